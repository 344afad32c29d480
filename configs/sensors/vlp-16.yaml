# Velodyne VLP-16 (Puck) as the simulator's built-in `--sensor vlp-16` models it: `cyolo
# synth --sensor-spec configs/sensors/vlp-16.yaml` gives the same frames, byte for byte,
# as `cyolo synth --sensor vlp-16` with the same seed. Format: docs/sensor-spec.md.
name: vlp-16
description: >-
  Velodyne VLP-16: 16 lasers from -15° to +15° at 2°, by laser id as in its manual;
  calibrated reflectivity.
elevations_deg: [-15, 1, -13, 3, -11, 5, -9, 7, -7, 9, -5, 11, -3, 13, -1, 15]
rotation_hz: 10
azimuth_step_deg: 0.2
min_range_m: 1
max_range_m: 100
range_noise_m: 0.02
range_noise_per_m: 0
dropout: 0.07
intensity:
  gain: 1
  gamma: 1
  noise: 0.025
  fade_at_40m: 0
  zero_below: 0
  echo_half_range_m: 40
  detection_threshold: 0.012
