//! The official KITTI object metric, after the devkit's `evaluate_object.cpp`
//! (and OpenPCDet's `kitti_object_eval_python`, which reproduces it).
//!
//! Per class and difficulty:
//! 1. *Clean the data.* A ground-truth object of the class that is too small (2D box
//!    height), too occluded or too truncated for the difficulty is *ignored* (neither a
//!    false negative nor a true positive; a detection on it is not a false positive).
//!    Neighbouring classes (Van for Car, Person_sitting for Pedestrian) are ignored the
//!    same way. Detections of the class whose 2D box is lower than the difficulty's
//!    minimum height are ignored; detections of other classes do not take part.
//! 2. *Thresholds.* Ground truth is matched greedily to the highest-scoring unassigned
//!    detection with overlap `> min_overlap`; the true positives' scores are sorted and
//!    [`get_thresholds`] keeps the ones that best approximate 41 linearly spaced recall
//!    steps.
//! 3. *Precision at each threshold.* With the detections scoring below the threshold
//!    dropped, each ground truth takes the overlapping detection of greatest overlap;
//!    unassigned detections are false positives, except those on a DontCare region
//!    (2D image box, intersection over the detection's own area `> min_overlap`).
//! 4. `precision[i] = max(precision[i..])`; AP|R11 is the mean over indices
//!    `0, 4, …, 40` and AP|R40 over `1..=40` (index `i` stands for recall `i/40`).
//!
//! Optional filters (not in the devkit; see [`super::filter`]: the BEV region and the
//! camera's field of view): with [`PreparedFrame::with_ignored`], ground truth the filter
//! rejects is ignored in step 1 exactly like ground truth that fails the difficulty
//! filter, and rejected detections of the class are ignored like detections below the
//! minimum height (neither true nor false positives). The devkit's rules then apply
//! unchanged; in particular a ground truth inside whose only match is an ignored detection
//! is neither a true positive nor a miss. [`PreparedFrame::new`] filters nothing: the
//! official metric.
//!
//! Three overlaps: image boxes (with the average orientation similarity, AOS, when the
//! detections carry an observation angle), rotated BEV boxes and 3D boxes. Labels are in
//! the rectified camera frame; [`camera_box`] turns one into a [`Box3d`] in a z-up frame
//! that is a pure rotation of the camera frame (x = z_cam, y = −x_cam, z = −y_cam), so
//! [`iou_bev`] and [`iou_3d`] give exactly the camera-frame x–z and 3D overlaps and no
//! calibration is needed.
//!
//! [`Box3d`]: crate::geometry::Box3d
//! [`iou_bev`]: crate::geometry::iou_bev
//! [`iou_3d`]: crate::geometry::iou_3d
//!
//! Known devkit quirk, kept on purpose: precision index `i` is the `i`-th *threshold*, not
//! exactly recall `i/40`; with fewer than about 40 ground-truth objects a class gets
//! fewer than 41 thresholds and the tail of the curve is 0, so small hand-built sets do
//! not reach 100 even when every detection is perfect.
//!
//! The objects, frames and their overlaps are in `objects.rs` (re-exported here); this file
//! is the devkit's procedure over them.

pub use super::objects::{
    Criterion, Frame, Metric, Object, PreparedFrame, camera_box, image_overlap,
};
use serde::{Deserialize, Serialize};

/// Recall sample points of the devkit (`N_SAMPLE_PTS`).
pub const N_SAMPLE_PTS: usize = 41;

/// A KITTI difficulty level.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Difficulty {
    /// Height ≥ 40 px, fully visible, truncation ≤ 0.15.
    Easy,
    /// Height ≥ 25 px, occlusion ≤ 1, truncation ≤ 0.30.
    Moderate,
    /// Height ≥ 25 px, occlusion ≤ 2, truncation ≤ 0.50.
    Hard,
    /// Every labelled object, whatever its height, occlusion or truncation: what a
    /// traffic monitor counts. Not one of the devkit's levels (not in [`Difficulty::ALL`]);
    /// the operating-point tables use it ([`super::operating`]).
    All,
}

impl Difficulty {
    /// Easy, Moderate, Hard.
    pub const ALL: [Difficulty; 3] = [Difficulty::Easy, Difficulty::Moderate, Difficulty::Hard];

    /// Minimum 2D box height in pixels.
    pub fn min_height(self) -> f32 {
        match self {
            Difficulty::Easy => 40.0,
            Difficulty::Moderate | Difficulty::Hard => 25.0,
            Difficulty::All => 0.0,
        }
    }
    /// Maximum occlusion level.
    pub fn max_occlusion(self) -> u8 {
        match self {
            Difficulty::Easy => 0,
            Difficulty::Moderate => 1,
            Difficulty::Hard => 2,
            Difficulty::All => u8::MAX,
        }
    }
    /// Maximum truncation.
    pub fn max_truncation(self) -> f32 {
        match self {
            Difficulty::Easy => 0.15,
            Difficulty::Moderate => 0.30,
            Difficulty::Hard => 0.50,
            Difficulty::All => f32::INFINITY,
        }
    }
    /// `easy`, `moderate`, `hard`.
    pub fn name(self) -> &'static str {
        match self {
            Difficulty::Easy => "easy",
            Difficulty::Moderate => "moderate",
            Difficulty::Hard => "hard",
            Difficulty::All => "all",
        }
    }
}

/// Where DontCare regions remove unmatched detections.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DontCarePolicy {
    /// As the devkit: only in the 2D image metric (its BEV/3D overlap with the
    /// placeholder DontCare boxes at −1000 m is always 0).
    #[default]
    Devkit,
    /// The 2D image rule in every metric: a BEV/3D detection whose projected 2D box lies
    /// on a DontCare region is not a false positive either.
    AllMetrics,
}

/// Neighbouring class of `class` whose ground truth is ignored rather than missed.
pub fn neighbour_class(class: &str) -> Option<&'static str> {
    if class.eq_ignore_ascii_case("Car") {
        Some("Van")
    } else if class.eq_ignore_ascii_case("Pedestrian") {
        Some("Person_sitting")
    } else {
        None
    }
}

/// What one evaluation (class, metric, difficulty, overlap) looks at.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Query<'a> {
    /// Class name, compared case-insensitively.
    pub class: &'a str,
    /// Overlap kind.
    pub metric: Metric,
    /// Difficulty.
    pub difficulty: Difficulty,
    /// A match needs overlap strictly above this.
    pub min_overlap: f64,
    /// DontCare handling.
    pub dontcare: DontCarePolicy,
}

/// `1`: ignored, `0`: counts, `-1`: not of this class (ground truth: not even ignored).
type Ignore = i8;

fn clean_gt(f: &PreparedFrame, q: &Query) -> (Vec<Ignore>, usize) {
    let neighbour = neighbour_class(q.class);
    let d = q.difficulty;
    let mut n_gt = 0;
    let ignored = f
        .frame()
        .gt
        .iter()
        .zip(f.gt_outside())
        .map(|(g, &outside)| {
            let valid = if g.kind.eq_ignore_ascii_case(q.class) {
                1
            } else if neighbour.is_some_and(|n| g.kind.eq_ignore_ascii_case(n)) {
                0
            } else {
                -1
            };
            let ignore = g.occluded > d.max_occlusion()
                || g.truncated > d.max_truncation()
                || g.height() < d.min_height()
                || outside;
            match (valid, ignore) {
                (1, false) => {
                    n_gt += 1;
                    0
                }
                (0, _) | (1, true) => 1,
                _ => -1,
            }
        })
        .collect();
    (ignored, n_gt)
}

fn clean_det(f: &PreparedFrame, q: &Query) -> Vec<Ignore> {
    f.frame()
        .det
        .iter()
        .zip(f.det_outside())
        .map(|(d, &outside)| {
            if d.height() < q.difficulty.min_height() {
                1
            } else if d.kind.eq_ignore_ascii_case(q.class) {
                if outside { 1 } else { 0 }
            } else {
                -1
            }
        })
        .collect()
}

/// Counts of one frame (or summed over frames) at one score threshold.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Stat {
    /// True positives.
    pub tp: usize,
    /// False positives.
    pub fp: usize,
    /// False negatives.
    pub fn_: usize,
    /// Sum of `(1 + cos Δα) / 2` over true positives (AOS numerator).
    pub similarity: f64,
    /// Scores of the true positives (threshold pass only).
    pub scores: Vec<f64>,
}

const NO_DETECTION: f64 = -10_000_000.0;

/// The devkit's `computeStatistics` for one frame. With `compute_fp` false it only
/// collects the true positives' scores (highest-score matching); with `compute_fp` true
/// it counts TP/FP/FN among detections scoring at least `thresh` (greatest-overlap
/// matching) and the AOS numerator.
fn statistics(
    f: &PreparedFrame,
    q: &Query,
    ign_gt: &[Ignore],
    ign_det: &[Ignore],
    compute_fp: bool,
    thresh: f64,
) -> Stat {
    let (gt, det) = (&f.frame().gt, &f.frame().det);
    let mo = q.min_overlap;
    let mut stat = Stat::default();
    let mut assigned = vec![false; det.len()];
    let below: Vec<bool> = det
        .iter()
        .map(|d| compute_fp && (d.score as f64) < thresh)
        .collect();
    let mut delta = Vec::new();
    // Detections of other classes never take part: skip them once.
    let relevant: Vec<usize> = (0..det.len()).filter(|&j| ign_det[j] != -1).collect();
    for i in 0..gt.len() {
        if ign_gt[i] == -1 {
            continue;
        }
        let mut det_idx = usize::MAX;
        let mut valid = NO_DETECTION;
        let mut max_iou = 0.0;
        let mut assigned_ignored_det = false;
        for &j in &relevant {
            if assigned[j] || below[j] {
                continue;
            }
            let o = f.overlap(q.metric, j, i);
            let score = det[j].score as f64;
            if !compute_fp && o > mo && score > valid {
                det_idx = j;
                valid = score;
            } else if compute_fp
                && o > mo
                && (o > max_iou || assigned_ignored_det)
                && ign_det[j] == 0
            {
                max_iou = o;
                det_idx = j;
                valid = 1.0;
                assigned_ignored_det = false;
            } else if compute_fp && o > mo && valid == NO_DETECTION && ign_det[j] == 1 {
                det_idx = j;
                valid = 1.0;
                assigned_ignored_det = true;
            }
        }
        if valid == NO_DETECTION {
            if ign_gt[i] == 0 {
                stat.fn_ += 1;
            }
        } else if ign_gt[i] == 1 || ign_det[det_idx] == 1 {
            assigned[det_idx] = true;
        } else {
            stat.tp += 1;
            stat.scores.push(det[det_idx].score as f64);
            delta.push((gt[i].alpha - det[det_idx].alpha) as f64);
            assigned[det_idx] = true;
        }
    }
    if compute_fp {
        stat.fp = (0..det.len())
            .filter(|&j| !(assigned[j] || ign_det[j] != 0 || below[j]))
            .count();
        let dontcare_applies =
            q.metric == Metric::Image || q.dontcare == DontCarePolicy::AllMetrics;
        if dontcare_applies {
            let mut nstuff = 0;
            for dc in gt
                .iter()
                .filter(|g| g.kind.eq_ignore_ascii_case("DontCare"))
            {
                for &j in &relevant {
                    if assigned[j] || ign_det[j] != 0 || below[j] {
                        continue;
                    }
                    if image_overlap(&det[j].bbox, &dc.bbox, Criterion::First) > mo {
                        assigned[j] = true;
                        nstuff += 1;
                    }
                }
            }
            stat.fp -= nstuff;
        }
        stat.similarity = delta.iter().map(|d| (1.0 + d.cos()) / 2.0).sum();
    }
    stat
}

/// The devkit's `getThresholds`: from the true positives' scores, the ones that best
/// approximate recall steps of `1/40`, highest first.
pub fn get_thresholds(scores: &mut [f64], n_gt: usize) -> Vec<f64> {
    scores.sort_by(|a, b| b.total_cmp(a));
    let n = n_gt as f64;
    let mut current = 0.0;
    let mut t = Vec::new();
    for i in 0..scores.len() {
        let l_recall = (i + 1) as f64 / n;
        let last = i + 1 == scores.len();
        let r_recall = if last { l_recall } else { (i + 2) as f64 / n };
        if (r_recall - current) < (current - l_recall) && !last {
            continue;
        }
        t.push(scores[i]);
        current += 1.0 / (N_SAMPLE_PTS as f64 - 1.0);
    }
    t
}

/// The precision–recall result of one class, metric, difficulty and overlap.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Curve {
    /// Ground-truth objects that count (the recall denominator).
    pub n_gt: usize,
    /// Score thresholds, highest first (at most 41).
    pub thresholds: Vec<f64>,
    /// Recall at each threshold.
    pub recall: Vec<f64>,
    /// Interpolated precision, 41 values (index `i` ≈ recall `i/40`; 0 past the last threshold).
    pub precision: Vec<f64>,
    /// Interpolated orientation similarity, 41 values, when computed.
    pub aos: Option<Vec<f64>>,
    /// AP|R11 in percent; `None` when the class has no ground truth that counts.
    pub ap_r11: Option<f64>,
    /// AP|R40 in percent.
    pub ap_r40: Option<f64>,
    /// AOS|R11 in percent.
    pub aos_r11: Option<f64>,
    /// AOS|R40 in percent.
    pub aos_r40: Option<f64>,
}

/// AP|R11 (percent) of a 41-point interpolated curve: mean of indices 0, 4, …, 40.
pub fn ap_r11(p: &[f64]) -> f64 {
    (0..N_SAMPLE_PTS)
        .step_by(4)
        .map(|i| p.get(i).copied().unwrap_or(0.0))
        .sum::<f64>()
        / 11.0
        * 100.0
}

/// AP|R40 (percent) of a 41-point interpolated curve: mean of indices 1..=40.
pub fn ap_r40(p: &[f64]) -> f64 {
    (1..N_SAMPLE_PTS)
        .map(|i| p.get(i).copied().unwrap_or(0.0))
        .sum::<f64>()
        / 40.0
        * 100.0
}

fn ratio(num: f64, den: f64) -> f64 {
    if den > 0.0 { num / den } else { 0.0 }
}

/// Evaluates one class, metric, difficulty and overlap over all frames (the devkit's
/// `eval_class`). `compute_aos` adds the orientation similarity (meaningful for the
/// image metric, with detections that carry `alpha`).
pub fn eval_class(frames: &[PreparedFrame], q: &Query, compute_aos: bool) -> Curve {
    let cleaned: Vec<_> = frames
        .iter()
        .map(|f| {
            let (ig, n) = clean_gt(f, q);
            (ig, clean_det(f, q), n)
        })
        .collect();
    let n_gt: usize = cleaned.iter().map(|c| c.2).sum();
    let mut scores = Vec::new();
    for (f, (ig, id, _)) in frames.iter().zip(&cleaned) {
        scores.extend(statistics(f, q, ig, id, false, 0.0).scores);
    }
    if n_gt == 0 {
        return Curve {
            n_gt,
            thresholds: Vec::new(),
            recall: Vec::new(),
            precision: vec![0.0; N_SAMPLE_PTS],
            aos: compute_aos.then(|| vec![0.0; N_SAMPLE_PTS]),
            ap_r11: None,
            ap_r40: None,
            aos_r11: None,
            aos_r40: None,
        };
    }
    let mut thresholds = get_thresholds(&mut scores, n_gt);
    thresholds.truncate(N_SAMPLE_PTS);
    let mut pr = vec![Stat::default(); thresholds.len()];
    for (f, (ig, id, _)) in frames.iter().zip(&cleaned) {
        for (t, &th) in thresholds.iter().enumerate() {
            let s = statistics(f, q, ig, id, true, th);
            pr[t].tp += s.tp;
            pr[t].fp += s.fp;
            pr[t].fn_ += s.fn_;
            pr[t].similarity += s.similarity;
        }
    }
    let mut precision = vec![0.0; N_SAMPLE_PTS];
    let mut aos = vec![0.0; N_SAMPLE_PTS];
    let mut recall = Vec::with_capacity(thresholds.len());
    for (i, s) in pr.iter().enumerate() {
        recall.push(ratio(s.tp as f64, (s.tp + s.fn_) as f64));
        precision[i] = ratio(s.tp as f64, (s.tp + s.fp) as f64);
        aos[i] = ratio(s.similarity, (s.tp + s.fp) as f64);
    }
    for i in (0..N_SAMPLE_PTS - 1).rev() {
        precision[i] = precision[i].max(precision[i + 1]);
        aos[i] = aos[i].max(aos[i + 1]);
    }
    Curve {
        n_gt,
        ap_r11: Some(ap_r11(&precision)),
        ap_r40: Some(ap_r40(&precision)),
        aos_r11: compute_aos.then(|| ap_r11(&aos)),
        aos_r40: compute_aos.then(|| ap_r40(&aos)),
        thresholds,
        recall,
        precision,
        aos: compute_aos.then_some(aos),
    }
}

/// TP / FP / FN summed over all frames with the detections scoring at least `score`
/// (the statistics behind a precision / recall / F1 table).
pub fn counts_at(frames: &[PreparedFrame], q: &Query, score: f64) -> Stat {
    let mut total = Stat::default();
    for f in frames {
        let (ig, _) = clean_gt(f, q);
        let id = clean_det(f, q);
        let s = statistics(f, q, &ig, &id, true, score);
        total.tp += s.tp;
        total.fp += s.fp;
        total.fn_ += s.fn_;
        total.similarity += s.similarity;
    }
    total
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn thresholds_follow_the_devkit() {
        // 2 GT, both found: one threshold a detection, no more.
        assert_eq!(get_thresholds(&mut [0.8, 0.9], 2), vec![0.9, 0.8]);
        // 41 GT, all found: 41 thresholds.
        let mut s: Vec<f64> = (0..41).map(|i| 1.0 - i as f64 / 100.0).collect();
        assert_eq!(get_thresholds(&mut s, 41).len(), 41);
        // 100 GT all found: still 41 (every ~2.5th score), ending at the lowest.
        let mut s: Vec<f64> = (0..100).map(|i| 1.0 - i as f64 / 1000.0).collect();
        let t = get_thresholds(&mut s, 100);
        assert_eq!(t.len(), 41);
        assert_eq!(*t.last().unwrap(), s[99]);
    }

    #[test]
    fn image_overlap_criteria() {
        let a = [0.0, 0.0, 10.0, 10.0];
        let b = [5.0, 0.0, 25.0, 10.0];
        assert!((image_overlap(&a, &b, Criterion::Union) - 50.0 / 250.0).abs() < 1e-12);
        assert!((image_overlap(&a, &b, Criterion::First) - 0.5).abs() < 1e-12);
        assert_eq!(
            image_overlap(&a, &[10.0, 0.0, 20.0, 10.0], Criterion::Union),
            0.0
        );
    }

    #[test]
    fn ap_sums() {
        let ones = vec![1.0; N_SAMPLE_PTS];
        assert!((ap_r11(&ones) - 100.0).abs() < 1e-9);
        assert!((ap_r40(&ones) - 100.0).abs() < 1e-9);
        let mut first = vec![0.0; N_SAMPLE_PTS];
        first[0] = 1.0;
        assert!((ap_r11(&first) - 100.0 / 11.0).abs() < 1e-9);
        assert_eq!(ap_r40(&first), 0.0);
    }
}
