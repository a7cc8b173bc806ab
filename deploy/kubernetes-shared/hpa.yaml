# Scales on the deployment's queue: with the shared store every replica reports the same
# deployment-wide a3d_queue_depth, so it is an External metric (one value for the Deployment,
# served by a Prometheus metrics adapter as e.g. max(a3d_queue_depth{pool="heavy"})) whose
# AverageValue target divides it by the replica count: two queued generations per replica.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: articulate3d
  labels:
    app.kubernetes.io/name: articulate3d
spec:
  scaleTargetRef:
    apiVersion: apps/v1
    kind: Deployment
    name: articulate3d
  minReplicas: 2
  maxReplicas: 10
  metrics:
    - type: External
      external:
        metric:
          name: a3d_queue_depth
          selector:
            matchLabels:
              pool: heavy
        target:
          type: AverageValue
          averageValue: "2"
    - type: Resource
      resource:
        name: cpu
        target:
          type: Utilization
          averageUtilization: 85
  behavior:
    scaleDown:
      # A generation takes minutes, and a removed replica's running jobs would be requeued.
      stabilizationWindowSeconds: 600
