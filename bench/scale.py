#!/usr/bin/env python3
"""Work-unit figures (issue #20, docs/scale.md): per-unit overhead, 6 drives on one Ray node
against two, and the dataset merge's time and memory as the number of drives grows.

    python bench/scale.py --ugvdata target/release/ugvdata [--work /dev/shm/ugv-scale] [--merge-drives 10,30,100]

Runs in the venv that has ray (tests/python/requirements.txt). Prints a Markdown table per
figure; nothing here is a pass/fail check.
"""
import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import time

HERE = os.path.dirname(os.path.abspath(__file__))
ROOT = os.path.dirname(HERE)
sys.path.insert(0, os.path.join(ROOT, "tests", "python"))
import scale_engines  # noqa: E402  (cluster start/stop helpers)


def run(cmd, **kw):
    return subprocess.run(cmd, check=True, capture_output=True, text=True, **kw)


def peak_rss_kib(cmd):
    """Runs `cmd`, sampling its own VmHWM (ru_maxrss of a child would include ours)."""
    p = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    peak = 0
    t0 = time.time()
    while p.poll() is None:
        try:
            with open(f"/proc/{p.pid}/status") as f:
                for line in f:
                    if line.startswith("VmHWM:"):
                        peak = max(peak, int(line.split()[1]))
        except OSError:
            pass
        time.sleep(0.002)
    wall = time.time() - t0
    if p.returncode != 0:
        raise SystemExit(f"{cmd} failed: {p.stderr.read()}")
    return wall, peak


def recipe(work):
    """The corridor recipe with an odometry replay of 2 s pairs (drives here are short), and no
    rebalancing, so every scan is a sample (the volume the merge has to move)."""
    corridor = open(os.path.join(ROOT, "pipelines/corridor-steering.toml")).read()
    corridor = corridor.replace('rebalance = "downsample"', 'rebalance = "none"')
    campus = open(os.path.join(ROOT, "pipelines/campus-odometry.toml")).read()
    odo = campus[campus.index("[odometry]\n"):campus.index("# Classes by")].replace("delta = 10.0", "delta = 2.0")
    p = os.path.join(work, "recipe.toml")
    with open(p, "w") as f:
        f.write(corridor + "\n" + odo)
    return p


def simulate(ug, work, n, seconds, seed0):
    raws = []
    for i in range(n):
        raw = os.path.join(work, "raw", f"d{seed0 + i:03d}")
        if not os.path.exists(os.path.join(raw, "drive.bag")):
            run([ug, "simulate", "--world", "corridor", "--seconds", str(seconds), "--seed", str(seed0 + i),
                 "--camera-subsample", "4", "--out", raw])
        raws.append(raw)
    return raws


def overhead(ug, work, pipeline, raws):
    plan = os.path.join(work, "overhead.plan.json")
    w = os.path.join(work, "overhead")
    shutil.rmtree(w, ignore_errors=True)
    run([ug, "plan", "--pipeline", pipeline, "--raw", raws[0], "--work", w, "--out", plan])
    units = json.load(open(plan))["units"]
    ingest = next(u for u in units if u["kind"] == "ingest")
    part = next(u for u in units if u["kind"] == "dataset-part")
    rows = []
    for u in (ingest, part):
        t0 = time.time()
        run([ug, "run-unit", plan, "--unit", u["id"]])
        first = time.time() - t0
        # The same command alone, to a fresh output.
        args = list(u["args"])
        out_i = args.index("--out") + 1
        args[out_i] = args[out_i] + "-alone"
        shutil.rmtree(args[out_i], ignore_errors=True)
        alone = []
        for _ in range(3):
            t0 = time.time()
            run([ug, *args])
            alone.append(time.time() - t0)
        skipped = []
        for _ in range(5):
            t0 = time.time()
            run([ug, "run-unit", plan, "--unit", u["id"]])
            skipped.append(time.time() - t0)
        rows.append((u["kind"], first, statistics.median(alone), statistics.median(skipped)))
    startup = []
    for _ in range(10):
        t0 = time.time()
        run([ug, "--version"])
        startup.append(time.time() - t0)
    print("\n### Per-unit overhead\n")
    print(f"`ugvdata --version` (process start-up): {statistics.median(startup) * 1e3:.1f} ms\n")
    print("| unit | run-unit (runs it) | the command alone | overhead | run-unit, already done (skip) |")
    print("| --- | ---: | ---: | ---: | ---: |")
    for kind, first, alone, skipped in rows:
        print(f"| {kind} | {first * 1e3:.0f} ms | {alone * 1e3:.0f} ms | {(first - alone) * 1e3:+.0f} ms | {skipped * 1e3:.0f} ms |")


def ray_nodes(ug, work, pipeline, raws, nodes):
    import ray  # noqa: F401
    ray_cli = os.path.join(os.path.dirname(sys.executable), "ray")
    base = "/tmp/ugvbench-ray"
    shutil.rmtree(base, ignore_errors=True)
    os.makedirs(base)
    w = os.path.join(work, f"ray{nodes}")
    shutil.rmtree(w, ignore_errors=True)
    plan = os.path.join(work, f"ray{nodes}.plan.json")
    run([ug, "plan", "--pipeline", pipeline, "--raw", *raws, "--work", w, "--out", plan])
    port = scale_engines.free_port()
    ip = scale_engines.RAY_IP
    common = ["--num-cpus=1", "--object-store-memory=200000000", "--disable-usage-stats", f"--node-ip-address={ip}"]
    try:
        run([ray_cli, "start", "--head", f"--port={port}", "--include-dashboard=false", *common, f"--temp-dir={base}/head"])
        if nodes == 2:
            run([ray_cli, "start", f"--address={ip}:{port}", *common, f"--temp-dir={base}/w1"])
        summary = os.path.join(base, "summary.json")
        t0 = time.time()
        run([sys.executable, os.path.join(ROOT, "scale/ray/run_plan.py"), plan, "--address", f"{ip}:{port}",
             "--ugvdata", ug, "--summary", summary])
        wall = time.time() - t0
        s = json.load(open(summary))
        json.dump(s, open(os.path.join(work, f"ray{nodes}.summary.json"), "w"))
    finally:
        scale_engines.kill_tree(base)
        shutil.rmtree(base, ignore_errors=True)
    by_kind = {}
    for uid, u in s["units"].items():
        kind = uid.rsplit("-", 1)[0] if uid.startswith(("ingest-", "dataset-part-", "odometry-part-")) else uid
        by_kind.setdefault(kind, []).append(u["seconds"])
    return wall, by_kind, len({u["node"] for u in s["units"].values()})


def merge_scaling(ug, work, pipeline, counts):
    raws = simulate(ug, work, max(counts), 3, 500)
    stores, parts = [], []
    for raw in raws:
        name = os.path.basename(raw)
        store = os.path.join(work, "mstores", name)
        part = os.path.join(work, "mparts", name)
        if not os.path.exists(os.path.join(part, "part.json")):
            run([ug, "ingest", os.path.join(raw, "drive.bag"), "--pipeline", pipeline, "--out", store, "--force"])
            run([ug, "build-dataset", "--pipeline", pipeline, "--part", "--drives", store, "--out", part, "--force",
                 "--format", "webdataset"])
        stores.append(store)
        parts.append(part)
    print("\n### Dataset merge against drives (3 s drives, WebDataset)\n")
    print("| drives | samples | part bytes in | merge wall | merge peak RSS | one-machine build-dataset wall | its peak RSS |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for n in counts:
        out = os.path.join(work, f"merged{n}")
        wall, rss = peak_rss_kib([ug, "build-dataset", "--pipeline", pipeline, "--merge", *parts[:n], "--out", out, "--force"])
        m = json.load(open(os.path.join(out, "manifest.json")))
        single = os.path.join(work, f"single{n}")
        swall, srss = peak_rss_kib([ug, "build-dataset", "--pipeline", pipeline, "--drives", *stores[:n], "--out", single,
                                   "--force", "--format", "webdataset"])
        same = all(open(os.path.join(out, f), "rb").read() == open(os.path.join(single, f), "rb").read()
                   for f in os.listdir(out))
        size = sum(os.path.getsize(os.path.join(p, "samples.bin")) for p in parts[:n])
        print(f"| {n} | {m['samples']} | {size / 1e6:.0f} MB | {wall:.2f} s | {rss / 1024:.0f} MiB | {swall:.2f} s | {srss / 1024:.0f} MiB |"
              + ("" if same else " **differs**"))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--ugvdata", required=True)
    ap.add_argument("--work", default="/dev/shm/ugv-scale")
    ap.add_argument("--merge-drives", default="10,30,100")
    ap.add_argument("--seconds", type=int, default=60, help="length of the 6 Ray drives")
    a = ap.parse_args()
    ug = os.path.abspath(a.ugvdata)
    os.makedirs(a.work, exist_ok=True)
    pipeline = recipe(a.work)
    raws = simulate(ug, a.work, 6, a.seconds, 100)
    overhead(ug, a.work, pipeline, raws)
    print(f"\n### 6 drives of {a.seconds} s on Ray: one node against two (1 CPU each)\n")
    res = {n: ray_nodes(ug, a.work, pipeline, raws, n) for n in (1, 2)}
    print("| nodes | wall | speed-up | nodes used | ingest (sum) | dataset parts (sum) | odometry parts (sum) | dataset merge | odometry merge |")
    print("| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |")
    for n, (wall, k, used) in res.items():
        f = lambda key: f"{sum(k.get(key, [0])):.1f} s"
        print(f"| {n} | {wall:.1f} s | {res[1][0] / wall:.2f}× | {used} | {f('ingest')} | {f('dataset-part')} | {f('odometry-part')} | {f('dataset-merge')} | {f('odometry-merge')} |")
    merge_scaling(ug, a.work, pipeline, [int(c) for c in a.merge_drives.split(",")])


if __name__ == "__main__":
    main()
