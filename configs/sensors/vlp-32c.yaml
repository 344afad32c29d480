# Velodyne VLP-32C as the simulator's built-in `--sensor vlp-32c` models it: `cyolo synth
# --sensor-spec configs/sensors/vlp-32c.yaml` gives the same frames, byte for byte, as
# `cyolo synth --sensor vlp-32c` with the same seed. Format: docs/sensor-spec.md.
name: vlp-32c
description: >-
  Velodyne VLP-32C: 32 lasers from +15° to -25°, dense near the horizon, by laser id as
  in its manual; calibrated reflectivity.
elevations_deg: [
  -25.0, -1.0, -1.667, -15.639, -11.31, 0.0, -0.667, -8.843,
  -7.254, 0.333, -0.333, -6.148, -5.333, 1.333, 0.667, -4.0,
  -4.667, 1.667, 1.0, -3.667, -3.333, 3.333, 2.333, -2.667,
  -3.0, 7.0, 4.667, -2.333, -2.0, 15.0, 10.333, -1.333,
]
# The real unit's lasers also sit at azimuth offsets of ±1.4° and ±4.2°; the built-in
# frame model casts every laser of a column at one azimuth, so they are left out here.
# To model them, uncomment (the frames then differ from --sensor vlp-32c):
# azimuth_offsets_deg: [
#   1.4, -4.2, 1.4, -1.4, 1.4, -1.4, 4.2, -1.4,
#   1.4, -4.2, 1.4, -1.4, 4.2, -1.4, 4.2, -1.4,
#   1.4, -4.2, 1.4, -4.2, 4.2, -1.4, 1.4, -1.4,
#   1.4, -1.4, 1.4, -4.2, 4.2, -1.4, 1.4, -1.4,
# ]
rotation_hz: 10
azimuth_step_deg: 0.2
min_range_m: 1
max_range_m: 200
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
