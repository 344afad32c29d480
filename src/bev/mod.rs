//! Points → bird's-eye-view tensor (thesis eq. 3.1–3.5).
//!
//! The region Ω and grid come from a [`BevSpec`] (the model metadata), so any grid
//! works: the thesis's 512 × 1024 over x ∈ [0, 40], y ∈ [−40, 40], z ∈ [−2, 1.25]
//! ([`thesis_spec`]) and the Complex-YOLOv4-style 608 × 608 over x ∈ [0, 50],
//! y ∈ [−25, 25], z ∈ [−2.73, 1.27] ([`v4_spec`]) alike.
//!
//! # Encoding
//!
//! With `res_x = (x_max − x_min) / rows` and `res_y = (y_max − y_min) / cols` in f32
//! ([`BevSpec::res_x`], [`BevSpec::res_y`]), a point falls in the cell
//! `row = floor((x_max − x) / res_x)`, `col = floor((y_max − y) / res_y)` (f32
//! arithmetic; row 0 is farthest ahead, column 0 the far left) and counts when
//! `0 ≤ row < rows`, `0 ≤ col < cols` and `z_min ≤ z ≤ z_max`. Points with a NaN
//! coordinate never count. For the `N > 0` points of a cell:
//!
//! - channel 0, height: `(max z − z_min) / (z_max − z_min)`;
//! - channel 1, intensity: the maximum reflectance, capped at [`MAX_INTENSITY`] (KITTI
//!   and the sensors give 0..1; a huge reflectance would overflow the network and blank
//!   the whole frame);
//! - channel 2, density: `min(1, ln(N + 1) / ln 64)` ([`density`]).
//!
//! Empty cells are 0. The maxima start from the empty cell's values (z_min, and
//! reflectance 0) and a point replaces the running value only when strictly greater,
//! so a NaN reflectance is ignored and a negative one reads as 0 (KITTI reflectance
//! is 0..1, where this is exactly the maximum). The output is one frame of the
//! float32 NCHW tensor, `[3, rows, cols]`, written into a caller-owned slice; a batch
//! `[B, 3, rows, cols]` is B consecutive frames ([`BevEncoder::encode_batch`]).
//!
//! # Two implementations, one result
//!
//! [`BevEncoder::encode_scalar`] is the plain reference: scatter every point into
//! zeroed per-cell state, then write every cell. [`BevEncoder::encode`] is the fast
//! path, built for locality (a naive scatter spends most of its time on cache misses
//! in ~6 MB of per-cell state of which only ~30k of 524k cells are touched):
//!
//! 1. index: each in-region point's cell and its `z`, `r`, compacted in input order
//!    (AVX2 when the CPU has it, detected at run time, else a portable loop);
//! 2. a counting sort of those triples by band of 2048 consecutive cells, in four
//!    interleaved lanes (the `i`-th triple to lane `i % 4` of its band, each lane with
//!    its own counter), because a ring's neighbouring points mostly fall in one band and
//!    one counter would make each store wait for the last (each store also prefetches
//!    its lane's line ahead);
//! 3. per band, a branch-free reduction into band-local state that stays in L1 and
//!    an occupancy bitmap; then the band's cells occupied now or by the previous
//!    frame (whose bitmap the [`BevTensor`] keeps per frame) are written in
//!    address order: new values, or the zeros that clear a cell the previous frame
//!    used. Nothing else in the output is touched.
//!
//! A cell's values do not depend on the order of its points: the maxima start from
//! the empty values and take only strictly greater ones, so among equal values the
//! first one stays, and the only equal f32s with different bits, ±0, give the same
//! height and intensity (a ±0 z can replace the start only when `z_min < 0`, and then
//! `z − z_min` is the same for both; a ±0 reflectance never replaces the start 0). So
//! the lanes may reorder a band's points, and as both paths use the same f32
//! expressions (the density comes from a table built with [`density`] itself), the
//! tensors are bit-identical; the tests check this on every real KITTI frame at both
//! grids, and on shuffled frames.

mod index;
mod tensor;
#[cfg(test)]
mod tests;

pub use tensor::BevTensor;

use crate::model::{BevSpec, Region};
use crate::pointcloud::Point;

/// log2 of the cells per band of the fast path's counting sort.
const BAND_SHIFT: u32 = 11;
/// Cells per band.
const BAND: usize = 1 << BAND_SHIFT;
/// Mask of a cell's index within its band.
const BAND_MASK: u32 = (BAND - 1) as u32;
/// Interleaved lanes of the counting sort: entry `i` goes to lane `i % LANES` of its
/// band, each lane with its own counter, so neighbouring entries of one band do not
/// serialise on one counter's store-to-load latency.
const LANES: usize = 4;
/// How far ahead of a lane's next slot (in entries, ~1.5 cache lines) the scatter
/// prefetches: the 1,024 lanes of the thesis grid write more lines at once than L1
/// holds, and a frame's `sorted` starts out of cache, so each lane's next line is
/// fetched before its store needs it (~10 % a frame when the caches are cold).
const PREFETCH_AHEAD: usize = 8;
/// Largest value of the intensity channel: reflectance above it reads as it.
pub const MAX_INTENSITY: f32 = 1.0;
/// Point counts below this have a density below 1 (`ln 64 / ln 64 = 1` at N = 63).
const DENSITY_TABLE: usize = 64;

/// The density channel for `n` points in a cell: `min(1, ln(n + 1) / ln 64)`, in f32.
///
/// This expression is the definition: the fast encoder's lookup table is built by
/// calling it.
pub fn density(n: u32) -> f32 {
    ((n as f32 + 1.0).ln() / 64f32.ln()).min(1.0)
}

/// The thesis's grid: 512 × 1024 over x ∈ [0, 40], y ∈ [−40, 40], z ∈ [−2, 1.25] m.
pub fn thesis_spec() -> BevSpec {
    BevSpec::new(Region::THESIS, 512, 1024)
}

/// The Complex-YOLOv4-style grid: 608 × 608 over x ∈ [0, 50], y ∈ [−25, 25],
/// z ∈ [−2.73, 1.27] m.
pub fn v4_spec() -> BevSpec {
    BevSpec::new(Region::V4, 608, 608)
}

/// What one encoded frame contained.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct BevStats {
    /// Points inside the region (grid and z range), i.e. the points encoded.
    pub in_region: usize,
}

/// The grid constants both paths use, in the exact f32 form of the formulas.
#[derive(Debug, Clone, Copy)]
struct Grid {
    x_max: f32,
    y_max: f32,
    res_x: f32,
    res_y: f32,
    rows_f: f32,
    cols_f: f32,
    z_min: f32,
    z_max: f32,
    z_range: f32,
    cols_u32: u32,
    cells: usize,
}

impl Grid {
    fn new(spec: &BevSpec) -> Self {
        let r = &spec.region;
        Grid {
            x_max: r.x_max,
            y_max: r.y_max,
            res_x: spec.res_x(),
            res_y: spec.res_y(),
            rows_f: spec.rows as f32,
            cols_f: spec.cols as f32,
            z_min: r.z_min,
            z_max: r.z_max,
            z_range: r.z_max - r.z_min,
            cols_u32: spec.cols as u32,
            cells: spec.rows * spec.cols,
        }
    }

    /// The cell index `row * cols + col` of a point that counts, else `None`.
    #[inline(always)]
    fn locate(&self, p: &Point) -> Option<u32> {
        let row = ((self.x_max - p.x) / self.res_x).floor();
        let col = ((self.y_max - p.y) / self.res_y).floor();
        let inside = row >= 0.0
            && row < self.rows_f
            && col >= 0.0
            && col < self.cols_f
            && p.z >= self.z_min
            && p.z <= self.z_max;
        inside.then(|| row as u32 * self.cols_u32 + col as u32)
    }

    /// Channel 0 for a cell whose highest point is at `z`.
    #[inline(always)]
    fn height(&self, z: f32) -> f32 {
        (z - self.z_min) / self.z_range
    }
}

/// Per-cell accumulator: max z, max reflectance, point count. Its initial state
/// ([`Acc::empty`]) already encodes to the empty cell's zeros.
#[derive(Debug, Clone, Copy)]
struct Acc {
    z: f32,
    r: f32,
    n: u32,
}

impl Acc {
    /// No points: z at `z_min` (height 0), reflectance 0, count 0 (density 0).
    #[inline(always)]
    fn empty(z_min: f32) -> Self {
        Acc {
            z: z_min,
            r: 0.0,
            n: 0,
        }
    }

    /// Adds a point (branch-free: compare-and-select maxima).
    #[inline(always)]
    fn add(&mut self, z: f32, r: f32) {
        self.z = if z > self.z { z } else { self.z };
        self.r = if r > self.r { r } else { self.r };
        self.n = self.n.saturating_add(1);
    }
}

/// One in-region point, sorted by band: its cell within the band, z and reflectance.
#[derive(Debug, Clone, Copy, Default)]
struct Entry {
    local: u32,
    z: f32,
    r: f32,
}

/// 64-bit words of a band's occupancy bitmap.
const WORDS: usize = BAND / 64;

/// Asks the CPU to fetch the cache line of `slice[i]` (a hint: no effect on results,
/// never a fault, even past the end).
#[inline(always)]
fn prefetch<T>(slice: &[T], i: usize) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_MM_HINT_T0, _mm_prefetch};
        let p = slice.as_ptr().wrapping_add(i) as *const i8;
        // SAFETY: a prefetch reads nothing into the program and never faults, whatever
        // the address.
        unsafe { _mm_prefetch::<_MM_HINT_T0>(p) };
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = (slice, i);
}

/// A BEV encoder for one grid, owning the scratch state of the fast path.
///
/// Build one per worker thread ([`BevEncoder::new`]) and reuse it: after the scratch
/// has grown to the largest frame seen (or [`BevEncoder::reserve`]),
/// [`BevEncoder::encode`] allocates nothing.
#[derive(Clone)]
pub struct BevEncoder {
    spec: BevSpec,
    grid: Grid,
    avx2: Option<index::Avx2>,
    density: [f32; DENSITY_TABLE],
    // Fast-path scratch.
    cells: Vec<u32>,
    zs: Vec<f32>,
    rs: Vec<f32>,
    sorted: Vec<Entry>,
    /// Per band and lane (`band * LANES + lane`): its start, then (after the scatter)
    /// its end in `sorted`.
    offsets: Vec<usize>,
    acc: Box<[Acc; BAND]>,
    // Reference-path state, grown on first use.
    reference: Vec<Acc>,
}

impl std::fmt::Debug for BevEncoder {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("BevEncoder")
            .field("spec", &self.spec)
            .field("avx2", &self.avx2)
            .field("capacity", &self.cells.len())
            .finish_non_exhaustive()
    }
}

impl BevEncoder {
    /// An encoder for `spec`'s region and grid.
    ///
    /// # Panics
    ///
    /// When the grid is empty or too large to index with `u32` cells
    /// (`rows * cols ≥ 2³²`, or `rows` or `cols` ≥ 2²⁴ where f32 stops counting
    /// exactly). [`crate::model::ModelMeta::validate`] rejects empty grids; a grid
    /// past the limits would need a tensor of tens of gigabytes.
    pub fn new(spec: &BevSpec) -> Self {
        assert!(spec.rows > 0 && spec.cols > 0, "BEV grid is empty");
        assert!(
            spec.rows < 1 << 24
                && spec.cols < 1 << 24
                && spec
                    .rows
                    .checked_mul(spec.cols)
                    .is_some_and(|c| c < 1 << 32),
            "BEV grid {}x{} is too large",
            spec.rows,
            spec.cols
        );
        let grid = Grid::new(spec);
        let bands = grid.cells.div_ceil(BAND);
        let mut table = [0.0; DENSITY_TABLE];
        for (n, d) in table.iter_mut().enumerate() {
            *d = density(n as u32);
        }
        BevEncoder {
            spec: spec.clone(),
            grid,
            avx2: index::Avx2::detect(),
            density: table,
            cells: Vec::new(),
            zs: Vec::new(),
            rs: Vec::new(),
            sorted: Vec::new(),
            offsets: vec![0; bands * LANES],
            acc: Box::new([Acc::empty(grid.z_min); BAND]),
            reference: Vec::new(),
        }
    }

    /// The spec this encoder was built for.
    pub fn spec(&self) -> &BevSpec {
        &self.spec
    }

    /// Elements of one `[3, rows, cols]` output frame.
    pub fn frame_len(&self) -> usize {
        self.spec.frame_len()
    }

    /// True when the fast path's index pass uses AVX2 on this CPU.
    pub fn uses_avx2(&self) -> bool {
        self.avx2.is_some()
    }

    /// Grows the scratch state for frames of up to `max_points` points, so that even
    /// the first [`BevEncoder::encode`] of such a frame allocates nothing.
    pub fn reserve(&mut self, max_points: usize) {
        self.grow(max_points);
    }

    /// Makes the scratch buffers large enough for `n` points. Allocates only when
    /// `n` exceeds every frame seen before.
    fn grow(&mut self, n: usize) {
        if self.cells.len() < n {
            self.cells.resize(n, 0);
            self.zs.resize(n, 0.0);
            self.rs.resize(n, 0.0);
            self.sorted.resize(n, Entry::default());
        }
    }

    /// An empty output of `frames` frames for this encoder's grid.
    pub fn tensor(&self, frames: usize) -> BevTensor {
        BevTensor::new(&self.spec, frames)
    }

    /// Encodes one frame into `out` on the fast path (`out` becomes a one-frame tensor);
    /// bit-identical to [`BevEncoder::encode_scalar`].
    ///
    /// `out` is written sparsely: it remembers the cells its last fast encode occupied,
    /// and only those and the new ones are written. Reuse one tensor to get the sparse
    /// clear; any encoder of the same grid may write it next.
    ///
    /// # Panics
    ///
    /// When `out` is another grid's tensor (a caller bug, not input).
    pub fn encode(&mut self, points: &[Point], out: &mut BevTensor) -> BevStats {
        self.check_out(out);
        out.set_frames(1);
        self.encode_frame(points, out, 0)
    }

    /// Encodes a batch: frame `i` of `frames` into frame `i` of `out`, which becomes a
    /// `[frames.len(), 3, rows, cols]` tensor. Each frame keeps its own clear state, so
    /// reusing the same tensor clears sparsely. Allocates only the returned statistics
    /// (and a frame's clear state the first time the batch is that large).
    ///
    /// # Panics
    ///
    /// When `out` is another grid's tensor.
    pub fn encode_batch(&mut self, frames: &[&[Point]], out: &mut BevTensor) -> Vec<BevStats> {
        self.check_out(out);
        out.set_frames(frames.len());
        frames
            .iter()
            .enumerate()
            .map(|(i, points)| self.encode_frame(points, out, i))
            .collect()
    }

    fn check_out(&self, out: &BevTensor) {
        assert!(
            out.fits(&self.spec),
            "BEV tensor {:?} is not of this encoder's {} x {} grid",
            out.shape(),
            self.spec.rows,
            self.spec.cols
        );
    }

    fn encode_frame(&mut self, points: &[Point], out: &mut BevTensor, frame: usize) -> BevStats {
        self.grow(points.len());
        let g = self.grid;
        let n = points.len();

        // 1. Index: in-region points' cells, z and r, compacted in input order, and
        //    the number of points per band.
        let offsets = &mut self.offsets;
        offsets.fill(0);
        let m = index::compact(
            &g,
            points,
            &mut self.cells[..n],
            &mut self.zs[..n],
            &mut self.rs[..n],
            offsets,
            self.avx2,
        );

        // 2. Counting sort by band, each band's entries in LANES runs (lane k: the
        //    band's entries i with i % LANES == k, in input order; the reduction below
        //    does not depend on the order). After the scatter, `offsets[b * LANES + k]`
        //    is the end of band b's lane k, so `offsets[b * LANES + LANES - 1]` ends
        //    band b.
        let mut start = 0;
        for o in offsets.iter_mut() {
            let count = *o;
            *o = start;
            start += count;
        }
        let sorted = &mut self.sorted[..m];
        let entry = |i: usize| Entry {
            local: self.cells[i] & BAND_MASK,
            z: self.zs[i],
            r: self.rs[i],
        };
        let quads = m / LANES;
        for q in 0..quads {
            for k in 0..LANES {
                let i = q * LANES + k;
                let o = &mut offsets[(self.cells[i] >> BAND_SHIFT) as usize * LANES + k];
                prefetch(sorted, *o + PREFETCH_AHEAD);
                sorted[*o] = entry(i);
                *o += 1;
            }
        }
        for i in quads * LANES..m {
            let o = &mut offsets[(self.cells[i] >> BAND_SHIFT) as usize * LANES + i % LANES];
            sorted[*o] = entry(i);
            *o += 1;
        }

        // 3. Per band: reduce into band-local state, then write, in address order,
        //    every cell occupied now or by the previous frame (an empty accumulator
        //    writes the zeros that clear it).
        let (out, state) = out.frame_mut(frame);
        let bits = state.get_or_insert_with(|| {
            out.fill(0.0);
            vec![0; offsets.len() / LANES * WORDS]
        });
        let (height, rest) = out.split_at_mut(g.cells);
        let (intensity, dens) = rest.split_at_mut(g.cells);
        let acc = &mut *self.acc;
        let empty = Acc::empty(g.z_min);
        let mut begin = 0usize;
        let ends = offsets.iter().skip(LANES - 1).step_by(LANES);
        for ((b, &end), prev) in ends.enumerate().zip(bits.chunks_exact_mut(WORDS)) {
            let entries = &sorted[begin..end];
            begin = end;
            if entries.is_empty() && prev.iter().all(|&w| w == 0) {
                continue;
            }
            let mut now = [0u64; WORDS];
            for e in entries {
                let l = (e.local & BAND_MASK) as usize;
                acc[l].add(e.z, e.r);
                now[l / 64] |= 1 << (l % 64);
            }
            let base = b << BAND_SHIFT;
            for (w, (&now, prev)) in now.iter().zip(prev.iter_mut()).enumerate() {
                let mut todo = now | *prev;
                *prev = now;
                while todo != 0 {
                    let l = w * 64 + todo.trailing_zeros() as usize;
                    todo &= todo - 1;
                    let a = std::mem::replace(&mut acc[l], empty);
                    let c = base + l;
                    height[c] = g.height(a.z);
                    intensity[c] = a.r.min(MAX_INTENSITY);
                    dens[c] = self.density.get(a.n as usize).copied().unwrap_or(1.0);
                }
            }
        }
        BevStats { in_region: m }
    }

    /// Encodes one frame into `out` (which becomes a one-frame tensor) with the plain
    /// reference algorithm: scatter every point into zeroed per-cell state, then write
    /// every cell. Slow; it defines the result the fast path must reproduce bit for bit.
    ///
    /// # Panics
    ///
    /// When `out` is another grid's tensor.
    pub fn encode_scalar(&mut self, points: &[Point], out: &mut BevTensor) -> BevStats {
        self.check_out(out);
        out.set_frames(1);
        let (out, state) = out.frame_mut(0);
        // Every cell is written here: no bitmap describes the frame any more.
        *state = None;
        let g = self.grid;
        self.reference.clear();
        self.reference.resize(g.cells, Acc::empty(g.z_min));
        let state = &mut self.reference;
        let mut in_region = 0;
        for p in points {
            if let Some(c) = g.locate(p) {
                state[c as usize].add(p.z, p.r);
                in_region += 1;
            }
        }
        let (height, rest) = out.split_at_mut(g.cells);
        let (intensity, dens) = rest.split_at_mut(g.cells);
        for (c, a) in state.iter().enumerate() {
            if a.n == 0 {
                height[c] = 0.0;
                intensity[c] = 0.0;
                dens[c] = 0.0;
            } else {
                height[c] = g.height(a.z);
                intensity[c] = a.r.min(MAX_INTENSITY);
                dens[c] = density(a.n);
            }
        }
        BevStats { in_region }
    }

    /// Test hook: run the fast path with the portable index pass.
    #[cfg(test)]
    fn set_avx2(&mut self, on: bool) {
        self.avx2 = index::Avx2::detect().filter(|_| on);
    }
}
