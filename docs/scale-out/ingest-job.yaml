# Ingest one folder of sessions into one catalog with 8 Kubernetes workers (an indexed Job):
#   kubectl apply -f docs/scale-out/ingest-job.yaml
# Pod k ingests shard k/8 (`--shard`, a split by session content hash), so the eight
# together ingest every session once. Both volumes are shared (ReadWriteMany); the catalog's
# must support `flock` (CephFS, NFSv4): commits and the same-session check are serialised
# by advisory locks under CATALOG/_locks. For a catalog on object storage instead, give
# `--catalog s3://BUCKET/PREFIX`, drop the catalog volume, and set the AWS_* variables from
# a Secret (the commented env below); the store needs conditional puts (AWS S3, MinIO, Ceph
# RGW, R2, SeaweedFS). A pod that fails is retried by the Job
# (backoffLimitPerIndex); a retry skips what its shard had committed.
apiVersion: batch/v1
kind: Job
metadata:
  name: mumi-ingest
spec:
  completionMode: Indexed
  completions: 8
  parallelism: 8
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: ingest
          image: registry.example.org/mumi:latest   # an image with the mumi binary
          command: ["/bin/sh", "-c"]
          args:
            - exec mumi ingest --catalog /catalog --shard "${JOB_COMPLETION_INDEX}/8" /sessions
          resources:
            requests: { cpu: "4", memory: 8Gi }
            limits: { memory: 16Gi }
          env:
            - name: RAYON_NUM_THREADS
              value: "4"
            # With --catalog s3://BUCKET/PREFIX:
            # - name: AWS_ENDPOINT_URL
            #   value: http://minio.storage:9000
            # - name: AWS_ACCESS_KEY_ID
            #   valueFrom: { secretKeyRef: { name: mumi-s3, key: access-key } }
            # - name: AWS_SECRET_ACCESS_KEY
            #   valueFrom: { secretKeyRef: { name: mumi-s3, key: secret-key } }
          volumeMounts:
            - { name: sessions, mountPath: /sessions, readOnly: true }
            - { name: catalog, mountPath: /catalog }
      volumes:
        - name: sessions
          persistentVolumeClaim: { claimName: mumi-sessions }
        - name: catalog
          persistentVolumeClaim: { claimName: mumi-catalog }
