# Scales on the per-pod queue depth (needs prometheus-adapter exposing cyolo_queue_depth
# as a pods metric) and on CPU as a fallback.
apiVersion: autoscaling/v2
kind: HorizontalPodAutoscaler
metadata:
  name: cyolo
spec:
  scaleTargetRef: {apiVersion: apps/v1, kind: Deployment, name: cyolo}
  minReplicas: 2
  maxReplicas: 20
  metrics:
    - type: Pods
      pods:
        metric: {name: cyolo_queue_depth}
        target: {type: AverageValue, averageValue: "4"}
    - type: Resource
      resource:
        name: cpu
        target: {type: Utilization, averageUtilization: 75}
