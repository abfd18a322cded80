#!/usr/bin/env python3
"""Recomputes a steering dataset from the raw bag with peer tools only and compares it with
what `ugvdata build-dataset` wrote (its Parquet shards).

Independent path: rosbags reads the bag; velodyne_decoder decodes each VelodyneScan; the range
image follows schemas/range-image-encoding.md (row = 15 - ring, column = floor((90 - az) / 0.2),
nearest return); the camera frame is the latest header.stamp <= scan stamp; steering is the
latest /teleop/cmd_vel (bag time) <= scan stamp, x -100 (REP-103: positive angular.z turns left;
labels are negative = left), clamped to [-100, 100]; the JPEG is
decoded and resized with Pillow (BILINEAR).

Usage: independent_dataset.py DRIVE.bag DATASET_DIR [--max-skew-ms 50] [--window-ms 250]
Prints a JSON report; exit 0 when every check passes.
"""
from __future__ import annotations

import argparse
import io
import json
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq
import velodyne_decoder as vd
from PIL import Image
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore

NS = 1_000_000_000


def stamp(h) -> int:
    return int(h.stamp.sec) * NS + int(h.stamp.nanosec)


def fail(msg):
    print(f"FAIL: {msg}", file=sys.stderr)
    sys.exit(1)


def range_image(pts, cols=900):
    x, y, z = (pts[:, i].astype(np.float64) for i in range(3))
    az = np.degrees(np.arctan2(y, x))
    col = np.floor((90.0 - az) / (180.0 / cols)).astype(np.int64)
    row = 15 - pts[:, 6].astype(np.int64)
    rng = np.sqrt(x * x + y * y + z * z)
    m = (col >= 0) & (col < cols) & (row >= 0) & (row < 16) & (rng > 0)
    cell = row[m] * cols + col[m]
    r = rng[m]
    order = np.lexsort((r, cell))
    cs = cell[order]
    first = np.ones(len(cs), bool)
    first[1:] = cs[1:] != cs[:-1]
    img = np.zeros(16 * cols, np.float32)
    img[cell[order[first]]] = r[order[first]]
    return img.reshape(16, cols)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("bag", type=Path)
    ap.add_argument("dataset", type=Path)
    ap.add_argument("--max-skew-ms", type=float, default=50.0)
    ap.add_argument("--window-ms", type=float, default=250.0)
    a = ap.parse_args()

    scans, cams, cmds = [], [], []
    with AnyReader([a.bag], default_typestore=get_typestore(Stores.ROS1_NOETIC)) as r:
        cons = [c for c in r.connections if c.topic in ("/velodyne_packets", "/camera/image_raw/compressed", "/teleop/cmd_vel")]
        for con, t, raw in r.messages(connections=cons):
            msg = r.deserialize(raw, con.msgtype)
            if con.topic == "/velodyne_packets":
                scans.append((stamp(msg.header), [(p.stamp.sec + p.stamp.nanosec * 1e-9, p.data.tobytes()) for p in msg.packets]))
            elif con.topic == "/camera/image_raw/compressed":
                cams.append((stamp(msg.header), msg.data.tobytes()))
            else:
                cmds.append((t, msg.angular.z))
    cams.sort(key=lambda c: c[0])
    cmds.sort(key=lambda c: c[0])
    cam_t = np.array([c[0] for c in cams], np.int64)
    cmd_t = np.array([c[0] for c in cmds], np.int64)
    by_stamp = {s[0]: s for s in scans}

    m = json.loads((a.dataset / "manifest.json").read_text())
    scaling = m["pipeline"]["config"]["camera"]["jpeg_scaling"]
    rows = []
    for s in m["shards"]:
        if s["format"] == "parquet":
            rows += pq.read_table(a.dataset / s["path"]).to_pylist()
    if not rows:
        fail("no parquet samples")

    # Which scans an independent pipeline keeps: an earlier camera frame within the skew and a
    # command within the window (ugvdata also drops partial revolutions: at most the first and last).
    eligible = []
    for st, pk in scans:
        ci = np.searchsorted(cam_t, st, side="right") - 1
        ki = np.searchsorted(cmd_t, st, side="right") - 1
        if ci < 0 or ki < 0 or st - cam_t[ci] > a.max_skew_ms * 1e6 or st - cmd_t[ki] > a.window_ms * 1e6:
            continue
        eligible.append(st)
    ours = sorted(r["lidar_time_ns"] for r in rows)
    if not set(ours) <= set(eligible):
        fail(f"{len(set(ours) - set(eligible))} samples at scan times no independent scan has")
    missing = sorted(set(eligible) - set(ours))
    if len(missing) > 2:
        fail(f"{len(missing)} eligible scans missing from the dataset (at most the partial first/last may be)")

    decoder = vd.ScanDecoder(vd.Config(model=vd.Model.VLP16))
    worst_rgb_mean, worst_rgb_max, cells_total, cells_agree, range_err = 0.0, 0, 0, 0, 0.0
    same_cell_close, ours_cells, ours_matched = 0, 0, 0
    for r in rows:
        st = r["lidar_time_ns"]
        ci = int(np.searchsorted(cam_t, st, side="right") - 1)
        ki = int(np.searchsorted(cmd_t, st, side="right") - 1)
        if r["camera_time_ns"] != int(cam_t[ci]):
            fail(f"{r['key']}: camera frame {r['camera_time_ns']}, independent {int(cam_t[ci])}")
        if r["skew_ns"] != int(cam_t[ci]) - st:
            fail(f"{r['key']}: skew {r['skew_ns']} vs {int(cam_t[ci]) - st}")
        want_steer = max(-100.0, min(100.0, -cmds[ki][1] * 100.0))
        if r["steering"] != want_steer:
            fail(f"{r['key']}: steering {r['steering']} vs {want_steer}")
        # camera: Pillow vs ugvdata. jpeg_scaling "none": full decode + BILINEAR resize (ours:
        # zune-jpeg + Pillow-exact resize); "dct": Pillow's draft() (libjpeg-turbo's reduced
        # IDCT, as ours) and the same resize if the size still differs.
        h, w, _ = m["sample_format"]["rgb_shape_hwc"]
        im = Image.open(io.BytesIO(cams[ci][1]))
        if scaling == "dct":
            im.draft("RGB", (w, h))
        im = im.convert("RGB")
        if im.size != (w, h):
            im = im.resize((w, h), Image.Resampling.BILINEAR)
        ref = np.asarray(im).astype(np.int16)
        got = np.frombuffer(r["rgb"], np.uint8).reshape(h, w, 3).astype(np.int16)
        d = np.abs(ref - got)
        worst_rgb_mean = max(worst_rgb_mean, float(d.mean()))
        worst_rgb_max = max(worst_rgb_max, int(d.max()))
        # range image
        pv = vd.PacketVector()
        for t, data in by_stamp[st][1]:
            pv.append(vd.VelodynePacket(t, data))
        _, pts = decoder.decode(pv)
        want = range_image(pts)
        ours_img = np.frombuffer(r["range"], "<f4").reshape(m["sample_format"]["range_shape"])[0]
        both = (want > 0) & (ours_img > 0)
        cells_total += int(((want > 0) | (ours_img > 0)).sum())
        cells_agree += int(both.sum())
        same_cell_close += int((np.abs(want - ours_img)[both] < 0.005).sum())
        # A return 0.2 deg from a column edge may land one column over in either decoder
        # (the firing spacing equals the column width): every ugvdata cell must have a
        # velodyne_decoder return in the same row within one column, within 5 mm.
        occ = np.argwhere(ours_img > 0)
        pad = np.pad(want, ((0, 0), (1, 1)))
        near = np.stack([pad[:, 0:-2], pad[:, 1:-1], pad[:, 2:]])
        d = np.abs(near[:, occ[:, 0], occ[:, 1]] - ours_img[occ[:, 0], occ[:, 1]])
        d[near[:, occ[:, 0], occ[:, 1]] == 0] = np.inf
        best = d.min(axis=0)
        ours_cells += len(best)
        ours_matched += int((best < 0.005).sum())
        range_err = max(range_err, float(np.percentile(best[np.isfinite(best)], 99)) if np.isfinite(best).any() else 0.0)
    rep = {
        "samples": len(rows), "scans": len(scans), "eligible": len(eligible), "missing_partial": len(missing),
        "jpeg_scaling": scaling, "rgb_mean_abs_diff_worst": worst_rgb_mean, "rgb_max_abs_diff": worst_rgb_max,
        "range_cells_both": cells_agree / max(cells_total, 1),
        "range_same_cell_within_5mm": same_cell_close / max(cells_agree, 1),
        "range_cells_matched_within_one_column": ours_matched / max(ours_cells, 1),
        "range_p99_err_m": range_err,
    }
    print(json.dumps(rep))
    if scaling == "dct" and worst_rgb_max != 0:
        fail(f"DCT-scaled frames differ from Pillow's draft() (both libjpeg-turbo's reduced IDCT): {rep}")
    if worst_rgb_mean > 1.0 or worst_rgb_max > 24:
        fail(f"camera pixels differ from Pillow more than JPEG decoders do: {rep}")
    # Measured: 98.4 % of cells occupied in both, 99.5 % of ugvdata cells matched within one
    # column; the p99 difference (2.9 mm) is velodyne_decoder ranging sqrt(x²+y²+z²) with the
    # beam offsets where ugvdata keeps the measured distance.
    if rep["range_cells_both"] < 0.97 or rep["range_cells_matched_within_one_column"] < 0.99 or range_err > 0.005:
        fail(f"range images differ: {rep}")


if __name__ == "__main__":
    main()
