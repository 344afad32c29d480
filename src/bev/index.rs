//! First pass of the fast encoder: each point's cell index, compacted.
//!
//! [`compact`] writes, for every point inside the region (in input order), its cell
//! index `row * cols + col` and its `z` and reflectance into three parallel scratch
//! slices, counts the points of each band of cells (the histogram of the counting
//! sort that follows), and returns how many it wrote. The AVX2 kernel handles 8 points at a time
//! (AoS → SoA transpose, the cell formula in the same f32 operations as
//! [`Grid::locate`], a left-pack through a permutation table); the portable loop is
//! [`Grid::locate`] itself. Both give identical results because IEEE division and
//! floor are exact in every lane.

use super::{BAND_SHIFT, Grid, LANES};
use crate::pointcloud::Point;

/// Proof that this CPU runs AVX2: [`Avx2::detect`] is the only way to make one, so the
/// SIMD kernel can only be reached where the feature was detected at run time.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(super) struct Avx2(());

impl Avx2 {
    /// `Some` when the CPU has AVX2.
    pub(super) fn detect() -> Option<Avx2> {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            return Some(Avx2(()));
        }
        None
    }
}

/// Compacts the in-region points of `points` into `cells`, `zs`, `rs` (each at least
/// `points.len()` long), adds one to `hist[(cell >> BAND_SHIFT) * LANES + i % LANES]`
/// for the `i`-th of them, and
/// returns their count: with the SIMD kernel when given the [`Avx2`] proof, else with
/// the portable loop.
pub(super) fn compact(
    grid: &Grid,
    points: &[Point],
    cells: &mut [u32],
    zs: &mut [f32],
    rs: &mut [f32],
    hist: &mut [usize],
    avx2: Option<Avx2>,
) -> usize {
    assert!(cells.len() >= points.len() && zs.len() >= points.len() && rs.len() >= points.len());
    #[cfg(target_arch = "x86_64")]
    if let Some(Avx2(())) = avx2 {
        // SAFETY: an `Avx2` exists only where `is_x86_feature_detected!("avx2")` said
        // so, and the slices are long enough (asserted above).
        return unsafe { compact_avx2(grid, points, cells, zs, rs, hist) };
    }
    let _ = avx2;
    compact_portable(grid, points, cells, zs, rs, hist)
}

/// The portable path: [`Grid::locate`] point by point.
fn compact_portable(
    grid: &Grid,
    points: &[Point],
    cells: &mut [u32],
    zs: &mut [f32],
    rs: &mut [f32],
    hist: &mut [usize],
) -> usize {
    let mut m = 0;
    for p in points {
        if let Some(c) = grid.locate(p) {
            hist[(c >> BAND_SHIFT) as usize * LANES + m % LANES] += 1;
            cells[m] = c;
            zs[m] = p.z;
            rs[m] = p.r;
            m += 1;
        }
    }
    m
}

/// For each 8-bit lane mask, the lanes that are set, in order (then zeros): the
/// index vector of `vpermd` that packs the selected lanes to the front.
#[cfg(target_arch = "x86_64")]
static PACK: [[u32; 8]; 256] = pack_table();

#[cfg(target_arch = "x86_64")]
const fn pack_table() -> [[u32; 8]; 256] {
    let mut t = [[0u32; 8]; 256];
    let mut mask = 0;
    while mask < 256 {
        let mut k = 0;
        let mut lane = 0;
        while lane < 8 {
            if mask & (1 << lane) != 0 {
                t[mask][k] = lane as u32;
                k += 1;
            }
            lane += 1;
        }
        mask += 1;
    }
    t
}

/// The AVX2 kernel of [`compact`].
///
/// # Safety
///
/// The CPU must support AVX2, and `cells`, `zs`, `rs` must each hold at least
/// `points.len()` elements.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn compact_avx2(
    grid: &Grid,
    points: &[Point],
    cells: &mut [u32],
    zs: &mut [f32],
    rs: &mut [f32],
    hist: &mut [usize],
) -> usize {
    use std::arch::x86_64::*;

    let x_max = _mm256_set1_ps(grid.x_max);
    let y_max = _mm256_set1_ps(grid.y_max);
    let res_x = _mm256_set1_ps(grid.res_x);
    let res_y = _mm256_set1_ps(grid.res_y);
    let rows_f = _mm256_set1_ps(grid.rows_f);
    let cols_f = _mm256_set1_ps(grid.cols_f);
    let z_min = _mm256_set1_ps(grid.z_min);
    let z_max = _mm256_set1_ps(grid.z_max);
    let zero = _mm256_setzero_ps();
    let cols_i = _mm256_set1_epi32(grid.cols_u32 as i32);

    let chunks = points.len() / 8;
    let src = points.as_ptr() as *const f32;
    let mut m = 0usize;
    for k in 0..chunks {
        // SAFETY: chunk `k` covers points 8k..8k+8 < points.len(), 32 floats.
        let (m0, m1, m2, m3) = unsafe {
            let p = src.add(k * 32);
            (
                _mm256_loadu_ps(p),
                _mm256_loadu_ps(p.add(8)),
                _mm256_loadu_ps(p.add(16)),
                _mm256_loadu_ps(p.add(24)),
            )
        };
        // m0 = [p0 | p1], m1 = [p2 | p3], m2 = [p4 | p5], m3 = [p6 | p7].
        let a = _mm256_permute2f128_ps::<0x20>(m0, m2); // [p0 | p4]
        let b = _mm256_permute2f128_ps::<0x31>(m0, m2); // [p1 | p5]
        let c = _mm256_permute2f128_ps::<0x20>(m1, m3); // [p2 | p6]
        let d = _mm256_permute2f128_ps::<0x31>(m1, m3); // [p3 | p7]
        let t0 = _mm256_unpacklo_ps(a, b); // x0 x1 y0 y1 | x4 x5 y4 y5
        let t1 = _mm256_unpackhi_ps(a, b); // z0 z1 r0 r1 | z4 z5 r4 r5
        let t2 = _mm256_unpacklo_ps(c, d); // x2 x3 y2 y3 | x6 x7 y6 y7
        let t3 = _mm256_unpackhi_ps(c, d); // z2 z3 r2 r3 | z6 z7 r6 r7
        let x = _mm256_shuffle_ps::<0x44>(t0, t2);
        let y = _mm256_shuffle_ps::<0xEE>(t0, t2);
        let z = _mm256_shuffle_ps::<0x44>(t1, t3);
        let r = _mm256_shuffle_ps::<0xEE>(t1, t3);

        // Same operations as `Grid::locate`: (x_max - x) / res_x, floor, range tests.
        let row = _mm256_floor_ps(_mm256_div_ps(_mm256_sub_ps(x_max, x), res_x));
        let col = _mm256_floor_ps(_mm256_div_ps(_mm256_sub_ps(y_max, y), res_y));
        let in_rows = _mm256_and_ps(
            _mm256_cmp_ps::<_CMP_GE_OQ>(row, zero),
            _mm256_cmp_ps::<_CMP_LT_OQ>(row, rows_f),
        );
        let in_cols = _mm256_and_ps(
            _mm256_cmp_ps::<_CMP_GE_OQ>(col, zero),
            _mm256_cmp_ps::<_CMP_LT_OQ>(col, cols_f),
        );
        let in_z = _mm256_and_ps(
            _mm256_cmp_ps::<_CMP_GE_OQ>(z, z_min),
            _mm256_cmp_ps::<_CMP_LE_OQ>(z, z_max),
        );
        let ok = _mm256_and_ps(_mm256_and_ps(in_rows, in_cols), in_z);
        let bits = _mm256_movemask_ps(ok) as usize;
        if bits == 0 {
            continue;
        }
        // Lanes that passed hold small non-negative integers: the conversions are exact.
        let cell = _mm256_add_epi32(
            _mm256_mullo_epi32(_mm256_cvttps_epi32(row), cols_i),
            _mm256_cvttps_epi32(col),
        );
        // SAFETY: `PACK[bits]` is 8 u32s; m <= 8k, so m + 8 <= 8(k + 1) <= points.len()
        // and the stores stay inside the slices.
        unsafe {
            let perm = _mm256_loadu_si256(PACK[bits].as_ptr() as *const __m256i);
            _mm256_storeu_si256(
                cells.as_mut_ptr().add(m) as *mut __m256i,
                _mm256_permutevar8x32_epi32(cell, perm),
            );
            _mm256_storeu_ps(zs.as_mut_ptr().add(m), _mm256_permutevar8x32_ps(z, perm));
            _mm256_storeu_ps(rs.as_mut_ptr().add(m), _mm256_permutevar8x32_ps(r, perm));
        }
        m += bits.count_ones() as usize;
    }
    // The histogram in its own pass: reading lanes back right after the vector
    // stores (store-forwarding stalls) costs more than a second sweep through L1/L2.
    histogram(&cells[..m], hist);
    for p in &points[chunks * 8..] {
        if let Some(c) = grid.locate(p) {
            hist[(c >> BAND_SHIFT) as usize * LANES + m % LANES] += 1;
            cells[m] = c;
            zs[m] = p.z;
            rs[m] = p.r;
            m += 1;
        }
    }
    m
}

/// Adds entry `i` of `cells` to `hist[band * LANES + i % LANES]`: one histogram per
/// lane, so that consecutive points of one band (the common case: a ring's neighbours)
/// increment different counters instead of waiting on each other's stores.
#[inline(always)]
fn histogram(cells: &[u32], hist: &mut [usize]) {
    let mut quads = cells.chunks_exact(LANES);
    for q in &mut quads {
        for (k, &c) in q.iter().enumerate() {
            hist[(c >> BAND_SHIFT) as usize * LANES + k] += 1;
        }
    }
    let done = cells.len() - quads.remainder().len();
    for (k, &c) in quads.remainder().iter().enumerate() {
        hist[(c >> BAND_SHIFT) as usize * LANES + (done + k) % LANES] += 1;
    }
}
