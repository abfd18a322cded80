#!/usr/bin/env python3
"""Reads a `ugvdata build-dataset` output with stock clients and checks it against itself.

* webdataset iterates every tar shard: members per sample, PNG / npy shapes, json labels;
* pyarrow reads every Parquet shard: the same samples, rgb/range bytes equal to the tar's;
* every shard's sha256 and sample count equal manifest.json;
* normalisation statistics equal numpy float64 over the training split (1e-6 relative);
* the failure schedule reproduces from the documented rule (sha256 ranking), and
* index.parquet lists every sample with its shard.

Usage: check_dataset.py DATASET_DIR [--json]   (exit 0 = every check passed)
"""
from __future__ import annotations

import argparse
import hashlib
import io
import json
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import webdataset as wds
from PIL import Image


def fail(msg: str) -> None:
    print(f"FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def sha256(p: Path) -> str:
    h = hashlib.sha256()
    with open(p, "rb") as f:
        for b in iter(lambda: f.read(1 << 20), b""):
            h.update(b)
    return h.hexdigest()


def schedule(keys, seed, epoch, fraction, camera_share):
    """The documented failure-schedule rule, from the manifest's `failure_schedule.rule`."""
    ranked = sorted(keys, key=lambda k: (hashlib.sha256(f"{seed}:{epoch}:{k}".encode()).hexdigest(), k))
    c = int(len(keys) * fraction + 0.5)
    cam = int(c * camera_share + 0.5)
    return {k: "camera" if i < cam else "lidar" if i < c else "none" for i, k in enumerate(ranked)}


def close(a: float, b: float, rel: float = 1e-6) -> bool:
    return abs(a - b) <= rel * max(abs(a), abs(b), 1e-12)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("dataset", type=Path)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    d = a.dataset
    m = json.loads((d / "manifest.json").read_text())
    stats = json.loads((d / "stats.json").read_text())
    if m["schema"] != "ugvdata/dataset/1":
        fail(f"schema {m['schema']}")
    if stats["normalisation"] != m["normalisation"]:
        fail("stats.json normalisation differs from manifest.json")
    fmt = m["sample_format"]
    hwc = fmt["rgb_shape_hwc"]
    rshape = fmt["range_shape"]

    # --- shard files: hashes, sizes
    for s in m["shards"]:
        p = d / s["path"]
        if p.stat().st_size != s["bytes"]:
            fail(f"{s['path']}: {p.stat().st_size} bytes, manifest says {s['bytes']}")
        if sha256(p) != s["sha256"]:
            fail(f"{s['path']}: sha256 differs from the manifest")

    # --- webdataset: every sample of every tar shard
    tar_samples = {}
    tars = [s for s in m["shards"] if s["format"] == "webdataset"]
    for s in tars:
        n = 0
        for sample in wds.WebDataset(str(d / s["path"]), shardshuffle=False, empty_check=False):
            key = sample["__key__"]
            meta = json.loads(sample["json"])
            if meta["key"] != key or meta["split"] != s["split"]:
                fail(f"{s['path']}: sample {key}: json key/split {meta['key']}/{meta['split']}")
            rec = {"meta": meta}
            if hwc:
                img = np.asarray(Image.open(io.BytesIO(sample["rgb.png"])))
                if list(img.shape) != hwc or img.dtype != np.uint8:
                    fail(f"{s['path']}: {key}.rgb.png is {img.shape} {img.dtype}, expected {hwc} uint8")
                rec["rgb"] = img
            if rshape:
                if "range.npy" in sample:
                    r = np.load(io.BytesIO(sample["range.npy"]))
                else:
                    r = np.asarray(Image.open(io.BytesIO(sample["range.png"]))).astype(np.float32)[None] * 0.004
                if list(r.shape) != rshape:
                    fail(f"{s['path']}: {key} range {r.shape}, expected {rshape}")
                rec["range"] = r
            if key in tar_samples:
                fail(f"sample {key} appears twice")
            tar_samples[key] = rec
            n += 1
        if n != s["samples"]:
            fail(f"{s['path']}: webdataset found {n} samples, manifest says {s['samples']}")

    # --- pyarrow: every Parquet shard, equal to the tar samples
    pq_samples = {}
    for s in (s for s in m["shards"] if s["format"] == "parquet"):
        t = pq.read_table(d / s["path"])
        if t.num_rows != s["samples"]:
            fail(f"{s['path']}: {t.num_rows} rows, manifest says {s['samples']}")
        for row in t.to_pylist():
            k = row["key"]
            rec = {"meta": row}
            if hwc:
                rec["rgb"] = np.frombuffer(row["rgb"], np.uint8).reshape(hwc)
            if rshape:
                rec["range"] = np.frombuffer(row["range"], "<f4").reshape(rshape)
            pq_samples[k] = rec
            if k in tar_samples:
                tr = tar_samples[k]
                tm = tr["meta"]
                for f in ("lidar_time_ns", "camera_time_ns", "steering", "class", "class_index", "drive", "split"):
                    if tm.get(f) != row[f]:
                        fail(f"{k}: {f} json {tm.get(f)!r} vs parquet {row[f]!r}")
                if tm["corruption"] != row["corruption"]:
                    fail(f"{k}: corruption json vs parquet")
                if (tm["skew_ms"] is None) != (row["skew_ns"] is None) or (
                    row["skew_ns"] is not None and abs(tm["skew_ms"] * 1e6 - row["skew_ns"]) > 1):
                    fail(f"{k}: skew json {tm['skew_ms']} ms vs parquet {row['skew_ns']} ns")
                if hwc and not np.array_equal(tr["rgb"], rec["rgb"]):
                    fail(f"{k}: rgb.png pixels differ from the parquet rgb")
                if rshape and "range.npy" in tar_samples[k] and not np.array_equal(tr["range"], rec["range"]):
                    fail(f"{k}: range.npy differs from the parquet range")
                if rshape and not np.allclose(tr["range"], rec["range"], atol=0.0021):
                    fail(f"{k}: range image differs from the parquet range")
    samples = pq_samples or tar_samples
    if tar_samples and pq_samples and set(tar_samples) != set(pq_samples):
        fail("tar and parquet shards hold different sample keys")
    if len(samples) != m["samples"]:
        fail(f"{len(samples)} samples read, manifest says {m['samples']}")
    for split, v in m["splits"].items():
        n = sum(1 for r in samples.values() if r["meta"]["split"] == split)
        if n != v["samples"]:
            fail(f"split {split}: {n} samples read, manifest says {v['samples']}")

    # --- index.parquet
    idx = pq.read_table(d / m["sample_index"]["path"]).to_pylist()
    if sha256(d / m["sample_index"]["path"]) != m["sample_index"]["sha256"]:
        fail("index.parquet sha256")
    if sorted(r["key"] for r in idx) != sorted(samples):
        fail("index.parquet keys differ from the shards' samples")
    shard_of = {}
    for s in m["shards"]:
        stem = s["path"].rsplit(".", 1)[0]
        shard_of.setdefault(stem, s)
    for r in idx:
        s = shard_of.get(r["shard"])
        if s is None or s["split"] != r["split"] or not (s["first_key"] <= r["key"] <= s["last_key"]):
            fail(f"index.parquet: {r['key']} in shard {r['shard']}?")

    # --- normalisation: numpy float64 over the training split
    train = m["normalisation"]["split"]
    ch = m["normalisation"]["channels"]
    tr = [r for r in samples.values() if r["meta"]["split"] == train]
    checked = []
    if tr and hwc:
        px = np.stack([r["rgb"] for r in tr]).astype(np.float64)
        for i, name in enumerate(("rgb_r", "rgb_g", "rgb_b")):
            v = px[..., i]
            want = {"count": v.size, "mean": v.mean(), "std": v.std(), "min": v.min(), "max": v.max()}
            got = ch[name]
            if got["count"] != want["count"] or not all(close(got[k], want[k]) for k in ("mean", "std", "min", "max")):
                fail(f"normalisation {name}: manifest {got} vs numpy {want}")
            checked.append(name)
    if tr and rshape and "range" in ch:
        rr = np.stack([r["range"] for r in tr]).astype(np.float64)
        v = rr[:, 0][rr[:, 0] > 0]
        want = {"count": v.size, "mean": v.mean(), "std": v.std(), "min": v.min(), "max": v.max()}
        got = ch["range"]
        # tar range.png stores 4 mm steps; exact checks need the float32 (npy / parquet) values
        if pq_samples or "range.npy" in fmt["tar_members"]:
            if got["count"] != want["count"] or not all(close(got[k], want[k]) for k in ("mean", "std", "min", "max")):
                fail(f"normalisation range: manifest {got} vs numpy {want}")
            checked.append("range")

    # --- failure schedule from the documented rule
    fs = m.get("failure_schedule")
    epochs_checked = 0
    if fs:
        keys = sorted(k for k, r in samples.items() if r["meta"]["split"] == fs["split"])
        for e in range(fs["epochs"]):
            want = schedule(keys, fs["seed"], e, fs["fraction"], fs["camera_share"])
            for k in keys:
                if samples[k]["meta"]["corruption"][e] != want[k]:
                    fail(f"failure schedule epoch {e}: {k} is {samples[k]['meta']['corruption'][e]}, rule says {want[k]}")
            counts = {c: list(want.values()).count(c) for c in ("camera", "lidar", "none")}
            if {k: v for k, v in fs["per_epoch"][e].items()} != {k: v for k, v in counts.items() if v}:
                fail(f"failure schedule epoch {e}: manifest counts {fs['per_epoch'][e]} vs {counts}")
            epochs_checked += 1
        for k, r in samples.items():
            if r["meta"]["split"] != fs["split"] and r["meta"]["corruption"]:
                fail(f"{k}: non-training sample with a corruption schedule")

    out = {
        "samples": len(samples),
        "tar_samples": len(tar_samples),
        "parquet_samples": len(pq_samples),
        "splits": {s: v["samples"] for s, v in m["splits"].items()},
        "normalisation_checked": checked,
        "schedule_epochs_checked": epochs_checked,
        "keys": sorted(samples),
        "steering": {k: r["meta"]["steering"] for k, r in samples.items()},
        "class": {k: r["meta"]["class"] for k, r in samples.items()},
        "lidar_time_ns": {k: r["meta"]["lidar_time_ns"] for k, r in samples.items()},
        "camera_time_ns": {k: r["meta"]["camera_time_ns"] for k, r in samples.items()},
    }
    print(json.dumps(out) if a.json else f"OK: {len(samples)} samples, checked {checked}, {epochs_checked} schedule epochs")


if __name__ == "__main__":
    main()
