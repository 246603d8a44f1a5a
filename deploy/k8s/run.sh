#!/bin/sh
# Runs a wdrq study on Kubernetes: the plan, then each stage as an Indexed Job, each stage
# waiting for the one before.
#
#   WDRQ_IMAGE=registry/wdrq:tag deploy/k8s/run.sh [PRESET] [SEEDS]
#
# Needs kubectl, envsubst (gettext) and a ReadWriteMany storage class for pvc.yaml.
# PARALLELISM (default 64) caps the pods a stage runs at once; TRAIN_CPUS (default 32) is
# the request of a training pod.
set -eu
HERE=$(cd "$(dirname "$0")" && pwd)
export PRESET=${1:-paper} SEEDS=${2:-5}
: "${WDRQ_IMAGE:?set WDRQ_IMAGE to an image built from deploy/Dockerfile}"
export WDRQ_IMAGE PARALLELISM=${PARALLELISM:-64}
kubectl apply -f "$HERE/pvc.yaml"
envsubst < "$HERE/plan.yaml" | kubectl apply -f -
kubectl wait --for=condition=complete --timeout=10m job/wdrq-plan
count() {
    kubectl run "wdrq-count-$1" --rm -i --restart=Never --image="$WDRQ_IMAGE" \
        --overrides='{"spec":{"volumes":[{"name":"s","persistentVolumeClaim":{"claimName":"wdrq-study"}}],"containers":[{"name":"c","image":"'"$WDRQ_IMAGE"'","command":["sh","-c","grep -c . /study/jobs-'"$1"'.txt"],"volumeMounts":[{"name":"s","mountPath":"/study"}]}]}}'
}
for stage in train eval oracle merge; do
    n=$(count "$stage" | tr -dc 0-9)
    [ "${n:-0}" -gt 0 ] || continue
    case $stage in train) cpus=${TRAIN_CPUS:-32} ;; oracle) cpus=16 ;; *) cpus=2 ;; esac
    STAGE=$stage COMPLETIONS=$n CPUS=$cpus envsubst < "$HERE/stage.yaml" | kubectl apply -f -
    kubectl wait --for=condition=complete --timeout=72h "job/wdrq-$stage"
done
echo "done: results.json is on the wdrq-study volume"
