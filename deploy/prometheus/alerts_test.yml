# Unit tests of alerts.yml for `promtool test rules` (run by tests/deploy.rs).
rule_files:
  - alerts.yml
evaluation_interval: 15s
tests:
  - interval: 15s
    input_series:
      # north goes silent at 30 s; south keeps sending.
      - series: 'cyolo_sensor_silent{job="cyolo",instance="a:8080",sensor="north"}'
        values: '0 0 1x12'
      - series: 'cyolo_sensor_silent{job="cyolo",instance="a:8080",sensor="south"}'
        values: '0x14'
    alert_rule_test:
      # Silent for 30 s: pending, not firing yet.
      - eval_time: 1m
        alertname: CyoloSensorSilent
        exp_alerts: []
      # Silent for over a minute: firing for north only.
      - eval_time: 2m30s
        alertname: CyoloSensorSilent
        exp_alerts:
          - exp_labels:
              severity: critical
              sensor: north
              job: cyolo
              instance: "a:8080"
            exp_annotations:
              summary: "sensor north sends no packets"
  - interval: 15s
    input_series:
      # Silent at first, then sending again: the alert resolves.
      - series: 'cyolo_sensor_silent{job="cyolo",instance="a:8080",sensor="north"}'
        values: '1x8 0x8'
    alert_rule_test:
      - eval_time: 1m30s
        alertname: CyoloSensorSilent
        exp_alerts:
          - exp_labels:
              severity: critical
              sensor: north
              job: cyolo
              instance: "a:8080"
            exp_annotations:
              summary: "sensor north sends no packets"
      - eval_time: 3m
        alertname: CyoloSensorSilent
        exp_alerts: []
  - interval: 1m
    input_series:
      # An instance that started at time 0 (promtool's clock starts there).
      - series: 'cyolo_instance_start_time_seconds{job="cyolo",instance="a:8080"}'
        values: '0x20'
    alert_rule_test:
      - eval_time: 5m
        alertname: CyoloInstanceRestarted
        exp_alerts:
          - exp_labels:
              severity: warning
              job: cyolo
              instance: "a:8080"
            exp_annotations:
              summary: "cyolo a:8080 started less than 10 minutes ago: its sensors' tracks and zone occupancy started afresh"
      - eval_time: 15m
        alertname: CyoloInstanceRestarted
        exp_alerts: []
