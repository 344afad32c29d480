//! Validation: the model (in eval mode, no autodiff) on a split, decoded with the server's
//! own [`erpn::postprocess`], scored with plain BEV AP per class ([`super::ap`]).

use std::sync::Arc;

use burn::tensor::{Device, Tensor, TensorData};

use super::ap::{ApAccumulator, Interpolation, mean_ap};
use crate::erpn::{self, DecodeParams, HeadView};
use crate::geometry::RotRect;
use crate::model::ModelMeta;
use crate::train::data::{DataError, FrameSource, Loader, LoaderConfig};
use crate::train::net::ComplexYolo;

/// How to validate.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalOptions {
    /// Frames per forward pass.
    pub batch_size: usize,
    /// Loader threads.
    pub workers: usize,
    /// At most this many frames (0: all).
    pub max_frames: usize,
    /// Score threshold of the detections that enter the AP.
    pub score: f32,
    /// BEV IoU a detection needs to match a ground-truth box.
    pub iou: f32,
}

/// Validation results.
#[derive(Debug, Clone, PartialEq)]
pub struct EvalReport {
    /// AP per class (class order of the model); `None` where the split has no such box.
    pub ap: Vec<Option<f32>>,
    /// Mean over classes with ground truth.
    pub map: Option<f32>,
    /// Frames evaluated.
    pub frames: usize,
    /// Detections that entered the AP.
    pub detections: usize,
}

/// Runs `model` over `source` and computes BEV AP@`opts.iou` (all-points interpolation).
pub fn evaluate(
    model: &ComplexYolo,
    meta: &ModelMeta,
    source: Arc<FrameSource>,
    opts: &EvalOptions,
) -> Result<EvalReport, DataError> {
    let device = Device::flex();
    let mut cfg = LoaderConfig::eval(opts.batch_size.max(1), opts.workers.max(1));
    cfg.ignore_iou = None;
    let limit = if opts.max_frames == 0 {
        usize::MAX
    } else {
        opts.max_frames
    };
    let mut acc = ApAccumulator::new(meta.classes.len());
    let params = DecodeParams {
        score: opts.score,
        nms_iou: meta.defaults.nms_iou,
        max_detections: meta.defaults.max_detections,
    };
    let mut detections = 0;
    for batch in Loader::new(source, &cfg, 0) {
        if acc.frames() >= limit {
            break;
        }
        let batch = batch?;
        let n = batch.len();
        let dims = [n, 3, meta.bev.rows, meta.bev.cols];
        let input = Tensor::<4>::from_data(TensorData::new(batch.input.clone(), dims), &device);
        let outputs: Vec<(Vec<f32>, [usize; 4])> = model
            .forward(input)
            .into_iter()
            .map(|t| {
                let dims = t.dims();
                let v = t
                    .into_data()
                    .convert::<f32>()
                    .try_to_vec::<f32>()
                    .unwrap_or_default();
                (v, dims)
            })
            .collect();
        for item in 0..n {
            if acc.frames() >= limit {
                break;
            }
            let views: Vec<HeadView> = outputs
                .iter()
                .map(|(v, [_, c, h, w])| {
                    let len = c * h * w;
                    HeadView {
                        data: &v[item * len..(item + 1) * len],
                        channels: *c,
                        h: *h,
                        w: *w,
                    }
                })
                .collect();
            let dets = erpn::postprocess(meta, &views, &params);
            let dets: Vec<(usize, f32, RotRect)> = dets
                .iter()
                .filter_map(|d| {
                    let class = meta.classes.iter().position(|c| c.name == d.class)?;
                    let rect = RotRect {
                        x: d.x,
                        y: d.y,
                        l: d.l,
                        w: d.w,
                        yaw: d.yaw,
                    };
                    Some((class, d.score, rect))
                })
                .collect();
            detections += dets.len();
            acc.add_frame(batch.gt[item].iter().map(|g| (g.class, g.rect)), dets);
        }
    }
    let ap = acc.ap(opts.iou, Interpolation::AllPoints);
    Ok(EvalReport {
        map: mean_ap(&ap),
        ap,
        frames: acc.frames(),
        detections,
    })
}
