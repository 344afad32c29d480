//! The fuzz harness: one `pub fn <target>(data: &[u8])` per fuzz target.
//!
//! Shared by the libFuzzer targets in `fuzz/fuzz_targets/` (`#[path = "../harness.rs"]`)
//! and by the stable replay test `tests/fuzz_replay.rs`, which runs every seed and every
//! regression file through the same functions in a plain `cargo test`.
//!
//! Every function uses only the public API of `complex_yolo`. Bad input must come back
//! as an error from the library; a panic here is a bug: either an invariant the
//! function asserts (the message says which) or a panic inside the library.

#![allow(dead_code)] // each fuzz target uses one of the functions

use complex_yolo::bev::{self, BevEncoder, MAX_INTENSITY};
use complex_yolo::engine::fake::{self, FakeBackend};
use complex_yolo::erpn::{self, Detection, HeadView};
use complex_yolo::geometry::iou_bev;
use complex_yolo::kitti::{self, Calib, Label};
use complex_yolo::model::{BevSpec, METADATA_KEY, ModelMeta, Region, Thresholds};
use complex_yolo::onnx::ModelInfo;
use complex_yolo::pointcloud::{self, FrameError, POINT_BYTES, Point};
use complex_yolo::velodyne::{
    Calibration, DecodedPacket, Decoder, DecoderConfig, LaserCorrection, PACKET_SIZE, Packet,
    PacketError, PcapReader, RotationAssembler, RotationConfig, SensorType,
};
use std::sync::OnceLock;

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

/// Byte `i` of `bytes`, 0 past the end.
fn byte(bytes: &[u8], i: usize) -> u8 {
    bytes.get(i).copied().unwrap_or(0)
}

// ---------------------------------------------------------------------------------------
// pointcloud_bev
// ---------------------------------------------------------------------------------------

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
/// finite and in their channel ranges; `in_region` matches the documented cell rule.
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
    let mut fast_out = vec![0f32; n];
    let mut scalar_out: Vec<(Vec<f32>, usize)> = Vec::new();
    for (k, f) in frames.iter().enumerate() {
        let fast_stats = fast.encode(f, &mut fast_out);
        // NaN first: the reference must write every cell.
        let mut s = vec![f32::NAN; n];
        let ref_stats = reference.encode_scalar(f, &mut s);
        assert_eq!(fast_stats, ref_stats, "frame {k}: stats differ");
        let want = f.iter().filter(|p| counts(&spec, p)).count();
        assert_eq!(ref_stats.in_region, want, "frame {k}: in_region");
        if let Some(i) = first_bit_difference(&fast_out, &s) {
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
    let mut batch = vec![0f32; 2 * n];
    for order in [[1usize, 0], [0, 1]] {
        let batch_frames = [frames[order[0]], frames[order[1]]];
        let stats = fast.encode_batch(&batch_frames, &mut batch);
        for (slot, &k) in order.iter().enumerate() {
            let (want, in_region) = &scalar_out[k];
            assert_eq!(
                stats[slot].in_region, *in_region,
                "encode_batch slot {slot}: stats"
            );
            if let Some(i) = first_bit_difference(&batch[slot * n..(slot + 1) * n], want) {
                panic!("encode_batch slot {slot} (frame {k}) differs from encode_scalar at {i}");
            }
        }
    }
}

fn same_bits(a: &Point, b: &Point) -> bool {
    [a.x, a.y, a.z, a.r].map(f32::to_bits) == [b.x, b.y, b.z, b.r].map(f32::to_bits)
}

// ---------------------------------------------------------------------------------------
// erpn_decode
// ---------------------------------------------------------------------------------------

/// Head tensors for a fake model: decode, NMS, postprocess.
///
/// Input: byte 0 picks the grid and heads (bits 0–1) and the batch size (bit 2);
/// bytes 1–4 the score threshold, NMS IoU, max detections and pre-NMS top-k; byte 5 a
/// shape fault (`% 8`: 0–3 none, 4 wrong channels, 5 swapped h/w, 6 one view short,
/// 7 data one value short); the rest little-endian f32s filling the head tensors
/// (cycled when short; NaN, ±∞ and huge logits welcome).
pub fn erpn_decode(data: &[u8]) {
    let config = byte(data, 0);
    let meta = match config % 4 {
        0 => fake::meta(16, 32, &[8]),
        1 => fake::meta(16, 32, &[4, 8]),
        2 => fake::meta(32, 64, &[8, 16]),
        _ => fake::meta(8, 8, &[8]),
    };
    let batch = 1 + usize::from((config >> 2) & 1);
    let score = f32::from(byte(data, 1)) / 255.0;
    let params = Thresholds {
        score,
        nms_iou: f32::from(byte(data, 2)) / 255.0,
        max_detections: usize::from(byte(data, 3) % 64),
        pre_nms_top_k: usize::from(byte(data, 4)),
    };
    let fault = byte(data, 5) % 8;
    let values: Vec<f32> = data
        .get(6..)
        .unwrap_or(&[])
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let mut next = 0usize;
    let mut fill = |len: usize| -> Vec<f32> {
        (0..len)
            .map(|_| {
                let v = values
                    .get(next % values.len().max(1))
                    .copied()
                    .unwrap_or(0.0);
                next += 1;
                v
            })
            .collect()
    };

    let classes = meta.classes.len();
    let shapes: Vec<[usize; 4]> = meta
        .heads
        .iter()
        .map(|h| {
            [
                batch,
                h.channels(classes),
                meta.bev.rows / h.stride,
                meta.bev.cols / h.stride,
            ]
        })
        .collect();
    let tensors: Vec<Vec<f32>> = shapes.iter().map(|s| fill(s.iter().product())).collect();
    let item = batch - 1;
    let views: Vec<HeadView> = tensors
        .iter()
        .zip(&shapes)
        .map(|(t, &s)| HeadView::of_batch(t, s, item).expect("the tensor holds the item"))
        .collect();
    assert!(
        tensors
            .iter()
            .zip(&shapes)
            .all(|(t, &s)| HeadView::of_batch(t, s, batch).is_none()),
        "of_batch past the batch"
    );
    erpn::check_heads(&meta, &views).expect("well-shaped heads");

    // The faulty variant: check_heads refuses it and decode must not panic on it.
    let mut bad = views.clone();
    let broken = match fault {
        4 => {
            bad[0].channels -= 1;
            true
        }
        5 if bad[0].h != bad[0].w => {
            let v = &mut bad[0];
            std::mem::swap(&mut v.h, &mut v.w);
            true
        }
        6 => {
            bad.pop();
            true
        }
        7 => {
            bad[0].data = &bad[0].data[1..];
            true
        }
        _ => false,
    };
    if broken {
        assert!(
            erpn::check_heads(&meta, &bad).is_err(),
            "check_heads accepted a broken shape (fault {fault})"
        );
        check_detections(&meta, &erpn::decode(&meta, &bad, score), score, false);
    }

    let dets = erpn::decode(&meta, &views, score);
    check_detections(&meta, &dets, score, true);

    let kept = erpn::nms(
        dets.clone(),
        params.nms_iou,
        params.max_detections,
        params.pre_nms_top_k,
    );
    check_nms(&dets, &kept, &params);

    let lifted = erpn::postprocess(&meta, &views, &params);
    assert_eq!(
        lifted.len(),
        kept.len(),
        "postprocess is not decode → nms → lift"
    );
    for (d3, d) in lifted.iter().zip(&kept) {
        assert_eq!(
            *d3,
            erpn::lift(&meta, d),
            "postprocess is not decode → nms → lift"
        );
        assert!(
            [d3.x, d3.y, d3.z, d3.l, d3.w, d3.h, d3.yaw, d3.score]
                .iter()
                .all(|v| v.is_finite()),
            "non-finite 3D detection {d3:?}"
        );
        assert!((0.0..=1.0).contains(&d3.score), "score {}", d3.score);
        assert!(meta.classes.iter().any(|c| c.name == d3.class));
    }
}

fn check_detections(meta: &ModelMeta, dets: &[Detection], score: f32, well_shaped: bool) {
    let r = &meta.bev.region;
    let slack = 1e-3;
    for d in dets {
        let rect = d.rect;
        assert!(d.class < meta.classes.len(), "class {}", d.class);
        assert!(
            d.score.is_finite() && d.score >= score && d.score <= 1.0,
            "score {} (threshold {score})",
            d.score
        );
        assert!(rect.is_valid(), "invalid box {rect:?}");
        assert!(
            rect.yaw >= -std::f32::consts::PI - 1e-6 && rect.yaw <= std::f32::consts::PI + 1e-6,
            "yaw {}",
            rect.yaw
        );
        if well_shaped {
            assert!(
                rect.x >= r.x_min - slack
                    && rect.x <= r.x_max + slack
                    && rect.y >= r.y_min - slack
                    && rect.y <= r.y_max + slack,
                "centre outside the region: {rect:?}"
            );
        }
    }
}

fn check_nms(dets: &[Detection], kept: &[Detection], params: &Thresholds) {
    assert!(kept.len() <= params.max_detections, "more than max");
    assert!(kept.len() <= params.pre_nms_top_k, "more than top_k");
    assert!(kept.len() <= dets.len());
    for w in kept.windows(2) {
        assert!(w[0].score >= w[1].score, "NMS output not sorted by score");
    }
    for k in kept {
        assert!(dets.contains(k), "NMS invented a box {k:?}");
    }
    // Only the top_k best scores are looked at.
    if dets.len() > params.pre_nms_top_k && params.pre_nms_top_k > 0 {
        let mut scores: Vec<f32> = dets.iter().map(|d| d.score).collect();
        scores.sort_by(|a, b| b.total_cmp(a));
        let cut = scores[params.pre_nms_top_k - 1];
        assert!(
            kept.iter().all(|k| k.score >= cut),
            "a box below the top_k cut"
        );
    }
    // No kept box suppresses a later one of its class (same IoU order as the code).
    for (i, a) in kept.iter().enumerate() {
        for b in &kept[i + 1..] {
            if a.class == b.class {
                let iou = iou_bev(&a.rect, &b.rect);
                assert!(
                    iou <= params.nms_iou,
                    "kept boxes overlap: IoU {iou} > {}",
                    params.nms_iou
                );
            }
        }
    }
}

// ---------------------------------------------------------------------------------------
// kitti_label, kitti_calib
// ---------------------------------------------------------------------------------------

fn close_f32(a: f32, b: f32, abs: f32) -> bool {
    (a - b).abs() <= abs + a.abs() * 1.2e-7
}

fn label_values(l: &Label) -> Vec<f32> {
    let mut v = vec![l.truncated, l.alpha];
    v.extend(l.bbox);
    v.extend([l.h, l.w, l.l]);
    v.extend(l.location);
    v.push(l.rotation_y);
    v
}

/// `kitti::parse_labels` on the input as (lossy) UTF-8. A parsed file written back
/// with `Label::to_line` parses to the same labels up to the 2-decimal rounding (4 for the
/// score), and after that one rounding the round trip is exact.
pub fn kitti_label(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    let Ok(labels) = kitti::parse_labels(&text) else {
        return;
    };
    let written: String = labels.iter().map(|l| l.to_line() + "\n").collect();
    let again = kitti::parse_labels(&written)
        .unwrap_or_else(|e| panic!("to_line output does not parse: {e}\n{written}"));
    assert_eq!(again.len(), labels.len());
    for (a, b) in labels.iter().zip(&again) {
        assert_eq!(a.kind, b.kind);
        assert_eq!(a.occluded, b.occluded);
        for (x, y) in label_values(a).into_iter().zip(label_values(b)) {
            assert!(
                close_f32(x, y, 0.005),
                "{x} came back as {y}: {}",
                a.to_line()
            );
        }
        match (a.score, b.score) {
            (None, None) => {}
            (Some(x), Some(y)) => assert!(close_f32(x, y, 0.00005), "score {x} came back {y}"),
            _ => panic!("score lost or invented: {a:?} vs {b:?}"),
        }
        // Nothing in the library may panic on any parsed label.
        let _ = kitti::label_to_box(a, &Calib::typical());
        let _ = kitti::class_map(&a.kind);
    }
    let rewritten: String = again.iter().map(|l| l.to_line() + "\n").collect();
    let third = kitti::parse_labels(&rewritten).expect("second round trip parses");
    assert_eq!(
        third, again,
        "the round trip is not stable after one rounding"
    );
}

fn calib_values(c: &Calib) -> Vec<f64> {
    let mut v = c.p2.as_flattened().to_vec();
    v.extend(c.r0_rect.as_flattened());
    v.extend(c.tr_velo_to_cam.as_flattened());
    v
}

/// `Calib::parse` on the input as (lossy) UTF-8; `to_kitti_string` parses back to the
/// same matrices up to `%.12e` rounding, and exactly after that one rounding.
pub fn kitti_calib(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    let Ok(calib) = Calib::parse(&text) else {
        return;
    };
    let written = calib.to_kitti_string();
    let again = Calib::parse(&written)
        .unwrap_or_else(|e| panic!("to_kitti_string output does not parse: {e}\n{written}"));
    for (x, y) in calib_values(&calib).into_iter().zip(calib_values(&again)) {
        assert!(
            (x - y).abs() <= x.abs() * 1e-12 + 1e-320,
            "{x:e} came back as {y:e}"
        );
    }
    let third = Calib::parse(&again.to_kitti_string()).expect("second round trip parses");
    assert_eq!(
        third, again,
        "the round trip is not stable after one rounding"
    );
    // The transforms must not panic on any parsed calibration.
    let p = [1.0, 2.0, 3.0];
    let _ = calib.velo_to_rect(p);
    let _ = calib.rect_to_velo(p);
    let _ = calib.project_velo_to_image(p);
}

// ---------------------------------------------------------------------------------------
// model_meta
// ---------------------------------------------------------------------------------------

/// The input as an ONNX model file (`ModelInfo::from_bytes`) and, separately, as the
/// `complex_yolo` metadata JSON. Metadata that passes `ModelMeta::from_json` must
/// validate, re-serialise to an equal document, be checkable against any model's I/O,
/// give a BEV encoder, and decode (small grids: all-zero heads, its own thresholds).
pub fn model_meta(data: &[u8]) {
    if let Ok(info) = ModelInfo::from_bytes(data) {
        assert_eq!(info.node_count(), info.ops.values().sum::<usize>());
        let _ = info.onnx_opset();
        let (inputs, outputs) = (info.input_shapes(), info.output_shapes());
        if let Some(json) = info.metadata.get(METADATA_KEY) {
            check_meta_json(json, Some((&inputs, &outputs)));
        }
    }
    if let Ok(text) = std::str::from_utf8(data) {
        check_meta_json(text, None);
    }
}

type Io<'a> = (
    &'a [(String, complex_yolo::model::Shape)],
    &'a [(String, complex_yolo::model::Shape)],
);

fn check_meta_json(json: &str, io: Option<Io>) {
    let Ok(meta) = ModelMeta::from_json(json) else {
        return;
    };
    meta.validate()
        .expect("from_json returned metadata that does not validate");
    let back = ModelMeta::from_json(&meta.to_json())
        .unwrap_or_else(|e| panic!("to_json of valid metadata does not parse back: {e}"));
    assert_eq!(back, meta, "to_json → from_json changed the metadata");
    if let Some((inputs, outputs)) = io {
        let _ = meta.check_io(inputs, outputs);
    }
    let _ = meta.class_names();

    // The validated grid must be one the encoder takes.
    let mut enc = BevEncoder::new(&meta.bev);
    let classes = meta.classes.len();
    let shapes: Vec<[usize; 4]> = meta
        .heads
        .iter()
        .map(|h| {
            [
                1,
                h.channels(classes),
                meta.bev.rows / h.stride,
                meta.bev.cols / h.stride,
            ]
        })
        .collect();
    let total: usize = shapes.iter().map(|s| s.iter().product::<usize>()).sum();
    if meta.bev.frame_len() <= 1 << 16 {
        let mut out = vec![0f32; enc.frame_len()];
        let _ = enc.encode(&[Point::new(1.0, 0.0, 0.0, 0.5)], &mut out);
    }
    if total <= 1 << 13 {
        // Logit 0 everywhere: σ = 0.5, anchors' own sizes, yaw atan2(0, 0).
        let tensors: Vec<Vec<f32>> = shapes
            .iter()
            .map(|s| vec![0.0; s.iter().product()])
            .collect();
        let views: Vec<HeadView> = tensors
            .iter()
            .zip(&shapes)
            .map(|(t, &s)| HeadView::of_batch(t, s, 0).expect("one item"))
            .collect();
        erpn::check_heads(&meta, &views).expect("heads shaped from the metadata");
        let mut params = meta.defaults;
        params.pre_nms_top_k = params.pre_nms_top_k.min(64);
        params.max_detections = params.max_detections.min(params.pre_nms_top_k);
        for d in erpn::postprocess(&meta, &views, &params) {
            assert!(d.score.is_finite() && (0.0..=1.0).contains(&d.score));
            assert!([d.x, d.y, d.l, d.w, d.yaw].iter().all(|v| v.is_finite()));
        }
    }
}

// ---------------------------------------------------------------------------------------
// velodyne_packet
// ---------------------------------------------------------------------------------------

/// A plausible HDL-64E calibration with every correction term in use.
fn hdl64e_calibration() -> Calibration {
    let lasers = (0..64)
        .map(|id| {
            let f = id as f64;
            let mut l = LaserCorrection::simple(
                id,
                (f * 0.37).sin() * 0.08,
                (2.0 - f * (26.9 / 63.0)).to_radians(),
            );
            l.dist_correction = 1.2 + 0.005 * f;
            l.dist_correction_x = 1.25 + 0.004 * f;
            l.dist_correction_y = 1.22 + 0.003 * f;
            l.vert_offset_correction = 0.21 - 0.001 * f;
            l.horiz_offset_correction = if id % 2 == 0 { 0.026 } else { -0.026 };
            l.focal_distance = 10.0 + f * 0.1;
            l.focal_slope = 1.2;
            l.min_intensity = f64::from((id % 5) as u8);
            l.max_intensity = 255.0 - f64::from((id % 7) as u8);
            l
        })
        .collect();
    Calibration::new(lasers, 0.002).expect("a valid calibration")
}

fn decoders() -> &'static [Decoder] {
    static DECODERS: OnceLock<Vec<Decoder>> = OnceLock::new();
    DECODERS.get_or_init(|| {
        let mut all: Vec<Decoder> = SensorType::ALL
            .iter()
            .filter(|&&s| s != SensorType::Hdl64e)
            .map(|&s| Decoder::new(s, DecoderConfig::default()).expect("fixed-table decoder"))
            .collect();
        all.push(
            Decoder::with_calibration(
                SensorType::Hdl64e,
                hdl64e_calibration(),
                DecoderConfig::default(),
            )
            .expect("HDL-64E decoder"),
        );
        // A range filter too.
        all.push(
            Decoder::new(
                SensorType::Vlp32c,
                DecoderConfig {
                    min_range_m: 1.0,
                    max_range_m: 60.0,
                },
            )
            .expect("filtered decoder"),
        );
        all
    })
}

fn check_decoded(decoder: &Decoder, d: &DecodedPacket) {
    let sensor = decoder.sensor();
    assert!([12, 6, 3].contains(&d.columns), "{} columns", d.columns);
    assert!(d.first_azimuth < 36_000 && d.last_azimuth < 36_000);
    assert!(
        d.column_step.is_finite() && d.column_step >= 0.0,
        "column step {}",
        d.column_step
    );
    assert!(
        d.points.len() <= 12 * 32,
        "{} points from one packet",
        d.points.len()
    );
    for p in &d.points {
        assert!(
            p.x.is_finite() && p.y.is_finite() && p.z.is_finite() && p.time_us.is_finite(),
            "{sensor}: non-finite point {p:?}"
        );
        assert!(
            (0.0..=1.0).contains(&p.intensity),
            "{sensor}: intensity {} outside 0..=1",
            p.intensity
        );
        assert!(
            (0.0..360.0).contains(&p.azimuth_deg),
            "{sensor}: azimuth {} outside [0, 360) in {p:?}",
            p.azimuth_deg
        );
        assert!(
            usize::from(p.laser) < sensor.num_lasers(),
            "{sensor}: laser {}",
            p.laser
        );
        assert!(
            p.time_us >= f64::from(d.timestamp_us),
            "{sensor}: firing before the packet"
        );
    }
}

/// Decodes one UDP payload with every decoder; returns the decoded packets (per decoder).
fn decode_all(payload: &[u8]) -> Vec<Option<DecodedPacket>> {
    let parsed = Packet::parse(payload);
    if payload.len() != PACKET_SIZE {
        assert_eq!(parsed, Err(PacketError::WrongLength(payload.len())));
    }
    decoders()
        .iter()
        .map(|decoder| {
            let via_bytes = decoder.decode_bytes(payload);
            if let Ok(p) = &parsed {
                let _ = p.product();
                let _ = p.return_mode();
                assert_eq!(
                    via_bytes,
                    decoder.decode(p),
                    "decode_bytes ≠ parse + decode"
                );
            } else {
                assert!(via_bytes.is_err());
            }
            let d = via_bytes.ok()?;
            check_decoded(decoder, &d);
            Some(d)
        })
        .collect()
}

/// Velodyne data: the input as one UDP payload (`Packet::parse`, then every decoder:
/// HDL-32E, VLP-16, VLP-32C, HDL-64E with a full calibration, a range-filtered VLP-32C);
/// and, when it starts with a pcap magic, as a capture (`PcapReader`) whose datagrams
/// go through the decoders and a rotation assembler per decoder, which must neither
/// lose nor invent points.
pub fn velodyne_packet(data: &[u8]) {
    decode_all(data);

    let Ok(reader) = PcapReader::new(std::io::Cursor::new(data)) else {
        return;
    };
    let n = decoders().len();
    let mut assemblers: Vec<RotationAssembler> = (0..n)
        .map(|_| RotationAssembler::new(RotationConfig::default()))
        .collect();
    let mut pushed = vec![0usize; n];
    let mut emitted = vec![0usize; n];
    for item in reader.take(256) {
        let Ok(udp) = item else { break };
        for (i, d) in decode_all(&udp.payload).into_iter().enumerate() {
            if let Some(d) = d {
                pushed[i] += d.points.len();
                if let Some(frame) = assemblers[i].push(d) {
                    emitted[i] += frame.points.len();
                    assert!(frame.packets > 0);
                }
            }
        }
    }
    for (i, a) in assemblers.iter_mut().enumerate() {
        if let Some(frame) = a.finish() {
            emitted[i] += frame.points.len();
        }
        assert_eq!(
            emitted[i], pushed[i],
            "the rotation assembler lost or invented points"
        );
        assert_eq!(a.stats().points, pushed[i] as u64);
    }
}

// ---------------------------------------------------------------------------------------
// http_detect
// ---------------------------------------------------------------------------------------

struct Http {
    runtime: tokio::runtime::Runtime,
    service: complex_yolo::service::Service,
}

fn http() -> &'static Http {
    static HTTP: OnceLock<Http> = OnceLock::new();
    HTTP.get_or_init(|| {
        use complex_yolo::engine::{EngineConfig, WorkerBackend};
        use complex_yolo::http::HttpConfig;
        use complex_yolo::pipeline::PipelineConfig;
        use complex_yolo::service::{Service, ServiceConfig};
        let runtime = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .expect("tokio runtime");
        let config = ServiceConfig {
            engine: EngineConfig::default(),
            pipeline: PipelineConfig {
                max_points: 4000,
                ..PipelineConfig::default()
            },
            http: HttpConfig {
                body_limit: 128 << 10,
                ..HttpConfig::default()
            },
            ..ServiceConfig::default()
        };
        let service = {
            let _guard = runtime.enter();
            let backend = FakeBackend::new(fake::meta(64, 128, &[8, 16]));
            Service::from_backends(vec![Box::new(backend) as WorkerBackend], config)
                .expect("service over the fake backend")
        };
        assert!(service.wait_ready(std::time::Duration::from_secs(30)));
        Http { runtime, service }
    })
}

/// The REST API over the fake backend: the input is a `/v1/detect` body (octets). An
/// input starting with `?` carries a query string in its first line; one starting with
/// `!` does the same for `/v1/render`. The answer is 200 or a 4xx with a JSON `kind`,
/// never a 5xx.
pub fn http_detect(data: &[u8]) {
    use axum::body::Body;
    use axum::http::{Request, header};
    use tower::ServiceExt;

    let (path, query, body) = match data.first() {
        Some(&c @ (b'?' | b'!')) => {
            let end = data.iter().position(|&b| b == b'\n').unwrap_or(data.len());
            let query = String::from_utf8_lossy(&data[1..end]).into_owned();
            let path = if c == b'?' {
                "/v1/detect"
            } else {
                "/v1/render"
            };
            (path, Some(query), data.get(end + 1..).unwrap_or(&[]))
        }
        _ => ("/v1/detect", None, data),
    };
    let uri = match &query {
        Some(q) => format!("{path}?{q}"),
        None => path.to_string(),
    };
    let Ok(req) = Request::post(uri)
        .header(header::CONTENT_TYPE, "application/octet-stream")
        .body(Body::from(body.to_vec()))
    else {
        return; // not a valid URI: nothing to send
    };
    let h = http();
    let (status, content_type, bytes) = h.runtime.block_on(async {
        let resp = h
            .service
            .router()
            .oneshot(req)
            .await
            .expect("the router is infallible");
        let status = resp.status();
        let ct = resp
            .headers()
            .get(header::CONTENT_TYPE)
            .map(|v| String::from_utf8_lossy(v.as_bytes()).into_owned())
            .unwrap_or_default();
        let bytes = axum::body::to_bytes(resp.into_body(), 64 << 20)
            .await
            .expect("response body");
        (status, ct, bytes)
    });
    assert!(
        !status.is_server_error(),
        "{status} for a {}-byte body, query {query:?}: {}",
        body.len(),
        String::from_utf8_lossy(&bytes)
    );
    if status.is_success() {
        assert_eq!(status.as_u16(), 200);
        if content_type.starts_with("application/json") {
            let v: serde_json::Value =
                serde_json::from_slice(&bytes).expect("a 200 JSON answer parses");
            for d in v["detections"].as_array().into_iter().flatten() {
                let score = d["score"].as_f64().expect("score");
                assert!((0.0..=1.0).contains(&score), "score {score}");
                for k in ["x", "y", "z", "l", "w", "h", "yaw"] {
                    assert!(d[k].as_f64().is_some_and(f64::is_finite), "{k} in {d}");
                }
            }
        }
    } else {
        assert!(status.is_client_error(), "status {status}");
        let v: serde_json::Value = serde_json::from_slice(&bytes)
            .unwrap_or_else(|e| panic!("{status} body is not JSON ({e}): {bytes:?}"));
        assert!(v["kind"].is_string(), "{status} without a `kind`: {v}");
    }
}
