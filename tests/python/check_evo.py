#!/usr/bin/env python3
"""Cross-checks `ugvdata evaluate-odometry --est --ref --json` against evo's Python API.

For every case (trajectory pair × delta × alignment × association) evo computes RPE
(translation and rotation angle in degrees) and APE (translation after optional Umeyama
alignment) with the same settings; every statistic must agree to 1e-9 relative. KITTI drift is
recomputed with a numpy port of the KITTI devkit's evaluate_odometry.cpp.

Usage: check_evo.py UGVDATA CASES.json   (a list of {"est", "ref", "format", "args": [...]})
Prints one line per case and exits 1 on the first disagreement.
"""
import copy
import json
import subprocess
import sys

import numpy as np
from evo.core import metrics, sync
from evo.core.sync_method import SyncMethod
from evo.tools import file_interface

REL = 1e-9


def stats(err):
    err = np.asarray(err, dtype=float)
    return {"rmse": float(np.sqrt(np.mean(err ** 2))), "mean": float(np.mean(err)), "median": float(np.median(err)),
            "std": float(np.std(err)), "min": float(np.min(err)), "max": float(np.max(err)), "n": int(err.size)}


def arg(args, name, default):
    return args[args.index(name) + 1] if name in args else default


def evo_case(case):
    args = case.get("args", [])
    fmt = case.get("format", "tum")
    unit = arg(args, "--delta-unit", "frames" if fmt == "kitti" else "s")
    delta = float(arg(args, "--delta", "1" if unit == "frames" else "10"))
    if unit == "s":
        raise SystemExit("evo has no seconds delta; cases must use frames or m")
    all_pairs = arg(args, "--pairs", "consecutive") == "all"
    align = arg(args, "--align", "none")
    max_diff = float(arg(args, "--t-max-diff", "0.01"))
    method = SyncMethod.interpolation if arg(args, "--sync", "nearest") == "interpolate" else SyncMethod.nearest_time
    if fmt == "kitti":
        ref = file_interface.read_kitti_poses_file(case["ref"])
        est = file_interface.read_kitti_poses_file(case["est"])
    else:
        ref = file_interface.read_tum_trajectory_file(case["ref"])
        est = file_interface.read_tum_trajectory_file(case["est"])
        ref, est = sync.associate_trajectories(ref, est, max_diff=max_diff, sync_method=method)
    u = metrics.Unit.frames if unit == "frames" else metrics.Unit.meters
    d = int(delta) if unit == "frames" else delta
    out = {"matched": est.num_poses}
    for rel, key in [(metrics.PoseRelation.translation_part, "trans_m"), (metrics.PoseRelation.rotation_angle_deg, "rot_deg")]:
        r = metrics.RPE(rel, delta=d, delta_unit=u, all_pairs=all_pairs)
        r.process_data((ref, est))
        out.setdefault("rpe", {})[key] = stats(r.error)
    e = copy.deepcopy(est)
    if align != "none":
        e.align(ref, correct_scale=(align == "sim3"))
    a = metrics.APE(metrics.PoseRelation.translation_part)
    a.process_data((ref, e))
    out["ape"] = {"trans_m": stats(a.error)}
    return out, ref, est


def kitti_devkit(ref, est):
    """evaluate_odometry.cpp: every 10th first frame, lengths 100..800 m."""
    gt = ref.poses_se3
    res = est.poses_se3
    dist = [0.0]
    for i in range(1, len(gt)):
        dist.append(dist[-1] + float(np.linalg.norm(gt[i][:3, 3] - gt[i - 1][:3, 3])))
    t_err, r_err = [], []
    for first in range(0, len(gt), 10):
        for length in [100, 200, 300, 400, 500, 600, 700, 800]:
            last = next((i for i in range(first, len(dist)) if dist[i] > dist[first] + length), -1)
            if last == -1:
                continue
            dg = np.linalg.inv(gt[first]) @ gt[last]
            de = np.linalg.inv(res[first]) @ res[last]
            err = np.linalg.inv(de) @ dg
            a, b, c = err[0, 0], err[1, 1], err[2, 2]
            r_err.append(np.arccos(max(min(0.5 * (a + b + c - 1.0), 1.0), -1.0)) / length)
            t_err.append(np.linalg.norm(err[:3, 3]) / length)
    return 100.0 * np.mean(t_err), np.degrees(np.mean(r_err)), len(t_err)


def close(a, b):
    return abs(a - b) <= REL * max(abs(a), abs(b)) + 1e-12


def compare(path, ours, ref):
    if isinstance(ref, dict):
        for k, v in ref.items():
            compare(f"{path}.{k}", ours[k], v)
    elif isinstance(ref, int):
        if ours != ref:
            raise AssertionError(f"{path}: ugvdata {ours} != evo {ref}")
    elif not close(float(ours), float(ref)):
        raise AssertionError(f"{path}: ugvdata {ours!r} != evo {ref!r} (rel {abs(ours - ref) / max(abs(ref), 1e-300):.3g})")


def main():
    exe, cases_path = sys.argv[1], sys.argv[2]
    cases = json.load(open(cases_path))
    worst = 0.0
    for case in cases:
        cmd = [exe, "evaluate-odometry", "--est", case["est"], "--ref", case["ref"], "--format", case.get("format", "tum"), "--json"] + case.get("args", [])
        ours = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True).stdout)
        want, ref, est = evo_case(case)
        compare("matched", ours["matched"], want["matched"])
        compare("rpe", ours["rpe"], want["rpe"])
        compare("ape", ours["ape"], want["ape"])
        for sect in ("rpe", "ape"):
            for key, s in want[sect].items():
                for k in ("rmse", "mean", "median", "std", "min", "max"):
                    if s[k] != 0:
                        worst = max(worst, abs(ours[sect][key][k] - s[k]) / abs(s[k]))
        line = f"ok {case['est'].split('/')[-1]} {' '.join(case.get('args', []))}: matched {want['matched']}, RPE rmse {want['rpe']['trans_m']['rmse']:.6f} m / {want['rpe']['rot_deg']['rmse']:.6f} deg, APE rmse {want['ape']['trans_m']['rmse']:.6f}"
        if case.get("format") == "kitti":
            t, r, n = kitti_devkit(ref, est)
            k = ours["kitti"]["average"]
            if k["segments"] != n or not close(k["trans_pct"], t) or not close(k["rot_deg_per_m"], r):
                raise AssertionError(f"KITTI drift: ugvdata {k} != devkit {t} % {r} deg/m over {n}")
            line += f", KITTI {t:.4f} % {r:.6f} deg/m ({n} segments)"
        print(line)
    print(f"all {len(cases)} cases agree with evo; worst relative difference {worst:.3g}")


if __name__ == "__main__":
    main()
