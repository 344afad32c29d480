# One box, one site: two detector instances sharing one sensors file (each serves its
# shard, 0/2 and 1/2), Mosquitto taking their MQTT messages, Prometheus scraping both,
# Grafana with the provisioned dashboard.
#   docker compose -f deploy/docker-compose.yml up --build
# Detectors http://localhost:8080 (shard 0) and http://localhost:8081 (shard 1), gRPC
# localhost:50051 (shard 0), MQTT localhost:1883 (mosquitto_sub -t 'cyolo/#' -v),
# Prometheus http://localhost:9090, Grafana http://localhost:3000.
# Each sensor sends to the instance that serves it: GET /v1/sensors on either says which.
x-cyolo: &cyolo
  build: ..
  image: complex-yolo:latest
  volumes:
    - ./site-sensors.yaml:/etc/cyolo/sensors.yaml:ro
  stop_grace_period: 30s
  restart: unless-stopped
  depends_on: [mosquitto]
services:
  cyolo-0:
    <<: *cyolo
    hostname: cyolo-0
    ports: ["8080:8080", "50051:50051", "2368:2368/udp", "2369:2369/udp", "2370:2370/udp", "2371:2371/udp"]
    environment: &cyolo-env
      # CYOLO_WORKERS unset: one single-threaded inference worker per core of the box.
      CYOLO_QUEUE_SIZE: "32"
      CYOLO_GRPC_ADDR: "0.0.0.0:50051"
      CYOLO_SENSOR_CONFIG: /etc/cyolo/sensors.yaml
      CYOLO_SHARD: "0/2"
      CYOLO_SHARD_PEER_URL: "http://cyolo-{index}:8080"
      CYOLO_SITE: compose
      CYOLO_MQTT_URL: "mqtt://mosquitto:1883"
  cyolo-1:
    <<: *cyolo
    hostname: cyolo-1
    # The same sensors file and UDP ports inside; the host maps them to 3368-3371.
    ports: ["8081:8080", "3368:2368/udp", "3369:2369/udp", "3370:2370/udp", "3371:2371/udp"]
    environment:
      <<: *cyolo-env
      CYOLO_SHARD: "1/2"
  mosquitto:
    image: eclipse-mosquitto:2.0.20
    volumes:
      - ./mosquitto/mosquitto.conf:/mosquitto/config/mosquitto.conf:ro
    ports: ["1883:1883"]
  prometheus:
    image: prom/prometheus:v3.1.0
    volumes:
      - ./prometheus/prometheus.yml:/etc/prometheus/prometheus.yml:ro
      - ./prometheus/alerts.yml:/etc/prometheus/alerts.yml:ro
    ports: ["9090:9090"]
    depends_on: [cyolo-0, cyolo-1]
  grafana:
    image: grafana/grafana:11.4.0
    environment:
      GF_AUTH_ANONYMOUS_ENABLED: "true"
      GF_AUTH_ANONYMOUS_ORG_ROLE: Viewer
    volumes:
      - ./grafana/provisioning:/etc/grafana/provisioning:ro
      - ./grafana/dashboards:/var/lib/grafana/dashboards:ro
    ports: ["3000:3000"]
    depends_on: [prometheus]
