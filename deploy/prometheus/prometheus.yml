global:
  scrape_interval: 5s
scrape_configs:
  - job_name: cyolo
    static_configs:
      - targets: ["cyolo:8080"]
