# One box: the detector, Prometheus scraping it, Grafana with a provisioned dashboard.
#   docker compose -f deploy/docker-compose.yml up --build
# Detector http://localhost:8080 and gRPC localhost:50051, Prometheus http://localhost:9090, Grafana http://localhost:3000
services:
  cyolo:
    build: ..
    image: complex-yolo:latest
    ports: ["8080:8080", "50051:50051"]
    environment:
      # CYOLO_WORKERS unset: one single-threaded inference worker per core of the box.
      CYOLO_QUEUE_SIZE: "32"
    stop_grace_period: 30s
    restart: unless-stopped
  prometheus:
    image: prom/prometheus:v3.1.0
    volumes:
      - ./prometheus/prometheus.yml:/etc/prometheus/prometheus.yml:ro
      - ./prometheus/alerts.yml:/etc/prometheus/alerts.yml:ro
    ports: ["9090:9090"]
    depends_on: [cyolo]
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
