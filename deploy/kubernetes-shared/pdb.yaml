apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: articulate3d
  labels:
    app.kubernetes.io/name: articulate3d
spec:
  minAvailable: 1
  selector:
    matchLabels:
      app.kubernetes.io/name: articulate3d
