#!/usr/bin/env python3
"""evaluate-steering against the Python loop a researcher would write (issue #19): the same
dataset, model and three conditions; webdataset reading + numpy normalisation + onnxruntime
on one side, `ugvdata evaluate-steering` on the other, run alternately in the same session.

    python bench/steering.py --ugvdata target/release/ugvdata --model fixtures/models/netgated.onnx \
        --dataset DS [--dataset DS_4x ...] [--repeat 3]

Prints samples/s of each and their ratio, for ugvdata as it runs (each sensor's trunk once per
sample, the fusion head per condition) and with --whole-graph (the whole network per
condition, as the Python loop runs it: the like-for-like runtime comparison); the RMSEs of
both sides must agree. And ugvdata's peak RSS per dataset (flat in length
means the same peak for a dataset four times as long). Needs onnxruntime, webdataset, pillow,
numpy (tests/python/requirements.txt). Nothing here is a pass/fail check.
"""
import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "examples" / "train"))


def python_loop(model, dataset):
    """What a researcher's script does: read the shards, normalise with the model's
    statistics, run onnxruntime in batches of 16 for each condition, score RMSE."""
    import onnxruntime as ort
    from ugvdata_dataset import UgvDataset

    sess = ort.InferenceSession(str(model), providers=["CPUExecutionProvider"])
    c = json.loads(sess.get_modelmeta().custom_metadata_map["ugvdata.contract"])
    manifest = json.loads((Path(dataset) / "manifest.json").read_text())
    n, se = 0, {k: 0.0 for k in ("both", "camera_failed", "lidar_failed")}
    for split in manifest["splits"]:
        ds = UgvDataset(dataset, split=split, schedule=False, to_tensor=False, normalisation=c["normalisation"])
        batch = []
        for s in ds:
            batch.append(s)
            if len(batch) == 16:
                n += run_batch(sess, batch, se, c["output_scale"])
                batch = []
        if batch:
            n += run_batch(sess, batch, se, c["output_scale"])
    return n, {k: (v / n) ** 0.5 for k, v in se.items()}


def run_batch(sess, batch, se, scale):
    rgb = np.stack([s["rgb"] for s in batch])
    rng = np.stack([s["range"] for s in batch])
    y = np.array([s["steering"] for s in batch])
    for cond, (zr, zl) in {"both": (0, 0), "camera_failed": (1, 0), "lidar_failed": (0, 1)}.items():
        out = sess.run(None, {"rgb": np.zeros_like(rgb) if zr else rgb, "range": np.zeros_like(rng) if zl else rng})[0][:, 0]
        se[cond] += float(np.sum((out * scale - y) ** 2))
    return len(batch)


def ugvdata_run(exe, model, dataset, out, extra=()):
    shutil.rmtree(out, ignore_errors=True)
    t = time.perf_counter()
    p = subprocess.run(["/usr/bin/time", "-f", "%M", exe, "evaluate-steering", "--model", model,
                        "--dataset", dataset, "--out", out, "--json", *extra],
                       capture_output=True, text=True, check=True)
    dt = time.perf_counter() - t
    rss_kib = int(p.stderr.strip().splitlines()[-1])
    return dt, rss_kib, json.loads(p.stdout)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ugvdata", required=True)
    ap.add_argument("--model", required=True)
    ap.add_argument("--dataset", action="append", required=True)
    ap.add_argument("--repeat", type=int, default=3)
    a = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="ugv-steer-bench-"))
    try:
        print("| dataset | samples | Python loop samples/s | ugvdata samples/s | ratio "
              "| ugvdata --whole-graph samples/s | ratio | ugvdata peak RSS |")
        print("| --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
        for ds in a.dataset:
            py_t, us_t, wg_t, rss = [], [], [], []
            for _ in range(a.repeat):
                t = time.perf_counter()
                n, py_rmse = python_loop(a.model, ds)
                py_t.append(time.perf_counter() - t)
                dt, r, o = ugvdata_run(a.ugvdata, a.model, ds, work / "rep")
                us_t.append(dt)
                rss.append(r)
                dt, _, ow = ugvdata_run(a.ugvdata, a.model, ds, work / "rep", ["--whole-graph"])
                wg_t.append(dt)
                # The same work on both sides: the same samples and the same scores.
                for out in (o, ow):
                    assert out["samples"] == n, (out["samples"], n)
                    scores = next(iter(out["models"].values()))
                    for cond, v in py_rmse.items():
                        assert abs(scores[cond]["rmse"] - v) < 1e-3, (cond, scores[cond]["rmse"], v)
            py, us, wg = min(py_t), min(us_t), min(wg_t)
            print(f"| {ds} | {n} | {n / py:.0f} | {n / us:.0f} | {py / us:.2f}× | {n / wg:.0f} "
                  f"| {py / wg:.2f}× | {max(rss) / 1024:.0f} MiB |")
    finally:
        shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
