#!/bin/sh
# Array task N of a wdrq plan stage: run-stage.sbatch DIR STAGE runs line
# $SLURM_ARRAY_TASK_ID of DIR/jobs-STAGE.txt.
#SBATCH --requeue
#SBATCH --open-mode=append
set -eu
id=$(sed -n "${SLURM_ARRAY_TASK_ID}p" "$1/jobs-$2.txt")
[ -n "$id" ] || { echo "no line $SLURM_ARRAY_TASK_ID in $1/jobs-$2.txt" >&2; exit 1; }
exec "${WDRQ:-wdrq}" reproduce --run-job "$1" "$id"
