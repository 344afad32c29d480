# Velodyne HDL-32E as the simulator's built-in `--sensor hdl-32e` models it: `cyolo synth
# --sensor-spec configs/sensors/hdl-32e.yaml` gives the same frames, byte for byte, as
# `cyolo synth --sensor hdl-32e` with the same seed. Format: docs/sensor-spec.md.
name: hdl-32e
description: >-
  Velodyne HDL-32E: 32 lasers from +10.67° to -30.67° at 4/3°, by laser id as in its
  manual; calibrated reflectivity.
elevations_deg: [
  -30.67, -9.33, -29.33, -8.00, -28.00, -6.67, -26.67, -5.33,
  -25.33, -4.00, -24.00, -2.67, -22.67, -1.33, -21.33, 0.00,
  -20.00, 1.33, -18.67, 2.67, -17.33, 4.00, -16.00, 5.33,
  -14.67, 6.67, -13.33, 8.00, -12.00, 9.33, -10.67, 10.67,
]
rotation_hz: 10
azimuth_step_deg: 0.16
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
