//! `pointcloud_bev`: frame parsing and the BEV encoder's fast, batch and scalar paths.

use super::byte;
use complex_yolo::bev::{self, BevEncoder, MAX_INTENSITY};
use complex_yolo::engine::fake;
use complex_yolo::model::{BevSpec, Region};
use complex_yolo::pointcloud::{self, FrameError, POINT_BYTES, Point};

/// The first index where two f32 slices differ bit for bit, `None` when they are equal.
fn first_bit_difference(a: &[f32], b: &[f32]) -> Option<usize> {
    assert_eq!(a.len(), b.len());
    // One memcmp first: a per-element loop is slow under the fuzzer's compare tracing.
    if bytemuck::cast_slice::<f32, u8>(a) == bytemuck::cast_slice::<f32, u8>(b) {
        return None;
    }
    a.iter()
        .zip(b)
        .position(|(x, y)| x.to_bits() != y.to_bits())
}

/// A `ModelMeta` around `bev`, so the library's own [`ModelMeta::validate`] says whether
/// the grid is one a model may declare.
fn valid_spec(bev: BevSpec) -> Option<BevSpec> {
    let mut meta = fake::meta(1, 1, &[1]); // stride 1 divides every grid
    meta.bev = bev;
    meta.validate().ok().map(|()| meta.bev)
}

/// The grid an input asks for with its trailing `len % 16` bytes (none: a small V4 grid;
/// byte 0 `% 8`: 1 the 608 × 608 V4 grid, 2–3 a thesis-region grid, 4–7 a grid and region
/// from bytes 1–8).
fn bev_spec_of(tail: &[u8]) -> BevSpec {
    let small = BevSpec::new(Region::V4, 96, 80); // 7680 cells: 3 full bands and a partial one
    match byte(tail, 0) % 8 {
        1 => bev::v4_spec(),
        2 | 3 => BevSpec::new(Region::THESIS, 64, 128),
        4..=7 => {
            // A grid and region from the tail: tiny to huge resolutions, odd sizes.
            let side = |min: u8, span: u8| {
                let min = f32::from(min as i8) * 0.5;
                let span = 2f32.powi(i32::from(span as i8) / 4);
                (min, min + span)
            };
            let (x_min, x_max) = side(byte(tail, 3), byte(tail, 4));
            let (y_min, y_max) = side(byte(tail, 5), byte(tail, 6));
            let (z_min, z_max) = side(byte(tail, 7), byte(tail, 8));
            let region = Region {
                x_min,
                x_max,
                y_min,
                y_max,
                z_min,
                z_max,
            };
            let rows = 1 + usize::from(byte(tail, 1));
            let cols = 1 + usize::from(byte(tail, 2));
            valid_spec(BevSpec::new(region, rows, cols)).unwrap_or(small)
        }
        _ => small,
    }
}

/// The documented cell rule, written out independently of the encoder.
fn counts(spec: &BevSpec, p: &Point) -> bool {
    let r = &spec.region;
    let row = ((r.x_max - p.x) / spec.res_x()).floor();
    let col = ((r.y_max - p.y) / spec.res_y()).floor();
    row >= 0.0
        && row < spec.rows as f32
        && col >= 0.0
        && col < spec.cols as f32
        && p.z >= r.z_min
        && p.z <= r.z_max
}

/// Checks one encoded frame's values against the documented channel ranges.
fn check_bev_frame(spec: &BevSpec, out: &[f32], in_region: usize, what: &str) {
    let cells = spec.rows * spec.cols;
    let (height, rest) = out.split_at(cells);
    let (intensity, density) = rest.split_at(cells);
    let mut occupied = 0;
    for c in 0..cells {
        let (h, i, d) = (height[c], intensity[c], density[c]);
        assert!(
            h.is_finite() && i.is_finite() && d.is_finite(),
            "{what}: cell {c} not finite: {h} {i} {d}"
        );
        assert!((0.0..=1.0).contains(&h), "{what}: cell {c} height {h}");
        assert!(
            (0.0..=MAX_INTENSITY).contains(&i),
            "{what}: cell {c} intensity {i}"
        );
        assert!((0.0..=1.0).contains(&d), "{what}: cell {c} density {d}");
        if d == 0.0 {
            assert!(h == 0.0 && i == 0.0, "{what}: empty cell {c} has {h} {i}");
        } else {
            occupied += 1;
        }
    }
    assert!(
        occupied <= in_region,
        "{what}: {occupied} occupied cells from {in_region} points"
    );
}

/// `pointcloud::parse` on the raw bytes, then the BEV encoder: the fast path (`encode`,
/// AVX2 when the CPU has it, reusing one buffer so the sparse clear runs), the batch path
/// and the scalar reference must give bit-identical tensors and equal stats; values are
/// finite and in their channel ranges; `in_region` matches the documented cell rule. A
/// file of another format (`pointcloud::sniff`) is refused and goes no further.
///
/// Input: a frame of 16-byte records; the `len % 16` trailing bytes (if any) choose the
/// grid ([`bev_spec_of`]) and, with a tenth byte, a point limit. Large grids (the 608 × 608
/// one) run two frames and no batch, to keep the fuzzer fast.
pub fn pointcloud_bev(data: &[u8]) {
    let frame_len = data.len() - data.len() % POINT_BYTES;
    let (frame, tail) = data.split_at(frame_len);

    // The whole input: exactly the documented errors.
    match pointcloud::parse(data, usize::MAX) {
        Err(FrameError::Empty) => assert!(data.is_empty()),
        Err(FrameError::BadLength { len }) => {
            assert_eq!(len, data.len());
            assert!(!data.len().is_multiple_of(POINT_BYTES));
        }
        // A file of another format is refused by its magic, whatever its length.
        Err(FrameError::NotAFrame(f)) => {
            assert_eq!(pointcloud::sniff(data), Some(f));
            return;
        }
        Err(e) => panic!("parse without a limit failed with {e}"),
        Ok(p) => assert!(!data.is_empty() && tail.is_empty() && p.len() + p.dropped > 0),
    }

    let limit = match tail.get(9) {
        Some(&b) => usize::from(b) * 16,
        None => usize::MAX,
    };
    let parsed = match pointcloud::parse(frame, limit) {
        Ok(p) => p,
        Err(FrameError::Empty) => {
            assert!(frame.is_empty());
            return;
        }
        Err(FrameError::TooManyPoints { points, max }) => {
            assert_eq!(max, limit);
            assert!(points > max && points == frame.len() / POINT_BYTES);
            return;
        }
        Err(FrameError::NotAFrame(f)) => {
            assert_eq!(pointcloud::sniff(frame), Some(f));
            return;
        }
        Err(e) => panic!("parse of a whole-record frame failed with {e}"),
    };

    // The kept points are exactly the finite records, in order, bit for bit.
    let expected: Vec<[u32; 4]> = frame
        .chunks_exact(POINT_BYTES)
        .map(|r| {
            std::array::from_fn(|i| u32::from_le_bytes(r[i * 4..i * 4 + 4].try_into().unwrap()))
        })
        .filter(|b| b.iter().all(|&v| f32::from_bits(v).is_finite()))
        .collect();
    let got: Vec<[u32; 4]> = parsed
        .points
        .iter()
        .map(|p| [p.x, p.y, p.z, p.r].map(f32::to_bits))
        .collect();
    assert_eq!(
        got, expected,
        "parse kept other points than the finite records"
    );
    assert_eq!(parsed.len() + parsed.dropped, frame.len() / POINT_BYTES);
    if parsed.dropped > 0 {
        assert!(
            !parsed.is_borrowed(),
            "a frame with dropped points is borrowed"
        );
    }
    // The same bytes at the other alignment parse to the same points.
    let mut shifted = vec![0u8; frame.len() + 1];
    shifted[1..].copy_from_slice(frame);
    let other = pointcloud::parse(&shifted[1..], limit).expect("same bytes, other alignment");
    assert_eq!(other.dropped, parsed.dropped);
    assert!(
        other
            .points
            .iter()
            .zip(parsed.points.iter())
            .all(|(a, b)| same_bits(a, b)),
        "aligned and unaligned parses differ"
    );

    let spec = bev_spec_of(tail);
    let points: &[Point] = &parsed.points;
    let half = points.len() / 2;
    let large = spec.rows * spec.cols > 1 << 16;
    let frames: Vec<&[Point]> = if large {
        vec![points, &points[..half]]
    } else {
        vec![&points[..half], points, &points[half..]]
    };

    let mut fast = BevEncoder::new(&spec);
    let mut reference = fast.clone();
    let n = fast.frame_len();
    assert_eq!(n, spec.frame_len());
    let mut fast_out = fast.tensor(1);
    let mut scalar_out: Vec<(Vec<f32>, usize)> = Vec::new();
    // One tensor for the reference too: what the fast path left in it must not survive.
    let mut scalar = reference.tensor(1);
    for (k, f) in frames.iter().enumerate() {
        // Into the tensor the reference wrote last: the fast path must not trust its
        // old bitmap.
        reference.encode(points, &mut scalar);
        let fast_stats = fast.encode(f, &mut fast_out);
        let ref_stats = reference.encode_scalar(f, &mut scalar);
        let s = scalar.as_slice().to_vec();
        let fast_out = fast_out.as_slice();
        assert_eq!(fast_stats, ref_stats, "frame {k}: stats differ");
        let want = f.iter().filter(|p| counts(&spec, p)).count();
        assert_eq!(ref_stats.in_region, want, "frame {k}: in_region");
        if let Some(i) = first_bit_difference(fast_out, &s) {
            panic!(
                "frame {k}: encode and encode_scalar differ at {i} (avx2 {}): {} vs {}",
                fast.uses_avx2(),
                fast_out[i],
                s[i]
            );
        }
        if std::ptr::eq(*f, points) {
            // The whole frame (the others are its halves).
            check_bev_frame(&spec, &s, ref_stats.in_region, "encode_scalar");
        }
        scalar_out.push((s, ref_stats.in_region));
    }
    if large {
        return;
    }
    // Batch: [all, first half], then again in the same buffer with the order swapped.
    let mut batch = fast.tensor(2);
    for order in [[1usize, 0], [0, 1]] {
        let batch_frames = [frames[order[0]], frames[order[1]]];
        let stats = fast.encode_batch(&batch_frames, &mut batch);
        for (slot, &k) in order.iter().enumerate() {
            let (want, in_region) = &scalar_out[k];
            assert_eq!(
                stats[slot].in_region, *in_region,
                "encode_batch slot {slot}: stats"
            );
            if let Some(i) = first_bit_difference(batch.frame(slot), want) {
                panic!("encode_batch slot {slot} (frame {k}) differs from encode_scalar at {i}");
            }
        }
    }
}

fn same_bits(a: &Point, b: &Point) -> bool {
    [a.x, a.y, a.z, a.r].map(f32::to_bits) == [b.x, b.y, b.z, b.r].map(f32::to_bits)
}
