//! AP with the recall points sampled from the precision–recall curve itself, for small
//! evaluation sets.
//!
//! The devkit's AP|R40 (and OpenPCDet's copy of it) takes precision at its `i`-th score
//! *threshold*, not at recall `i/40`: a class with `n < 41` ground-truth objects gets
//! only `n` thresholds, so even perfect detections score about `(n − 1)/40`. On a handful
//! of real frames (7 cars) that caps Car AP near 0.15 whatever the detector does. Here
//! precision and recall are measured at every detection score (with the devkit's own
//! matching, ignore and DontCare rules, [`kitti_ap::counts_at`]), the precision is
//! interpolated (`p(r) = max precision at recall ≥ r`) and averaged over `r = i/40`,
//! `i = 1..=40` (R40) or `r = 0, 0.1, …, 1` (R11) — the definition of Simonelli et al.
//! With 41 or more objects it agrees with the devkit's number up to its threshold
//! sampling.

use super::kitti_ap::{self, PreparedFrame, Query};

/// Most score thresholds visited (evenly spaced among the sorted scores beyond that).
const MAX_THRESHOLDS: usize = 400;

/// AP|R40 and AP|R11 in percent, sampled from the curve; `None` without ground truth
/// that counts for the query.
pub fn sampled_ap(frames: &[PreparedFrame], q: &Query) -> (Option<f64>, Option<f64>) {
    let curves = FrameCurves::new(frames, q);
    match curves.ap(0..curves.len()) {
        Some((r40, r11)) => (Some(r40), Some(r11)),
        None => (None, None),
    }
}

/// A query's curve counted frame by frame: each frame's ground truth that counts (TP + FN
/// at any threshold) and its `(tp, fp)` at every distinct detection score of the whole set
/// (at most 400 of them, evenly spaced, as [`sampled_ap`] measures the curve).
/// Counts add up over frames, so the set's curve is the sum of the rows, and so is the
/// curve of any draw of its frames ([`super::bootstrap`]); at a threshold where a draw has
/// no detection its point repeats the next one, which leaves the AP unchanged.
pub struct FrameCurves {
    rows: Vec<(usize, Vec<(usize, usize)>)>,
    thresholds: usize,
}

impl FrameCurves {
    /// Counts every frame of `frames` for `q`.
    pub fn new(frames: &[PreparedFrame], q: &Query) -> Self {
        let thresholds = thresholds(frames, q);
        let rows = frames
            .iter()
            .map(|f| {
                let one = std::slice::from_ref(f);
                let all = kitti_ap::counts_at(one, q, f64::NEG_INFINITY);
                let row = thresholds
                    .iter()
                    .map(|&t| {
                        let s = kitti_ap::counts_at(one, q, t);
                        (s.tp, s.fp)
                    })
                    .collect();
                (all.tp + all.fn_, row)
            })
            .collect();
        FrameCurves {
            rows,
            thresholds: thresholds.len(),
        }
    }

    /// The number of frames.
    pub fn len(&self) -> usize {
        self.rows.len()
    }

    /// Whether there are no frames.
    pub fn is_empty(&self) -> bool {
        self.rows.is_empty()
    }

    /// AP|R40 and AP|R11 in percent of the frames `pick` (indices into the set, repeats
    /// allowed); `None` when no ground truth among them counts.
    pub fn ap(&self, pick: impl IntoIterator<Item = usize>) -> Option<(f64, f64)> {
        let mut sums = vec![(0usize, 0usize); self.thresholds];
        let mut positives = 0;
        for i in pick {
            let (pos, row) = &self.rows[i];
            positives += pos;
            for (c, (tp, fp)) in sums.iter_mut().zip(row) {
                c.0 += tp;
                c.1 += fp;
            }
        }
        ap_of_curve(sums, positives)
    }
}

/// The score thresholds the curve is measured at: every distinct detection score of the
/// query's class, highest first ([`MAX_THRESHOLDS`] of them, evenly spaced, beyond that).
fn thresholds(frames: &[PreparedFrame], q: &Query) -> Vec<f64> {
    let mut scores: Vec<f64> = frames
        .iter()
        .flat_map(|f| &f.frame().det)
        .filter(|d| d.kind.eq_ignore_ascii_case(q.class))
        .map(|d| f64::from(d.score))
        .filter(|s| s.is_finite())
        .collect();
    scores.sort_by(|a, b| b.total_cmp(a));
    scores.dedup();
    if scores.len() > MAX_THRESHOLDS {
        let n = scores.len();
        scores = (0..MAX_THRESHOLDS)
            .map(|k| scores[k * (n - 1) / (MAX_THRESHOLDS - 1)])
            .collect();
    }
    scores
}

/// AP|R40 and AP|R11 in percent from the curve's `(tp, fp)` counts at each threshold and
/// the number of ground-truth objects that count; `None` when there are none.
fn ap_of_curve(
    counts: impl IntoIterator<Item = (usize, usize)>,
    positives: usize,
) -> Option<(f64, f64)> {
    if positives == 0 {
        return None;
    }
    let curve: Vec<(f64, f64)> = counts
        .into_iter()
        .map(|(tp, fp)| {
            let precision = if tp + fp > 0 {
                tp as f64 / (tp + fp) as f64
            } else {
                0.0
            };
            (tp as f64 / positives as f64, precision)
        })
        .collect();
    let at = |r: f64| {
        curve
            .iter()
            .filter(|(recall, _)| *recall >= r - 1e-12)
            .map(|(_, p)| *p)
            .fold(0.0, f64::max)
    };
    let r40 = (1..=40).map(|i| at(i as f64 / 40.0)).sum::<f64>() / 40.0;
    let r11 = (0..=10).map(|i| at(i as f64 / 10.0)).sum::<f64>() / 11.0;
    Some((100.0 * r40, 100.0 * r11))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use crate::eval::{Difficulty, DontCarePolicy, Frame, Metric, Object};
    use crate::geometry::Box3d;

    pub(crate) fn obj(kind: &str, x: f32, score: f32) -> Object {
        Object {
            kind: kind.into(),
            truncated: 0.0,
            occluded: 0,
            alpha: 0.0,
            bbox: [100.0, 100.0, 200.0, 200.0],
            box3d: Box3d {
                x,
                y: 0.0,
                z: 0.0,
                l: 4.0,
                w: 1.7,
                h: 1.5,
                yaw: 0.0,
            },
            score,
            lidar_xy: None,
            in_fov: None,
        }
    }

    pub(crate) fn q() -> Query<'static> {
        Query {
            class: "Car",
            metric: Metric::Bev,
            difficulty: Difficulty::Moderate,
            min_overlap: 0.5,
            dontcare: DontCarePolicy::Devkit,
        }
    }

    #[test]
    fn perfect_detections_of_few_objects_score_100() {
        // 3 cars found exactly: the devkit's R40 stops at 2/40; sampled AP is 100.
        let frames: Vec<PreparedFrame> = (0..3)
            .map(|k| {
                let x = 10.0 + k as f32 * 10.0;
                PreparedFrame::new(Frame {
                    gt: vec![obj("Car", x, 0.0)],
                    det: vec![obj("Car", x, 0.9 - k as f32 * 0.1)],
                })
            })
            .collect();
        let devkit = kitti_ap::eval_class(&frames, &q(), false);
        assert!(devkit.ap_r40.unwrap() < 10.0, "{devkit:?}");
        let (r40, r11) = sampled_ap(&frames, &q());
        assert!((r40.unwrap() - 100.0).abs() < 1e-9 && (r11.unwrap() - 100.0).abs() < 1e-9);
    }

    #[test]
    fn a_false_positive_above_the_hits_halves_the_first_points() {
        // Two cars; the top-scoring detection is wrong, then both hits.
        let frames = vec![PreparedFrame::new(Frame {
            gt: vec![obj("Car", 10.0, 0.0), obj("Car", 30.0, 0.0)],
            det: vec![
                obj("Car", 50.0, 0.9),
                obj("Car", 10.0, 0.8),
                obj("Car", 30.0, 0.7),
            ],
        })];
        // Recall 0.5 at precision 1/2, recall 1 at precision 2/3: p(r) = 2/3 everywhere.
        let (r40, _) = sampled_ap(&frames, &q());
        assert!((r40.unwrap() - 200.0 / 3.0).abs() < 1e-9, "{r40:?}");
        // Half the cars missed: precision 1 up to recall 0.5, then 0.
        let frames = vec![PreparedFrame::new(Frame {
            gt: vec![obj("Car", 10.0, 0.0), obj("Car", 30.0, 0.0)],
            det: vec![obj("Car", 10.0, 0.8)],
        })];
        assert!((sampled_ap(&frames, &q()).0.unwrap() - 50.0).abs() < 1e-9);
        // No ground truth: undefined.
        let none = vec![PreparedFrame::new(Frame::default())];
        assert_eq!(sampled_ap(&none, &q()), (None, None));
    }
}
