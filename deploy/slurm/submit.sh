#!/bin/sh
# Submits a wdrq study to Slurm as dependent jobs: one job per training (sized from the
# plan), then the evaluations as one job array, then the oracle, then the merge.
#
#   deploy/slurm/submit.sh DIR [wdrq reproduce options...]
#   e.g. deploy/slurm/submit.sh /shared/study --preset paper --seeds 5
#
# DIR must be on a filesystem every node sees. `wdrq` must be on every node's PATH (or set
# WDRQ=/path/to/wdrq). MAX_CPUS caps the cores one job asks for (default 32); PARTITION and
# ACCOUNT are passed to sbatch when set. Prints the job ids; `squeue -u $USER` follows them.
set -eu
[ $# -ge 1 ] || { echo "usage: $0 DIR [wdrq reproduce options...]" >&2; exit 2; }
DIR=$1; shift
WDRQ=${WDRQ:-wdrq}
MAX_CPUS=${MAX_CPUS:-32}
HERE=$(cd "$(dirname "$0")" && pwd)
SB="sbatch --parsable --export=ALL,WDRQ=$WDRQ"
[ -n "${PARTITION:-}" ] && SB="$SB --partition=$PARTITION"
[ -n "${ACCOUNT:-}" ] && SB="$SB --account=$ACCOUNT"
mkdir -p "$DIR/slurm-logs"

"$WDRQ" reproduce "$@" --plan "$DIR"

# Trainings: one job each, with the cores the plan says it can use.
train_ids=""
while IFS="$(printf '\t')" read -r stage id threads cpu deps; do
    [ "$stage" = train ] || continue
    cpus=$(( threads < MAX_CPUS ? threads : MAX_CPUS ))
    jid=$($SB --job-name="wdrq-$id" --cpus-per-task="$cpus" \
        --output="$DIR/slurm-logs/%x-%j.log" "$HERE/run-job.sbatch" "$DIR" "$id")
    train_ids="$train_ids:$jid"
done < "$DIR/jobs.tsv"
after_train=${train_ids:+--dependency=afterok$train_ids}

# Evaluations (and the authors' networks): independent, small, one array.
n_eval=$(grep -c . "$DIR/jobs-eval.txt" || true)
eval_dep=$after_train
if [ "$n_eval" -gt 0 ]; then
    eval_id=$($SB --job-name=wdrq-eval --cpus-per-task=2 --array="1-$n_eval" $after_train \
        --output="$DIR/slurm-logs/%x-%A_%a.log" "$HERE/run-stage.sbatch" "$DIR" eval)
    eval_dep="--dependency=afterok:$eval_id"
fi

# The oracle (when planned) once every model exists (the authors' are imported in the
# eval stage), then the merge.
merge_dep=$eval_dep
if [ "$(grep -c . "$DIR/jobs-oracle.txt" || true)" -gt 0 ]; then
    oracle_id=$($SB --job-name=wdrq-oracle --cpus-per-task="$MAX_CPUS" $eval_dep \
        --output="$DIR/slurm-logs/%x-%j.log" "$HERE/run-job.sbatch" "$DIR" oracle)
    merge_dep="$eval_dep:$oracle_id"
fi
merge_id=$($SB --job-name=wdrq-merge --cpus-per-task=1 $merge_dep \
    --output="$DIR/slurm-logs/%x-%j.log" "$HERE/run-job.sbatch" "$DIR" merge)
echo "submitted: trainings${train_ids:- none}, eval array ${eval_id:-none}, oracle ${oracle_id:-none}, merge $merge_id"
echo "results: $DIR/results.json once job $merge_id has finished"
