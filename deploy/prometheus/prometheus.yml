global:
  scrape_interval: 5s
rule_files:
  - alerts.yml
scrape_configs:
  - job_name: cyolo
    static_configs:
      - targets: ["cyolo:8080"]
