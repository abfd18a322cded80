#!/usr/bin/env bash
# Submits a ugvdata plan to Slurm: one job array per stage (ingest, map, reduce), each task
# one unit (SLURM_ARRAY_TASK_ID → unit, scale/slurm/unit.sbatch), each stage's array
# dependent on the previous one (--dependency=afterok), so the merges run after every part.
#
#   UGVDATA=/opt/ugvdata/bin/ugvdata scale/slurm/submit.sh PLAN.json [sbatch options...]
#
# Prints the job ids, one per stage, as `stage<TAB>jobid`; the last is the merges' job.
# Task logs go to <work>/units/slurm-<job>_<task>.out. A failed task fails its array, and
# the later stages are cancelled (DependencyNeverSatisfied); resubmitting the same plan runs
# only the units that are not done (run-unit skips the rest).
set -euo pipefail
plan=${1:?usage: submit.sh PLAN.json [sbatch options...]}
shift
plan=$(cd "$(dirname "$plan")" && pwd -P)/$(basename "$plan")
here=$(cd "$(dirname "$0")" && pwd -P)
UGVDATA=${UGVDATA:-ugvdata}
listing=$("$UGVDATA" run-unit "$plan" --list)
work=$(printf '%s\n' "$listing" | awk -F'\t' '$1 == "work" { print $2 }')
mkdir -p "$work/units"
dep=""
while IFS=$'\t' read -r stage count cpus; do
  [ "$stage" = work ] && continue
  [ "$count" -gt 0 ] || continue
  jid=$(sbatch --parsable --array="0-$((count - 1))" --cpus-per-task="$cpus" \
      --job-name="ugvdata-$stage" --output="$work/units/slurm-%A_%a.out" \
      --export="ALL,PLAN=$plan,STAGE=$stage,UGVDATA=$UGVDATA" \
      ${dep:+--dependency=afterok:$dep} "$@" "$here/unit.sbatch")
  jid=${jid%%;*}
  printf '%s\t%s\n' "$stage" "$jid"
  dep=$jid
done <<< "$listing"
