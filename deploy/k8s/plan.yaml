# Writes the plan (plan.json, jobs-<stage>.txt) onto the shared volume; run.sh reads the job
# counts from it before rendering the stage manifests.
apiVersion: batch/v1
kind: Job
metadata:
  name: wdrq-plan
spec:
  backoffLimit: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: plan
          image: ${WDRQ_IMAGE}
          args: ["reproduce", "--preset", "${PRESET}", "--seeds", "${SEEDS}", "--plan", "/study"]
          volumeMounts:
            - { name: study, mountPath: /study }
      volumes:
        - name: study
          persistentVolumeClaim: { claimName: wdrq-study }
