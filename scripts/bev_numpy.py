"""The numpy lexsort BEV encoder: `cyolo bench`'s baseline.

This is how Python Complex-YOLO code builds its BEV map (`makeBVFeature`: filter the
points to the region, `np.lexsort` them by row, column and height, `np.unique` the
(row, column) pairs for each cell's highest point and count), written
with the formulas of DESIGN.md in float32 so its tensor can be compared with the Rust
encoder's: row = floor((x_max - x) / res_x), col = floor((y_max - y) / res_y); height
(max z - z_min) / (z_max - z_min), intensity min(1, max reflectance) from 0 (NaN
ignored), density min(1, ln(N + 1) / ln 64).

`cyolo bench` runs it with the same frames in the same run: it sends one JSON object
as the only argument, `{"frames": [paths], "rows": R, "cols": C, "region": {x_min, x_max,
y_min, y_max, z_min, z_max}, "repeat": K}`, and reads one JSON object from stdout:
`{"p50_ms": ..., "timings": n, "checksums": [per frame]}`, where a checksum is the sum
over the tensor of (element index + 1) * (its float32 bits), modulo 2**64 (the bench
computes the same of its own tensors). Each timed call is one frame: points in memory
to a new `[3, rows, cols]` float32 tensor, as the Python code allocates it.
"""

import json
import sys
import time

import numpy as np


def encoder(rows, cols, region):
    f32 = np.float32
    x_max, y_max = f32(region["x_max"]), f32(region["y_max"])
    z_min, z_max = f32(region["z_min"]), f32(region["z_max"])
    res_x = f32(f32(region["x_max"]) - f32(region["x_min"])) / f32(rows)
    res_y = f32(f32(region["y_max"]) - f32(region["y_min"])) / f32(cols)
    z_range = f32(z_max - z_min)
    # ln in float64 rounded to float32: the correctly rounded logf that Rust's f32::ln
    # gives here (numpy's own float32 log is 1 ulp off at some counts, e.g. 7).
    ln64 = f32(np.log(64.0))

    def encode(points):
        x, y, z, r = points[:, 0], points[:, 1], points[:, 2], points[:, 3]
        with np.errstate(invalid="ignore"):
            row = np.floor((x_max - x) / res_x)
            col = np.floor((y_max - y) / res_y)
            keep = (
                (row >= 0) & (row < rows) & (col >= 0) & (col < cols)
                & (z >= z_min) & (z <= z_max)
            )
        row, col, z, r = row[keep], col[keep], z[keep], r[keep]
        out = np.zeros((3, rows, cols), dtype=np.float32)
        if z.size == 0:
            return out, 0
        # As Complex-YOLO's makeBVFeature: sort by row, column, then height (highest
        # first), and take each cell's first point and count with np.unique.
        order = np.lexsort((-z, col, row))
        row, col, z, r = row[order], col[order], z[order], r[order]
        rc = np.stack([row, col], axis=1)
        _, first, counts = np.unique(rc, axis=0, return_index=True, return_counts=True)
        top_r, top_c = row[first].astype(np.int64), col[first].astype(np.int64)
        out[0, top_r, top_c] = (z[first] - z_min) / z_range
        # The maximum reflectance of the cell (Complex-YOLO takes the top point's).
        rmax = np.fmax.reduceat(np.fmax(r, f32(0.0)), first)
        out[1, top_r, top_c] = np.minimum(rmax, f32(1.0))
        ln = np.log(counts + 1.0).astype(np.float32)
        out[2, top_r, top_c] = np.minimum(ln / ln64, f32(1.0))
        return out, int(z.size)

    return encode


def checksum(tensor):
    bits = tensor.reshape(-1).view(np.uint32).astype(np.uint64)
    weights = np.arange(1, bits.size + 1, dtype=np.uint64)
    return int(np.sum(bits * weights, dtype=np.uint64))


def main():
    job = json.loads(sys.argv[1])
    encode = encoder(job["rows"], job["cols"], job["region"])
    frames = [np.fromfile(p, dtype=np.float32).reshape(-1, 4) for p in job["frames"]]
    checksums = [checksum(encode(f)[0]) for f in frames]
    times = []
    for _ in range(job["repeat"]):
        for f in frames:
            t = time.perf_counter()
            encode(f)
            times.append(time.perf_counter() - t)
    times.sort()
    p50 = times[(len(times) - 1) // 2] * 1e3 if times else 0.0
    json.dump({"p50_ms": p50, "timings": len(times), "checksums": checksums}, sys.stdout)


if __name__ == "__main__":
    main()
