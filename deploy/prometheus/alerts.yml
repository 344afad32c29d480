# Alert rules for complex-yolo (loaded by deploy/prometheus/prometheus.yml; checked by
# tests/deploy.rs: every metric they use exists, every rule has a severity and a summary).
groups:
  - name: cyolo
    rules:
      - alert: CyoloDown
        expr: up{job="cyolo"} == 0
        for: 1m
        labels: { severity: critical }
        annotations:
          summary: "cyolo {{ $labels.instance }} is not answering scrapes"
      - alert: CyoloServerErrors
        # Frames the server failed (not the client's bad input): internal errors, timeouts,
        # refusals while shutting down, over 1% of all frames.
        expr: |
          sum(rate(cyolo_frames_total{outcome=~"internal|timeout|unavailable"}[5m]))
            / clamp_min(sum(rate(cyolo_frames_total[5m])), 1e-9) > 0.01
        for: 5m
        labels: { severity: critical }
        annotations:
          summary: "more than 1% of frames fail on the server side"
      - alert: CyoloQueueSaturated
        # The inference queue sheds load (503 / RESOURCE_EXHAUSTED) for five minutes.
        expr: sum(rate(cyolo_frames_total{outcome="queue_full"}[5m])) > 0
        for: 5m
        labels: { severity: warning }
        annotations:
          summary: "the inference queue is full and frames are refused; add workers or replicas"
      - alert: CyoloLatencyOverBudget
        # p99 from arrival to answer above the 100 ms a 10 Hz sensor can afford.
        expr: |
          histogram_quantile(0.99,
            sum by (le, transport) (rate(cyolo_request_duration_seconds_bucket[5m]))) > 0.1
        for: 10m
        labels: { severity: warning }
        annotations:
          summary: "p99 latency over 100 ms on {{ $labels.transport }}"
      - alert: CyoloSensorSilent
        # No UDP datagram for longer than cyolo serve --sensor-silent-after-s (3 s): power,
        # cable, switch, or the sensor sends to another address (its web page sets it).
        expr: cyolo_sensor_silent == 1
        for: 1m
        labels: { severity: critical }
        annotations:
          summary: "sensor {{ $labels.sensor }} sends no packets"
      - alert: CyoloSensorPacketLoss
        expr: |
          rate(cyolo_sensor_packets_lost_total[5m])
            / clamp_min(rate(cyolo_sensor_packets_total[5m]), 1e-9) > 0.01
        for: 5m
        labels: { severity: warning }
        annotations:
          summary: "sensor {{ $labels.sensor }} loses more than 1% of its packets"
      - alert: CyoloSensorFramesDropped
        # Rotations replaced before the detector took them: the detector is slower than
        # the sensors' rotation rate.
        expr: |
          sum by (sensor) (rate(cyolo_sensor_frames_dropped_total[5m]))
            / clamp_min(sum by (sensor) (rate(cyolo_sensor_frames_total[5m])), 1e-9) > 0.05
        for: 5m
        labels: { severity: warning }
        annotations:
          summary: "sensor {{ $labels.sensor }}: more than 5% of rotations are not answered"
      - alert: CyoloUntrainedModel
        expr: cyolo_model_info{trained="false"} == 1
        for: 1m
        labels: { severity: critical }
        annotations:
          summary: "cyolo serves a randomly initialised model"
      - alert: CyoloZoneFileRefused
        # A changed zone file did not parse or check: the old zones are still counting.
        expr: increase(cyolo_zone_reloads_total{outcome="refused"}[10m]) > 0
        for: 0m
        labels: { severity: warning }
        annotations:
          summary: "the zone file was refused; the zones in force are the previous ones"
      - alert: CyoloModelReloadRefused
        # POST /v1/admin/reload or SIGHUP found a bad model file: the old model still serves.
        expr: increase(cyolo_model_reloads_total{outcome="refused"}[10m]) > 0
        for: 0m
        labels: { severity: warning }
        annotations:
          summary: "a model reload was refused; the model in service is the previous one"
      - alert: CyoloSubscribersSkipping
        # WebSocket / gRPC subscribers read slower than the sensor answers.
        expr: rate(cyolo_sensor_subscriber_skipped_total[5m]) > 0.5
        for: 5m
        labels: { severity: warning }
        annotations:
          summary: "subscribers of sensor {{ $labels.sensor }} skip answers (too slow readers)"
      - alert: CyoloInstanceRestarted
        # The instance started in the last 10 minutes (a restart, a reschedule or a rollout):
        # its sensors' tracks, zone occupancy and dwell times started afresh, track IDs under a
        # new epoch (README, "Many sensors across instances").
        expr: time() - cyolo_instance_start_time_seconds < 600
        for: 0m
        labels: { severity: warning }
        annotations:
          summary: "cyolo {{ $labels.instance }} started less than 10 minutes ago: its sensors' tracks and zone occupancy started afresh"
