//! A deterministic [`Backend`] for tests of everything above the engine (pipeline,
//! router, gRPC service) without ONNX Runtime or a model file.
//!
//! It "sees" one car per frame at the density-weighted centroid of the occupied BEV
//! cells (heading along +x), written into the heads exactly as a network would, so the
//! real decoder, NMS and 3D lift run on its output. An empty BEV gives no detection.
//! It can also be told to wait, fail or panic on every run, to test queues and faults.

use super::backend::{Backend, BackendInfo, check_input, declared_io};
use super::{Device, EngineError, HeadOutput};
use crate::erpn;
use crate::geometry::RotRect;
use crate::model::{
    Anchor, BOX_FIELDS, BevSpec, ClassSpec, HeadSpec, ModelMeta, Provenance, Region,
    SCHEMA_VERSION, Thresholds,
};
use ndarray::{ArrayView3, ArrayView4, Axis, s};
use std::time::Duration;

/// The footprint of the car the fake sees, metres (`w`, `l`).
pub const FAKE_CAR: (f32, f32) = (1.6, 3.9);

/// What the fake does on each run besides answering.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Fault {
    /// Nothing: answer.
    #[default]
    None,
    /// Fail with [`EngineError::Inference`].
    Fail,
    /// Panic (the worker must survive it).
    Panic,
}

/// The deterministic test backend.
#[derive(Debug, Clone)]
pub struct FakeBackend {
    info: BackendInfo,
    delay: Duration,
    fault: Fault,
    spared: usize,
    runs: usize,
}

/// Metadata of a small model the fake can serve: a `rows × cols` grid over the
/// thesis region, the three KITTI classes, one head per stride with a car and a
/// pedestrian anchor.
pub fn meta(rows: usize, cols: usize, strides: &[usize]) -> ModelMeta {
    ModelMeta {
        schema: SCHEMA_VERSION,
        name: "fake".into(),
        version: "0.0.1".into(),
        bev: BevSpec::new(Region::THESIS, rows, cols),
        classes: ClassSpec::kitti(),
        heads: strides
            .iter()
            .map(|&s| HeadSpec {
                output: format!("head{s}"),
                stride: s,
                anchors: vec![
                    Anchor {
                        w: FAKE_CAR.0,
                        l: FAKE_CAR.1,
                    },
                    Anchor { w: 0.6, l: 0.8 },
                ],
            })
            .collect(),
        defaults: Thresholds {
            score: 0.5,
            nms_iou: 0.3,
            max_detections: 50,
            pre_nms_top_k: crate::model::DEFAULT_PRE_NMS_TOP_K,
            per_class: true,
        },
        provenance: Provenance::default(),
        quantization: None,
    }
}

impl FakeBackend {
    /// A fake serving `meta`.
    pub fn new(meta: ModelMeta) -> Self {
        let (inputs, outputs) = declared_io(&meta);
        FakeBackend {
            info: BackendInfo {
                meta,
                device: Device::Cpu,
                path: "fake:".into(),
                inputs,
                outputs,
            },
            delay: Duration::ZERO,
            fault: Fault::None,
            spared: 0,
            runs: 0,
        }
    }

    /// Sleeps `delay` in every run (a slow network, to fill queues).
    pub fn with_delay(mut self, delay: Duration) -> Self {
        self.delay = delay;
        self
    }

    /// Injects `fault` into every run after the first `after` (warm-up included).
    pub fn with_fault(mut self, fault: Fault, after: usize) -> Self {
        self.fault = fault;
        self.spared = after;
        self
    }

    /// Where the fake sees the car of one `[3, rows, cols]` frame: the density-weighted
    /// centroid of its occupied cells, in the LiDAR frame; `None` when it is empty.
    pub fn car_at(bev: &BevSpec, frame: ArrayView3<'_, f32>) -> Option<(f32, f32)> {
        if frame.dim() != (3, bev.rows, bev.cols) {
            return None;
        }
        let (mut sum, mut su, mut sv) = (0.0f64, 0.0f64, 0.0f64);
        for ((v, u), &d) in frame.index_axis(Axis(0), 2).indexed_iter() {
            if d > 0.0 && d.is_finite() {
                sum += d as f64;
                su += d as f64 * (u as f64 + 0.5);
                sv += d as f64 * (v as f64 + 0.5);
            }
        }
        (sum > 0.0).then(|| bev.from_pixel((su / sum) as f32, (sv / sum) as f32))
    }

    fn heads(&self, input: ArrayView4<'_, f32>) -> Vec<HeadOutput> {
        let meta = &self.info.meta;
        let batch = input.len_of(Axis(0));
        let classes = meta.classes.len();
        let fields = BOX_FIELDS + classes;
        let mut heads: Vec<HeadOutput> = meta
            .heads
            .iter()
            .map(|h| {
                let (rows, cols) = (meta.bev.rows / h.stride, meta.bev.cols / h.stride);
                let mut out = HeadOutput::zeros((batch, h.channels(classes), rows, cols));
                // Objectness off everywhere.
                for a in 0..h.anchors.len() {
                    out.slice_mut(s![.., a * fields + 6, .., ..]).fill(-20.0);
                }
                out
            })
            .collect();
        for (b, frame) in input.outer_iter().enumerate() {
            let Some((x, y)) = Self::car_at(&meta.bev, frame) else {
                continue;
            };
            let rect = RotRect {
                x,
                y,
                w: FAKE_CAR.0,
                l: FAKE_CAR.1,
                yaw: 0.0,
            };
            let Some(c) = erpn::encode_box(meta, 0, 0, &rect) else {
                continue;
            };
            let out = &mut heads[0];
            let at = |k: usize| [b, k, c.i, c.j];
            let logit = |p: f32| {
                let p = p.clamp(1e-4, 1.0 - 1e-4);
                (p / (1.0 - p)).ln()
            };
            for (k, v) in [logit(c.tx), logit(c.ty), c.tw, c.tl, c.t_im, c.t_re]
                .into_iter()
                .enumerate()
            {
                out[at(k)] = v;
            }
            out[at(6)] = 8.0;
            for k in 0..classes {
                out[at(BOX_FIELDS + k)] = if k == 0 { 8.0 } else { -8.0 };
            }
        }
        heads
    }
}

impl Backend for FakeBackend {
    fn info(&self) -> &BackendInfo {
        &self.info
    }

    fn run(&mut self, input: ArrayView4<'_, f32>) -> Result<Vec<HeadOutput>, EngineError> {
        check_input(&self.info.meta, &input)?;
        self.runs = self.runs.saturating_add(1);
        if !self.delay.is_zero() {
            std::thread::sleep(self.delay);
        }
        if self.runs > self.spared {
            match self.fault {
                Fault::None => {}
                Fault::Fail => {
                    return Err(EngineError::Inference("injected failure".into()));
                }
                Fault::Panic => panic!("injected panic"),
            }
        }
        Ok(self.heads(input))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bev::BevEncoder;
    use crate::pointcloud::Point;

    #[test]
    fn sees_one_car_where_the_points_are_and_none_in_an_empty_frame() {
        let m = meta(64, 128, &[8, 16]);
        let mut fake = FakeBackend::new(m.clone());
        let mut enc = BevEncoder::new(&m.bev);
        let mut bev = enc.tensor(1);
        let cluster: Vec<Point> = (0..50)
            .map(|i| Point {
                x: 20.0 + (i % 5) as f32 * 0.1,
                y: 3.0 + (i / 5) as f32 * 0.05,
                z: -1.0,
                r: 0.5,
            })
            .collect();
        enc.encode(&cluster, &mut bev);
        let mut input = bev.as_slice().to_vec();
        input.extend(std::iter::repeat_n(0.0, m.bev.frame_len()));
        let input = ndarray::ArrayView4::from_shape((2, 3, 64, 128), &input).unwrap();
        let heads = fake.run(input).unwrap();
        let views = crate::engine::views(&heads, 0).unwrap();
        let dets = erpn::postprocess(&m, &views, &m.defaults);
        assert_eq!(dets.len(), 1, "{dets:?}");
        let d = &dets[0];
        assert_eq!(d.class, "Car");
        assert!(
            (d.box3d.x - 20.2).abs() < 0.5 && (d.box3d.y - 3.2).abs() < 0.5,
            "{d:?}"
        );
        assert!(
            (d.box3d.l - FAKE_CAR.1).abs() < 0.01 && d.score > 0.99,
            "{d:?}"
        );
        let empty = crate::engine::views(&heads, 1).unwrap();
        assert!(erpn::postprocess(&m, &empty, &m.defaults).is_empty());
        // Faults come after the runs they are told to spare.
        let mut failing = FakeBackend::new(m.clone()).with_fault(Fault::Fail, 1);
        assert!(failing.run(bev.view()).is_ok());
        assert!(matches!(
            failing.run(bev.view()),
            Err(EngineError::Inference(_))
        ));
        let cut = bev.view().slice_move(ndarray::s![.., .., 1.., ..]);
        assert!(matches!(fake.run(cut), Err(EngineError::Input(_))));
        let flipped = bev.view().slice_move(ndarray::s![.., .., ..;-1, ..]);
        assert!(matches!(fake.run(flipped), Err(EngineError::Input(_))));
    }
}
