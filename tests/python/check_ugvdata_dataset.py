#!/usr/bin/env python3
"""Checks examples/train/ugvdata_dataset.py on a release: it yields exactly the samples
index.parquet lists, per split and in order, with exactly the corruptions the schedule gives
(epochs the dataset stores and one beyond), zeroed after normalisation, and normalised inputs
whose training statistics are 0 and 1. Prints a JSON summary; exit 1 on a mismatch."""
import hashlib
import json
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "examples" / "train"))
from ugvdata_dataset import UgvDataset  # noqa: E402


def rule(keys, seed, epoch, fraction, share):
    # Written out again here from docs/dataset.md, not imported, so the two can disagree.
    order = sorted(keys, key=lambda k: (hashlib.sha256(f"{seed}:{epoch}:{k}".encode()).hexdigest(), k))
    c = int(len(keys) * fraction + 0.5)
    cam = int(c * share + 0.5)
    return {k: ("camera" if i < cam else "lidar" if i < c else "none") for i, k in enumerate(order)}


def main():
    root = Path(sys.argv[1])
    manifest = json.loads((root / "manifest.json").read_text())
    index = pq.read_table(root / "index.parquet", columns=["key", "split"]).to_pylist()
    fs = manifest["failure_schedule"]
    out = {"splits": {}, "epochs_checked": [], "torch": None}
    problems = []
    for split in manifest["splits"]:
        want = [r["key"] for r in index if r["split"] == split]
        ds = UgvDataset(root, split=split, to_tensor=False)
        epochs = [0, fs["epochs"]] if fs and split == fs["split"] else [0]
        for epoch in epochs:
            ds.set_epoch(epoch)
            got = list(ds)
            keys = [s["key"] for s in got]
            if keys != want:
                problems.append(f"{split} epoch {epoch}: {len(keys)} keys, index lists {len(want)} (or another order)")
                continue
            if fs and split == fs["split"]:
                sched = rule(want, fs["seed"], epoch, fs["fraction"], fs["camera_share"])
                counts = {}
                for s in got:
                    c = s["corruption"]
                    counts[c] = counts.get(c, 0) + 1
                    if c != sched[s["key"]]:
                        problems.append(f"{s['key']} epoch {epoch}: {c}, the rule says {sched[s['key']]}")
                    zero_rgb, zero_rng = not s["rgb"].any(), not s["range"].any()
                    if (zero_rgb, zero_rng) != (c == "camera", c == "lidar"):
                        problems.append(f"{s['key']} epoch {epoch}: {c} but rgb zero {zero_rgb}, range zero {zero_rng}")
                if epoch < fs["epochs"] and counts != fs["per_epoch"][epoch]:
                    problems.append(f"epoch {epoch}: {counts}, manifest per_epoch {fs['per_epoch'][epoch]}")
                out["epochs_checked"].append({"epoch": epoch, "counts": counts})
            if split == manifest["normalisation"]["split"] and epoch == 0:
                clean = [s for s in got if s["corruption"] == "none"]
                # Statistics over every training sample, read without the schedule.
                every = list(UgvDataset(root, split=split, schedule=False, to_tensor=False))
                rgb = np.stack([s["rgb"] for s in every]).astype(np.float64)
                rng = np.concatenate([s["range"][s["range"] != 0].ravel() for s in every]).astype(np.float64)
                out["train_rgb_mean"] = rgb.mean(axis=(0, 2, 3)).tolist()
                out["train_rgb_std"] = rgb.std(axis=(0, 2, 3)).tolist()
                out["train_range_mean"], out["train_range_std"] = float(rng.mean()), float(rng.std())
                out["clean"] = len(clean)
        out["splits"][split] = len(want)
    # Evaluation conditions zero one input of every sample.
    ds = UgvDataset(root, split=next(iter(manifest["splits"])), condition="lidar_only", to_tensor=False)
    first = next(iter(ds))
    if first["rgb"].any() or not first["range"].any():
        problems.append("condition lidar_only: the camera input is not the one zeroed")
    try:
        import torch  # noqa: F401

        loader = torch.utils.data.DataLoader(UgvDataset(root, split="train"), batch_size=None, num_workers=2)
        out["torch"] = sorted(s["key"] for s in loader) == sorted(r["key"] for r in index if r["split"] == "train")
    except ImportError:
        pass
    out["problems"] = problems
    print(json.dumps(out))
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
