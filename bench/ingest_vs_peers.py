#!/usr/bin/env python3
"""Side-by-side benchmark of `ugvdata info`/`ingest` and the Python peers on one drive.

For each input (a ROS1 bag and a plain MCAP written by ../shared/peers/make_drive.py) it runs,
alternating A B A B ... so machine drift hits both sides alike:

  cat            cat FILE > /dev/null                          (the I/O floor)
  ugv-ingest     ugvdata ingest FILE --out TMP --force          (whole file → drive store)
  ugv-small      ugvdata ingest FILE --topic <small topics>     (IMU, odometry, TF, Twist decoded)
  ugv-info       ugvdata info FILE --json                       (index only)
  ugv-read       read_decode FILE --raw                         (every message's bytes, no output)
  ugv-decode     read_decode FILE --types <small types>         (read + typed decode of small messages)
  peer-raw       rosbags / mcap reader: every message's raw bytes
  peer-small     rosbags AnyReader: deserialise the small-message topics only

and prints the median wall time, MB/s, messages/s, peak RSS and ugvdata/peer ratios.
Usage: bench/ingest_vs_peers.py DRIVE_DIR [--ugvdata target/release/ugvdata] [--repeat 3]
       (build first: cargo build --release && cargo build --release -p ugv-formats --example read_decode)
Python: a venv with `rosbags` and `mcap` (../shared/peers/requirements-peers.txt).
"""
from __future__ import annotations

import argparse
import shutil
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

SMALL_TYPES = ("sensor_msgs/msg/Imu", "nav_msgs/msg/Odometry", "tf2_msgs/msg/TFMessage",
               "geometry_msgs/msg/Twist", "geometry_msgs/msg/PoseStamped")

PEER_RAW = r"""
import sys
p = sys.argv[1]
n = 0
if p.endswith('.bag'):
    from rosbags.rosbag1 import Reader
    with Reader(p) as r:
        for _, _, raw in r.messages():
            n += 1
else:
    from mcap.reader import make_reader
    with open(p, 'rb') as f:
        for _ in make_reader(f).iter_messages():
            n += 1
print(n)
"""

PEER_SMALL = r"""
import sys
from rosbags.highlevel import AnyReader
from rosbags.typesys import Stores, get_typestore
p, types = sys.argv[1], sys.argv[2].split(',')
n = 0
with AnyReader([__import__('pathlib').Path(p)], default_typestore=get_typestore(Stores.ROS2_JAZZY)) as r:
    cons = [c for c in r.connections if c.msgtype in types]
    for c, _, raw in r.messages(connections=cons):
        r.deserialize(raw, c.msgtype)
        n += 1
print(n)
"""


def measure(cmd: list[str]) -> tuple[float, int, str]:
    """Wall seconds, peak RSS in MiB, stdout — using GNU time's accounting of the child."""
    t = time.perf_counter()
    p = subprocess.run(["/usr/bin/time", "-f", "%M", *cmd], stdout=subprocess.PIPE,
                       stderr=subprocess.PIPE, text=True)
    wall = time.perf_counter() - t
    if p.returncode not in (0, 3):
        sys.exit(f"failed ({p.returncode}): {' '.join(cmd)}\n{p.stderr}")
    rss_kib = int(p.stderr.strip().splitlines()[-1])
    return wall, rss_kib // 1024, p.stdout


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("drive", type=Path)
    ap.add_argument("--ugvdata", default="target/release/ugvdata")
    ap.add_argument("--read-decode", default="target/release/examples/read_decode")
    ap.add_argument("--python", default=sys.executable)
    ap.add_argument("--out-dir", default="/dev/shm", help="where drive stores are written (tmpfs keeps disk writeback out of the figures)")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--json", type=Path)
    a = ap.parse_args()

    inputs = [p for p in (a.drive / "drive.bag", a.drive / "drive_ros2.mcap") if p.exists()]
    tmp = Path(tempfile.mkdtemp(prefix="ugv-bench-", dir=a.out_dir))
    results = {}
    for f in inputs:
        size_mb = f.stat().st_size / 1e6
        info = json.loads(subprocess.run([a.ugvdata, "info", str(f), "--json"], check=True,
                                         stdout=subprocess.PIPE, text=True).stdout)
        total = info["messages"]
        small = [t for t in info["topics"] if t["type"].replace("/msg/", "/") in
                 {s.replace("/msg/", "/") for s in SMALL_TYPES}]
        n_small = sum(t["count"] for t in small)
        topic_args = [x for t in small for x in ("--topic", t["topic"])]
        cmds = {
            "cat": ["sh", "-c", f"cat '{f}' > /dev/null"],
            "ugv-ingest": [a.ugvdata, "ingest", str(f), "--out", str(tmp / "d"), "--force"],
            "ugv-small": [a.ugvdata, "ingest", str(f), "--out", str(tmp / "s"), "--force", *topic_args],
            "ugv-info": [a.ugvdata, "info", str(f), "--json"],
            "ugv-read": [a.read_decode, str(f), "--raw"],
            "ugv-decode": [a.read_decode, str(f), "--types", ",".join(SMALL_TYPES)],
            "peer-raw": [a.python, "-c", PEER_RAW, str(f)],
            "peer-small": [a.python, "-c", PEER_SMALL, str(f), ",".join(SMALL_TYPES)],
        }
        runs = {k: [] for k in cmds}
        measure(cmds["cat"])  # warm the page cache
        for _ in range(a.repeat):
            for k, c in cmds.items():
                runs[k].append(measure(c)[:2])
        med = {k: statistics.median(w for w, _ in v) for k, v in runs.items()}
        rss = {k: max(r for _, r in v) for k, v in runs.items()}
        r = {
            "file": f.name, "size_mb": round(size_mb, 1), "messages": total, "small_messages": n_small,
            "median_s": {k: round(v, 3) for k, v in med.items()},
            "peak_rss_mib": rss,
            "ingest_mb_s": round(size_mb / med["ugv-ingest"], 1),
            "ingest_msgs_s": round(total / med["ugv-ingest"]),
            "ingest_vs_cat": round(med["ugv-ingest"] / med["cat"], 2),
            "peer_raw_msgs_s": round(total / med["peer-raw"]),
            "ingest_speedup_vs_peer_raw": round(med["peer-raw"] / med["ugv-ingest"], 2),
            "small_msgs_s": round(n_small / med["ugv-small"]),
            "peer_small_msgs_s": round(n_small / med["peer-small"]),
            "small_speedup_vs_peer": round(med["peer-small"] / med["ugv-small"], 2),
            "read_speedup_vs_peer_raw": round(med["peer-raw"] / med["ugv-read"], 2),
            "decode_msgs_s": round(n_small / med["ugv-decode"]),
            "decode_speedup_vs_peer": round(med["peer-small"] / med["ugv-decode"], 2),
        }
        results[f.name] = r
        print(f"\n== {f.name}: {r['size_mb']} MB, {total} messages ({n_small} small)")
        for k in cmds:
            print(f"  {k:11} median {med[k]:8.3f} s   peak RSS {rss[k]:6d} MiB")
        print(f"  ingest: {r['ingest_mb_s']} MB/s, {r['ingest_msgs_s']} msgs/s, "
              f"{r['ingest_vs_cat']}x the time of cat, {r['ingest_speedup_vs_peer_raw']}x faster than the peer's raw read")
        print(f"  ingest of the small topics only: {r['small_msgs_s']} msgs/s vs peer deserialising them "
              f"{r['peer_small_msgs_s']} msgs/s = {r['small_speedup_vs_peer']}x (ingest also hashes the whole input)")
        print(f"  read every message: {r['read_speedup_vs_peer_raw']}x the peer's raw read")
        print(f"  read + decode small messages: {r['decode_msgs_s']} msgs/s = {r['decode_speedup_vs_peer']}x the peer")
    shutil.rmtree(tmp, ignore_errors=True)
    if a.json:
        a.json.write_text(json.dumps(results, indent=1) + "\n")


if __name__ == "__main__":
    main()
