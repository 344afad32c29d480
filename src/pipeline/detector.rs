//! The synchronous half of the one way from points to detections: BEV encoding → a
//! [`Backend`] → E-RPN decode, rotated NMS and 3D lift, on the calling thread.
//!
//! [`Detector`] serves `cyolo detect`, `eval`, `render`, `track-eval` and the trainer's
//! validation; the served [`super::Pipeline`] runs the same two halves (`cover.rs`: the
//! views' encode before its queue and their decode and merge after it), so every caller
//! turns points into boxes the same way.

use super::cover::{decode_views, encode_views};
use crate::bev::{BevEncoder, BevTensor};
use crate::engine::{Backend, EngineConfig, EngineError, OnnxModel};
use crate::erpn::Detection3d;
use crate::model::ModelMeta;
use crate::model::Thresholds;
use crate::mount::Cover;
use crate::pointcloud::Point;
use std::path::Path;
use std::time::{Duration, Instant};

/// One frame's detections and what it took.
#[derive(Debug, Clone, PartialEq)]
pub struct Detected {
    /// Detections in the LiDAR frame, best first per class.
    pub detections: Vec<Detection3d>,
    /// Points inside the BEV region (summed over the views).
    pub points_in_region: usize,
    /// BEV encoding time.
    pub bev: Duration,
    /// Backend time (one run, every view in its batch).
    pub inference: Duration,
    /// Decode, NMS and lift time.
    pub decode: Duration,
}

/// Points in, detections out, on the calling thread.
pub struct Detector<B: Backend> {
    backend: B,
    encoder: BevEncoder,
    input: BevTensor,
    params: Thresholds,
    cover: Cover,
    turned: Vec<Point>,
}

impl<B: Backend> std::fmt::Debug for Detector<B> {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Detector")
            .field("model", &self.backend.info().path)
            .field("params", &self.params)
            .field("cover", &self.cover)
            .finish_non_exhaustive()
    }
}

impl Detector<OnnxModel> {
    /// Loads the model at `path` into one ONNX Runtime session.
    pub fn load(path: &Path, config: &EngineConfig) -> Result<Self, EngineError> {
        Ok(Detector::new(OnnxModel::load(path, config)?))
    }
}

impl<B: Backend> Detector<B> {
    /// A detector over `backend` with the model's default thresholds.
    pub fn new(backend: B) -> Self {
        let meta = &backend.info().meta;
        Detector {
            encoder: BevEncoder::new(&meta.bev),
            input: BevTensor::new(&meta.bev, 1),
            params: meta.defaults,
            cover: Cover::Front,
            turned: Vec::new(),
            backend,
        }
    }

    /// Uses `params` instead of the model's defaults.
    pub fn with_params(mut self, params: Thresholds) -> Self {
        self.params = params;
        self
    }

    /// Drops detections scoring below `score` (the model's default where `None`).
    pub fn with_min_score(mut self, score: Option<f32>) -> Self {
        if let Some(s) = score {
            self.params.score = s;
            // A named score holds for every class, as a request's `?score=` does.
            self.params.per_class = false;
        }
        self
    }

    /// Runs the views of `cover` (one batch item a view; [`Cover::Front`] by default).
    pub fn with_cover(mut self, cover: Cover) -> Self {
        self.cover = cover;
        self
    }

    /// The views it runs.
    pub fn cover(&self) -> Cover {
        self.cover
    }

    /// The decode parameters in use.
    pub fn params(&self) -> &Thresholds {
        &self.params
    }

    /// The model's metadata.
    pub fn meta(&self) -> &ModelMeta {
        &self.backend.info().meta
    }

    /// The backend.
    pub fn backend(&self) -> &B {
        &self.backend
    }

    /// Detects the objects of one frame (every view of its cover, in one backend run).
    pub fn detect(&mut self, points: &[Point]) -> Result<Detected, EngineError> {
        let t = Instant::now();
        let stats = encode_views(
            &mut self.encoder,
            points,
            self.cover,
            &mut self.turned,
            &mut self.input,
        );
        let bev = t.elapsed();
        let t = Instant::now();
        let heads = self.backend.run(self.input.view())?;
        let inference = t.elapsed();
        let t = Instant::now();
        let meta = &self.backend.info().meta;
        let detections = decode_views(meta, &heads, 0, self.cover, &self.params)?;
        Ok(Detected {
            detections,
            points_in_region: stats.in_region,
            bev,
            inference,
            decode: t.elapsed(),
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::fake::{self, FakeBackend};

    #[test]
    fn points_in_detections_out_through_the_backend() {
        let m = fake::meta(64, 128, &[8, 16]);
        let mut det = Detector::new(FakeBackend::new(m.clone()));
        let car: Vec<Point> = (0..40)
            .map(|i| Point {
                x: 15.0 + (i % 4) as f32 * 0.2,
                y: -4.0 + (i / 4) as f32 * 0.1,
                z: -1.2,
                r: 0.3,
            })
            .collect();
        let out = det.detect(&car).unwrap();
        assert_eq!(out.points_in_region, 40);
        assert_eq!(out.detections.len(), 1, "{:?}", out.detections);
        assert!((out.detections[0].box3d.x - 15.3).abs() < 0.5);
        assert!(det.detect(&[]).unwrap().detections.is_empty());
        // A score above the fake's confidence drops its car.
        let mut strict = Detector::new(FakeBackend::new(m.clone())).with_min_score(Some(0.9999));
        assert!(strict.detect(&car).unwrap().detections.is_empty());
        // A class's own serving threshold in the metadata applies by default …
        let mut picky = m.clone();
        picky.classes[0].score = Some(0.9999);
        let mut served = Detector::new(FakeBackend::new(picky.clone()));
        assert!(served.detect(&car).unwrap().detections.is_empty());
        // … and a named score overrides every class's.
        let mut named = Detector::new(FakeBackend::new(picky)).with_min_score(Some(0.5));
        assert_eq!(named.detect(&car).unwrap().detections.len(), 1);
    }
}
