//! Tests of the BEV encoder: exactness of the fast path against the reference on
//! real KITTI frames, the cell formula at the region's edges, and the channels.

use super::*;
use crate::pointcloud::read_bin;

const KITTI: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/kitti");

/// Every real frame under `../shared` (training, then testing), in file order.
fn real_frames() -> Vec<Vec<Point>> {
    let mut frames = Vec::new();
    for split in ["training", "testing"] {
        let dir = format!("{KITTI}/{split}/velodyne");
        let mut paths: Vec<_> = std::fs::read_dir(&dir)
            .unwrap()
            .map(|e| e.unwrap().path())
            .filter(|p| p.extension().is_some_and(|e| e == "bin"))
            .collect();
        paths.sort();
        for p in paths {
            frames.push(read_bin(&p).unwrap());
        }
    }
    assert!(frames.len() >= 2, "expected real frames under {KITTI}");
    frames
}

fn bits(v: &[f32]) -> Vec<u32> {
    v.iter().map(|f| f.to_bits()).collect()
}

/// Asserts two tensors are bit-identical, naming the first difference.
fn assert_same(fast: &[f32], reference: &[f32], what: &str) {
    assert_eq!(fast.len(), reference.len());
    if let Some(i) = (0..fast.len()).find(|&i| fast[i].to_bits() != reference[i].to_bits()) {
        panic!(
            "{what}: element {i} differs: fast {} vs reference {}",
            fast[i], reference[i]
        );
    }
    assert_eq!(bits(fast), bits(reference));
}

fn reference(spec: &BevSpec, points: &[Point]) -> (Vec<f32>, BevStats) {
    let mut enc = BevEncoder::new(spec);
    let mut out = enc.tensor(1);
    let stats = enc.encode_scalar(points, &mut out);
    (out.as_slice().to_vec(), stats)
}

/// Value of channel `ch` at `(row, col)`.
fn at(spec: &BevSpec, out: &[f32], ch: usize, row: usize, col: usize) -> f32 {
    out[ch * spec.rows * spec.cols + row * spec.cols + col]
}

/// Deterministic pseudo-random points: a 64-bit LCG, no dependencies.
fn lcg_points(n: usize, seed: u64, spread: f32) -> Vec<Point> {
    let mut s = seed;
    let mut next = move || {
        s = s
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        (s >> 40) as f32 / (1u64 << 24) as f32
    };
    (0..n)
        .map(|_| {
            Point::new(
                next() * spread - 2.0,
                (next() - 0.5) * spread,
                next() * 5.0 - 3.0,
                next(),
            )
        })
        .collect()
}

#[test]
fn real_frames_fast_equals_reference_at_both_grids() {
    let frames = real_frames();
    for spec in [thesis_spec(), v4_spec()] {
        let refs: Vec<_> = frames.iter().map(|f| reference(&spec, f)).collect();
        for avx2 in [true, false] {
            let mut enc = BevEncoder::new(&spec);
            enc.set_avx2(avx2);
            let mut out = BevTensor::new(&spec, 1);
            // Back to back into the same buffer, forwards then backwards, so every
            // frame follows a different one and the sparse clear is exercised.
            let order: Vec<usize> = (0..frames.len()).chain((0..frames.len()).rev()).collect();
            for &i in &order {
                let stats = enc.encode(&frames[i], &mut out);
                let what = format!(
                    "{}x{} frame {i} avx2={}",
                    spec.rows,
                    spec.cols,
                    enc.uses_avx2()
                );
                assert_eq!(stats, refs[i].1, "{what}");
                assert_same(out.as_slice(), &refs[i].0, &what);
            }
        }
        // The frames are real: most points in front fall in the region.
        let (out, stats) = &refs[0];
        assert!(stats.in_region > 10_000, "{stats:?}");
        let occupied = out[2 * spec.rows * spec.cols..]
            .iter()
            .filter(|&&d| d > 0.0)
            .count();
        assert!(occupied > 5_000, "{occupied} occupied cells");
    }
}

#[test]
fn avx2_is_used_where_available() {
    let enc = BevEncoder::new(&thesis_spec());
    #[cfg(target_arch = "x86_64")]
    assert_eq!(enc.uses_avx2(), is_x86_feature_detected!("avx2"));
    #[cfg(not(target_arch = "x86_64"))]
    assert!(!enc.uses_avx2());
}

#[test]
fn synthetic_clouds_match_including_tails_and_nan() {
    for spec in [thesis_spec(), v4_spec()] {
        for (n, seed, spread) in [(0, 1, 40.0), (1, 2, 40.0), (7, 3, 40.0), (1001, 4, 90.0)]
            .into_iter()
            .chain([(20_003, 5, 3.0), (50_000, 6, 60.0)])
        {
            let mut pts = lcg_points(n, seed, spread);
            // Sprinkle non-finite values: they must never count (coordinates) and
            // must be handled the same way by both paths (reflectance).
            for (i, p) in pts.iter_mut().enumerate() {
                match i % 97 {
                    1 => p.x = f32::NAN,
                    2 => p.y = f32::INFINITY,
                    3 => p.z = f32::NAN,
                    4 => p.r = f32::NAN,
                    5 => p.x = f32::NEG_INFINITY,
                    _ => {}
                }
            }
            let (want, stats) = reference(&spec, &pts);
            for avx2 in [true, false] {
                let mut enc = BevEncoder::new(&spec);
                enc.set_avx2(avx2);
                let mut out = BevTensor::new(&spec, 1);
                // Twice: once into a zeroed buffer, once after a different frame.
                enc.encode(&lcg_points(3000, seed + 100, 50.0), &mut out);
                for _ in 0..2 {
                    assert_eq!(enc.encode(&pts, &mut out), stats);
                    assert_same(
                        out.as_slice(),
                        &want,
                        &format!("n={n} seed={seed} avx2={avx2}"),
                    );
                }
            }
        }
    }
}

#[test]
fn region_edges() {
    let spec = thesis_spec();
    let (res_x, res_y) = (spec.res_x(), spec.res_y());
    assert_eq!((res_x, res_y), (0.078125, 0.078125));
    let cases = [
        // (point, expected cell)
        (Point::new(40.0, 0.0, 0.0, 0.5), Some((0, 512))), // x = x_max: row 0
        (Point::new(0.0, 0.0, 0.0, 0.5), None),            // x = x_min: row 512, outside
        (Point::new(1e-3, 0.0, 0.0, 0.5), Some((511, 512))),
        (Point::new(40.001, 0.0, 0.0, 0.5), None), // ahead of x_max: row -1
        (Point::new(20.0, 40.0, 0.0, 0.5), Some((256, 0))), // y = y_max: col 0
        (Point::new(20.0, -40.0, 0.0, 0.5), None), // y = y_min: col 1024, outside
        (Point::new(20.0, -39.999, 0.0, 0.5), Some((256, 1023))),
        (Point::new(20.0, 40.01, 0.0, 0.5), None),
        (Point::new(10.0, 5.0, -2.0, 0.5), Some((384, 448))), // z = z_min counts
        (Point::new(10.0, 5.0, 1.25, 0.5), Some((384, 448))), // z = z_max counts
        (Point::new(10.0, 5.0, 1.25f32.next_up(), 0.5), None),
        (Point::new(10.0, 5.0, (-2.0f32).next_down(), 0.5), None),
        (Point::new(f32::NAN, 5.0, 0.0, 0.5), None),
        (Point::new(10.0, f32::NAN, 0.0, 0.5), None),
        (Point::new(10.0, 5.0, f32::NAN, 0.5), None),
        (Point::new(f32::INFINITY, 5.0, 0.0, 0.5), None),
        (Point::new(1e30, -1e30, 0.0, 0.5), None),
    ];
    let mut enc = BevEncoder::new(&spec);
    let mut out = BevTensor::new(&spec, 1);
    for (p, cell) in cases {
        // Pad to 9 points (one AVX2 chunk plus a tail), all the same point.
        let pts = vec![p; 9];
        let (want, stats) = reference(&spec, &pts);
        assert_eq!(enc.encode(&pts, &mut out), stats, "{p:?}");
        assert_same(out.as_slice(), &want, &format!("{p:?}"));
        let Some((row, col)) = cell else {
            assert_eq!(stats.in_region, 0, "{p:?} must not count");
            assert!(out.as_slice().iter().all(|&v| v == 0.0), "{p:?}");
            continue;
        };
        assert_eq!(stats.in_region, 9, "{p:?}");
        // The cell agrees with BevSpec::to_pixel, the convention everyone decodes by.
        let (u, v) = spec.to_pixel(p.x, p.y);
        assert_eq!(
            (v.floor() as usize, u.floor() as usize),
            (row, col),
            "{p:?}"
        );
        assert_eq!(at(&spec, out.as_slice(), 2, row, col), density(9), "{p:?}");
        assert_eq!(at(&spec, out.as_slice(), 1, row, col), 0.5);
        let nonzero = out.as_slice().iter().filter(|&&v| v != 0.0).count();
        assert!(nonzero <= 3, "{p:?} touched {nonzero} values");
    }
    // Height at the z limits.
    let pts = [Point::new(10.0, 5.0, -2.0, 0.25)];
    enc.encode(&pts, &mut out);
    assert_eq!(at(&spec, out.as_slice(), 0, 384, 448), 0.0);
    assert_eq!(at(&spec, out.as_slice(), 1, 384, 448), 0.25);
    let pts = [Point::new(10.0, 5.0, 1.25, 0.25)];
    enc.encode(&pts, &mut out);
    assert_eq!(at(&spec, out.as_slice(), 0, 384, 448), 1.0);
}

#[test]
fn channels_take_maxima_and_density() {
    let spec = thesis_spec();
    let mut enc = BevEncoder::new(&spec);
    let mut out = BevTensor::new(&spec, 1);
    // Two points in one cell: the max z and the max reflectance come from different points.
    let pts = [
        Point::new(10.01, 5.01, -1.0, 0.9),
        Point::new(10.02, 5.02, 0.5, 0.1),
    ];
    enc.encode(&pts, &mut out);
    assert_same(out.as_slice(), &reference(&spec, &pts).0, "two points");
    assert_eq!(at(&spec, out.as_slice(), 0, 383, 447), (0.5 + 2.0) / 3.25);
    assert_eq!(at(&spec, out.as_slice(), 1, 383, 447), 0.9);
    assert_eq!(at(&spec, out.as_slice(), 2, 383, 447), density(2));

    // NaN reflectance is ignored, negative reflectance reads as 0.
    let pts = [
        Point::new(10.01, 5.01, -1.0, f32::NAN),
        Point::new(10.02, 5.02, -1.5, -0.5),
    ];
    enc.encode(&pts, &mut out);
    assert_same(out.as_slice(), &reference(&spec, &pts).0, "odd reflectance");
    assert_eq!(at(&spec, out.as_slice(), 0, 383, 447), 1.0 / 3.25);
    assert_eq!(
        at(&spec, out.as_slice(), 1, 383, 447).to_bits(),
        0.0f32.to_bits()
    );
    assert_eq!(at(&spec, out.as_slice(), 2, 383, 447), density(2));

    assert!((density(1) - 1.0 / 6.0).abs() < 1e-6, "{}", density(1));
    assert!(density(62) < 1.0);
    for (n, want) in [(1usize, density(1)), (63, 1.0), (64, 1.0), (100, 1.0)] {
        let pts = vec![Point::new(30.0, -12.0, 0.0, 0.5); n];
        enc.encode(&pts, &mut out);
        assert_same(
            out.as_slice(),
            &reference(&spec, &pts).0,
            &format!("{n} points"),
        );
        let (u, v) = spec.to_pixel(30.0, -12.0);
        assert_eq!(
            at(&spec, out.as_slice(), 2, v as usize, u as usize),
            want,
            "{n} points"
        );
    }
    // The table's edge: density saturates exactly at N = 63 and stays 1.
    assert!(density(DENSITY_TABLE as u32 - 2) < 1.0);
    for n in [63, 64, 65, 1000, 1 << 20, u32::MAX] {
        assert_eq!(density(n), 1.0, "N = {n}");
    }
}

#[test]
fn v4_grid_cells_follow_to_pixel() {
    let spec = v4_spec();
    let pts = lcg_points(4000, 9, 60.0);
    let (out, stats) = reference(&spec, &pts);
    let mut enc = BevEncoder::new(&spec);
    let mut fast = BevTensor::new(&spec, 1);
    assert_eq!(enc.encode(&pts, &mut fast), stats);
    assert_same(fast.as_slice(), &out, "608x608");
    let r = spec.region;
    let mut counted = 0;
    for p in &pts {
        let (u, v) = spec.to_pixel(p.x, p.y);
        let (row, col) = (v.floor(), u.floor());
        let inside = (0.0..608.0).contains(&row)
            && (0.0..608.0).contains(&col)
            && (r.z_min..=r.z_max).contains(&p.z);
        if inside {
            counted += 1;
            assert!(
                at(&spec, out.as_slice(), 2, row as usize, col as usize) > 0.0,
                "{p:?}"
            );
        }
    }
    assert_eq!(counted, stats.in_region);
    assert!(counted > 500);
}

#[test]
fn tensors_written_by_others_are_cleared_correctly() {
    let spec = v4_spec();
    let frames = [lcg_points(5000, 11, 60.0), lcg_points(5000, 12, 60.0)];
    let mut enc = BevEncoder::new(&spec);
    let mut out = enc.tensor(1);
    enc.encode(&frames[0], &mut out);
    // The reference path writes every cell; the fast path must not trust an old
    // bitmap afterwards.
    enc.encode_scalar(&frames[1], &mut out);
    enc.encode(&frames[0], &mut out);
    assert_same(
        out.as_slice(),
        &reference(&spec, &frames[0]).0,
        "after encode_scalar",
    );
    // Another encoder of the same grid writes the tensor in between: the bitmap
    // travels with the tensor, not the encoder.
    let mut other_enc = BevEncoder::new(&spec);
    other_enc.encode(&frames[1], &mut out);
    enc.encode(&frames[0], &mut out);
    assert_same(
        out.as_slice(),
        &reference(&spec, &frames[0]).0,
        "after another encoder",
    );
    // Alternating between two tensors, and between batch sizes of one tensor.
    let mut other = enc.tensor(1);
    for i in 0..4 {
        let (a, b) = (&frames[i % 2], &frames[(i + 1) % 2]);
        enc.encode(a, &mut out);
        enc.encode(b, &mut other);
        assert_same(out.as_slice(), &reference(&spec, a).0, "tensor a");
        assert_same(other.as_slice(), &reference(&spec, b).0, "tensor b");
        enc.encode_batch(&[b, a], &mut out);
        assert_same(out.frame(1), &reference(&spec, a).0, "batch frame 1");
    }
}

#[test]
fn batches_are_consecutive_frames() {
    let spec = v4_spec();
    let frames: Vec<Vec<Point>> = (0..3).map(|s| lcg_points(4000, 20 + s, 60.0)).collect();
    let len = spec.frame_len();
    let mut enc = BevEncoder::new(&spec);
    let mut batch = enc.tensor(3);
    for order in [[0, 1, 2], [2, 0, 1], [1, 1, 0]] {
        let views: Vec<&[Point]> = order.iter().map(|&i| frames[i].as_slice()).collect();
        let stats = enc.encode_batch(&views, &mut batch);
        for (k, &i) in order.iter().enumerate() {
            let (want, s) = reference(&spec, &frames[i]);
            assert_eq!(stats[k], s);
            assert_same(batch.frame(k), &want, &format!("slot {k}"));
            assert_same(
                batch.as_slice()[k * len..(k + 1) * len].as_ref(),
                batch.frame_view(k).as_slice().unwrap(),
                "view",
            );
        }
    }
}

#[test]
fn no_allocation_after_the_largest_frame() {
    let spec = thesis_spec();
    let frames = real_frames();
    let largest = frames.iter().map(Vec::len).max().unwrap();
    let mut enc = BevEncoder::new(&spec);
    let mut out = BevTensor::new(&spec, 1);
    enc.reserve(largest);
    let fingerprint = |e: &BevEncoder, t: &BevTensor| {
        vec![
            e.cells.as_ptr() as usize,
            e.zs.as_ptr() as usize,
            e.rs.as_ptr() as usize,
            e.sorted.as_ptr() as usize,
            e.offsets.as_ptr() as usize,
            t.as_slice().as_ptr() as usize,
        ]
    };
    enc.encode(&frames[0], &mut out);
    let before = fingerprint(&enc, &out);
    for f in frames.iter().chain(&frames) {
        enc.encode(f, &mut out);
        assert_eq!(fingerprint(&enc, &out), before);
    }
}

#[test]
#[should_panic(expected = "is not of this encoder's")]
fn another_grids_tensor_is_a_caller_bug() {
    let mut enc = BevEncoder::new(&v4_spec());
    enc.encode(&[], &mut BevTensor::new(&thesis_spec(), 1));
}

/// The fast path's lanes reorder a band's points; the result must not depend on the
/// order of a cell's points. A real frame shuffled (a fixed permutation) and reversed
/// encodes exactly as the reference does the frame in its own order.
#[test]
fn point_order_does_not_change_the_tensor() {
    let frames = real_frames();
    for spec in [thesis_spec(), v4_spec()] {
        let mut enc = BevEncoder::new(&spec);
        let mut out = enc.tensor(1);
        for (i, f) in frames.iter().enumerate().take(3) {
            let want = reference(&spec, f);
            let reversed: Vec<Point> = f.iter().rev().copied().collect();
            // k ↦ 7919 k mod n is a permutation (7919 is prime and does not divide n)
            // that moves neighbours far apart.
            let n = f.len();
            assert_ne!(n % 7919, 0);
            let shuffled: Vec<Point> = (0..n).map(|k| f[(k * 7919) % n]).collect();
            for (what, pts) in [("reversed", &reversed), ("shuffled", &shuffled)] {
                let stats = enc.encode(pts, &mut out);
                assert_eq!(stats, want.1);
                assert_same(out.as_slice(), &want.0, &format!("frame {i} {what}"));
            }
        }
    }
}

/// ±0 compare equal but differ in bits: in one cell, in either order, with z_min below
/// zero and at zero, both paths give the same bits.
#[test]
fn signed_zeros_in_one_cell_in_either_order() {
    for z_min in [-2.0f32, 0.0, -0.0] {
        let region = Region {
            z_min,
            ..Region::THESIS
        };
        let spec = BevSpec::new(region, 64, 128);
        for pts in [
            [
                Point::new(10.0, 1.0, -0.0, -0.0),
                Point::new(10.0, 1.0, 0.0, 0.0),
            ],
            [
                Point::new(10.0, 1.0, 0.0, 0.0),
                Point::new(10.0, 1.0, -0.0, -0.0),
            ],
        ] {
            // Many copies so that the lanes split the cell's points.
            let cloud: Vec<Point> = pts.iter().cycle().take(41).copied().collect();
            let (want, stats) = reference(&spec, &cloud);
            assert_eq!(stats.in_region, 41, "z_min {z_min}");
            let mut enc = BevEncoder::new(&spec);
            let mut out = enc.tensor(1);
            for avx2 in [true, false] {
                enc.set_avx2(avx2);
                enc.encode(&cloud, &mut out);
                assert_same(out.as_slice(), &want, &format!("z_min {z_min} avx2 {avx2}"));
            }
        }
    }
}
