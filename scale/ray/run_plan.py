#!/usr/bin/env python3
"""Run a ugvdata plan (PLAN.json from `ugvdata plan`) on a Ray cluster.

Each unit becomes one Ray task that runs `ugvdata run-unit PLAN.json --unit ID` on whichever
node Ray places it, reserving the unit's `num_cpus`. A unit's task takes the results of the
units it reads as arguments, so Ray starts it only after they finished; a task whose process
dies or whose unit fails is retried (`--max-retries`), which is safe: a unit writes into a
staging directory and renames it, and `run-unit` skips a unit already done with the same
inputs. The work directory in the plan must be a path every node sees.

    python scale/ray/run_plan.py PLAN.json --address 10.0.0.1:6379 --ugvdata /opt/ugvdata/bin/ugvdata

Prints one JSON summary (also written to --summary): per unit its status, seconds, node and
attempts; exit 0 when every unit is done or skipped, 1 otherwise.
"""
import argparse
import ctypes
import json
import os
import signal
import subprocess
import sys
import time

import ray

PR_SET_PDEATHSIG = 1


def _die_with_parent():
    # When Ray kills (or loses) the worker, the unit must not keep writing beside the retry.
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(PR_SET_PDEATHSIG, signal.SIGKILL)


@ray.remote
def run_unit(ugvdata, plan, unit_id, attempts_dir, *after):
    """One unit; `after` are the results of the units it reads (unused: they order it)."""
    os.makedirs(attempts_dir, exist_ok=True)
    with open(os.path.join(attempts_dir, unit_id), "a") as f:
        f.write(f"{os.getpid()}\n")
    t0 = time.time()
    p = subprocess.run(
        [ugvdata, "run-unit", plan, "--unit", unit_id],
        capture_output=True,
        text=True,
        preexec_fn=_die_with_parent,
    )
    lines = [l for l in p.stdout.splitlines() if l.startswith("{")]
    res = json.loads(lines[-1]) if lines else {"unit": unit_id, "status": "failed"}
    if p.returncode != 0 or res.get("status") == "failed":
        # An exception, so that Ray retries it (retry_exceptions=True).
        raise RuntimeError(
            f"unit {unit_id} exited {p.returncode}: {res.get('error') or p.stderr[-2000:]}"
        )
    res["node"] = ray.get_runtime_context().get_node_id()
    res["started"] = t0
    res["finished"] = time.time()
    return res


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("plan", help="PLAN.json")
    ap.add_argument("--address", default="auto", help="Ray cluster address (default: auto / $RAY_ADDRESS)")
    ap.add_argument("--ugvdata", default=os.environ.get("UGVDATA", "ugvdata"), help="the ugvdata binary on every node")
    ap.add_argument("--max-retries", type=int, default=3, help="retries per unit (process deaths and failures)")
    ap.add_argument("--summary", help="also write the summary JSON here")
    a = ap.parse_args()

    plan_path = os.path.abspath(a.plan)
    with open(plan_path) as f:
        plan = json.load(f)
    units = {u["id"]: u for u in plan["units"]}
    attempts = os.path.join(plan["work"], "units", "attempts")
    t0 = time.time()
    ray.init(address=a.address, log_to_driver=False, logging_level="ERROR")
    nodes = [n["NodeID"] for n in ray.nodes() if n["Alive"]]
    refs = {}
    # Stages are in dependency order, so every unit's inputs have a task already.
    for stage in plan["stages"]:
        for uid in stage["units"]:
            u = units[uid]
            refs[uid] = run_unit.options(
                num_cpus=u["num_cpus"],
                max_retries=a.max_retries,
                retry_exceptions=True,
                # Without it Ray reuses a leased worker for the next unit of the same kind,
                # so units queue on one node while another sits idle (measured: bench/scale.py).
                scheduling_strategy="SPREAD",
                name=uid,
            ).remote(a.ugvdata, plan_path, uid, attempts, *[refs[d] for d in u["after"]])
    results, failed = {}, {}
    for uid, ref in refs.items():
        try:
            results[uid] = ray.get(ref)
        except Exception as e:  # noqa: BLE001 - reported per unit
            failed[uid] = f"{type(e).__name__}: {e}"[:2000]
    for uid in results:
        path = os.path.join(attempts, uid)
        results[uid]["attempts"] = sum(1 for _ in open(path)) if os.path.exists(path) else 1
    summary = {
        "plan": plan_path,
        "nodes": len(nodes),
        "seconds": round(time.time() - t0, 3),
        "units": results,
        "failed": failed,
        "ok": not failed,
    }
    text = json.dumps(summary, indent=2, sort_keys=True)
    if a.summary:
        with open(a.summary, "w") as f:
            f.write(text + "\n")
    print(text)
    ray.shutdown()
    return 0 if not failed else 1


if __name__ == "__main__":
    sys.exit(main())
