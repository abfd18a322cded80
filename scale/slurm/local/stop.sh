#!/bin/bash
# Stop the cluster started by start.sh BASE_DIR (uses its pid files only).
# Usage: stop.sh BASE_DIR
set -uo pipefail
BASE=${1:?usage: $0 BASE_DIR}
BASE=$(cd "$BASE" && pwd -P) || exit 1
export SLURM_CONF="$BASE/slurm.conf"
log() { echo "[stop_slurm] $*" >&2; }

alive() { [ -f "$1" ] && kill -0 "$(cat "$1")" 2>/dev/null; }

# Cancel all jobs while the controller is still up
if alive "$BASE/slurmctld.pid"; then
  scancel --quiet --user=root --full 2>/dev/null || true
  scancel --quiet --state=PENDING 2>/dev/null || true
  # wait (max 15s) for running jobs/slurmstepd to finish before stopping slurmd
  for _ in $(seq 150); do
    [ -z "$(squeue -h -o %i 2>/dev/null)" ] && break; sleep 0.1
  done
fi

stop() {  # pidfile name
  local pf="$BASE/$1.pid" pid
  if ! alive "$pf"; then rm -f "$pf"; return 0; fi
  pid=$(cat "$pf")
  kill -TERM "$pid" 2>/dev/null
  for _ in $(seq 100); do kill -0 "$pid" 2>/dev/null || break; sleep 0.1; done
  if kill -0 "$pid" 2>/dev/null; then
    log "$1 (pid $pid) ignored SIGTERM for 10s; sending SIGKILL"
    kill -KILL "$pid" 2>/dev/null; sleep 0.2
  fi
  rm -f "$pf"
  log "stopped $1 (pid $pid) at $(date +%T.%3N)"
}

stop slurmd
stop slurmctld
stop munged
