//! The operating point: what the detector returns at the score it is served with.
//!
//! A traffic monitor counts the boxes a model gives at its default score, not the ones it
//! would give at some better threshold, so AP (which is good whenever the right boxes
//! exist at *any* score) can hide a detector that misses most of the road. This module
//! scores the detections at each class's serving threshold
//! ([`super::EvalConfig::threshold`]): precision, recall and F1, and false positives per
//! frame, per class and per slice of the set:
//!
//! - `all`: every object the evaluation's filters keep (region, camera view);
//! - distance bands [`BANDS`] by the range of the box centre from the sensor in the
//!   ground plane (LiDAR frame);
//! - headings [`Heading`] by the box's yaw against the sensor's forward axis: `away`
//!   (|yaw| ≤ 45°, a car driving ahead, seen from behind), `oncoming` (|yaw| ≥ 135°) and
//!   `crossing` (the rest).
//!
//! Objects outside a distance band are ignored the way the region filter ignores them
//! (ground truth and detections alike, [`PreparedFrame::also_ignoring`]), so a band's
//! figures follow the same rules as the whole set's. A heading slice ignores ground truth
//! only: a box's footprint, which the match compares, is the same whichever way it
//! points, so a detection turned by π still finds its car, and a false box has no
//! heading to be counted under. Heading rows therefore give recall only (no precision,
//! false positives or F1). Matching is Table 4.1's (BEV IoU > 0.5, greatest overlap
//! first); DontCare regions take the detections on them in every metric, as for the false
//! positives per frame ([`super::fp`]). Difficulty: [`Difficulty::All`], every labelled
//! object however small, occluded or truncated: a missed car is a miscount whatever the
//! devkit's level would have called it. Each figure comes with its frame-bootstrap
//! interval when the evaluation asks for intervals ([`bootstrap::counts_interval`]).

use super::bootstrap::{self, Interval};
use super::kitti_ap::{self, Difficulty, DontCarePolicy, Metric, Object, PreparedFrame, Query};
use serde::{Deserialize, Serialize};
use std::borrow::Cow;

/// The distance bands, metres from the sensor: `[from, to)`.
pub const BANDS: [(f32, f32); 3] = [(0.0, 15.0), (15.0, 30.0), (30.0, 45.0)];

/// The BEV IoU a detection needs to match.
pub const MIN_OVERLAP: f64 = 0.5;

/// The difficulty of the operating-point rows (see the module docs).
pub const DIFFICULTY: Difficulty = Difficulty::All;

/// Heading of a box against the sensor's forward axis (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Heading {
    /// |yaw| ≤ 45°: moving the sensor's way.
    Away,
    /// 45° < |yaw| < 135°.
    Crossing,
    /// |yaw| ≥ 135°: coming towards the sensor.
    Oncoming,
}

impl Heading {
    /// The three headings.
    pub const ALL: [Heading; 3] = [Heading::Away, Heading::Crossing, Heading::Oncoming];

    /// The heading of a box with yaw `yaw` (radians, LiDAR frame, any turn).
    pub fn of_yaw(yaw: f32) -> Heading {
        let a = yaw.sin().atan2(yaw.cos()).abs().to_degrees();
        if a <= 45.0 {
            Heading::Away
        } else if a >= 135.0 {
            Heading::Oncoming
        } else {
            Heading::Crossing
        }
    }

    /// `away`, `crossing`, `oncoming`.
    pub fn name(self) -> &'static str {
        match self {
            Heading::Away => "away",
            Heading::Crossing => "crossing",
            Heading::Oncoming => "oncoming",
        }
    }
}

/// A part of the set.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Slice {
    /// Every object the filters keep.
    All,
    /// Centres at a ground range in `[from, to)` metres.
    Band(f32, f32),
    /// Boxes of one heading.
    Heading(Heading),
}

impl Slice {
    /// `all`, the bands, then the headings.
    pub fn every() -> Vec<Slice> {
        std::iter::once(Slice::All)
            .chain(BANDS.iter().map(|&(a, b)| Slice::Band(a, b)))
            .chain(Heading::ALL.map(Slice::Heading))
            .collect()
    }

    /// `all`, `0–15 m`, …, `away`, ….
    pub fn name(&self) -> String {
        match self {
            Slice::All => "all".to_string(),
            Slice::Band(a, b) => format!("{a}–{b} m"),
            Slice::Heading(h) => h.name().to_string(),
        }
    }

    /// Whether the slice sorts detections too (distance bands), not ground truth only
    /// (headings; see the module docs).
    pub fn slices_detections(&self) -> bool {
        !matches!(self, Slice::Heading(_))
    }

    /// Whether `o` lies in the slice.
    pub fn contains(&self, o: &Object) -> bool {
        match *self {
            Slice::All => true,
            Slice::Band(a, b) => (a..b).contains(&ground_range(o)),
            Slice::Heading(h) => Heading::of_yaw(o.box3d.yaw) == h,
        }
    }
}

/// The ground-plane distance of an object's centre from the sensor: its LiDAR-frame
/// centre where known, else the camera-aligned box's (a few decimetres off).
pub fn ground_range(o: &Object) -> f32 {
    let [x, y] = o.lidar_xy.unwrap_or([o.box3d.x, o.box3d.y]);
    x.hypot(y)
}

/// One row: a class in one slice at its serving threshold.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct OpRow {
    /// Class name.
    pub class: String,
    /// The slice ([`Slice::name`]).
    pub slice: String,
    /// Detections scoring below this were dropped.
    pub score_threshold: f32,
    /// True positives.
    pub tp: usize,
    /// False positives; `None` in a slice that does not sort detections (headings).
    pub fp: Option<usize>,
    /// Ground truth not found.
    pub fn_: usize,
    /// TP / (TP + FP); `None` without detections.
    pub precision: Option<f64>,
    /// TP / (TP + FN); `None` without ground truth.
    pub recall: Option<f64>,
    /// Harmonic mean of the two; `None` when either is undefined.
    pub f1: Option<f64>,
    /// False positives over the frames evaluated (`None` as for `fp`).
    pub fp_per_frame: Option<f64>,
    /// Frame-bootstrap interval of `precision`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub precision_interval: Option<Interval>,
    /// Frame-bootstrap interval of `recall`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub recall_interval: Option<Interval>,
    /// Frame-bootstrap interval of `f1`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub f1_interval: Option<Interval>,
}

/// Precision, recall and F1, each `None` where undefined.
pub type Figures = (Option<f64>, Option<f64>, Option<f64>);

/// Precision, recall and F1 of summed `[tp, fp, fn]` counts.
pub fn figures([tp, fp, fn_]: [usize; 3]) -> Figures {
    let ratio = |a: usize, b: usize| (b > 0).then(|| a as f64 / b as f64);
    let p = ratio(tp, tp + fp);
    let r = ratio(tp, tp + fn_);
    let f1 = match (p, r) {
        (Some(p), Some(r)) if p + r > 0.0 => Some(2.0 * p * r / (p + r)),
        (Some(_), Some(_)) => Some(0.0),
        _ => None,
    };
    (p, r, f1)
}

/// The query the operating point is scored with (see the module docs).
pub fn query(class: &str) -> Query<'_> {
    Query {
        class,
        metric: Metric::Bev,
        difficulty: DIFFICULTY,
        min_overlap: MIN_OVERLAP,
        dontcare: DontCarePolicy::AllMetrics,
    }
}

/// The sum of per-frame `[tp, fp, fn]` counts.
pub fn total(per_frame: &[[usize; 3]]) -> [usize; 3] {
    per_frame
        .iter()
        .fold([0; 3], |[a, b, c], [x, y, z]| [a + x, b + y, c + z])
}

/// Per-frame `[tp, fp, fn]` of `class` at `threshold` over `frames`.
pub fn frame_counts(frames: &[PreparedFrame], class: &str, threshold: f32) -> Vec<[usize; 3]> {
    let q = query(class);
    frames
        .iter()
        .map(|f| {
            let s = kitti_ap::counts_at(std::slice::from_ref(f), &q, f64::from(threshold));
            [s.tp, s.fp, s.fn_]
        })
        .collect()
}

/// Every class × [`Slice::every`] over `frames` (prepared with the evaluation's filters),
/// each class at `threshold(class)`, with `resamples` bootstrap draws (0: no intervals).
pub fn rows(
    frames: &[PreparedFrame],
    classes: &[String],
    threshold: impl Fn(&str) -> f32,
    resamples: usize,
) -> Vec<OpRow> {
    let n = frames.len();
    let mut out = Vec::new();
    for slice in Slice::every() {
        let sliced: Cow<[PreparedFrame]> = match slice {
            Slice::All => Cow::Borrowed(frames),
            _ => Cow::Owned(
                frames
                    .iter()
                    .map(|f| {
                        f.also_ignoring(
                            |o| !slice.contains(o),
                            |o| slice.slices_detections() && !slice.contains(o),
                        )
                    })
                    .collect(),
            ),
        };
        for class in classes {
            let t = threshold(class);
            let per_frame = frame_counts(&sliced, class, t);
            let sum = total(&per_frame);
            let dets = slice.slices_detections();
            let (mut precision, recall, mut f1) = figures(sum);
            if !dets {
                (precision, f1) = (None, None);
            }
            let interval = |pick: fn(Figures) -> Option<f64>| {
                bootstrap::counts_interval(&per_frame, resamples, |c| pick(figures(c)))
            };
            out.push(OpRow {
                class: class.clone(),
                slice: slice.name(),
                score_threshold: t,
                tp: sum[0],
                fp: dets.then_some(sum[1]),
                fn_: sum[2],
                precision,
                recall,
                f1,
                fp_per_frame: dets.then(|| if n > 0 { sum[1] as f64 / n as f64 } else { 0.0 }),
                precision_interval: interval(|f| f.0).filter(|_| dets),
                recall_interval: interval(|f| f.1),
                f1_interval: interval(|f| f.2).filter(|_| dets),
            });
        }
    }
    out
}

/// One class's serving threshold as [`choose`] picked it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Choice {
    /// Class name.
    pub class: String,
    /// The threshold chosen.
    pub threshold: f32,
    /// The class's false-positive budget a frame.
    pub budget: f64,
    /// Whether some threshold of the grid met the budget (else the grid's highest).
    pub met: bool,
    /// `[tp, fp, fn]` over the frames at the threshold.
    pub counts: [usize; 3],
    /// False positives a frame at the threshold.
    pub fp_per_frame: f64,
    /// Recall at the threshold.
    pub recall: Option<f64>,
}

/// `[tp, fp, fn]` of `class` per frame at each threshold of `grid`: `table[g][f]`.
fn grid_counts(frames: &[PreparedFrame], class: &str, grid: &[f32]) -> Vec<Vec<[usize; 3]>> {
    grid.iter()
        .map(|&t| frame_counts(frames, class, t))
        .collect()
}

/// The grid index the rule picks from summed counts `sums[g]` over `frames` frames, and
/// whether it met the budget (else the last index).
fn pick(sums: &[[usize; 3]], frames: usize, budget: f64) -> (usize, bool) {
    let n = frames.max(1) as f64;
    match sums.iter().position(|c| c[1] as f64 / n <= budget) {
        Some(g) => (g, true),
        None => (sums.len() - 1, false),
    }
}

/// The grid, or `[1.0]` when it is empty.
fn or_one(grid: &[f32]) -> &[f32] {
    if grid.is_empty() { &[1.0] } else { grid }
}

/// The rule for a class's serving threshold: the lowest threshold of `grid` (ascending)
/// at which the class's false positives a frame over `frames` stay within `budget` —
/// the highest recall the budget allows, since lowering a threshold only adds
/// detections; the grid's highest value when none does. Counted as the operating point
/// counts ([`query`]: every labelled object, BEV IoU 0.5, DontCare taking its detections).
pub fn choose(frames: &[PreparedFrame], class: &str, budget: f64, grid: &[f32]) -> Choice {
    let grid = or_one(grid);
    let sums: Vec<[usize; 3]> = grid_counts(frames, class, grid)
        .iter()
        .map(|per_frame| total(per_frame))
        .collect();
    let (g, met) = pick(&sums, frames.len(), budget);
    let counts = sums[g];
    Choice {
        class: class.to_string(),
        threshold: grid[g],
        budget,
        met,
        counts,
        fp_per_frame: counts[1] as f64 / frames.len().max(1) as f64,
        recall: figures(counts).1,
    }
}

/// The rule's counts on frames it did not see: each frame scored at the threshold
/// [`choose`] picks on all the other frames, summed (`[tp, fp, fn]`). On a handful of
/// frames this is the honest estimate of what the chosen threshold will return, where
/// the counts at the threshold chosen on all frames are optimistic. The frames are
/// counted once at every threshold; each held-out choice subtracts its frame.
pub fn leave_one_out(
    frames: &[PreparedFrame],
    class: &str,
    budget: f64,
    grid: &[f32],
) -> [usize; 3] {
    let table = grid_counts(frames, class, or_one(grid));
    let sums: Vec<[usize; 3]> = table.iter().map(|per_frame| total(per_frame)).collect();
    let held_out: Vec<[usize; 3]> = (0..frames.len())
        .map(|i| {
            let others: Vec<[usize; 3]> = sums
                .iter()
                .zip(&table)
                .map(|(s, t)| [s[0] - t[i][0], s[1] - t[i][1], s[2] - t[i][2]])
                .collect();
            let (g, _) = pick(&others, frames.len() - 1, budget);
            table[g][i]
        })
        .collect();
    total(&held_out)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::Frame;
    use crate::eval::sampled::tests::obj;

    #[test]
    fn headings_split_at_45_and_135_degrees() {
        let d = |deg: f32| Heading::of_yaw(deg.to_radians());
        assert_eq!(d(0.0), Heading::Away);
        assert_eq!(d(-44.0), Heading::Away);
        assert_eq!(d(90.0), Heading::Crossing);
        assert_eq!(d(-100.0), Heading::Crossing);
        assert_eq!(d(180.0), Heading::Oncoming);
        assert_eq!(d(-179.0), Heading::Oncoming);
        assert_eq!(d(540.0), Heading::Oncoming);
    }

    #[test]
    fn precision_recall_and_f1_of_counts() {
        assert_eq!(figures([3, 1, 1]), (Some(0.75), Some(0.75), Some(0.75)));
        assert_eq!(figures([0, 0, 2]), (None, Some(0.0), None));
        assert_eq!(figures([0, 2, 0]), (Some(0.0), None, None));
        assert_eq!(figures([0, 1, 1]), (Some(0.0), Some(0.0), Some(0.0)));
    }

    /// One frame: a car at `x` metres found with `score`, and a false car at 40 m.
    fn frame(x: f32, score: f32) -> PreparedFrame {
        PreparedFrame::new(Frame {
            gt: vec![obj("Car", x, 0.0)],
            det: vec![obj("Car", x, score), obj("Car", 40.0, 0.9)],
        })
    }

    #[test]
    fn threshold_and_bands_decide_what_counts() {
        // A near car found at 0.3 and a far one at 0.8, each frame with a false box at 40 m.
        let frames = vec![frame(10.0, 0.3), frame(20.0, 0.8)];
        let classes = vec!["Car".to_string()];
        let at = |t: f32| rows(&frames, &classes, |_| t, 0);
        let row = |rows: &[OpRow], slice: &str| rows.iter().find(|r| r.slice == slice).cloned();
        let served = at(0.5);
        let all = row(&served, "all").unwrap();
        assert_eq!((all.tp, all.fp, all.fn_), (1, Some(2), 1));
        assert_eq!(all.recall, Some(0.5));
        assert_eq!(all.fp_per_frame, Some(1.0));
        let near = row(&served, "0–15 m").unwrap();
        assert_eq!(
            (near.tp, near.fp, near.fn_),
            (0, Some(0), 1),
            "the near car scores 0.3"
        );
        let mid = row(&served, "15–30 m").unwrap();
        assert_eq!((mid.tp, mid.fp, mid.fn_), (1, Some(0), 0));
        let far = row(&served, "30–45 m").unwrap();
        assert_eq!((far.tp, far.fp, far.fn_), (0, Some(2), 0));
        assert_eq!(far.recall, None);
        // Headings: recall only. Both cars point the sensor's way.
        let away = row(&served, "away").unwrap();
        assert_eq!(
            (away.tp, away.fp, away.fn_, away.precision),
            (1, None, 1, None)
        );
        assert_eq!(row(&served, "oncoming").unwrap().recall, None);
        // At a lower threshold the near car is returned.
        let low = at(0.2);
        assert_eq!(row(&low, "0–15 m").unwrap().recall, Some(1.0));
        assert_eq!(row(&low, "all").unwrap().recall, Some(1.0));
    }

    #[test]
    fn a_detection_turned_by_pi_still_finds_an_oncoming_car() {
        let mut gt = obj("Car", 10.0, 0.0);
        gt.box3d.yaw = std::f32::consts::PI;
        let det = obj("Car", 10.0, 0.8); // yaw 0: the footprint is the same
        let frames = vec![PreparedFrame::new(Frame {
            gt: vec![gt],
            det: vec![det],
        })];
        let rows = rows(&frames, &["Car".to_string()], |_| 0.5, 0);
        let oncoming = rows.iter().find(|r| r.slice == "oncoming").unwrap();
        assert_eq!((oncoming.tp, oncoming.fn_), (1, 0));
        let away = rows.iter().find(|r| r.slice == "away").unwrap();
        assert_eq!((away.tp, away.fn_), (0, 0));
    }

    #[test]
    fn the_rule_takes_the_lowest_threshold_within_the_budget() {
        // Two frames, each a true car at 0.3 and a false car at 40 m: 0.9 in frame 0,
        // 0.2 in frame 1.
        let mk = |fp: f32| {
            PreparedFrame::new(Frame {
                gt: vec![obj("Car", 10.0, 0.0)],
                det: vec![obj("Car", 10.0, 0.3), obj("Car", 40.0, fp)],
            })
        };
        let frames = vec![mk(0.9), mk(0.2)];
        let grid = [0.1, 0.25, 0.5, 0.95];
        // At 0.1: 2 false boxes (1 a frame); at 0.25: 1 (0.5 a frame), both cars found.
        let c = choose(&frames, "Car", 0.5, &grid);
        assert_eq!((c.threshold, c.met, c.counts), (0.25, true, [2, 1, 0]));
        // A budget of 0 needs 0.95, which loses the cars.
        let c = choose(&frames, "Car", 0.0, &grid);
        assert_eq!((c.threshold, c.counts), (0.95, [0, 0, 2]));
        // Unmeetable budget: the grid's highest.
        let c = choose(&frames, "Car", -1.0, &grid);
        assert!(!c.met && c.threshold == 0.95);
        // Frame 0 held out: chosen on frame 1 (0.25 keeps it within 0.5), frame 0 at 0.25
        // has its car and its 0.9 false box; frame 1 held out: chosen on frame 0 needs 0.95.
        assert_eq!(leave_one_out(&frames, "Car", 0.5, &grid), [1, 1, 1]);
    }

    #[test]
    fn intervals_bracket_the_figures() {
        let frames: Vec<_> = (0..6)
            .map(|i| frame(10.0, if i % 2 == 0 { 0.8 } else { 0.3 }))
            .collect();
        let rows = rows(&frames, &["Car".to_string()], |_| 0.5, 200);
        let all = rows.iter().find(|r| r.slice == "all").unwrap();
        assert_eq!(all.recall, Some(0.5));
        let i = all.recall_interval.unwrap();
        assert!(i.lo < 0.5 && i.hi > 0.5, "{i:?}");
    }
}
