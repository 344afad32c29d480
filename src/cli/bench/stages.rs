//! Steps 1–3 of `cyolo bench`: BEV encoding (scalar reference, fast encoder, memset floor;
//! the numpy baseline is [`super::numpy`]),
//! bare ONNX Runtime inference at batch 1 and 4, and decode + NMS on its real outputs.

use super::numpy::NumpyFigures;
use super::{BATCH, BenchFrame, Recorder, mean, p50};
use complex_yolo::bev::{BevEncoder, BevTensor};
use complex_yolo::engine::{self, HeadOutput, OnnxModel};
use complex_yolo::erpn;
use complex_yolo::model::{BevSpec, ModelMeta, Thresholds};
use complex_yolo::pointcloud::Point;
use serde::Serialize;
use std::hint::black_box;
use std::time::Instant;

/// BEV timings at one grid, ms per frame.
#[derive(Debug, Clone, Serialize)]
pub(super) struct BevFigures {
    pub(super) grid: &'static str,
    pub(super) rows: usize,
    pub(super) cols: usize,
    pub(super) scalar_ms: f64,
    pub(super) fast_ms: f64,
    pub(super) memset_ms: f64,
    /// The floor of the fast encoder, in two parts: reading every point of the frame
    /// once (an XOR of their bits)...
    pub(super) read_floor_ms: f64,
    /// ... and writing the three channels of the cells occupied by the frame or the
    /// frame before (what the sparse write must touch), in address order.
    pub(super) touched_floor_ms: f64,
    /// The fast encoder's tensors equal the scalar reference's, bit for bit.
    pub(super) identical: bool,
    pub(super) avx2: bool,
    /// The numpy lexsort encoder in the same run (`--numpy`).
    pub(super) numpy: Option<NumpyFigures>,
    /// Why the numpy baseline was not measured, when it was asked for and failed.
    pub(super) numpy_error: Option<String>,
    #[serde(skip)]
    pub(super) spec: BevSpec,
}

/// Bare ONNX Runtime figures, ms.
#[derive(Debug, Clone, Serialize)]
pub(super) struct InferenceFigures {
    pub(super) batch1_median_ms: f64,
    pub(super) batch1_p99_ms: f64,
    pub(super) batch1_runs: usize,
    pub(super) batch4_median_ms: f64,
    pub(super) batch4_per_frame_ms: f64,
    pub(super) batch4_runs: usize,
}

/// Times the scalar reference, the fast encoder, the memset of the whole tensor and the
/// fast encoder's floor (reading the frame, writing the cells it must write) at `spec`.
pub(super) fn bench_bev(
    grid: &'static str,
    spec: &BevSpec,
    frames: &[BenchFrame],
    repeat: usize,
) -> BevFigures {
    let mut scalar = BevEncoder::new(spec);
    let mut fast = BevEncoder::new(spec);
    let mut reference = scalar.tensor(1);
    let mut buf = fast.tensor(1);
    let mut floor = vec![0f32; spec.frame_len()];
    let mut identical = true;
    let cells = spec.rows * spec.cols;
    // Per frame: its occupied cells (a positive density).
    let mut occupied = Vec::with_capacity(frames.len());
    for f in frames {
        scalar.encode_scalar(&f.points, &mut reference);
        fast.encode(&f.points, &mut buf);
        identical &= reference
            .as_slice()
            .iter()
            .zip(buf.as_slice())
            .all(|(a, b)| a.to_bits() == b.to_bits());
        let density = &reference.as_slice()[2 * cells..];
        occupied.push((0..cells).filter(|&c| density[c] > 0.0).collect::<Vec<_>>());
    }
    // The cells the fast encoder writes for frame i after frame i - 1.
    let touched: Vec<Vec<usize>> = (0..frames.len())
        .map(|i| {
            let prev = &occupied[(i + frames.len() - 1) % frames.len()];
            let mut both: Vec<usize> = occupied[i].iter().chain(prev).copied().collect();
            both.sort_unstable();
            both.dedup();
            both
        })
        .collect();
    let (mut t_scalar, mut t_fast, mut t_memset) =
        (Recorder::new(), Recorder::new(), Recorder::new());
    let (mut t_read, mut t_touched) = (Recorder::new(), Recorder::new());
    for _ in 0..repeat {
        for (f, touched) in frames.iter().zip(&touched) {
            let t = Instant::now();
            black_box(scalar.encode_scalar(black_box(&f.points), &mut reference));
            t_scalar.timed(t.elapsed());
            let t = Instant::now();
            black_box(fast.encode(black_box(&f.points), &mut buf));
            t_fast.timed(t.elapsed());
            let t = Instant::now();
            floor.fill(0.0);
            black_box(&mut floor);
            t_memset.timed(t.elapsed());
            let t = Instant::now();
            let bits = black_box(&f.points).iter().fold(0u32, |a, p| {
                a ^ p.x.to_bits() ^ p.y.to_bits() ^ p.z.to_bits() ^ p.r.to_bits()
            });
            black_box(bits);
            t_read.timed(t.elapsed());
            let t = Instant::now();
            for &c in touched {
                floor[c] = 0.0;
                floor[cells + c] = 0.0;
                floor[2 * cells + c] = 0.0;
            }
            black_box(&mut floor);
            t_touched.timed(t.elapsed());
        }
    }
    BevFigures {
        grid,
        rows: spec.rows,
        cols: spec.cols,
        scalar_ms: p50(&t_scalar),
        fast_ms: p50(&t_fast),
        memset_ms: p50(&t_memset),
        read_floor_ms: p50(&t_read),
        touched_floor_ms: p50(&t_touched),
        identical,
        avx2: fast.uses_avx2(),
        numpy: None,
        numpy_error: None,
        spec: spec.clone(),
    }
}

/// Bare inference at batch 1 and 4; returns the figures and each frame's heads.
pub(super) fn bench_inference(
    model: &OnnxModel,
    frames: &[BenchFrame],
    iterations: usize,
) -> anyhow::Result<(InferenceFigures, Vec<Vec<HeadOutput>>)> {
    let spec = &model.meta().bev;
    let mut enc = BevEncoder::new(spec);
    let inputs: Vec<BevTensor> = frames
        .iter()
        .map(|f| {
            let mut buf = enc.tensor(1);
            enc.encode(&f.points, &mut buf);
            buf
        })
        .collect();
    let mut batch = enc.tensor(BATCH);
    let four: Vec<&[Point]> = (0..BATCH)
        .map(|i| frames[i % frames.len()].points.as_slice())
        .collect();
    enc.encode_batch(&four, &mut batch);
    // Warm-up (first runs allocate and pick kernels); keeps every frame's heads.
    let heads = inputs
        .iter()
        .map(|x| model.run(x.view()))
        .collect::<Result<Vec<_>, _>>()?;
    model.run(batch.view())?;
    let mut t1 = Recorder::new();
    for i in 0..iterations {
        let t = Instant::now();
        black_box(model.run(inputs[i % inputs.len()].view())?);
        t1.timed(t.elapsed());
    }
    let runs4 = (iterations / BATCH).max(3);
    let mut t4 = Recorder::new();
    for _ in 0..runs4 {
        let t = Instant::now();
        black_box(model.run(batch.view())?);
        t4.timed(t.elapsed());
    }
    let b4 = p50(&t4);
    Ok((
        InferenceFigures {
            batch1_median_ms: p50(&t1),
            batch1_p99_ms: t1.latency().p99_ms,
            batch1_runs: iterations,
            batch4_median_ms: b4,
            batch4_per_frame_ms: b4 / BATCH as f64,
            batch4_runs: runs4,
        },
        heads,
    ))
}

/// Decode + NMS + lift timings.
#[derive(Debug, Clone, Copy, Serialize)]
pub(super) struct DecodeFigures {
    /// p50 ms with the model's default thresholds.
    pub(super) default_ms: f64,
    /// Mean boxes a frame with them.
    pub(super) mean_detections: f64,
    /// p50 ms of the worst request, `score=0` (every candidate passes), with the
    /// model's pre-NMS top-k cap.
    pub(super) worst_ms: f64,
    /// The same without the cap (every candidate into NMS): what the cap saves.
    pub(super) uncapped_ms: f64,
    /// The cap.
    pub(super) top_k: usize,
}

/// Decode + NMS + lift at the model's thresholds and at the worst-case `score=0`, with
/// and without the pre-NMS cap.
pub(super) fn bench_decode(
    meta: &ModelMeta,
    heads: &[Vec<HeadOutput>],
    repeat: usize,
) -> DecodeFigures {
    let time = |params: &Thresholds, repeat: usize| {
        let mut times = Recorder::new();
        let mut boxes = Vec::new();
        for _ in 0..repeat {
            for frame in heads {
                let Some(views) = engine::views(frame, 0) else {
                    continue;
                };
                let t = Instant::now();
                let dets = black_box(erpn::postprocess(meta, &views, params));
                times.timed(t.elapsed());
                boxes.push(dets.len() as f64);
            }
        }
        (p50(&times), mean(&boxes))
    };
    let params = meta.defaults;
    let (default_ms, mean_detections) = time(&params, repeat);
    let worst = Thresholds {
        score: 0.0,
        per_class: false,
        ..params
    };
    let (worst_ms, _) = time(&worst, repeat.div_ceil(4).max(1));
    let uncapped = Thresholds {
        pre_nms_top_k: usize::MAX,
        ..worst
    };
    let (uncapped_ms, _) = time(&uncapped, repeat.div_ceil(4).max(1));
    DecodeFigures {
        default_ms,
        mean_detections,
        worst_ms,
        uncapped_ms,
        top_k: params.pre_nms_top_k,
    }
}
