apiVersion: monitoring.coreos.com/v1
kind: ServiceMonitor
metadata:
  name: cyolo
  labels: {app: cyolo}
spec:
  selector:
    matchLabels: {app: cyolo}
  endpoints:
    - {port: http, path: /metrics, interval: 5s}
