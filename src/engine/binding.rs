//! CUDA I/O binding (cuda builds): a CUDA session's BEV input and head outputs live in
//! page-locked ("pinned") host buffers bound to the session once per batch size, so a frame
//! costs one host → device copy of the BEV (queued when it is bound) and one device → host
//! copy of each head, with no staging copies in between and no allocation per frame.
//!
//! Built and type-checked in CI (`cargo clippy --features cuda`), not yet measured on a GPU.

use super::{EngineError, HeadOutput};
use crate::model::{INPUT_NAME, ModelMeta};
use ndarray::{ArrayView4, Axis, Ix4};
use ort::memory::{AllocationDevice, Allocator, AllocatorType, MemoryInfo, MemoryType};
use ort::session::{IoBinding, Session};
use ort::value::Tensor;

/// The pinned buffers and binding of one CUDA session.
pub(super) struct CudaIo {
    binding: IoBinding,
    input_alloc: Allocator,
    output_alloc: Allocator,
    /// The BEV buffer, `[batch, 3, rows, cols]`, for the batch size last run.
    input: Option<Tensor<f32>>,
    batch: usize,
}

fn pinned(session: &Session, kind: MemoryType) -> ort::Result<Allocator> {
    let info = MemoryInfo::new(
        AllocationDevice::CUDA_PINNED,
        0,
        AllocatorType::Device,
        kind,
    )?;
    Allocator::new(session, info)
}

impl CudaIo {
    /// Pinned allocators and a binding for `session` (a CUDA session).
    pub(super) fn new(session: &Session) -> ort::Result<CudaIo> {
        Ok(CudaIo {
            binding: session.create_binding()?,
            input_alloc: pinned(session, MemoryType::CPUInput)?,
            output_alloc: pinned(session, MemoryType::CPUOutput)?,
            input: None,
            batch: 0,
        })
    }

    /// (Re)allocates the BEV buffer and binds a pinned output per head for `batch` frames.
    fn prepare(&mut self, meta: &ModelMeta, batch: usize) -> ort::Result<()> {
        if self.input.is_some() && self.batch == batch {
            return Ok(());
        }
        let (rows, cols) = (meta.bev.rows, meta.bev.cols);
        self.input = Some(Tensor::<f32>::new(
            &self.input_alloc,
            [batch, 3, rows, cols],
        )?);
        self.binding.clear_outputs();
        for head in &meta.heads {
            let shape = [
                batch,
                head.channels(meta.classes.len()),
                rows / head.stride,
                cols / head.stride,
            ];
            let out = Tensor::<f32>::new(&self.output_alloc, shape)?;
            self.binding.bind_output(head.output.as_str(), out)?;
        }
        self.batch = batch;
        Ok(())
    }

    /// Runs a checked `[batch, 3, rows, cols]` batch through `session` with the bound
    /// buffers; returns the heads in `meta.heads` order.
    pub(super) fn run(
        &mut self,
        session: &mut Session,
        meta: &ModelMeta,
        input: ArrayView4<'_, f32>,
    ) -> Result<Vec<HeadOutput>, EngineError> {
        let err = |e: ort::Error| EngineError::Inference(format!("I/O binding: {e}"));
        let batch = input.len_of(Axis(0));
        self.prepare(meta, batch).map_err(err)?;
        let Some(tensor) = self.input.as_mut() else {
            return Err(EngineError::Inference(
                "I/O binding: no input buffer".into(),
            ));
        };
        let (_, buf) = tensor.extract_tensor_mut();
        if buf.len() != input.len() {
            return Err(EngineError::Input(format!(
                "{} values for a bound input of {}",
                input.len(),
                buf.len()
            )));
        }
        // Logical (row-major) order, whatever the view's strides.
        for (d, s) in buf.iter_mut().zip(input.iter()) {
            *d = *s;
        }
        // Binding copies the BEV to the device (asynchronously) once, here.
        self.binding.bind_input(INPUT_NAME, &*tensor).map_err(err)?;
        let outputs = session.run_binding(&self.binding).map_err(err)?;
        self.binding.synchronize_outputs().map_err(err)?;
        let mut heads = Vec::with_capacity(meta.heads.len());
        for head in &meta.heads {
            let value = outputs.get(&head.output).ok_or_else(|| {
                EngineError::Inference(format!("bound output `{}` missing", head.output))
            })?;
            let array = value
                .try_extract_array::<f32>()
                .map_err(err)?
                .into_dimensionality::<Ix4>()
                .map_err(|e| EngineError::Inference(format!("output `{}`: {e}", head.output)))?;
            heads.push(array.to_owned());
        }
        Ok(heads)
    }
}
