"""Trains one of the steering-fusion study's networks on a ugvdata dataset and exports ONNX.

    python examples/train/train_steering.py --net NetGated --train DS --val HELD_OUT \
        --out fixtures/models/netgated.onnx

The study's protocol (../shared/NETWORKS.md, docs/models.md): Huber loss (δ = 1) against the
human command, Adagrad at 0.01 with steps to 0.005 and 0.001, no bias terms, two stages —
first clean samples, then continued with the dataset's per-epoch failure schedule (40 %
corrupted: half the camera zeroed, half the LiDAR, after normalisation). The target is the
command / 100, so the network's output is of order 1; the contract says so.
"""
import argparse
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import CONTRACT_SCHEMA, dataset_identity, environment, load_split, normalisation, write_onnx  # noqa: E402
from nets import STEERING_NETS  # noqa: E402
from ugvdata_dataset import schedule  # noqa: E402

SCALE = 100.0


def predict(net, rgb, rng, zero=(), batch=64):
    net.eval()
    out = []
    with torch.no_grad():
        for i in range(0, len(rgb), batch):
            r = torch.from_numpy(rgb[i:i + batch])
            l = torch.from_numpy(rng[i:i + batch])
            if "rgb" in zero:
                r = torch.zeros_like(r)
            if "range" in zero:
                l = torch.zeros_like(l)
            out.append(net(r, l)[:, 0].numpy())
    return np.concatenate(out) * SCALE


def scores(pred, truth, mean, threshold):
    cls = lambda v: np.where(v < -threshold, 0, np.where(v > threshold, 2, 1))  # noqa: E731
    return {
        "rmse": float(np.sqrt(np.mean((pred - truth) ** 2))),
        "mae": float(np.mean(np.abs(pred - truth))),
        "class_accuracy": float(np.mean(cls(pred) == cls(truth))),
        "mean_predictor_rmse": float(np.sqrt(np.mean((mean - truth) ** 2))),
    }


CONDITIONS = {"both": (), "camera_failed": ("rgb",), "lidar_failed": ("range",)}


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--net", choices=sorted(STEERING_NETS), required=True)
    ap.add_argument("--train", required=True, help="dataset directory (its train split is used)")
    ap.add_argument("--val", help="held-out dataset directory (scored in the card, never trained on)")
    ap.add_argument("--val-split", default="train")
    ap.add_argument("--out", required=True, help="the .onnx to write; the card goes beside it (.md, .json)")
    ap.add_argument("--width", type=float, default=0.25, help="trunk kernel-count scale (study: 1)")
    ap.add_argument("--clean-epochs", type=int, default=8)
    ap.add_argument("--corrupt-epochs", type=int, default=12)
    ap.add_argument("--lr-steps", default="10,16", help="epochs after which lr becomes 0.005, 0.001 (study: 30,60)")
    ap.add_argument("--batch", type=int, default=32)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=2)
    a = ap.parse_args()
    torch.manual_seed(a.seed)
    torch.set_num_threads(a.threads)
    rng = np.random.default_rng(a.seed)
    t0 = time.time()
    tr = load_split(a.train, "train")
    manifest = tr["dataset"].manifest
    fs = manifest["failure_schedule"]
    threshold = manifest["pipeline"]["config"]["steering"]["straight_threshold"]
    y = tr["steering"] / SCALE
    n = len(y)
    print(f"{n} training samples loaded in {time.time() - t0:.0f} s", flush=True)
    net = STEERING_NETS[a.net](width=a.width)
    opt = torch.optim.Adagrad(net.parameters(), lr=0.01)
    steps = [int(s) for s in a.lr_steps.split(",")]
    loss_fn = torch.nn.HuberLoss(delta=1.0)
    key_pos = {k: i for i, k in enumerate(tr["keys"])}
    history = []
    total = a.clean_epochs + a.corrupt_epochs
    for epoch in range(total):
        lr = 0.01 if epoch < steps[0] else 0.005 if epoch < steps[1] else 0.001
        for g in opt.param_groups:
            g["lr"] = lr
        zero_rgb = np.zeros(n, bool)
        zero_rng = np.zeros(n, bool)
        if epoch >= a.clean_epochs:  # stage 2: the manifest's schedule, epochs counted from 0
            sched = schedule(tr["keys"], fs["seed"], epoch - a.clean_epochs, fs["fraction"], fs["camera_share"])
            for k, c in sched.items():
                zero_rgb[key_pos[k]] = c == "camera"
                zero_rng[key_pos[k]] = c == "lidar"
        net.train()
        order = rng.permutation(n)
        run = 0.0
        for i in range(0, n, a.batch):
            idx = order[i:i + a.batch]
            r = torch.from_numpy(tr["rgb"][idx])
            l = torch.from_numpy(tr["range"][idx])
            r[torch.from_numpy(zero_rgb[idx])] = 0
            l[torch.from_numpy(zero_rng[idx])] = 0
            loss = loss_fn(net(r, l)[:, 0], torch.from_numpy(y[idx]))
            opt.zero_grad()
            loss.backward()
            opt.step()
            run += loss.item() * len(idx)
        history.append({"epoch": epoch, "stage": "clean" if epoch < a.clean_epochs else "corrupted",
                        "lr": lr, "loss": run / n})
        print(f"epoch {epoch} ({history[-1]['stage']}, lr {lr}): Huber {run / n:.5f}  [{time.time() - t0:.0f} s]", flush=True)
    mean = float(tr["steering"].mean())
    train_pred = predict(net, tr["rgb"], tr["range"])
    metrics = {"train": scores(train_pred, tr["steering"], mean, threshold)}
    if a.val:
        # Held-out samples are normalised with the training split's moments, as the model
        # will be fed them (its contract), not with the held-out dataset's own.
        va = load_split(a.val, a.val_split, normalisation=normalisation(a.train, ["rgb_r", "rgb_g", "rgb_b", "range"]))
        metrics["held_out"] = {c: scores(predict(net, va["rgb"], va["range"], z), va["steering"], mean, threshold)
                               for c, z in CONDITIONS.items()}
        metrics["held_out_samples"] = len(va["keys"])
    norm = normalisation(a.train, ["rgb_r", "rgb_g", "rgb_b", "range"])
    contract = {
        "schema": CONTRACT_SCHEMA,
        "task": "steering",
        "network": a.net,
        "inputs": [
            {"name": "rgb", "shape": ["N", 3, 120, 160], "dtype": "float32",
             "normalise": "(pixel - mean) / std per channel, pixels 0-255, channels rgb_r rgb_g rgb_b",
             "failed": "all zeros after normalisation"},
            {"name": "range", "shape": ["N", 1, 16, 900], "dtype": "float32",
             "normalise": "(metres - mean) / std where a cell has a return, 0 where it has none",
             "failed": "all zeros after normalisation"},
        ],
        "outputs": [{"name": "steering", "shape": ["N", 1], "dtype": "float32",
                     "meaning": "steering command / 100: multiply by 100 for [-100, 100], negative = left"}],
        "output_scale": SCALE,
        "normalisation": norm,
        "straight_threshold": threshold,
        "mean_steering": mean,
    }
    example = (torch.zeros(1, 3, 120, 160), torch.zeros(1, 1, 16, 900))
    sha = write_onnx(net, example, a.out, contract, ["rgb", "range"], ["steering"])
    card = {
        "model": Path(a.out).name, "sha256": sha, "network": a.net, "task": "steering",
        "trained_on": dataset_identity(a.train),
        "held_out": dataset_identity(a.val) if a.val else None,
        "training": {"width": a.width, "clean_epochs": a.clean_epochs, "corrupt_epochs": a.corrupt_epochs,
                     "lr": [0.01, 0.005, 0.001], "lr_steps": steps, "batch": a.batch, "seed": a.seed,
                     "optimizer": "Adagrad", "loss": "Huber (delta 1) on command / 100", "bias_terms": False,
                     "samples": n, "seconds": round(time.time() - t0, 1), "history": history},
        "metrics": metrics,
        "parameters": sum(p.numel() for p in net.parameters()),
        "environment": environment(),
        "command": "python " + " ".join(sys.argv),
    }
    Path(a.out).with_suffix(".card.json").write_text(json.dumps(card, indent=2, sort_keys=True) + "\n")
    print(json.dumps(metrics, indent=2))


if __name__ == "__main__":
    main()
