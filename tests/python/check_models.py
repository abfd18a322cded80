"""onnxruntime as the oracle for ugvdata's tract inference.

    check_models.py steering MODEL.onnx DATASET REPORT_DIR [--limit 100]
    check_models.py scene MODEL.onnx DATASET PREDICTIONS.csv [--limit 100]

steering: for the first LIMIT samples of DATASET (read and normalised by
examples/train/ugvdata_dataset.py, the training side's reader), runs the model under the three
conditions with onnxruntime and compares with REPORT_DIR/predictions.parquet
(`<model>/<condition>` columns, steering units = output × output_scale).
scene: compares onnxruntime's probabilities of the dataset's frames with the class and
confidence `ugvdata classify --every 0` wrote for the frame of the same time.
Prints a JSON summary: samples compared, the largest absolute difference on the model's own
output scale, and class agreement.
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np
import onnxruntime as ort
import pyarrow.parquet as pq

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "examples" / "train"))
from ugvdata_dataset import UgvDataset  # noqa: E402


def contract_of(path):
    sess = ort.InferenceSession(str(path), providers=["CPUExecutionProvider"])
    meta = sess.get_modelmeta().custom_metadata_map
    return sess, json.loads(meta["ugvdata.contract"])


def first(ds, limit):
    out = []
    for s in ds:
        out.append(s)
        if len(out) == limit:
            break
    return out


def steering(a):
    sess, c = contract_of(a.model)
    scale = c["output_scale"]
    name = Path(a.model).stem
    table = pq.read_table(Path(a.report) / "predictions.parquet").to_pydict()
    row = {k: i for i, k in enumerate(table["key"])}
    worst, n = 0.0, 0
    for split in json.loads((Path(a.dataset) / "manifest.json").read_text())["splits"]:
        for cond, zero in (("both", ()), ("camera_failed", ("rgb",)), ("lidar_failed", ("range",))):
            ds = UgvDataset(a.dataset, split=split, schedule=False, to_tensor=False, normalisation=c["normalisation"])
            samples = first(ds, a.limit)
            rgb = np.stack([s["rgb"] for s in samples])
            rng = np.stack([s["range"] for s in samples])
            if "rgb" in zero:
                rgb = np.zeros_like(rgb)
            if "range" in zero:
                rng = np.zeros_like(rng)
            out = sess.run(None, {"rgb": rgb, "range": rng})[0][:, 0]
            ours = np.array([table[f"{name}/{cond}"][row[s["key"]]] for s in samples]) / scale
            worst = max(worst, float(np.max(np.abs(out - ours))))
            n += len(samples)
        break  # the first split holds enough samples
    return {"kind": "steering", "compared": n, "max_abs_diff": worst}


def scene(a):
    sess, c = contract_of(a.model)
    classes = c["classes"]
    by_time = {}
    for line in Path(a.predictions).read_text().splitlines()[1:]:
        if line.startswith("#"):
            continue
        t, cls, conf, drive = line.split(",")
        sec, frac = t.split(".")
        by_time[(drive, int(sec) * 1_000_000_000 + int(frac))] = (cls, float(conf))
    manifest = json.loads((Path(a.dataset) / "manifest.json").read_text())
    worst, agree, n = 0.0, 0, 0
    for split in manifest["splits"]:
        ds = UgvDataset(a.dataset, split=split, schedule=False, to_tensor=False, normalisation=c["normalisation"])
        for s in first(ds, a.limit - n):
            meta_time = s["time_ns"]
            key = (s["drive"], meta_time)
            if key not in by_time:
                raise SystemExit(f"no classify line for drive {s['drive']} at {meta_time} ns")
            p = sess.run(None, {c["inputs"][0]["name"]: s["rgb"][None]})[0][0]
            cls, conf = by_time[key]
            worst = max(worst, abs(float(p.max()) - conf))
            agree += classes[int(p.argmax())] == cls
            n += 1
        if n >= a.limit:
            break
    return {"kind": "scene", "compared": n, "max_abs_diff": worst, "class_agreement": agree / max(n, 1)}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("kind", choices=["steering", "scene"])
    ap.add_argument("model")
    ap.add_argument("dataset")
    ap.add_argument("result", help="steering: the report directory; scene: the predictions CSV")
    ap.add_argument("--limit", type=int, default=100)
    a = ap.parse_args()
    if a.kind == "steering":
        a.report = a.result
        r = steering(a)
    else:
        a.predictions = a.result
        r = scene(a)
    print(json.dumps(r))


if __name__ == "__main__":
    main()
