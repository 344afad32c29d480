# Velodyne HDL-64E as the simulator's built-in `--sensor hdl-64e` models it (KITTI's
# sensor): `cyolo synth --sensor-spec configs/sensors/hdl-64e.yaml` gives the same frames,
# byte for byte, as `cyolo synth --sensor hdl-64e` with the same seed.
# Format: docs/sensor-spec.md.
name: hdl-64e
description: >-
  Velodyne HDL-64E, KITTI's nominal layout: an upper block of 32 lasers from +2° at
  1/3°, a lower block of 32 from -8.83° to -24.9° (≈ 0.518° apart); intensity fading
  with range as fitted to the real KITTI training frames.
# Degrees, positive up (real units differ per laser: see their calibration file).
elevations_deg: [
  2, 1.6666666, 1.3333334, 1, 0.6666667, 0.33333334, 0, -0.33333334,
  -0.6666667, -1, -1.3333334, -1.6666666, -2, -2.3333333, -2.6666667, -3,
  -3.3333333, -3.6666667, -4, -4.3333335, -4.6666665, -5, -5.3333335, -5.6666665,
  -6, -6.3333335, -6.6666665, -7, -7.3333335, -7.6666665, -8, -8.333333,
  -8.83, -9.348387, -9.866775, -10.385161, -10.903548, -11.421935, -11.940323, -12.45871,
  -12.977097, -13.495483, -14.013871, -14.532258, -15.050645, -15.569033, -16.08742, -16.605806,
  -17.124193, -17.64258, -18.160967, -18.679356, -19.197742, -19.71613, -20.234516, -20.752903,
  -21.27129, -21.789677, -22.308065, -22.826452, -23.34484, -23.863226, -24.381613, -24.9,
]
rotation_hz: 10
# KITTI's frames: 0.17° between two firings of a laser at 10 Hz.
azimuth_step_deg: 0.17
min_range_m: 1
max_range_m: 120
range_noise_m: 0.02
range_noise_per_m: 0
dropout: 0.07
intensity:
  gain: 1
  gamma: 1
  noise: 0.025
  # Raw intensity: weak echoes fade with range and read 0 (KITTI's HDL-64E).
  fade_at_40m: 0.2
  zero_below: 0.04
  echo_half_range_m: 40
  detection_threshold: 0.012
