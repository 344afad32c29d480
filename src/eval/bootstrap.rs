//! Frame-bootstrap intervals: how far a figure measured on a small set of frames could
//! move on another set of frames like them.
//!
//! The frames are drawn with replacement, as many as there are, `resamples` times; each
//! draw is scored like the set itself, and the interval runs from the 5th to the 95th
//! percentile of the draws' figures ([`LEVEL`]). Draws in which no ground truth counts
//! leave the AP undefined and are left out. On 7 real frames with 5 cars the recall-sampled
//! Car AP's interval spans tens of points: one car more or less found moves the AP by up to
//! 20. The draws are seeded ([`SEED`]), so a report is reproducible.
//!
//! Sets of more than [`MAX_FRAMES`] frames get no interval: there it is narrow, and the
//! draws would cost seconds per class.

use super::sampled::FrameCurves;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

/// The interval's coverage: the 5th to the 95th percentile of the draws.
pub const LEVEL: f64 = 0.9;

/// Sets with more frames get no interval (see the module docs).
pub const MAX_FRAMES: usize = 1000;

/// Seed of the draws.
pub const SEED: u64 = 0x00c0_ffee;

/// A percentile interval over frame draws.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Interval {
    /// Lower bound (the `(1 − level) / 2` quantile of the draws).
    pub lo: f64,
    /// Upper bound (the `(1 + level) / 2` quantile).
    pub hi: f64,
    /// Coverage, [`LEVEL`].
    pub level: f64,
    /// Draws that gave a figure (those without counted ground truth are left out).
    pub draws: usize,
}

/// Whether a set of `frames` frames gets intervals with `resamples` draws.
pub fn applies(frames: usize, resamples: usize) -> bool {
    resamples > 0 && frames > 0 && frames <= MAX_FRAMES
}

fn draw_indices(n: usize, resamples: usize) -> impl Iterator<Item = Vec<usize>> {
    let mut rng = ChaCha8Rng::seed_from_u64(SEED);
    (0..resamples).map(move |_| (0..n).map(|_| rng.random_range(0..n)).collect())
}

/// The `[LEVEL]` percentile interval of `values` (sorted here); `None` when empty.
pub fn percentile_interval(mut values: Vec<f64>) -> Option<Interval> {
    if values.is_empty() {
        return None;
    }
    values.sort_by(f64::total_cmp);
    let last = (values.len() - 1) as f64;
    let at = |q: f64| values[(q * last).round() as usize];
    Some(Interval {
        lo: at((1.0 - LEVEL) / 2.0),
        hi: at((1.0 + LEVEL) / 2.0),
        level: LEVEL,
        draws: values.len(),
    })
}

/// Interval of the recall-sampled AP|R40 ([`super::sampled::sampled_ap`]) of the frames counted
/// in `curves`, percent; `None` when the set is out of [`applies`]' range or no draw has
/// counted ground truth. A draw sums its frames' counts ([`FrameCurves::ap`]).
pub fn sampled_ap_interval(curves: &FrameCurves, resamples: usize) -> Option<Interval> {
    if !applies(curves.len(), resamples) {
        return None;
    }
    let values = draw_indices(curves.len(), resamples)
        .filter_map(|idx| curves.ap(idx).map(|(r40, _)| r40))
        .collect();
    percentile_interval(values)
}

/// Interval of false positives per frame, from each frame's own count (`per_frame[i]`:
/// the false positives of frame `i`); `None` out of [`applies`]' range.
pub fn rate_interval(per_frame: &[usize], resamples: usize) -> Option<Interval> {
    if !applies(per_frame.len(), resamples) {
        return None;
    }
    let n = per_frame.len() as f64;
    let values = draw_indices(per_frame.len(), resamples)
        .map(|idx| idx.iter().map(|&i| per_frame[i] as f64).sum::<f64>() / n)
        .collect();
    percentile_interval(values)
}

/// Interval of a figure of summed counts (precision, recall or F1 at a threshold), from
/// each frame's own counts (`per_frame[i]`: true positives, false positives and false
/// negatives of frame `i`); `figure` maps the summed counts of a draw to its value, `None`
/// where it is undefined (a draw left out). `None` out of [`applies`]' range or when no
/// draw gives a value.
pub fn counts_interval(
    per_frame: &[[usize; 3]],
    resamples: usize,
    figure: impl Fn([usize; 3]) -> Option<f64>,
) -> Option<Interval> {
    if !applies(per_frame.len(), resamples) {
        return None;
    }
    let values = draw_indices(per_frame.len(), resamples)
        .filter_map(|idx| {
            let mut sum = [0usize; 3];
            for i in idx {
                for (s, c) in sum.iter_mut().zip(per_frame[i]) {
                    *s += c;
                }
            }
            figure(sum)
        })
        .collect();
    percentile_interval(values)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::Frame;
    use crate::eval::kitti_ap::PreparedFrame;
    use crate::eval::sampled::{
        self,
        tests::{obj, q},
    };

    /// A frame with one car at x = 10, found at `hit` (if any), and a false car at x = 40
    /// scoring `fp` (if any).
    fn frame(hit: Option<f32>, fp: Option<f32>) -> PreparedFrame {
        let mut det = Vec::new();
        det.extend(hit.map(|s| obj("Car", 10.0, s)));
        det.extend(fp.map(|s| obj("Car", 40.0, s)));
        PreparedFrame::new(Frame {
            gt: vec![obj("Car", 10.0, 0.0)],
            det,
        })
    }

    #[test]
    fn ap_interval_of_identical_frames_is_their_ap() {
        let frames: Vec<_> = (0..5).map(|_| frame(Some(0.8), Some(0.9))).collect();
        let ap = sampled::sampled_ap(&frames, &q()).0.unwrap();
        let i = sampled_ap_interval(&FrameCurves::new(&frames, &q()), 100).unwrap();
        assert!(
            (i.lo - ap).abs() < 1e-9 && (i.hi - ap).abs() < 1e-9,
            "{ap} {i:?}"
        );
        assert_eq!(i.draws, 100);
    }

    #[test]
    fn ap_interval_brackets_the_sets_ap_and_is_wide_on_few_frames() {
        // 6 cars: 4 found cleanly, one found below a confident false box, one missed.
        let frames = vec![
            frame(Some(0.9), None),
            frame(Some(0.85), None),
            frame(Some(0.8), None),
            frame(Some(0.75), None),
            frame(Some(0.3), Some(0.95)),
            frame(None, None),
        ];
        let ap = sampled::sampled_ap(&frames, &q()).0.unwrap();
        let curves = FrameCurves::new(&frames, &q());
        let i = sampled_ap_interval(&curves, 1000).unwrap();
        assert!(i.lo <= ap && ap <= i.hi, "{ap} {i:?}");
        assert!(i.hi - i.lo > 20.0, "{i:?}");
        assert!(i.lo >= 0.0 && i.hi <= 100.0, "{i:?}");
        assert_eq!(sampled_ap_interval(&curves, 0), None);
    }

    #[test]
    fn percentiles_of_known_values() {
        let v: Vec<f64> = (0..=100).map(f64::from).collect();
        let i = percentile_interval(v).unwrap();
        assert_eq!((i.lo, i.hi, i.draws), (5.0, 95.0, 101));
        assert_eq!(percentile_interval(vec![]), None);
        let one = percentile_interval(vec![3.0]).unwrap();
        assert_eq!((one.lo, one.hi), (3.0, 3.0));
    }

    #[test]
    fn a_constant_rate_has_a_point_interval_and_a_varied_one_brackets_its_mean() {
        let i = rate_interval(&[1, 1, 1, 1], 200).unwrap();
        assert_eq!((i.lo, i.hi), (1.0, 1.0));
        // 7 frames, 7 false positives in all, 4 of them in one frame: the mean is 1, and
        // draws with and without that frame spread it widely.
        let per = [4, 1, 1, 1, 0, 0, 0];
        let i = rate_interval(&per, 1000).unwrap();
        assert!(i.lo < 1.0 && i.hi > 1.0, "{i:?}");
        assert!(i.lo >= 0.0 && i.hi <= 4.0, "{i:?}");
        assert!(i.hi - i.lo > 0.5, "{i:?}");
        // Seeded: the same draws every time.
        assert_eq!(rate_interval(&per, 1000), Some(i));
        // Off, too large, or empty: no interval.
        assert_eq!(rate_interval(&per, 0), None);
        assert_eq!(rate_interval(&vec![1; MAX_FRAMES + 1], 10), None);
        assert_eq!(rate_interval(&[], 10), None);
    }
}
