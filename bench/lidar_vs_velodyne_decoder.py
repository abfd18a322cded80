#!/usr/bin/env python3
"""Side-by-side VLP-16 decode benchmark: ugv-algo (Rust) vs velodyne_decoder 3.1 (C++ core).

Input: a VLP-16 pcap of >= 100k data packets, by default the peer kit's synthetic 150 s drive
(`make_drive.py --seconds 150 --containers pcap --seed 3`, generated when absent, ~1-2 min).

Rounds alternate A B A B ... (`--rounds`, 5 by default, after one warm-up of each side) so
machine drift hits both sides alike:

  A   ours, one process per round (`benches/decode.rs`, 1 untimed warm-up pass per mode):
        decode     packet -> points, payloads in memory, one thread
        scans      payloads in memory -> ScanAssembler -> scans        (= StreamDecoder)
        e2e        pcap file -> ugv_formats reader -> scans            (= read_pcap)
        e2e-range  e2e + one 16x900 range image per scan
  A2  ours with --threads N (default 2) on decode / scans / range (payloads in memory, the
      packets cut into N contiguous chunks, one assembler per chunk: N-1 extra partial scans)
  B   velodyne_decoder in this process, single thread:
        stream     StreamDecoder.decode(host_s, payload) over payloads in memory
        read_pcap  vd.read_pcap(pcap) end to end (dpkt in Python + C++ decode)
        pcap-range read_pcap + the peer kit's numpy range image per scan
                   (ref_pipeline.range_image: the same 16x900, -90..90 deg, nearest rule)

Same work on both sides: ours runs with `--config vd` = velodyne_decoder's defaults (ranges
0.1..200 m, one rotation rate per packet, packet-granular cut at 180 deg, split gap 300 ms),
so both count the same points (after the zero-range drop and the same range filter) and cut
the same scans; the script checks the totals against each other and against the number of
non-zero returns in the payloads, and exits non-zero when they disagree.

Printed: median wall time per mode, packets/s, points/s, scans and range images/s, the
throughput ratio ours/peer, allocations per packet and per scan on our side (counting global
allocator, timed runs only: `decode` allocates nothing per packet; the scan modes allocate
each scan's ten point columns, ~10 per scan, never per point), and what else was running
(`top -bn1`; the machine has 2 cores). Single-return captures (the non-zero-returns check
counts every slot).

Usage: bench/lidar_vs_velodyne_decoder.py [--pcap PCAP] [--rounds 5] [--threads 2]
       [--bin target/release/deps/decode-HASH] [--json OUT]
Python: /work/venv-peers (velodyne-decoder 3.1.0, numpy, dpkt).
"""
from __future__ import annotations

import argparse
import importlib.metadata
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import velodyne_decoder as vd

VD_VERSION = importlib.metadata.version("velodyne-decoder")
REPO = Path(__file__).resolve().parent.parent
PEERS = REPO.parent / "shared" / "peers"
DEFAULT_DIR = REPO.parent / "bench" / "lidar150"
OUR_MODES = ["decode", "scans", "e2e", "e2e-range"]
OUR_MT_MODES = ["decode", "scans", "range"]
PEER_MODES = ["stream", "read_pcap", "pcap-range"]
# (our mode, peer mode, what is compared)
PAIRS = [
    ("decode", "stream", "decode only (ours: no scan assembly) vs StreamDecoder"),
    ("scans", "stream", "payloads in memory -> scans"),
    ("e2e", "read_pcap", "pcap file -> scans, end to end"),
    ("e2e-range", "pcap-range", "pcap -> scans -> range images"),
]


def sh(cmd: list[str], **kw) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, check=True, text=True, stdout=subprocess.PIPE, **kw)


def ensure_pcap(a) -> Path:
    if a.pcap:
        return a.pcap
    pcap = a.out_dir / "velodyne.pcap"
    if pcap.exists():
        print(f"reusing {pcap}")
        return pcap
    cmd = [sys.executable, str(PEERS / "make_drive.py"), "--seconds", str(a.seconds),
           "--containers", "pcap", "--out-dir", str(a.out_dir), "--seed", str(a.seed)]
    print("generating:", " ".join(cmd), flush=True)
    t = time.perf_counter()
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL)
    print(f"  {time.perf_counter() - t:.0f} s")
    return pcap


def build_bench() -> Path:
    cmd = ["cargo", "build", "--release", "-p", "ugv-algo", "--benches", "--message-format=json"]
    print("building:", " ".join(cmd[:-1]), flush=True)
    out = sh(cmd, cwd=REPO).stdout
    exe = None
    for line in out.splitlines():
        try:
            m = json.loads(line)
        except json.JSONDecodeError:
            continue
        t = m.get("target") or {}
        if m.get("reason") == "compiler-artifact" and t.get("name") == "decode" and "bench" in t.get("kind", []):
            exe = m.get("executable")
    if not exe:
        sys.exit("could not find the decode bench executable in cargo's output")
    return Path(exe)


def machine_load() -> tuple[str, list[str]]:
    """`top -bn1 | head -15` and the processes using > 10 % CPU (besides top)."""
    top = sh(["top", "-bn1"]).stdout.splitlines()
    head = "\n".join(top[:15])
    busy = []
    for line in top[7:]:
        f = line.split()
        if len(f) >= 12 and f[11] != "top":
            try:
                cpu = float(f[8])
            except ValueError:
                continue
            if cpu > 10.0:
                busy.append(f"{f[11]} (pid {f[0]}) {cpu:.0f}% CPU")
    return head, busy


def ours(exe: Path, pcap: Path, modes: list[str], threads: int) -> dict[str, dict]:
    cmd = [str(exe), "--pcap", str(pcap), "--mode", ",".join(modes), "--threads", str(threads),
           "--warmup", "1", "--repeat", "1", "--config", "vd", "--json"]
    res = {}
    for line in sh(cmd).stdout.splitlines():
        m = json.loads(line)
        if m["kind"] == "input":
            res["_input"] = m
        else:
            res[m["mode"]] = m
    return res


class Peer:
    """velodyne_decoder runs, in this process."""

    def __init__(self, pcap: Path):
        sys.path.insert(0, str(PEERS))
        from ref_pipeline import range_image  # the peer kit's own numpy range image

        self.range_image = range_image
        self.pcap = pcap
        self.cfg = vd.Config(model=vd.Model.VLP16, cut_angle=180.0)
        # Payloads in memory, untimed.
        self.stamps, self.payloads = [], []
        for host, data in vd.util.iter_pcap(str(pcap)):
            if len(data) == vd.PACKET_SIZE:
                self.stamps.append(host)
                self.payloads.append(bytes(data))

    def nonzero_returns(self) -> int:
        blob = np.frombuffer(b"".join(self.payloads), np.uint8).reshape(-1, 1206)[:, :1200]
        d = blob.reshape(-1, 12, 100)[:, :, 4:].reshape(-1, 12, 32, 3)
        dist = d[..., 0].astype(np.uint16) | (d[..., 1].astype(np.uint16) << 8)
        return int(np.count_nonzero(dist))

    def run(self, mode: str) -> dict:
        n_scans = n_pts = n_img = 0
        t = time.perf_counter()
        if mode == "stream":
            dec = vd.StreamDecoder(self.cfg)
            for ts, pl in zip(self.stamps, self.payloads):
                r = dec.decode(ts, pl)
                if r is not None:
                    n_scans += 1
                    n_pts += len(r[1])
            r = dec.finish()
            if r is not None:
                n_scans += 1
                n_pts += len(r[1])
        else:
            cfg = vd.Config(model=vd.Model.VLP16, cut_angle=180.0)
            for s in vd.read_pcap(self.pcap, config=cfg):
                n_scans += 1
                n_pts += len(s.points)
                if mode == "pcap-range":
                    self.range_image(s.points)
                    n_img += 1
        secs = time.perf_counter() - t
        return {"mode": mode, "seconds": secs, "packets": len(self.payloads), "points": n_pts,
                "scans": n_scans, "range_images": n_img}


def med(runs: list[dict]) -> float:
    return statistics.median(r["seconds"] for r in runs)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--pcap", type=Path, help="VLP-16 pcap (default: the generated drive)")
    ap.add_argument("--out-dir", type=Path, default=DEFAULT_DIR)
    ap.add_argument("--seconds", type=float, default=150)
    ap.add_argument("--seed", type=int, default=3)
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--threads", type=int, default=2, help="threads of the multi-core runs (1: skip)")
    ap.add_argument("--bin", type=Path, help="the decode bench binary (default: build it)")
    ap.add_argument("--json", type=Path, help="results (default: OUT_DIR/lidar_vs_velodyne_decoder.json)")
    a = ap.parse_args(argv)

    pcap = ensure_pcap(a)
    exe = a.bin or build_bench()
    head0, busy0 = machine_load()
    print(f"pcap: {pcap} ({pcap.stat().st_size / 1e6:.1f} MB)\nours: {exe}")
    print(f"machine: {os.cpu_count()} CPUs, {platform.processor() or platform.machine()}, "
          f"Python {platform.python_version()}, velodyne-decoder {VD_VERSION} (pylib {vd.__version__}), "
          f"numpy {np.__version__}")
    print(head0)

    peer = Peer(pcap)
    nonzero = peer.nonzero_returns()
    print(f"{len(peer.payloads)} data packets, {nonzero} non-zero returns")
    if len(peer.payloads) < 100_000:
        print("warning: fewer than 100k packets")

    # Warm-up of each side, then A B A B ...
    ours(exe, pcap, ["decode"], 1)
    for m in PEER_MODES:
        peer.run(m)
    runs = {"ours": [], "ours_mt": [], "peer": []}
    busy_seen = set(busy0)
    for r in range(a.rounds):
        runs["ours"].append(ours(exe, pcap, OUR_MODES, 1))
        if a.threads > 1:
            runs["ours_mt"].append(ours(exe, pcap, OUR_MT_MODES, a.threads))
        runs["peer"].append({m: peer.run(m) for m in PEER_MODES})
        busy_seen.update(machine_load()[1])
        print(f"round {r + 1}/{a.rounds}: ours scans {runs['ours'][-1]['scans']['seconds']:.3f} s, "
              f"peer stream {runs['peer'][-1]['stream']['seconds']:.3f} s", flush=True)
    head1, busy1 = machine_load()

    # Apples to apples: the same points and scans on both sides.
    o, p = runs["ours"][0], runs["peer"][0]
    inp = o["_input"]
    checks = {
        "packets": (inp["packets"], len(peer.payloads)),
        "non-zero returns": (inp["nonzero_returns"], nonzero),
        "points, payloads -> scans (scans vs stream)": (o["scans"]["points"], p["stream"]["points"]),
        "points, end to end (e2e vs read_pcap)": (o["e2e"]["points"], p["read_pcap"]["points"]),
        "points, decode only vs stream": (o["decode"]["points"], p["stream"]["points"]),
        "scans (scans vs stream)": (o["scans"]["scans"], p["stream"]["scans"]),
        "scans (e2e vs read_pcap)": (o["e2e"]["scans"], p["read_pcap"]["scans"]),
    }
    ok = True
    print("\nsame work on both sides:")
    for k, (x, y) in checks.items():
        flag = "ok" if x == y else "DIFFERENT"
        ok &= x == y
        print(f"  {k:46s} ours {x:>11,}  peer {y:>11,}  {flag}")
    dropped = nonzero - o["scans"]["points"]
    print(f"  non-zero returns outside 0.1..200 m (dropped by both range filters): {dropped:,}")

    def row(side: str, mode: str, rs: list[dict], threads: int) -> dict:
        sel = [x[mode] for x in rs]
        s = med(sel)
        r0 = sel[0]
        d = {"side": side, "mode": mode, "threads": threads, "median_s": s,
             "runs_s": [round(x["seconds"], 4) for x in sel],
             "packets_per_s": r0["packets"] / s, "points_per_s": r0["points"] / s,
             "scans": r0["scans"], "range_images_per_s": r0["range_images"] / s if r0["range_images"] else None}
        if "allocs" in r0:
            d["allocs_per_packet"] = statistics.median(x["allocs"] for x in sel) / r0["packets"]
            d["alloc_bytes_per_packet"] = statistics.median(x["alloc_bytes"] for x in sel) / r0["packets"]
            if r0["scans"]:
                d["allocs_per_scan"] = statistics.median(x["allocs"] for x in sel) / r0["scans"]
        return d

    rows = [row("ugv-algo", m, runs["ours"], 1) for m in OUR_MODES]
    if runs["ours_mt"]:
        rows += [row("ugv-algo", m, runs["ours_mt"], a.threads) for m in OUR_MT_MODES]
    rows += [row("velodyne_decoder", m, runs["peer"], 1) for m in PEER_MODES]
    by = {(r["side"], r["mode"], r["threads"]): r for r in rows}

    print(f"\nmedian of {a.rounds} alternating rounds ({len(peer.payloads):,} packets, "
          f"{o['scans']['points']:,} points, {o['scans']['scans']} scans):\n")
    print("| side | mode | threads | median s | packets/s | M points/s | range images/s | allocs/packet | allocs/scan | runs s |")
    print("|---|---|---:|---:|---:|---:|---:|---:|---:|---|")
    for r in rows:
        ri = f"{r['range_images_per_s']:.0f}" if r["range_images_per_s"] else "—"
        al = f"{r['allocs_per_packet']:.4f}" if "allocs_per_packet" in r else "n/a"
        asc = f"{r['allocs_per_scan']:.1f}" if "allocs_per_scan" in r else ("—" if "allocs_per_packet" in r else "n/a")
        print(f"| {r['side']} | {r['mode']} | {r['threads']} | {r['median_s']:.3f} | {r['packets_per_s']:,.0f} | "
              f"{r['points_per_s'] / 1e6:.2f} | {ri} | {al} | {asc} | {', '.join(map(str, r['runs_s']))} |")
    print("\nratios ours/peer (throughput = peer median time / our median time):")
    ratios = {}
    for om, pm, what in PAIRS:
        x, y = by[("ugv-algo", om, 1)], by[("velodyne_decoder", pm, 1)]
        ratios[f"{om}/{pm}"] = y["median_s"] / x["median_s"]
        line = f"  {om:>9} / {pm:<10} {ratios[f'{om}/{pm}']:6.2f}x   ({what})"
        mt = by.get(("ugv-algo", {"e2e-range": "range"}.get(om, om), a.threads))
        if mt and om != "e2e":
            line += f"; {a.threads} threads: {y['median_s'] / mt['median_s']:.2f}x"
        print(line)
    for m in OUR_MT_MODES:
        one, mt = by.get(("ugv-algo", m, 1)), by.get(("ugv-algo", m, a.threads))
        if one and mt:
            print(f"  {m}: {a.threads} threads / 1 thread = {one['median_s'] / mt['median_s']:.2f}x")
    busy = sorted(busy_seen | set(busy1))
    print("\nother load seen during the runs (top -bn1, > 10 % CPU):", "; ".join(busy) if busy else "none")
    if len(busy) and (os.cpu_count() or 0) <= 2:
        print("  -> with 2 cores, single-thread figures share the machine and the 2-thread "
              "figures compete with that load")

    out = a.json or (pcap.parent / "lidar_vs_velodyne_decoder.json")
    out.write_text(json.dumps({
        "pcap": str(pcap), "packets": len(peer.payloads), "nonzero_returns": nonzero,
        "rounds": a.rounds, "threads": a.threads, "bench_binary": str(exe),
        "velodyne_decoder": VD_VERSION, "velodyne_decoder_pylib": vd.__version__, "python": platform.python_version(),
        "checks": {k: list(v) for k, v in checks.items()}, "same_work": ok,
        "rows": rows, "ratios": ratios, "top_before": head0, "top_after": head1, "other_load": busy,
    }, indent=1))
    print(f"\nwrote {out}")
    if not ok:
        print("point or scan counts differ: not apples to apples", file=sys.stderr)
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
