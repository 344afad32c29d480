#!/usr/bin/env python3
"""Decode a Velodyne pcap with the reference decoder and dump every rotation.

Reference: the PyPI package `velodyne-decoder` (tested with 3.1.0):

    python3 -m venv /tmp/vref/venv && /tmp/vref/venv/bin/pip install velodyne-decoder==3.1.0
    /tmp/vref/venv/bin/python scripts/velodyne_reference.py CAPTURE.pcap MODEL OUT_DIR [--cut DEG]

MODEL is one of hdl-32e, vlp-16, vlp-32c. The output directory gets:

* `rotations.csv`: one line per rotation, `index,point_count,stamp` (header line first);
* `points.f32`: all points of all rotations in order, little-endian float32, 8 values
  per point: x, y, z (m; x forward, y left, z up), intensity (raw 0..255),
  time (s, relative to the rotation stamp), column, ring, return type.

The decoder is configured to keep every non-zero return (min_range 0, max_range 1000 m)
and to cut rotations at `--cut` degrees (default 180, the same default as the Rust
frame assembler), so the Rust decoder can be compared point by point.
"""

import argparse
import os
import sys

import numpy as np
import velodyne_decoder as vd

MODELS = {
    "hdl-32e": vd.Model.HDL32E,
    "vlp-16": vd.Model.VLP16,
    "vlp-32c": vd.Model.VLP32C,
}


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("pcap")
    parser.add_argument("model", choices=sorted(MODELS))
    parser.add_argument("out_dir")
    parser.add_argument("--cut", type=float, default=180.0, help="cut azimuth in degrees")
    args = parser.parse_args()

    config = vd.Config(
        model=MODELS[args.model],
        min_range=0.0,
        max_range=1000.0,
        cut_angle=args.cut,
    )
    os.makedirs(args.out_dir, exist_ok=True)
    index_lines = ["index,point_count,stamp"]
    with open(os.path.join(args.out_dir, "points.f32"), "wb") as points_file:
        for i, (stamp, points) in enumerate(vd.read_pcap(args.pcap, config)):
            points = np.ascontiguousarray(points, dtype="<f4")
            if points.ndim != 2 or points.shape[1] != 8:
                sys.exit(f"unexpected point array shape {points.shape}")
            points_file.write(points.tobytes())
            index_lines.append(f"{i},{points.shape[0]},{float(stamp.host):.6f}")
    with open(os.path.join(args.out_dir, "rotations.csv"), "w") as index_file:
        index_file.write("\n".join(index_lines) + "\n")
    print(f"{len(index_lines) - 1} rotations written to {args.out_dir}")


if __name__ == "__main__":
    main()
