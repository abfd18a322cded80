#!/bin/bash
# Start a throw-away single-node Slurm cluster (munged + slurmctld + slurmd)
# entirely under BASE. Usage: start.sh BASE_DIR [CTLD_PORT] [SLURMD_PORT]
# Prints the env lines (SLURM_CONF=...) clients need. Must run as root.
set -euo pipefail

BASE=${1:?usage: $0 BASE_DIR [CTLD_PORT] [SLURMD_PORT]}
mkdir -p "$BASE"
BASE=$(cd "$BASE" && pwd -P)
CTLD_PORT=${2:-6917}
SLURMD_PORT=${3:-6918}
HOST=$(hostname -s)
NCPU=$(nproc)
TIMEOUT=${SLURM_START_TIMEOUT:-60}

log() { echo "[slurm-local] $*" >&2; }
die() { log "ERROR: $*"; exit 1; }

[ "$(id -u)" = 0 ] || die "must run as root"
for p in "$BASE/munged.pid" "$BASE/slurmctld.pid" "$BASE/slurmd.pid"; do
  if [ -f "$p" ] && kill -0 "$(cat "$p")" 2>/dev/null; then
    die "daemon from $p (pid $(cat "$p")) still running; run stop.sh $BASE first"
  fi
done
for port in "$CTLD_PORT" "$SLURMD_PORT"; do
  if ss -ltnH "sport = :$port" 2>/dev/null | grep -q .; then die "port $port is in use"; fi
done

# Fresh state (keep nothing from a previous run)
rm -rf "$BASE/munge" "$BASE/spool" "$BASE/state" "$BASE/log" "$BASE"/*.pid "$BASE/slurm.conf" "$BASE/env.sh"
mkdir -p "$BASE/munge" "$BASE/spool" "$BASE/state" "$BASE/log" "$BASE/jobs"
chmod 0755 "$BASE"            # munged refuses group/world-writable dirs (no sticky bit)
chmod 0755 "$BASE/munge"        # 0755 so non-root clients can reach the socket

# ---- munge ----
MUNGE_SOCK="$BASE/munge/munge.socket"
mungekey --create --keyfile="$BASE/munge/munge.key" --force >/dev/null 2>&1 || \
  { dd if=/dev/urandom of="$BASE/munge/munge.key" bs=1024 count=1 status=none; }
chmod 0600 "$BASE/munge/munge.key"
munged --force \
  --socket="$MUNGE_SOCK" \
  --key-file="$BASE/munge/munge.key" \
  --pid-file="$BASE/munged.pid" \
  --log-file="$BASE/log/munged.log" \
  --seed-file="$BASE/munge/munged.seed" \
  || die "munged failed to start; see $BASE/log/munged.log"
for _ in $(seq 50); do [ -S "$MUNGE_SOCK" ] && break; sleep 0.1; done
munge -n -S "$MUNGE_SOCK" | unmunge -S "$MUNGE_SOCK" >/dev/null || die "munge self-test failed"

# ---- slurm.conf ----
cat > "$BASE/slurm.conf" <<EOF
ClusterName=ugv
SlurmctldHost=$HOST(127.0.0.1)
SlurmctldPort=$CTLD_PORT
SlurmdPort=$SLURMD_PORT
SlurmUser=root
SlurmdUser=root
AuthType=auth/munge
CredType=cred/munge
AuthInfo=socket=$MUNGE_SOCK
MpiDefault=none
ProctrackType=proctrack/linuxproc
TaskPlugin=task/none
JobAcctGatherType=jobacct_gather/none
AccountingStorageType=accounting_storage/none
JobCompType=jobcomp/none
SelectType=select/cons_tres
SelectTypeParameters=CR_CPU
SchedulerType=sched/backfill
SchedulerParameters=${SLURM_SCHED_PARAMS:-batch_sched_delay=0,sched_min_interval=0,bf_interval=1}
DependencyParameters=kill_invalid_depend
MailProg=/bin/true
ReturnToService=2
StateSaveLocation=$BASE/state
SlurmdSpoolDir=$BASE/spool
SlurmctldPidFile=$BASE/slurmctld.pid
SlurmdPidFile=$BASE/slurmd.pid
SlurmctldLogFile=$BASE/log/slurmctld.log
SlurmdLogFile=$BASE/log/slurmd.log
SlurmctldDebug=info
SlurmdDebug=info
PlugStackConfig=$BASE/plugstack.conf
MinJobAge=300
SlurmctldTimeout=30
SlurmdTimeout=30
InactiveLimit=0
KillWait=5
NodeName=$HOST NodeAddr=127.0.0.1 CPUs=$NCPU State=UNKNOWN
PartitionName=debug Nodes=ALL Default=YES MaxTime=INFINITE State=UP OverSubscribe=NO
EOF
: > "$BASE/plugstack.conf"
export SLURM_CONF="$BASE/slurm.conf"

# ---- daemons (-D keeps them in foreground; we background them ourselves) ----
T0=$(date +%s.%N)
setsid slurmctld -D -i -f "$SLURM_CONF" >"$BASE/log/slurmctld.out" 2>&1 < /dev/null &
echo $! > "$BASE/slurmctld.pid"
for _ in $(seq $((TIMEOUT*10))); do
  scontrol ping >/dev/null 2>&1 && break
  kill -0 "$(cat "$BASE/slurmctld.pid")" 2>/dev/null || die "slurmctld died: $(tail -5 "$BASE/log/slurmctld.out" "$BASE/log/slurmctld.log" 2>/dev/null)"
  sleep 0.1
done
scontrol ping 2>/dev/null | grep -q UP || die "slurmctld not answering"

setsid slurmd -D -f "$SLURM_CONF" >"$BASE/log/slurmd.out" 2>&1 < /dev/null &
echo $! > "$BASE/slurmd.pid"

state=""
for i in $(seq $((TIMEOUT*10))); do
  kill -0 "$(cat "$BASE/slurmd.pid")" 2>/dev/null || die "slurmd died: $(tail -5 "$BASE/log/slurmd.out" "$BASE/log/slurmd.log" 2>/dev/null)"
  state=$(sinfo -h -N -n "$HOST" -o '%T' 2>/dev/null || true)
  case "$state" in
    idle|mixed|allocated) break ;;
    down*|drain*|fail*) [ $((i % 20)) = 0 ] && scontrol update nodename="$HOST" state=resume >/dev/null 2>&1 || true ;;
  esac
  sleep 0.1
done
case "$state" in idle|mixed|allocated) ;; *) die "node $HOST not idle (state='$state'); see $BASE/log";; esac
T1=$(date +%s.%N)
log "cluster up in $(awk "BEGIN{printf \"%.2f\", $T1-$T0}")s (node $HOST: $state, logs in $BASE/log)"

cat > "$BASE/env.sh" <<EOF
export SLURM_CONF=$SLURM_CONF
EOF
echo "SLURM_CONF=$SLURM_CONF"
