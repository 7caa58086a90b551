# One problem spread over 4 pods with a Kubernetes Indexed Job: each pod
# reconstructs the part its JOB_COMPLETION_INDEX names (--slab auto; the
# count, which Kubernetes does not export, is VKEM_SHARDS and must equal
# .spec.completions), and all 4 run at once (parallelism = completions),
# meeting through the exchange folder on the one ReadWriteMany volume
# (the claim "scans") that also holds the scan and the outputs.
#   kubectl apply -f docs/slabs-indexed-job.yaml
#   # when it is complete: vkem stitch /data/rec (in any pod or machine
#   # that mounts the volume)
# A part cannot rejoin the others after a restart, so no pod is retried:
# after a failure, remove /data/rec.exchange and apply the Job again.
apiVersion: batch/v1
kind: Job
metadata:
  name: vkem-slabs
spec:
  completions: 4
  parallelism: 4
  completionMode: Indexed
  backoffLimit: 0
  template:
    spec:
      restartPolicy: Never
      containers:
        - name: vkem
          # An image with vkem and a Vulkan driver (for NVIDIA, the
          # container toolkit provides the ICD).
          image: registry.example.org/vkem:latest
          command: ["vkem", "reconstruct", "/data/scan", "-o", "/data/rec", "--slab", "auto"]
          env:
            - name: VKEM_SHARDS
              value: "4"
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
