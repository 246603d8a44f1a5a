# One stage of the plan as an Indexed Job: pod k runs line k + 1 of /study/jobs-${STAGE}.txt.
# A pod that is killed is retried and resumes (finished jobs are skipped, trainings restart
# from their checkpoints). run.sh fills in the placeholders with envsubst.
apiVersion: batch/v1
kind: Job
metadata:
  name: wdrq-${STAGE}
spec:
  completionMode: Indexed
  completions: ${COMPLETIONS}
  parallelism: ${PARALLELISM}
  backoffLimitPerIndex: 3
  maxFailedIndexes: 0
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: job
          image: ${WDRQ_IMAGE}
          command: ["/bin/sh", "-c"]
          args:
            - id=$(sed -n "$((JOB_COMPLETION_INDEX + 1))p" /study/jobs-${STAGE}.txt) && exec wdrq reproduce --run-job /study "$id"
          resources:
            requests: { cpu: "${CPUS}", memory: 2Gi }
            limits: { memory: 8Gi }
          volumeMounts:
            - { name: study, mountPath: /study }
      volumes:
        - name: study
          persistentVolumeClaim: { claimName: wdrq-study }
