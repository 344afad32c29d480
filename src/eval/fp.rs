//! False positives per frame at the model's default score: how often a deployed model,
//! run at its shipped threshold, reports an object that is not there.
//!
//! For each class: the detections scoring at least [`super::EvalConfig::score_threshold`]
//! that pass the evaluation's filters (region, camera FOV) and match no ground truth, by
//! the rule of Table 4.1 ([`kitti_ap::counts_at`]: BEV overlap, IoU 0.5, greatest-overlap
//! matching), divided by the number of frames evaluated (frames without detections
//! included). A total row sums the classes (each detection has one class, so nothing is
//! counted twice).
//!
//! Not counted, as in the devkit: a detection on a ground truth that is ignored (too
//! small, occluded or truncated for the difficulty) or of a neighbouring class (Van for
//! Car, Person_sitting for Pedestrian), a detection whose 2D box is lower than the
//! difficulty's minimum height (25 px: a car beyond about 43 m), and, here in every metric, a
//! detection whose 2D box lies on a DontCare region (the devkit's 2D rule,
//! [`DontCarePolicy::AllMetrics`]): KITTI marks unlabelled vehicles that way, so a
//! detection there is no evidence of a false alarm. This is why the count can be lower
//! than Table 4.1's FP column, which follows [`super::EvalConfig::dontcare`].
//!
//! Difficulty: [`FP_DIFFICULTY`], Moderate. Moderate and Hard give the same count (both
//! ignore detections under 25 px, and a ground truth ignored by the difficulty still takes
//! the detection on it, exactly as one that counts), and Easy would also ignore detections
//! 25–40 px high, so Moderate ignores the least while naming the devkit's headline level.

use super::bootstrap::{self, Interval};
use super::kitti_ap::{self, Difficulty, DontCarePolicy, Metric, PreparedFrame, Query};
use serde::{Deserialize, Serialize};

/// The difficulty at which false positives are counted (see the module docs).
pub const FP_DIFFICULTY: Difficulty = Difficulty::Moderate;

/// The BEV IoU a detection needs to match (Table 4.1's).
pub const FP_MIN_OVERLAP: f64 = 0.5;

/// The class name of the total row.
pub const ALL_CLASSES: &str = "all";

/// False positives of one class (or [`ALL_CLASSES`]) at the score threshold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FpRow {
    /// Class name, or [`ALL_CLASSES`] for the total.
    pub class: String,
    /// Difficulty ([`FP_DIFFICULTY`]).
    pub difficulty: Difficulty,
    /// Minimum BEV overlap of a match ([`FP_MIN_OVERLAP`]).
    pub min_overlap: f64,
    /// Detections scoring below this were dropped.
    pub score_threshold: f32,
    /// False positives over all frames.
    pub fp: usize,
    /// Frames evaluated (the denominator).
    pub frames: usize,
    /// `fp / frames` (0 without frames).
    pub fp_per_frame: f64,
    /// Frame-bootstrap interval of `fp_per_frame` ([`bootstrap::rate_interval`]), when
    /// asked for.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub interval: Option<Interval>,
}

/// One row per class of `classes`, then the total, over `frames` (prepared with the
/// evaluation's filters), each class at `threshold(class)`. Each row's false positives are counted
/// frame by frame and summed, so the same counts give its frame-bootstrap interval
/// ([`bootstrap::rate_interval`], `resamples` draws; the total row from the frames'
/// summed counts); no intervals when [`bootstrap::applies`] says no.
pub fn fp_per_frame(
    frames: &[PreparedFrame],
    classes: &[String],
    threshold: impl Fn(&str) -> f32,
    resamples: usize,
) -> Vec<FpRow> {
    let n = frames.len();
    let intervals = bootstrap::applies(n, resamples);
    let row = |class: &str, score_threshold: f32, per_frame: &[usize]| {
        let fp = per_frame.iter().sum();
        FpRow {
            class: class.to_string(),
            difficulty: FP_DIFFICULTY,
            min_overlap: FP_MIN_OVERLAP,
            score_threshold,
            fp,
            frames: n,
            fp_per_frame: if n > 0 { fp as f64 / n as f64 } else { 0.0 },
            interval: intervals
                .then(|| bootstrap::rate_interval(per_frame, resamples))
                .flatten(),
        }
    };
    let mut total = vec![0usize; n];
    let mut rows: Vec<FpRow> = classes
        .iter()
        .map(|class| {
            let q = query(class);
            let score_threshold = threshold(class);
            let per_frame: Vec<usize> = frames
                .iter()
                .map(|f| {
                    kitti_ap::counts_at(std::slice::from_ref(f), &q, f64::from(score_threshold)).fp
                })
                .collect();
            total.iter_mut().zip(&per_frame).for_each(|(t, p)| *t += p);
            row(class.as_str(), score_threshold, &per_frame)
        })
        .collect();
    // The total row names the lowest of the classes' thresholds.
    let lowest = rows
        .iter()
        .map(|r| r.score_threshold)
        .reduce(f32::min)
        .unwrap_or_else(|| threshold(ALL_CLASSES));
    rows.push(row(ALL_CLASSES, lowest, &total));
    rows
}

/// The query a class's false positives are counted with (see the module docs).
fn query(class: &str) -> Query<'_> {
    Query {
        class,
        metric: Metric::Bev,
        difficulty: FP_DIFFICULTY,
        min_overlap: FP_MIN_OVERLAP,
        dontcare: DontCarePolicy::AllMetrics,
    }
}
