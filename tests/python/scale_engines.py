#!/usr/bin/env python3
"""Runs a ugvdata plan on a real engine started here, then stops the engine whatever happens.

    scale_engines.py ray   --ugvdata BIN --plan PLAN.json [--kill-unit ID]
    scale_engines.py slurm --ugvdata BIN --plan PLAN.json

ray: a head node and a second node joined with `ray start --address`, 1 CPU each, on the
loopback address 127.0.0.2 (Ray rewrites 127.0.0.1 to the machine's outward address unless
private settings are patched; any other 127/8 address it keeps, with public flags only), then
scale/ray/run_plan.py. With --kill-unit, the Ray worker running that unit is killed with its
process group (SIGKILL, like a lost node) once the unit's command is running, and Ray retries.

slurm: munged, slurmctld and slurmd from Debian's packages (scale/slurm/local/start.sh, as
root), then scale/slurm/submit.sh, waiting for the last stage's job array.

Prints one JSON line; exit 0 when the engine ran the plan, 1 when not, 77 when the engine
is not installed (the message says what is missing).
"""
import argparse
import json
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
RAY_IP = "127.0.0.2"


def free_port():
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    p = s.getsockname()[1]
    s.close()
    return p


def procs():
    """pid -> (ppid, cmdline) of every process."""
    out = {}
    for d in os.listdir("/proc"):
        if not d.isdigit():
            continue
        try:
            with open(f"/proc/{d}/stat") as f:
                ppid = int(f.read().rsplit(")", 1)[1].split()[1])
            with open(f"/proc/{d}/cmdline", "rb") as f:
                cmd = f.read().replace(b"\0", b" ").decode(errors="replace")
        except (OSError, IndexError, ValueError):
            continue
        out[int(d)] = (ppid, cmd)
    return out


def tree_of(marker):
    """Processes whose command line contains `marker`, and all their descendants."""
    ps = procs()
    root = {p for p, (_, c) in ps.items() if marker in c and p != os.getpid()}
    changed = True
    while changed:
        changed = False
        for p, (pp, _) in ps.items():
            if p not in root and pp in root:
                root.add(p)
                changed = True
    return root


def kill_tree(marker):
    for _ in range(100):
        pids = tree_of(marker)
        if not pids:
            return True
        for p in pids:
            try:
                os.kill(p, signal.SIGKILL)
            except OSError:
                pass
        time.sleep(0.1)
    return not tree_of(marker)


def run_ray(a):
    try:
        import ray  # noqa: F401
    except ImportError as e:
        print(json.dumps({"skipped": f"ray is not importable in {sys.executable}: {e}"}))
        return 77
    venv_bin = os.path.dirname(sys.executable)
    ray_cli = os.path.join(venv_bin, "ray")
    # Short: Ray's socket paths under it must stay within 107 bytes.
    base = tempfile.mkdtemp(prefix="ugvray-", dir="/tmp")
    port = free_port()
    common = ["--num-cpus=1", "--object-store-memory=200000000", "--disable-usage-stats", f"--node-ip-address={RAY_IP}"]
    result = {"engine": "ray", "address": f"{RAY_IP}:{port}"}
    env = dict(os.environ, RAY_USAGE_STATS_ENABLED="0")
    try:
        t0 = time.time()
        subprocess.run([ray_cli, "start", "--head", f"--port={port}", "--include-dashboard=false", *common, f"--temp-dir={base}/head"],
                       check=True, capture_output=True, env=env, timeout=180)
        subprocess.run([ray_cli, "start", f"--address={RAY_IP}:{port}", *common, f"--temp-dir={base}/w1"],
                       check=True, capture_output=True, env=env, timeout=180)
        result["cluster_start_s"] = round(time.time() - t0, 2)
        summary = os.path.join(base, "summary.json")
        driver = subprocess.Popen(
            [sys.executable, os.path.join(ROOT, "scale/ray/run_plan.py"), a.plan, "--address", f"{RAY_IP}:{port}",
             "--ugvdata", a.ugvdata, "--summary", summary],
            stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, env=env, text=True)
        killed = None
        deadline = time.time() + a.timeout
        while driver.poll() is None and time.time() < deadline:
            if a.kill_unit and killed is None:
                for pid, (ppid, cmd) in procs().items():
                    if "run-unit" in cmd and f"--unit {a.kill_unit}" in cmd and cmd.startswith(a.ugvdata):
                        # Its parent is the Ray worker; its process group holds the unit too.
                        try:
                            pg = os.getpgid(ppid)
                            os.killpg(pg, signal.SIGKILL)
                            killed = {"worker": ppid, "pgid": pg, "after_s": round(time.time() - t0, 2)}
                        except OSError as e:
                            killed = {"error": str(e)}
                        break
            time.sleep(0.01)
        if driver.poll() is None:
            driver.kill()
            result["error"] = f"run_plan.py did not finish within {a.timeout} s"
            return 1
        result["driver_exit"] = driver.returncode
        result["driver_stderr"] = driver.stderr.read()[-3000:]
        result["killed"] = killed
        if os.path.exists(summary):
            with open(summary) as f:
                result["summary"] = json.load(f)
        return 0 if driver.returncode == 0 else 1
    finally:
        result["stopped"] = kill_tree(base)
        shutil.rmtree(base, ignore_errors=True)
        print(json.dumps(result))


def run_slurm(a):
    missing = [t for t in ("munged", "slurmctld", "slurmd", "sbatch", "scontrol") if shutil.which(t) is None]
    if missing:
        print(json.dumps({"skipped": f"not installed: {', '.join(missing)} (apt-get install slurm-wlm munge)"}))
        return 77
    if os.geteuid() != 0:
        print(json.dumps({"skipped": "the Slurm daemons are started as root; this is not root"}))
        return 77
    base = tempfile.mkdtemp(prefix="ugvslurm-", dir="/tmp")
    local = os.path.join(ROOT, "scale/slurm/local")
    result = {"engine": "slurm"}
    started = False
    try:
        t0 = time.time()
        p = subprocess.run([os.path.join(local, "start.sh"), base, str(free_port()), str(free_port())],
                           capture_output=True, text=True, timeout=120)
        started = True
        if p.returncode != 0:
            result["error"] = f"the Slurm daemons did not start: {p.stderr[-2000:]}"
            return 1
        result["cluster_start_s"] = round(time.time() - t0, 2)
        env = dict(os.environ, SLURM_CONF=os.path.join(base, "slurm.conf"), UGVDATA=a.ugvdata)
        t1 = time.time()
        p = subprocess.run([os.path.join(ROOT, "scale/slurm/submit.sh"), a.plan], capture_output=True, text=True,
                           env=env, cwd=base, timeout=120)
        if p.returncode != 0:
            result["error"] = f"submit.sh failed: {p.stderr[-2000:]}"
            return 1
        jobs = [l.split("\t") for l in p.stdout.splitlines() if "\t" in l]
        result["jobs"] = jobs
        states = {}
        deadline = time.time() + a.timeout
        while time.time() < deadline:
            for stage, jid in jobs:
                q = subprocess.run(["scontrol", "show", "job", jid], capture_output=True, text=True, env=env)
                # An array shows one record per task: every task's state.
                states[stage] = sorted({w.split("=", 1)[1] for w in q.stdout.split() if w.startswith("JobState=")})
            last = states[jobs[-1][0]]
            if last and all(s in ("COMPLETED", "FAILED", "CANCELLED", "TIMEOUT", "NODE_FAIL") for s in last):
                break
            time.sleep(0.5)
        result["states"] = states
        result["run_s"] = round(time.time() - t1, 2)
        ok = all(st == ["COMPLETED"] for st in states.values())
        return 0 if ok else 1
    finally:
        if started:
            s = subprocess.run([os.path.join(local, "stop.sh"), base], capture_output=True, text=True, timeout=120)
            result["stopped"] = s.returncode == 0
        shutil.rmtree(base, ignore_errors=True)
        print(json.dumps(result))


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("engine", choices=["ray", "slurm"])
    ap.add_argument("--ugvdata", required=True)
    ap.add_argument("--plan", required=True)
    ap.add_argument("--kill-unit")
    ap.add_argument("--timeout", type=float, default=900)
    a = ap.parse_args()
    a.plan = os.path.abspath(a.plan)
    a.ugvdata = os.path.abspath(a.ugvdata)
    return run_ray(a) if a.engine == "ray" else run_slurm(a)


if __name__ == "__main__":
    sys.exit(main())
