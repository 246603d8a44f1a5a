#!/bin/sh
# One job of a wdrq plan: run-job.sbatch DIR ID. A rerun (requeue, or the same job
# submitted again) skips finished work and resumes a training from its checkpoint.
#SBATCH --requeue
#SBATCH --open-mode=append
set -eu
exec "${WDRQ:-wdrq}" reproduce --run-job "$1" "$2"
