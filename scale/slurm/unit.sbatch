#!/usr/bin/env bash
# One ugvdata work unit per array task: SLURM_ARRAY_TASK_ID picks the unit of stage $STAGE in
# plan $PLAN (both passed with --export by submit.sh). The plan's work directory must be on a
# filesystem every node mounts; $UGVDATA is the ugvdata binary on the nodes.
#SBATCH --job-name=ugvdata
#SBATCH --requeue
set -euo pipefail
exec "${UGVDATA:-ugvdata}" run-unit "$PLAN" --stage "$STAGE" --index "$SLURM_ARRAY_TASK_ID"
