//! The inference seam: what the engine's workers (and [`crate::pipeline::Detector`])
//! need from a network, with no ONNX Runtime type in it.
//!
//! [`super::OnnxModel`] is the product's implementation; [`super::fake::FakeBackend`]
//! is a deterministic one for fast tests of everything above the engine; the trainer
//! wraps its Burn network in one for validation.

use super::{Device, EngineError, HeadOutput};
use crate::model::ModelMeta;
use crate::onnx::{Dim, TensorInfo};
use ndarray::ArrayView4;
use std::path::PathBuf;

/// What a backend runs: the validated metadata and the tensors it was checked against.
#[derive(Debug, Clone, PartialEq)]
pub struct BackendInfo {
    /// The model's `complex_yolo` metadata.
    pub meta: ModelMeta,
    /// The device actually used (`Cpu` or `Cuda`, never `Auto`).
    pub device: Device,
    /// Where the model came from (a file, or a name such as `fake:`).
    pub path: PathBuf,
    /// The model's inputs.
    pub inputs: Vec<TensorInfo>,
    /// The model's outputs.
    pub outputs: Vec<TensorInfo>,
}

/// Runs a batch of BEV tensors through a network and hands back its head outputs.
pub trait Backend {
    /// What this backend runs.
    fn info(&self) -> &BackendInfo;

    /// Runs a batch: `input` is float32 NCHW `[batch, 3, rows, cols]` of
    /// `info().meta.bev`, in standard (row-major) layout. Returns one [`HeadOutput`] per
    /// head, in `meta.heads` order, each `[batch, channels, h, w]`.
    fn run(&mut self, input: ArrayView4<'_, f32>) -> Result<Vec<HeadOutput>, EngineError>;
}

impl<B: Backend + ?Sized> Backend for Box<B> {
    fn info(&self) -> &BackendInfo {
        (**self).info()
    }

    fn run(&mut self, input: ArrayView4<'_, f32>) -> Result<Vec<HeadOutput>, EngineError> {
        (**self).run(input)
    }
}

/// Checks `input` is a non-empty row-major `[batch, 3, rows, cols]` batch of `meta`'s BEV
/// (the contract of [`Backend::run`]) and returns `batch`.
pub fn check_input(meta: &ModelMeta, input: &ArrayView4<'_, f32>) -> Result<usize, EngineError> {
    let bev = &meta.bev;
    let [batch, channels, rows, cols] = input.dim().into();
    if batch == 0 || (channels, rows, cols) != (3, bev.rows, bev.cols) {
        return Err(EngineError::Input(format!(
            "got a {:?} batch, expected [batch ≥ 1, 3, {}, {}]",
            input.shape(),
            bev.rows,
            bev.cols
        )));
    }
    if !input.is_standard_layout() {
        return Err(EngineError::Input("the batch is not row-major".into()));
    }
    Ok(batch)
}

/// The input and output tensors `meta` declares (what a backend without a model file
/// reports).
pub fn declared_io(meta: &ModelMeta) -> (Vec<TensorInfo>, Vec<TensorInfo>) {
    let bev = &meta.bev;
    let batch = || Dim::Param("batch".into());
    let fixed = |n: usize| Dim::Fixed(n as i64);
    let input = TensorInfo::f32(
        crate::model::INPUT_NAME,
        vec![batch(), fixed(3), fixed(bev.rows), fixed(bev.cols)],
    );
    let outputs = meta
        .heads
        .iter()
        .map(|h| {
            TensorInfo::f32(
                h.output.clone(),
                vec![
                    batch(),
                    fixed(h.anchors.len() * (crate::model::BOX_FIELDS + meta.classes.len())),
                    fixed(bev.rows / h.stride),
                    fixed(bev.cols / h.stride),
                ],
            )
        })
        .collect();
    (vec![input], outputs)
}
