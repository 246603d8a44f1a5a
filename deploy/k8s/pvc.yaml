# The study directory every job reads and writes: plan.json, models/, evals/, results.json.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: wdrq-study
spec:
  accessModes: ["ReadWriteMany"]
  resources:
    requests:
      storage: 20Gi
