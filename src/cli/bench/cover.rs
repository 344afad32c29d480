//! The cost of `cover=surround`: one rotation end to end through the library's
//! [`Detector`] (BEV of every view, one backend run of the views' batch, decode and merge)
//! with `front` and with `surround`, alternating rotation by rotation in the same run so
//! both see the same machine, each next to the other.

use super::{BenchFrame, Recorder, p50};
use complex_yolo::engine::{EngineConfig, OnnxModel};
use complex_yolo::mount::Cover;
use complex_yolo::pipeline::Detector;
use serde::Serialize;
use std::hint::black_box;
use std::path::Path;

/// The target of issue 25: surround costs at most this many times front, per rotation.
pub(super) const TARGET_RATIO: f64 = 2.2;

/// One cover's figures per rotation, ms (p50).
#[derive(Debug, Clone, Copy, Serialize)]
pub(super) struct CoverRun {
    pub(super) cover: Cover,
    /// BEV + inference + decode and merge.
    pub(super) total_ms: f64,
    /// The backend run alone (every view in one batch).
    pub(super) inference_ms: f64,
    /// BEV encoding of every view.
    pub(super) bev_ms: f64,
    /// Decode, NMS (and the seam merge) and 3D lift.
    pub(super) decode_ms: f64,
    /// Mean detections per rotation.
    pub(super) mean_detections: f64,
}

/// Front against surround.
#[derive(Debug, Clone, Copy, Serialize)]
pub(super) struct CoverFigures {
    pub(super) front: CoverRun,
    pub(super) surround: CoverRun,
    /// Rotations timed per cover.
    pub(super) rotations: usize,
    /// `surround.total_ms / front.total_ms`.
    pub(super) ratio: f64,
    /// `surround.inference_ms / front.inference_ms`.
    pub(super) inference_ratio: f64,
    /// [`TARGET_RATIO`].
    pub(super) target_ratio: f64,
}

/// Times `rotations` rotations (cycling over `frames`) with each cover, interleaved, after
/// one warm-up rotation each.
pub(super) fn bench_cover(
    model: &Path,
    config: &EngineConfig,
    frames: &[BenchFrame],
    rotations: usize,
) -> anyhow::Result<CoverFigures> {
    let mut front = Detector::new(OnnxModel::load(model, config)?);
    let mut around = Detector::new(OnnxModel::load(model, config)?).with_cover(Cover::Surround);
    #[derive(Default)]
    struct Acc {
        total: Recorder,
        inference: Recorder,
        bev: Recorder,
        decode: Recorder,
        detections: usize,
    }
    let (mut acc_front, mut acc_around) = (Acc::default(), Acc::default());
    let first = &frames[0].points;
    front.detect(first)?;
    around.detect(first)?;
    for i in 0..rotations {
        let points = &frames[i % frames.len()].points;
        // Alternate which goes first, so neither always finds the caches warm.
        let order: [bool; 2] = if i % 2 == 0 {
            [false, true]
        } else {
            [true, false]
        };
        for surround in order {
            let (det, acc) = if surround {
                (&mut around, &mut acc_around)
            } else {
                (&mut front, &mut acc_front)
            };
            let d = black_box(det.detect(points)?);
            acc.total.timed(d.bev + d.inference + d.decode);
            acc.inference.timed(d.inference);
            acc.bev.timed(d.bev);
            acc.decode.timed(d.decode);
            acc.detections += d.detections.len();
        }
    }
    let run = |cover: Cover, a: &Acc| CoverRun {
        cover,
        total_ms: p50(&a.total),
        inference_ms: p50(&a.inference),
        bev_ms: p50(&a.bev),
        decode_ms: p50(&a.decode),
        mean_detections: a.detections as f64 / rotations as f64,
    };
    let (f, s) = (
        run(Cover::Front, &acc_front),
        run(Cover::Surround, &acc_around),
    );
    Ok(CoverFigures {
        ratio: s.total_ms / f.total_ms.max(1e-9),
        inference_ratio: s.inference_ms / f.inference_ms.max(1e-9),
        front: f,
        surround: s,
        rotations,
        target_ratio: TARGET_RATIO,
    })
}
