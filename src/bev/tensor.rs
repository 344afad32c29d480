//! [`BevTensor`]: the encoder's output, a float32 NCHW batch `[frames, 3, rows, cols]`
//! that only a [`super::BevEncoder`] writes.
//!
//! Everyone else reads it, as a slice or as an `ndarray` view over the same memory (what
//! ONNX Runtime takes without a copy). Because nothing else can write it, the tensor
//! carries, per frame, the cells the fast path occupied last, and the next encode clears
//! exactly those: the sparse clear holds no precondition on the caller.

use ndarray::{ArrayView3, ArrayView4, Axis};

use crate::model::BevSpec;

/// BEV frames `[frames, 3, rows, cols]`, written only by the encoder. See the module docs.
#[derive(Clone)]
pub struct BevTensor {
    data: Vec<f32>,
    rows: usize,
    cols: usize,
    /// Per frame: the occupancy bitmap of the fast path's last write (one bit a cell, in
    /// bands), `None` when the frame's content is not described by one (new, or written
    /// by the reference path): the next fast encode then clears it in full.
    occupied: Vec<Option<Vec<u64>>>,
}

impl std::fmt::Debug for BevTensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BevTensor")
            .field("shape", &self.shape())
            .finish_non_exhaustive()
    }
}

impl BevTensor {
    /// `frames` empty (all-zero) frames of `spec`'s grid.
    pub fn new(spec: &BevSpec, frames: usize) -> BevTensor {
        BevTensor {
            data: vec![0.0; frames * spec.frame_len()],
            rows: spec.rows,
            cols: spec.cols,
            occupied: vec![None; frames],
        }
    }

    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.occupied.len()
    }

    /// `[frames, 3, rows, cols]`.
    pub fn shape(&self) -> [usize; 4] {
        [self.frames(), 3, self.rows, self.cols]
    }

    /// Elements of one frame (`3 · rows · cols`).
    pub fn frame_len(&self) -> usize {
        3 * self.rows * self.cols
    }

    /// All frames, row-major NCHW.
    pub fn as_slice(&self) -> &[f32] {
        &self.data
    }

    /// Frame `i` as `[3, rows, cols]` values.
    ///
    /// # Panics
    ///
    /// When `i ≥ frames()`.
    pub fn frame(&self, i: usize) -> &[f32] {
        let n = self.frame_len();
        &self.data[i * n..(i + 1) * n]
    }

    /// The batch as an `[frames, 3, rows, cols]` view over the same memory.
    pub fn view(&self) -> ArrayView4<'_, f32> {
        ArrayView4::from_shape(self.shape(), &self.data)
            .expect("BevTensor's buffer always holds its shape")
    }

    /// Frame `i` as a `[3, rows, cols]` view.
    ///
    /// # Panics
    ///
    /// When `i ≥ frames()`.
    pub fn frame_view(&self, i: usize) -> ArrayView3<'_, f32> {
        self.view().index_axis_move(Axis(0), i)
    }

    /// Whether the grid is `spec`'s.
    pub(super) fn fits(&self, spec: &BevSpec) -> bool {
        (self.rows, self.cols) == (spec.rows, spec.cols)
    }

    /// Makes the tensor hold `frames` frames: frames kept keep their content and clear
    /// state, new ones are zero.
    pub(super) fn set_frames(&mut self, frames: usize) {
        if frames != self.frames() {
            self.data.resize(frames * self.frame_len(), 0.0);
            self.occupied.resize(frames, None);
        }
    }

    /// Frame `i`'s values and its clear state, for the encoder.
    pub(super) fn frame_mut(&mut self, i: usize) -> (&mut [f32], &mut Option<Vec<u64>>) {
        let n = self.frame_len();
        (&mut self.data[i * n..(i + 1) * n], &mut self.occupied[i])
    }
}

impl AsRef<[f32]> for BevTensor {
    fn as_ref(&self) -> &[f32] {
        &self.data
    }
}
