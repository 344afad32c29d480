# The site's one sensors file, the same for every sensor pod (each serves its share).
apiVersion: v1
kind: ConfigMap
metadata:
  name: cyolo-site-sensors
  labels: {app: cyolo-sensors}
data:
  sensors.yaml: |
    sensors:
      - {name: north, url: "udp://0.0.0.0:2368", type: hdl-32e, pose: "0,0,3.27,0,8,0"}
      - {name: south, url: "udp://0.0.0.0:2369", type: vlp-16}
      - {name: east, url: "udp://0.0.0.0:2370", type: vlp-32c}
      - {name: west, url: "udp://0.0.0.0:2371", type: hdl-32e, cover: surround}
