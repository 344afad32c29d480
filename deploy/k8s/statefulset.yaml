# The sensor instances: live Velodynes are tracked by one instance each, so sensor traffic
# scales by sensor, not by request load (a request-load autoscaler would split one
# sensor's rotations over trackers). Every pod reads the same site-wide sensors file and
# serves the sensors rendezvous hashing of their names assigns to its ordinal
# (CYOLO_SHARD=auto: INDEX from the host name cyolo-sensors-N, COUNT from
# CYOLO_SHARD_COUNT, which must equal `replicas`). Changing replicas moves about
# 1/replicas of the sensors; a moved sensor's tracks start afresh on its new pod.
# A sensor sends its UDP packets to the pod that serves it: GET /v1/sensors on any pod
# says which (served_elsewhere[].shard, .url); give each pod a stable address the
# sensors can reach (cyolo-sensors-N.cyolo-sensors in the cluster, or a per-pod Service
# selecting statefulset.kubernetes.io/pod-name for sensors outside it).
apiVersion: apps/v1
kind: StatefulSet
metadata:
  name: cyolo-sensors
  labels: {app: cyolo-sensors}
spec:
  serviceName: cyolo-sensors
  replicas: 3
  # Pods start and stop in parallel: no pod depends on another.
  podManagementPolicy: Parallel
  selector:
    matchLabels: {app: cyolo-sensors}
  template:
    metadata:
      labels: {app: cyolo-sensors}
    spec:
      terminationGracePeriodSeconds: 30
      securityContext: {runAsNonRoot: true, runAsUser: 10001}
      containers:
        - name: cyolo
          image: complex-yolo:latest
          args: ["serve"]
          ports:
            - {name: http, containerPort: 8080}
            - {name: lidar-0, containerPort: 2368, protocol: UDP}
            - {name: lidar-1, containerPort: 2369, protocol: UDP}
            - {name: lidar-2, containerPort: 2370, protocol: UDP}
            - {name: lidar-3, containerPort: 2371, protocol: UDP}
          env:
            - {name: CYOLO_SENSOR_CONFIG, value: /etc/cyolo/sensors.yaml}
            - {name: CYOLO_SHARD, value: auto}
            - {name: CYOLO_SHARD_COUNT, value: "3"}
            - {name: CYOLO_SHARD_PEER_URL, value: "http://cyolo-sensors-{index}.cyolo-sensors:8080"}
            - {name: CYOLO_WORKERS, value: "2"}
            - {name: CYOLO_INTRA_THREADS, value: "1"}
            - {name: CYOLO_ADMIN_ADDR, value: "127.0.0.1:8081"}
            # - {name: CYOLO_MQTT_URL, value: "mqtts://broker.site.example:8883"}
          volumeMounts:
            - {name: sensors, mountPath: /etc/cyolo, readOnly: true}
          resources:
            requests: {cpu: "2", memory: 1Gi}
            limits: {cpu: "2", memory: 2Gi}
          livenessProbe:
            httpGet: {path: /healthz, port: http}
            periodSeconds: 10
          readinessProbe:
            httpGet: {path: /readyz, port: http}
            periodSeconds: 5
          startupProbe:
            httpGet: {path: /readyz, port: http}
            failureThreshold: 30
            periodSeconds: 2
      volumes:
        - name: sensors
          configMap: {name: cyolo-site-sensors}
