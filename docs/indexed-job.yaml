# A Kubernetes Indexed Job that reconstructs a manifest's scans with vkem
# batch: 8 pods, each taking every 8th scan from its JOB_COMPLETION_INDEX
# (which Kubernetes sets in an Indexed Job; the count, which it does not
# export, is given as --shards and must equal .spec.completions).
#   kubectl apply -f docs/indexed-job.yaml
# The scans, the manifest, the outputs and the cache live on one
# ReadWriteMany volume (the claim "scans"); a pod that fails and is
# retried skips the scans whose outputs are complete.
apiVersion: batch/v1
kind: Job
metadata:
  name: vkem-batch
spec:
  completions: 8
  parallelism: 8
  completionMode: Indexed
  backoffLimitPerIndex: 2
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: vkem
          # An image with vkem and a Vulkan driver (for NVIDIA, the
          # container toolkit provides the ICD).
          image: registry.example.org/vkem:latest
          command: ["vkem", "batch", "/data/manifest.json", "--shards", "8"]
          env:
            - name: VKEM_CACHE_DIR
              value: /data/vkem-cache
          resources:
            limits:
              nvidia.com/gpu: 1
          volumeMounts:
            - name: data
              mountPath: /data
      volumes:
        - name: data
          persistentVolumeClaim:
            claimName: scans
