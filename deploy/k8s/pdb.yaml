# A voluntary disruption (a node drain, an upgrade) takes at most one sensor pod at a
# time: its sensors' tracks restart, the others keep theirs.
apiVersion: policy/v1
kind: PodDisruptionBudget
metadata:
  name: cyolo-sensors
  labels: {app: cyolo-sensors}
spec:
  maxUnavailable: 1
  selector:
    matchLabels: {app: cyolo-sensors}
