#!/usr/bin/env python3
"""Load a ugvdata release with nothing but numpy and the standard library.

  python docs/examples/load_release.py RELEASE_DIR [--epoch 0]

1. checks every file against SHA256SUMS (what `sha256sum -c SHA256SUMS` does);
2. reads the WebDataset tar shards with `tarfile`: `<key>.rgb.png` (decoded here with zlib),
   `<key>.range.npy` (np.load) and `<key>.json`;
3. normalises with the training-split statistics in stats.json (range: valid cells only);
4. applies the failure schedule of `--epoch` (zeroes the camera or the LiDAR input), after
   re-deriving it from the documented seeded rule and checking it equals the sample's labels;
5. prints a JSON summary (samples per split, normalised means/stds of the training split).
"""
import argparse
import hashlib
import io
import json
import struct
import sys
import tarfile
import zlib
from pathlib import Path

import numpy as np


def png_rgb8(data: bytes) -> np.ndarray:
    """Decodes an 8-bit RGB, non-interlaced PNG (what ugvdata writes) to H×W×3 uint8."""
    assert data[:8] == b"\x89PNG\r\n\x1a\n", "not a PNG"
    pos, idat, w = 8, b"", None
    while pos < len(data):
        n, kind = struct.unpack(">I4s", data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        if kind == b"IHDR":
            w, h, depth, ctype, _, _, interlace = struct.unpack(">IIBBBBB", body)
            assert depth == 8 and ctype == 2 and interlace == 0, "expected 8-bit RGB"
        elif kind == b"IDAT":
            idat += body
        pos += 12 + n
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + 3 * w)
    out = np.zeros((h, 3 * w), np.int32)
    prev = np.zeros(3 * w, np.int32)
    for y in range(h):
        f, line = raw[y, 0], raw[y, 1:].astype(np.int32)
        if f == 0:
            cur = line
        elif f == 2:
            cur = (line + prev) & 255
        else:  # 1 (sub), 3 (average), 4 (Paeth) depend on the byte to the left: plain Python
            ln, pv = line.tolist(), prev.tolist()
            cur = [0] * (3 * w)
            for x in range(3 * w):
                a = cur[x - 3] if x >= 3 else 0
                b = pv[x]
                c = pv[x - 3] if x >= 3 else 0
                if f == 1:
                    pred = a
                elif f == 3:
                    pred = (a + b) >> 1
                else:
                    p = a + b - c
                    pa, pb, pc = abs(p - a), abs(p - b), abs(p - c)
                    pred = a if pa <= pb and pa <= pc else b if pb <= pc else c
                cur[x] = (ln[x] + pred) & 255
            cur = np.array(cur, np.int32)
        out[y] = cur
        prev = cur
    return out.reshape(h, w, 3).astype(np.uint8)


def schedule(keys, seed, epoch, fraction, camera_share):
    """docs/dataset.md: rank keys by sha256("seed:epoch:key"), corrupt the first `fraction`."""
    ranked = sorted(keys, key=lambda k: (hashlib.sha256(f"{seed}:{epoch}:{k}".encode()).hexdigest(), k))
    c = int(len(keys) * fraction + 0.5)
    cam = int(c * camera_share + 0.5)
    return {k: "camera" if i < cam else "lidar" if i < c else "none" for i, k in enumerate(ranked)}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("release", type=Path)
    ap.add_argument("--epoch", type=int, default=0)
    a = ap.parse_args()
    root = a.release
    for line in (root / "SHA256SUMS").read_text().splitlines():
        want, name = line.split("  ", 1)
        got = hashlib.sha256((root / name).read_bytes()).hexdigest()
        if got != want:
            sys.exit(f"{name}: sha256 {got} != {want}")
    manifest = json.loads((root / "manifest.json").read_text())
    ch = json.loads((root / "stats.json").read_text())["normalisation"]["channels"]
    mean = np.array([ch[c]["mean"] for c in ("rgb_r", "rgb_g", "rgb_b")])
    std = np.array([ch[c]["std"] for c in ("rgb_r", "rgb_g", "rgb_b")])
    samples, per_split, train_rgb, train_range = {}, {}, [], []
    for shard in manifest["shards"]:
        if shard["format"] != "webdataset":
            continue
        with tarfile.open(root / shard["path"]) as tar:
            for m in tar.getmembers():
                key, ext = m.name.split(".", 1)
                samples.setdefault(key, {})[ext] = tar.extractfile(m).read()
    for key, files in samples.items():
        meta = json.loads(files["json"])
        per_split[meta["split"]] = per_split.get(meta["split"], 0) + 1
        rgb = (png_rgb8(files["rgb.png"]).astype(np.float64) - mean) / std       # H×W×3
        x = {"rgb": rgb.transpose(2, 0, 1)}                                      # 3×H×W
        if "range.npy" in files:
            rng = np.load(io.BytesIO(files["range.npy"])).astype(np.float64)      # 1×16×900
            valid = rng > 0
            x["range"] = np.where(valid, (rng - ch["range"]["mean"]) / ch["range"]["std"], 0.0)
        if meta["split"] == "train":
            train_rgb.append(x["rgb"])
            if "range" in x:
                train_range.append(x["range"][valid])
        corrupt = meta["corruption"][a.epoch] if meta.get("corruption") else "none"
        if corrupt == "camera":
            x["rgb"] = np.zeros_like(x["rgb"])
        elif corrupt == "lidar" and "range" in x:
            x["range"] = np.zeros_like(x["range"])
    fs = manifest["failure_schedule"]
    train_keys = [k for k, f in samples.items() if json.loads(f["json"])["split"] == "train"]
    if fs.get("fraction"):
        want = schedule(train_keys, manifest["pipeline"]["config"]["seed"], a.epoch, fs["fraction"], fs["camera_share"])
        for k in train_keys:
            assert json.loads(samples[k]["json"])["corruption"][a.epoch] == want[k], k
    rgb = np.stack(train_rgb)
    out = {
        "samples": len(samples),
        "splits": per_split,
        "train_rgb_mean": rgb.mean(axis=(0, 2, 3)).round(6).tolist(),
        "train_rgb_std": rgb.std(axis=(0, 2, 3)).round(6).tolist(),
        "schedule_checked": len(train_keys) if fs.get("fraction") else 0,
    }
    if train_range:
        r = np.concatenate(train_range)
        out["train_range_mean"], out["train_range_std"] = round(float(r.mean()), 6), round(float(r.std()), 6)
    print(json.dumps(out))


if __name__ == "__main__":
    main()
