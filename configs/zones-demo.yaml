# Counting zones for the simulated demo capture (README, Live sensors):
#   cyolo synth --sequence --sequences 1 --frames 300 --seed 7 --sensor hdl-32e --pcap demo.pcap
# A street along x seen from a pole on its right pavement (the sensor at 0, 0, 1.73 m up):
# lanes away from the sensor at y = 4.5 and 8 m, towards it at 12 and 16 m, parked cars at
# y = 1.5 m, pedestrians and cyclists on the pavement at y < 0. The detector sees x 0-40 m
# ahead, y -40..40 m across: every zone lies inside.
zones:
  - name: street-line            # across pavement and road 10 m ahead: every road user
    line: [[10, -5], [10, 19]]   # `out`: away from the sensor, `in`: towards it
  - name: near-lanes             # the two lanes away from the sensor, 5-35 m ahead
    polygon: [[5, 2.8], [35, 2.8], [35, 10], [5, 10]]
    classes: [Car]
  - name: pavement               # the sensor's pavement, 2-30 m ahead
    polygon: [[2, -4], [30, -4], [30, 0.3], [2, 0.3]]
    classes: [Pedestrian, Cyclist]
