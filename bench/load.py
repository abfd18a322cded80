#!/usr/bin/env python3
"""bench/load.py: N concurrent ingest + build-dataset pipelines against the same N run one
after another (issue #22): every concurrent output must be byte-identical to its sequential
twin, and the peak memory of the N together must stay within N x the peak of one run.

Each pipeline is `ugvdata ingest DRIVE --out STORE` then `ugvdata build-dataset --drives
STORE --out DATASET` on its own simulated drive (different seeds, so different bytes), with
the shipped NetGated recipe. Memory is sampled every 10 ms from /proc: the sum of the
resident set sizes of every live ugvdata process is the "together" figure; a single run's
figure is the larger peak of its ingest and its build (from the same sampler).

Usage:
  bench/load.py                          # 8 pipelines on 60 s corridor drives
  bench/load.py --pipelines 8 --seconds 120 --work /tmp/ugvdata-load
Environment: CARGO_TARGET_DIR (where `cargo build --release` put the binary).
"""
from __future__ import annotations

import argparse
import hashlib
import json
import os
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TARGET = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
BIN = TARGET / "release" / "ugvdata"
RECIPE = ROOT / "pipelines" / "corridor-steering.toml"


class RssSampler:
    """Samples the summed RSS of every running ugvdata process until stopped."""

    def __init__(self) -> None:
        self.peak_kb = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def __enter__(self) -> "RssSampler":
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join()

    def _run(self) -> None:
        while not self._stop.is_set():
            total = 0
            for pid in os.listdir("/proc"):
                if not pid.isdigit():
                    continue
                try:
                    with open(f"/proc/{pid}/status") as f:
                        status = f.read()
                except OSError:
                    continue  # the process ended between listdir and open
                if "\nName:\tugvdata\n" not in "\n" + status:
                    continue
                for line in status.splitlines():
                    if line.startswith("VmRSS:"):
                        total += int(line.split()[1])
            self.peak_kb = max(self.peak_kb, total)
            time.sleep(0.01)


def run(cmd: list[str]) -> None:
    r = subprocess.run(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    if r.returncode != 0:
        sys.exit(f"failed ({r.returncode}): {' '.join(cmd)}\n{r.stderr}")


def pipeline(drive: Path, store: Path, dataset: Path) -> None:
    run([str(BIN), "ingest", str(drive), "--out", str(store), "--force"])
    run([str(BIN), "build-dataset", "--pipeline", str(RECIPE), "--drives", str(store),
         "--out", str(dataset), "--force"])


def tree_digest(root: Path) -> dict[str, str]:
    out = {}
    for p in sorted(root.rglob("*")):
        if p.is_file():
            out[str(p.relative_to(root))] = hashlib.sha256(p.read_bytes()).hexdigest()
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pipelines", type=int, default=8)
    ap.add_argument("--seconds", type=int, default=60)
    ap.add_argument("--work", type=Path, default=Path("/tmp/ugvdata-load"))
    ap.add_argument("--json", action="store_true", help="print the figures as JSON")
    a = ap.parse_args()
    if not BIN.exists():
        sys.exit(f"{BIN} not found: run `cargo build --release` first")
    # Same output names under seq/ and par/: a store's name is its drive's name, which the
    # dataset records (and seeds its split with), so only the parent may differ.
    for sub in ("seq", "par"):
        (a.work / sub).mkdir(parents=True, exist_ok=True)
    n = a.pipelines

    drives = []
    for i in range(n):
        d = a.work / f"drive-{a.seconds}s-seed{i + 1}"
        if not (d / "simulate.json").exists():
            run([str(BIN), "simulate", "--world", "corridor", "--seconds", str(a.seconds),
                 "--seed", str(i + 1), "--out", str(d), "--force"])
        drives.append(d / "drive.bag")

    seq_peak = 0
    t0 = time.perf_counter()
    for i, drive in enumerate(drives):
        with RssSampler() as s:
            pipeline(drive, a.work / "seq" / f"store-{i}", a.work / "seq" / f"ds-{i}")
        seq_peak = max(seq_peak, s.peak_kb)
    seq_wall = time.perf_counter() - t0

    t0 = time.perf_counter()
    with RssSampler() as s:
        threads = [threading.Thread(target=pipeline, args=(d, a.work / "par" / f"store-{i}", a.work / "par" / f"ds-{i}"))
                   for i, d in enumerate(drives)]
        for t in threads:
            t.start()
        for t in threads:
            t.join()
    par_wall = time.perf_counter() - t0
    par_peak = s.peak_kb

    identical = 0
    for i in range(n):
        for kind in ("store", "ds"):
            a_, b_ = tree_digest(a.work / "seq" / f"{kind}-{i}"), tree_digest(a.work / "par" / f"{kind}-{i}")
            if a_ != b_:
                diff = sorted(k for k in set(a_) | set(b_) if a_.get(k) != b_.get(k))
                sys.exit(f"pipeline {i}: concurrent {kind} differs from the sequential one in {diff[:5]}")
        identical += 1

    fig = {
        "pipelines": n,
        "drive_seconds": a.seconds,
        "cores": os.cpu_count(),
        "sequential_wall_s": round(seq_wall, 2),
        "concurrent_wall_s": round(par_wall, 2),
        "one_run_peak_rss_mb": round(seq_peak / 1024, 1),
        "concurrent_peak_rss_mb": round(par_peak / 1024, 1),
        "peak_ratio_vs_n_runs": round(par_peak / (n * seq_peak), 3),
        "identical_pipelines": identical,
    }
    if a.json:
        print(json.dumps(fig, indent=2))
    else:
        print(f"{n} pipelines (ingest + build-dataset) of {a.seconds} s corridor drives, {os.cpu_count()} cores")
        print(f"  sequential: {seq_wall:.1f} s wall, one run's peak RSS {seq_peak / 1024:.0f} MB")
        print(f"  concurrent: {par_wall:.1f} s wall, peak RSS of all {n} together {par_peak / 1024:.0f} MB "
              f"= {fig['peak_ratio_vs_n_runs']:.2f} x ({n} x one run)")
        print(f"  outputs byte-identical to the sequential runs: {identical}/{n}")
    if par_peak > n * seq_peak:
        sys.exit(f"peak memory of the {n} together exceeds {n} x one run")


if __name__ == "__main__":
    main()
