#!/usr/bin/env python3
"""Relative and absolute pose error on big trajectories: `ugvdata evaluate-odometry` vs evo.

Writes a ground-truth and an estimated TUM file of N poses (100 Hz, a wandering planar drive
with a drifting estimate), then alternates runs of
  ugvdata:  evaluate-odometry --est E --ref R --delta 1 --delta-unit frames --align se3 --json
            (a whole process: read both files, associate, RPE translation + rotation, APE)
  evo:      the same in one Python process with evo's API (read_tum_trajectory_file,
            associate_trajectories, RPE translation and rotation_angle_deg, align, APE),
            timed after the imports,
and prints the median wall times, the ratio and poses/s. Checks the two agree.

Usage: bench/rpe_vs_evo.py --ugvdata target/release/ugvdata [--poses 1000000] [--repeat 3] [--work DIR]
"""
import argparse
import copy
import json
import statistics
import subprocess
import time
from pathlib import Path

import numpy as np


def write_pair(work: Path, n: int):
    gt, est = work / f"gt_{n}.tum", work / f"est_{n}.tum"
    if gt.exists() and est.exists():
        return gt, est
    rng = np.random.default_rng(1)
    t = 1.7e9 + np.arange(n) * 0.01
    w = np.cumsum(rng.normal(0, 0.002, n))
    yaw = np.cumsum(0.01 * np.sin(w))
    x = np.cumsum(0.02 * np.cos(yaw))
    y = np.cumsum(0.02 * np.sin(yaw))
    z = 0.01 * np.sin(np.arange(n) / 500.0)
    for path, (xx, yy, yw) in [(gt, (x, y, yaw)), (est, (x * 1.01 + np.cumsum(rng.normal(0, 1e-4, n)), y + np.cumsum(rng.normal(0, 1e-4, n)), yaw + np.cumsum(rng.normal(0, 1e-5, n))))]:
        q = np.stack([np.zeros(n), np.zeros(n), np.sin(yw / 2), np.cos(yw / 2)], axis=1)
        np.savetxt(path, np.column_stack([t, xx, yy, z, q]), fmt="%.6f %.9f %.9f %.9f %.9f %.9f %.9f %.9f")
    return gt, est


def run_evo(gt, est):
    from evo.core import metrics, sync
    from evo.tools import file_interface
    t0 = time.perf_counter()
    ref = file_interface.read_tum_trajectory_file(str(gt))
    e = file_interface.read_tum_trajectory_file(str(est))
    ref, e = sync.associate_trajectories(ref, e, max_diff=0.01)
    out = {}
    for rel, key in [(metrics.PoseRelation.translation_part, "trans"), (metrics.PoseRelation.rotation_angle_deg, "rot")]:
        r = metrics.RPE(rel, delta=1, delta_unit=metrics.Unit.frames)
        r.process_data((ref, e))
        out[key] = r.get_statistic(metrics.StatisticsType.rmse)
    al = copy.deepcopy(e)
    al.align(ref)
    a = metrics.APE(metrics.PoseRelation.translation_part)
    a.process_data((ref, al))
    out["ape"] = a.get_statistic(metrics.StatisticsType.rmse)
    return time.perf_counter() - t0, out


def run_ours(exe, gt, est):
    t0 = time.perf_counter()
    p = subprocess.run([exe, "evaluate-odometry", "--est", str(est), "--ref", str(gt), "--delta", "1", "--delta-unit", "frames", "--align", "se3", "--json"], check=True, capture_output=True, text=True)
    dt = time.perf_counter() - t0
    j = json.loads(p.stdout)
    return dt, {"trans": j["rpe"]["trans_m"]["rmse"], "rot": j["rpe"]["rot_deg"]["rmse"], "ape": j["ape"]["trans_m"]["rmse"]}


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--ugvdata", required=True)
    ap.add_argument("--poses", type=int, default=1_000_000)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--work", type=Path, default=Path("/tmp/ugvdata-bench-rpe"))
    a = ap.parse_args()
    a.work.mkdir(parents=True, exist_ok=True)
    gt, est = write_pair(a.work, a.poses)
    ours, theirs = [], []
    for _ in range(a.repeat):
        dt, o = run_ours(a.ugvdata, gt, est)
        ours.append(dt)
        dt, e = run_evo(gt, est)
        theirs.append(dt)
    for k in o:
        assert abs(o[k] - e[k]) <= 1e-9 * abs(e[k]), (k, o[k], e[k])
    mo, me = statistics.median(ours), statistics.median(theirs)
    mb = (gt.stat().st_size + est.stat().st_size) / 1e6
    print(f"| poses | ugvdata (s) | evo (s) | ratio | ugvdata poses/s | ugvdata MB/s |")
    print(f"| ---: | ---: | ---: | ---: | ---: | ---: |")
    print(f"| {a.poses:,} | {mo:.3f} | {me:.3f} | {me / mo:.1f}× | {a.poses / mo:,.0f} | {mb / mo:.0f} |")
    print(f"runs: ugvdata {[round(x, 3) for x in ours]}, evo {[round(x, 3) for x in theirs]}; RPE rmse {o['trans']:.6f} m, {o['rot']:.6f} deg, APE {o['ape']:.6f} m (equal to 1e-9)")


if __name__ == "__main__":
    main()
