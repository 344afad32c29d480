global:
  scrape_interval: 5s
rule_files:
  - alerts.yml
scrape_configs:
  - job_name: cyolo
    static_configs:
      - targets: ["cyolo-0:8080", "cyolo-1:8080"]
