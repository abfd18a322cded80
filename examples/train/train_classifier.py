"""Trains the scene classifier (industrial / parking lot / off-road) on a ugvdata camera
dataset and exports ONNX.

    python examples/train/train_classifier.py --train DS --val-split val \
        --out fixtures/models/scene.onnx

Not the study's classifier: it fine-tunes an ImageNet VGG16, whose weights cannot be
downloaded here. This is a small CNN (nets.SceneNet) trained from scratch on simulated frames
of the training route, with Adam and cross-entropy; flips and brightness jitter as
augmentation. Its output is the softmax over the dataset's classes, in their order.
"""
import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import CONTRACT_SCHEMA, dataset_identity, environment, load_split, normalisation, write_onnx  # noqa: E402
from nets import SceneNet  # noqa: E402


def predict(net, x, batch=64):
    net.eval()
    with torch.no_grad():
        return np.concatenate([net(torch.from_numpy(x[i:i + batch])).numpy() for i in range(0, len(x), batch)])


def accuracy(prob, y):
    return float(np.mean(prob.argmax(1) == y)) if len(y) else float("nan")


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--train", required=True, help="dataset directory (camera input, environment labels)")
    ap.add_argument("--val", help="dataset directory to score (default: --train)")
    ap.add_argument("--val-split", default="val")
    ap.add_argument("--out", required=True)
    ap.add_argument("--epochs", type=int, default=12)
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--lr", type=float, default=2e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    torch.manual_seed(a.seed)
    torch.set_num_threads(a.threads)
    rng = np.random.default_rng(a.seed)
    t0 = time.time()
    tr = load_split(a.train, "train")
    classes = tr["dataset"].manifest["sample_format"]["classes"]
    x, y = tr["rgb"], tr["class_index"]
    print(f"{len(y)} training frames, per class {np.bincount(y, minlength=len(classes)).tolist()}", flush=True)
    net = SceneNet(len(classes))
    opt = torch.optim.Adam(net.parameters(), lr=a.lr, weight_decay=1e-4)
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, a.epochs)
    loss_fn = torch.nn.CrossEntropyLoss()
    history = []
    for epoch in range(a.epochs):
        net.train()
        order = rng.permutation(len(y))
        run, correct = 0.0, 0
        for i in range(0, len(y), a.batch):
            idx = order[i:i + a.batch]
            xb = torch.from_numpy(x[idx])
            flip = torch.from_numpy(rng.random(len(idx)) < 0.5)
            xb[flip] = torch.flip(xb[flip], dims=[3])
            xb = xb * torch.from_numpy(rng.uniform(0.85, 1.15, (len(idx), 1, 1, 1)).astype(np.float32)) \
                + torch.from_numpy(rng.normal(0, 0.1, (len(idx), 3, 1, 1)).astype(np.float32))
            yb = torch.from_numpy(y[idx])
            logits = net.logits(xb)
            loss = loss_fn(logits, yb)
            opt.zero_grad()
            loss.backward()
            opt.step()
            run += loss.item() * len(idx)
            correct += int((logits.argmax(1) == yb).sum())
        sched.step()
        history.append({"epoch": epoch, "loss": run / len(y), "train_accuracy": correct / len(y)})
        print(f"epoch {epoch}: loss {run / len(y):.4f} acc {correct / len(y):.4f} [{time.time() - t0:.0f} s]", flush=True)
    metrics = {"train_accuracy": accuracy(predict(net, x), y)}
    va = load_split(a.val or a.train, a.val_split, normalisation=normalisation(a.train, ["rgb_r", "rgb_g", "rgb_b"]))
    if va["rgb"] is not None:
        p = predict(net, va["rgb"])
        metrics["val_accuracy"] = accuracy(p, va["class_index"])
        metrics["val_frames"] = int(len(va["class_index"]))
        metrics["val_confusion"] = [[int(np.sum((va["class_index"] == t) & (p.argmax(1) == q)))
                                     for q in range(len(classes))] for t in range(len(classes))]
    h, w = x.shape[2], x.shape[3]
    contract = {
        "schema": CONTRACT_SCHEMA,
        "task": "scene",
        "network": "SceneNet",
        "inputs": [{"name": "image", "shape": ["N", 3, h, w], "dtype": "float32",
                    "normalise": "(pixel - mean) / std per channel, pixels 0-255, channels rgb_r rgb_g rgb_b"}],
        "outputs": [{"name": "probabilities", "shape": ["N", len(classes)], "dtype": "float32",
                     "meaning": "softmax over classes, in the order of `classes`"}],
        "classes": classes,
        "normalisation": normalisation(a.train, ["rgb_r", "rgb_g", "rgb_b"]),
        "jpeg_scaling": tr["dataset"].manifest["pipeline"]["config"]["camera"]["jpeg_scaling"],
    }
    net.eval()
    sha = write_onnx(net, (torch.zeros(1, 3, h, w),), a.out, contract, ["image"], ["probabilities"])
    card = {
        "model": Path(a.out).name, "sha256": sha, "network": "SceneNet", "task": "scene",
        "classes": classes, "trained_on": dataset_identity(a.train),
        "training": {"epochs": a.epochs, "batch": a.batch, "lr": a.lr, "optimizer": "Adam, cosine schedule",
                     "seed": a.seed, "frames": int(len(y)), "seconds": round(time.time() - t0, 1),
                     "history": history, "pretrained": False},
        "metrics": metrics, "parameters": sum(p.numel() for p in net.parameters()),
        "environment": environment(), "command": "python " + " ".join(sys.argv),
    }
    Path(a.out).with_suffix(".card.json").write_text(json.dumps(card, indent=2, sort_keys=True) + "\n")
    print(json.dumps(metrics, indent=2))


if __name__ == "__main__":
    main()
