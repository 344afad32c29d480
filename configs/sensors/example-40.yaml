# An example of a sensor the simulator has no built-in model for: a made-up 40-laser
# spinning LiDAR with a uniform 1° pattern from +15° to -24°. It is not any real
# product's table; copy it and put in your own sensor's numbers (docs/sensor-spec.md).
name: example-40
description: >-
  Example only: 40 lasers at 1° from +15° to -24°, 18 kHz firing rate per laser at
  10 Hz (0.2° step), range noise growing with range, raw intensity that fades.
elevations_deg: [
  15, 14, 13, 12, 11, 10, 9, 8, 7, 6,
  5, 4, 3, 2, 1, 0, -1, -2, -3, -4,
  -5, -6, -7, -8, -9, -10, -11, -12, -13, -14,
  -15, -16, -17, -18, -19, -20, -21, -22, -23, -24,
]
rotation_hz: 10
# 360° · 10 Hz / 18000 Hz = 0.2° between two firings of a laser.
firing_rate_hz: 18000
min_range_m: 0.5
max_range_m: 150
# σ = 0.015 m + 0.0002 · range: 2.5 cm at 50 m, 4.5 cm at 150 m.
range_noise_m: 0.015
range_noise_per_m: 0.0002
dropout: 0.05
intensity:
  gain: 1.1
  gamma: 0.8
  noise: 0.02
  fade_at_40m: 0.1
  zero_below: 0.02
  echo_half_range_m: 50
  detection_threshold: 0.012
