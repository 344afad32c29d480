# Prometheus scrapes every sensor pod through the headless Service (one target a pod).
apiVersion: monitoring.coreos.com/v1
kind: ServiceMonitor
metadata:
  name: cyolo-sensors
  labels: {app: cyolo-sensors}
spec:
  selector:
    matchLabels: {app: cyolo-sensors}
  endpoints:
    - {port: http, path: /metrics, interval: 5s}
