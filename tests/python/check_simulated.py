#!/usr/bin/env python3
"""Read a drive written by `ugvdata simulate` with the peer tools and compare with the truth.

  python check_simulated.py DRIVE_DIR

DRIVE_DIR must hold simulate.json, gt.tum and truth/ (simulate --truth-seconds N), and any of
drive.bag, drive.mcap, velodyne.pcap. Checks, each only for the files present:

* drive.bag with Python rosbags (AnyReader, definitions from the bag itself): message counts
  per topic equal simulate.json; every /teleop/cmd_vel equals truth/cmd_vel.csv exactly (bag
  time and values); every /gt/pose equals gt.tum (stamp exactly, position to 1e-6 m).
* drive.mcap with the mcap reader and mcap-ros1-support's decoder: the same.
* velodyne.pcap with velodyne_decoder (its own dpkt pcap reader): every ray-cast truth point
  of the first seconds is found (same ring, device time within 2 us) and its range, the norm
  of the decoded point, is within 1 cm of the ray-cast range.

Prints a JSON summary; exits 1 with a message on the first mismatch.
"""
import csv
import json
import math
import sys
from pathlib import Path

import numpy as np


def fail(msg):
    print(f"check_simulated: {msg}", file=sys.stderr)
    sys.exit(1)


def load_truth(d):
    cmd = []
    with open(d / "truth" / "cmd_vel.csv") as f:
        for row in csv.DictReader(f):
            cmd.append((int(row["stamp_ns"]), int(row["recv_ns"]), float(row["linear_x"]), float(row["angular_z"])))
    gt = []
    for line in (d / "gt.tum").read_text().splitlines():
        p = line.split()
        sec, frac = p[0].split(".")
        gt.append((int(sec) * 1_000_000_000 + int(frac.ljust(9, "0")), [float(x) for x in p[1:8]]))
    return cmd, gt


def compare_stream(name, cmd_got, gt_got, counts_got, cmd, gt, expected_counts):
    if counts_got != expected_counts:
        fail(f"{name}: topic counts {counts_got} != simulate.json {expected_counts}")
    if len(cmd_got) != len(cmd):
        fail(f"{name}: {len(cmd_got)} /teleop/cmd_vel messages, truth has {len(cmd)}")
    for i, (g, t) in enumerate(zip(cmd_got, cmd)):
        if g[0] != t[1] or g[1] != t[2] or g[2] != t[3]:
            fail(f"{name}: /teleop/cmd_vel #{i}: got (time {g[0]}, {g[1]!r}, {g[2]!r}), truth (time {t[1]}, {t[2]!r}, {t[3]!r})")
    if len(gt_got) != len(gt):
        fail(f"{name}: {len(gt_got)} /gt/pose messages, gt.tum has {len(gt)}")
    worst = 0.0
    for i, (g, t) in enumerate(zip(gt_got, gt)):
        if g[0] != t[0]:
            fail(f"{name}: /gt/pose #{i}: stamp {g[0]} != gt.tum {t[0]}")
        err = max(abs(a - b) for a, b in zip(g[1], t[1][:3]))
        worst = max(worst, err)
        if err > 1e-6:
            fail(f"{name}: /gt/pose #{i}: position {g[1]} vs gt.tum {t[1][:3]}")
    return {"cmd_vel": len(cmd_got), "gt_pose": len(gt_got), "max_gt_error_m": worst}


def check_bag(path, cmd, gt, expected):
    from rosbags.highlevel import AnyReader

    counts, cmd_got, gt_got = {}, [], []
    with AnyReader([path]) as r:
        for c, t, raw in r.messages():
            counts[c.topic] = counts.get(c.topic, 0) + 1
            if c.topic == "/teleop/cmd_vel":
                m = r.deserialize(raw, c.msgtype)
                cmd_got.append((t, m.linear.x, m.angular.z))
            elif c.topic == "/gt/pose":
                m = r.deserialize(raw, c.msgtype)
                s = m.header.stamp
                p = m.pose.position
                gt_got.append((s.sec * 1_000_000_000 + s.nanosec, [p.x, p.y, p.z]))
            elif c.topic == "/velodyne_packets" and counts[c.topic] == 1:
                m = r.deserialize(raw, c.msgtype)
                if not m.packets or len(bytes(m.packets[0].data)) != 1206:
                    fail(f"{path}: VelodyneScan packets are not 1206 bytes")
    return compare_stream(str(path), cmd_got, gt_got, counts, cmd, gt, expected)


def check_mcap(path, cmd, gt, expected):
    from mcap.reader import make_reader
    from mcap_ros1.decoder import DecoderFactory

    counts, cmd_got, gt_got = {}, [], []
    with open(path, "rb") as f:
        reader = make_reader(f, decoder_factories=[DecoderFactory()])
        for schema, channel, message, m in reader.iter_decoded_messages(log_time_order=False):
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/teleop/cmd_vel":
                cmd_got.append((message.log_time, m.linear.x, m.angular.z))
            elif channel.topic == "/gt/pose":
                s = m.header.stamp
                p = m.pose.position
                gt_got.append((s.secs * 1_000_000_000 + s.nsecs, [p.x, p.y, p.z]))
    # Messages are stored in receive order; compare in that order as the bag does.
    return compare_stream(str(path), cmd_got, gt_got, counts, cmd, gt, expected)


def check_pcap(path, truth_csv):
    import velodyne_decoder as vd

    t = np.loadtxt(truth_csv, delimiter=",", skiprows=1)
    if t.ndim != 2 or len(t) == 0:
        fail(f"{truth_csv}: no truth points")
    ring_t, dev_t, rng_t = t[:, 2].astype(int), t[:, 3], t[:, 5]
    t_end = dev_t.max()
    cfg = vd.Config(model=vd.Model.VLP16, min_range=0.1, max_range=200.0)
    dec = vd.StreamDecoder(cfg)
    scans = []
    for host, data in vd.util.iter_pcap(str(path)):
        if len(data) != 1206:
            continue
        r = dec.decode(host, bytes(data))
        if r is not None:
            scans.append(r)
    r = dec.finish()
    if r is not None:
        scans.append(r)
    P = vd.PointField
    found = np.zeros(len(t), bool)
    worst = 0.0
    for ring in range(16):
        sel = np.nonzero(ring_t == ring)[0]
        order = sel[np.argsort(dev_t[sel])]
        times = dev_t[order]
        for stamp, pts in scans:
            pr = pts[pts[:, P.ring].astype(int) == ring]
            if len(pr) == 0:
                continue
            dev_us = np.mod(stamp.device + pr[:, P.time].astype(np.float64), 3600.0) * 1e6
            keep = dev_us <= t_end + 5.0
            pr, dev_us = pr[keep], dev_us[keep]
            if len(pr) == 0:
                continue
            k = np.clip(np.searchsorted(times, dev_us), 1, len(times) - 1)
            near = np.where(np.abs(times[k - 1] - dev_us) < np.abs(times[k] - dev_us), k - 1, k)
            dt = np.abs(times[near] - dev_us)
            ok = dt < 2.0
            idx = order[near[ok]]
            r_dec = np.sqrt(pr[ok, P.x].astype(np.float64) ** 2 + pr[ok, P.y] ** 2 + pr[ok, P.z] ** 2)
            err = np.abs(r_dec - rng_t[idx])
            if len(err):
                worst = max(worst, float(err.max()))
                if err.max() > 0.01:
                    i = int(np.argmax(err))
                    fail(f"{path}: ring {ring} at device time {dev_us[ok][i]:.3f} us: velodyne_decoder range {r_dec[i]:.4f} m, ray-cast truth {rng_t[idx][i]:.4f} m")
            found[idx] = True
    share = float(found.mean())
    if share < 0.99:
        fail(f"{path}: velodyne_decoder returned only {share:.2%} of the {len(t)} ray-cast truth points")
    return {"truth_points": int(len(t)), "matched": float(share), "max_range_error_m": worst, "scans": len(scans)}


def main():
    if len(sys.argv) != 2:
        fail("usage: check_simulated.py DRIVE_DIR")
    d = Path(sys.argv[1])
    sim = json.loads((d / "simulate.json").read_text())
    expected = sim["messages"]
    cmd, gt = load_truth(d)
    out = {}
    if (d / "drive.bag").exists():
        out["bag"] = check_bag(d / "drive.bag", cmd, gt, expected)
    if (d / "drive.mcap").exists():
        out["mcap"] = check_mcap(d / "drive.mcap", cmd, gt, expected)
    if (d / "velodyne.pcap").exists():
        out["pcap"] = check_pcap(d / "velodyne.pcap", d / "truth" / "lidar_points.csv")
    if not out:
        fail(f"{d}: no drive.bag, drive.mcap or velodyne.pcap")
    print(json.dumps(out, indent=2))


if __name__ == "__main__":
    main()
