# The model directory (model.json, weights.safetensors, the CLIP vocabulary), filled once by an
# operator (see docs/deploy.md) and mounted read-only by every pod.
apiVersion: v1
kind: PersistentVolumeClaim
metadata:
  name: articulate3d-models
  labels:
    app.kubernetes.io/name: articulate3d
spec:
  accessModes: ["ReadOnlyMany"]
  resources:
    requests:
      storage: 20Gi
