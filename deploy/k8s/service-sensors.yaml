# Headless: each sensor pod gets a stable DNS name, cyolo-sensors-N.cyolo-sensors, which
# the sensors' UDP packets and --shard-peer-url point at (no load balancing: a sensor's
# packets must reach the one pod that serves it).
apiVersion: v1
kind: Service
metadata:
  name: cyolo-sensors
  labels: {app: cyolo-sensors}
spec:
  clusterIP: None
  selector: {app: cyolo-sensors}
  ports:
    - {name: http, port: 8080, targetPort: http}
    - {name: lidar-0, port: 2368, targetPort: lidar-0, protocol: UDP}
    - {name: lidar-1, port: 2369, targetPort: lidar-1, protocol: UDP}
    - {name: lidar-2, port: 2370, targetPort: lidar-2, protocol: UDP}
    - {name: lidar-3, port: 2371, targetPort: lidar-3, protocol: UDP}
