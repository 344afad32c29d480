apiVersion: 1
providers:
  - name: complex-yolo
    folder: complex-yolo
    type: file
    options:
      path: /var/lib/grafana/dashboards
