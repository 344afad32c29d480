//! `cyolo bench --int8 MODEL`: the float model and its INT8 form (`cyolo quantize`) on the
//! same frames, their runs interleaved (FP32, INT8, FP32, …) so that a busy machine
//! slows both alike; p50 of each at batch 1 and per frame at batch 4.

use super::{BATCH, BenchFrame, Recorder, p50};
use complex_yolo::bev::BevEncoder;
use complex_yolo::engine::OnnxModel;
use complex_yolo::pointcloud::Point;
use ndarray::ArrayView4;
use serde::Serialize;
use std::hint::black_box;
use std::time::Instant;

/// FP32 against INT8, ms.
#[derive(Debug, Clone, Serialize)]
pub(super) struct Int8Figures {
    pub(super) model: String,
    pub(super) calibration: String,
    pub(super) fp32_batch1_ms: f64,
    pub(super) int8_batch1_ms: f64,
    pub(super) fp32_batch4_per_frame_ms: f64,
    pub(super) int8_batch4_per_frame_ms: f64,
    pub(super) runs: usize,
}

/// Interleaved runs of `fp32` and `int8` (same grid) on `frames`.
pub(super) fn bench_int8(
    fp32: &OnnxModel,
    int8: &OnnxModel,
    frames: &[BenchFrame],
    iterations: usize,
) -> anyhow::Result<Int8Figures> {
    anyhow::ensure!(
        fp32.meta().bev == int8.meta().bev,
        "--int8 {}: its BEV grid differs from --model's",
        int8.path().display()
    );
    let mut enc = BevEncoder::new(&fp32.meta().bev);
    let ones: Vec<_> = frames
        .iter()
        .map(|f| {
            let mut t = enc.tensor(1);
            enc.encode(&f.points, &mut t);
            t
        })
        .collect();
    let mut four = enc.tensor(BATCH);
    let batch: Vec<&[Point]> = (0..BATCH)
        .map(|i| frames[i % frames.len()].points.as_slice())
        .collect();
    enc.encode_batch(&batch, &mut four);
    let (mut a1, mut b1, mut a4, mut b4) = (
        Recorder::new(),
        Recorder::new(),
        Recorder::new(),
        Recorder::new(),
    );
    for m in [fp32, int8] {
        m.run(four.view())?; // warm-up
    }
    for i in 0..iterations {
        let one = ones[i % ones.len()].view();
        timed(fp32, &mut a1, one)?;
        timed(int8, &mut b1, one)?;
    }
    for _ in 0..(iterations / BATCH).max(3) {
        timed(fp32, &mut a4, four.view())?;
        timed(int8, &mut b4, four.view())?;
    }
    Ok(Int8Figures {
        model: int8.path().display().to_string(),
        calibration: int8
            .meta()
            .quantization
            .as_ref()
            .map_or_else(|| "not quantized".into(), |q| q.calibration.clone()),
        fp32_batch1_ms: p50(&a1),
        int8_batch1_ms: p50(&b1),
        fp32_batch4_per_frame_ms: p50(&a4) / BATCH as f64,
        int8_batch4_per_frame_ms: p50(&b4) / BATCH as f64,
        runs: iterations,
    })
}

/// Runs `m` on `x` once, timed into `r`.
fn timed(m: &OnnxModel, r: &mut Recorder, x: ArrayView4<'_, f32>) -> anyhow::Result<()> {
    let t = Instant::now();
    black_box(m.run(x)?);
    r.timed(t.elapsed());
    Ok(())
}

/// The report's INT8 rows: (stage, ms a frame, note).
pub(super) fn rows(f: &Int8Figures) -> Vec<(String, f64, String)> {
    let speed = |a: f64, b: f64| a / b.max(1e-9);
    vec![
        (
            "FP32 inference, batch 1, p50 (interleaved with INT8)".into(),
            f.fp32_batch1_ms,
            format!("{} runs each", f.runs),
        ),
        (
            "INT8 inference, batch 1, p50".into(),
            f.int8_batch1_ms,
            format!(
                "{}: {:.2}× FP32 speed ({})",
                f.model,
                speed(f.fp32_batch1_ms, f.int8_batch1_ms),
                f.calibration
            ),
        ),
        (
            format!("FP32 inference, batch {BATCH}, per frame (interleaved)"),
            f.fp32_batch4_per_frame_ms,
            "p50 run / 4".into(),
        ),
        (
            format!("INT8 inference, batch {BATCH}, per frame"),
            f.int8_batch4_per_frame_ms,
            format!(
                "{:.2}× FP32 speed",
                speed(f.fp32_batch4_per_frame_ms, f.int8_batch4_per_frame_ms)
            ),
        ),
    ]
}
