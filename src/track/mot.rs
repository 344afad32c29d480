//! Multi-object tracking metrics in the bird's-eye view: CLEAR MOT (MOTA, MOTP, misses,
//! false positives, ID switches, fragmentations), the identity metrics IDF1 / IDP / IDR,
//! and mostly tracked / partly tracked / mostly lost trajectories.
//!
//! Ground truth and tracker output are [`MotObject`]s (an identity, a class, a BEV
//! centre) per [`MotFrame`]; everything is counted per class, a hypothesis matching only
//! ground truth of its own class.
//!
//! **Matching (CLEAR MOT).** In each frame a ground-truth object and a hypothesis may
//! match when their BEV centres lie within the class's distance threshold
//! ([`MotConfig::threshold_m`]). Correspondences still current from earlier frames are
//! kept first where still within the threshold (the most recent match of both the
//! object and the hypothesis, also across frames where the object was missed); the
//! rest are matched by the optimal assignment ([`assign`](super::assign())) minimising
//! total distance. A match whose hypothesis differs from the object's most recent
//! hypothesis is an ID switch. Unmatched ground truth is a miss (FN); an unmatched
//! hypothesis is a false positive (FP) unless it lies outside the scored area or within
//! the threshold of an ignored place (`DontCare` regions, ground truth outside the
//! area), where it is not counted at all.
//!
//! - MOTA = 1 − (FN + FP + IDSW) / GT; MOTP = the mean BEV centre distance of the
//!   matches, metres (lower is better).
//! - A fragmentation is an interruption of a ground-truth trajectory's tracked frames
//!   (tracked, then missed for one or more frames where it is present, then tracked
//!   again).
//! - A trajectory is mostly tracked when matched in at least
//!   [`MotConfig::mostly_tracked`] of its frames, mostly lost below
//!   [`MotConfig::mostly_lost`], partly tracked in between.
//! - IDF1 (Ristani et al. 2016): per sequence and class, the one-to-one matching of
//!   ground-truth trajectories to hypothesis trajectories that maximises the number of
//!   frames in which both are present and within the threshold (IDTP), found as a
//!   min-cost bipartite assignment; IDFN / IDFP are the ground-truth / counted
//!   hypothesis boxes left over; IDP = IDTP / (IDTP + IDFP), IDR = IDTP / (IDTP + IDFN),
//!   IDF1 = 2 IDTP / (2 IDTP + IDFP + IDFN).
//!
//! Identities are per sequence: [`MotEvaluator`] evaluates each sequence on its own and
//! sums the counts. Each count also splits its recall by range band and by parked or
//! moving trajectory ([`Breakdown`], `breakdown.rs`).

mod breakdown;

pub use breakdown::{
    Breakdown, PARKED_M, RANGE_BANDS, RANGE_EDGES_M, Tally, markdown_breakdown, range_band,
};

use super::assign;
use crate::kitti::{self, Calib, TrackingLabel};
use serde::{Deserialize, Serialize};
use std::collections::{BTreeMap, BTreeSet, HashMap};

/// Settings of the evaluation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MotConfig {
    /// Largest BEV centre distance of a match for vehicle classes (and any class not a
    /// vulnerable road user), metres.
    pub vehicle_m: f32,
    /// Largest BEV centre distance of a match for `Pedestrian`, `Cyclist` and
    /// `Person_sitting`, metres.
    pub vru_m: f32,
    /// Fraction of its frames a trajectory must be matched in to count as mostly
    /// tracked.
    pub mostly_tracked: f32,
    /// A trajectory matched in less than this fraction of its frames is mostly lost.
    pub mostly_lost: f32,
}

impl Default for MotConfig {
    fn default() -> Self {
        MotConfig {
            vehicle_m: 2.0,
            vru_m: 1.0,
            mostly_tracked: 0.8,
            mostly_lost: 0.2,
        }
    }
}

impl MotConfig {
    /// The match threshold for `class`, metres.
    pub fn threshold_m(&self, class: &str) -> f32 {
        match class {
            "Pedestrian" | "Cyclist" | "Person_sitting" => self.vru_m,
            _ => self.vehicle_m,
        }
    }

    /// Checks the settings.
    ///
    /// # Errors
    ///
    /// [`MotError::Config`] naming the bad setting.
    pub fn validate(&self) -> Result<(), MotError> {
        let bad = |what: &str| Err(MotError::Config(what.to_string()));
        if !(self.vehicle_m.is_finite() && self.vehicle_m > 0.0) {
            return bad("the vehicle threshold must be a positive distance");
        }
        if !(self.vru_m.is_finite() && self.vru_m > 0.0) {
            return bad("the pedestrian / cyclist threshold must be a positive distance");
        }
        if !(0.0..=1.0).contains(&self.mostly_lost)
            || !(0.0..=1.0).contains(&self.mostly_tracked)
            || self.mostly_lost > self.mostly_tracked
        {
            return bad("need 0 ≤ mostly lost ≤ mostly tracked ≤ 1");
        }
        Ok(())
    }
}

/// A ground-truth object or a tracker's hypothesis in one frame.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct MotObject {
    /// Identity: unique per frame, the same across the frames of one trajectory.
    pub id: u64,
    /// Class name.
    pub class: String,
    /// BEV centre x, metres.
    pub x: f32,
    /// BEV centre y, metres.
    pub y: f32,
}

/// The ground truth and the tracker output of one frame.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct MotFrame {
    /// Ground truth that counts.
    pub gt: Vec<MotObject>,
    /// The tracker's reported tracks.
    pub hyp: Vec<MotObject>,
    /// BEV places to ignore (e.g. `DontCare` boxes): a hypothesis left unmatched
    /// within the threshold of one is not a false positive.
    pub ignore: Vec<[f32; 2]>,
}

impl MotFrame {
    /// The ground truth and ignored places of one frame from its KITTI tracking labels
    /// in the camera frame of `calib`: a label of an evaluated class (after
    /// [`kitti::class_map`]: `Van` → `Car`, …) with a track id is ground truth; the
    /// others (`DontCare`, classes not in `classes`) are ignored places; a label with no
    /// 3D box ([`kitti::Label::has_box`]) is left out.
    pub fn from_tracking_labels<'a>(
        labels: impl IntoIterator<Item = &'a TrackingLabel>,
        calib: &Calib,
        classes: &[String],
    ) -> MotFrame {
        let mut frame = MotFrame::default();
        for l in labels {
            let b = kitti::label_to_box(&l.label, calib);
            if !(b.x.is_finite() && b.y.is_finite() && l.label.has_box()) {
                continue;
            }
            let class = kitti::class_map(&l.label.kind).filter(|c| classes.iter().any(|k| k == c));
            match class {
                Some(class) if l.track_id >= 0 => frame.gt.push(MotObject {
                    id: l.track_id as u64,
                    class: class.to_string(),
                    x: b.x,
                    y: b.y,
                }),
                _ => frame.ignore.push([b.x, b.y]),
            }
        }
        frame
    }
}

/// Why an evaluation failed.
#[derive(Debug, thiserror::Error)]
pub enum MotError {
    /// A setting is out of range.
    #[error("invalid MOT config: {0}")]
    Config(String),
    /// One id twice in one frame (per class list).
    #[error("frame {frame}: {what} id {id} appears twice")]
    DuplicateId {
        /// Frame index within the sequence.
        frame: usize,
        /// `ground truth` or `hypothesis`.
        what: &'static str,
        /// The id.
        id: u64,
    },
    /// A position that is not finite.
    #[error("frame {frame}: {what} id {id} has a non-finite position")]
    NonFinite {
        /// Frame index within the sequence.
        frame: usize,
        /// `ground truth`, `hypothesis` or `ignore`.
        what: &'static str,
        /// The id (0 for an ignored place).
        id: u64,
    },
}

/// Counts of an evaluation (one class or several summed).
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct MotCounts {
    /// Ground-truth boxes.
    pub gt: u64,
    /// Matched ground-truth boxes (true positives).
    pub matches: u64,
    /// Hypotheses matched to nothing (and not ignored).
    pub false_positives: u64,
    /// Ground-truth boxes matched to nothing.
    pub misses: u64,
    /// Matches whose hypothesis differs from the object's previous one.
    pub id_switches: u64,
    /// Interruptions of tracked ground-truth trajectories that resume.
    pub fragmentations: u64,
    /// Sum of the matches' BEV centre distances, metres.
    pub distance_sum: f64,
    /// Ground-truth trajectories.
    pub gt_tracks: u64,
    /// Hypothesis trajectories that were counted in some frame.
    pub hyp_tracks: u64,
    /// Trajectories mostly tracked.
    pub mostly_tracked: u64,
    /// Trajectories partly tracked.
    pub partly_tracked: u64,
    /// Trajectories mostly lost.
    pub mostly_lost: u64,
    /// Identity true positives.
    pub idtp: u64,
    /// Identity false positives.
    pub idfp: u64,
    /// Identity false negatives.
    pub idfn: u64,
    /// Recall by range band and motion.
    pub breakdown: Breakdown,
}

fn ratio(num: u64, den: u64) -> Option<f64> {
    (den > 0).then(|| num as f64 / den as f64)
}

impl MotCounts {
    /// Adds `o` to these counts.
    pub fn add(&mut self, o: &MotCounts) {
        self.gt += o.gt;
        self.matches += o.matches;
        self.false_positives += o.false_positives;
        self.misses += o.misses;
        self.id_switches += o.id_switches;
        self.fragmentations += o.fragmentations;
        self.distance_sum += o.distance_sum;
        self.gt_tracks += o.gt_tracks;
        self.hyp_tracks += o.hyp_tracks;
        self.mostly_tracked += o.mostly_tracked;
        self.partly_tracked += o.partly_tracked;
        self.mostly_lost += o.mostly_lost;
        self.idtp += o.idtp;
        self.idfp += o.idfp;
        self.idfn += o.idfn;
        self.breakdown.add(&o.breakdown);
    }

    /// MOTA = 1 − (FN + FP + IDSW) / GT (`None` without ground truth).
    pub fn mota(&self) -> Option<f64> {
        let errors = self.misses + self.false_positives + self.id_switches;
        ratio(errors, self.gt).map(|e| 1.0 - e)
    }

    /// MOTP: mean BEV centre distance of the matches, metres (`None` without matches).
    pub fn motp_m(&self) -> Option<f64> {
        (self.matches > 0).then(|| self.distance_sum / self.matches as f64)
    }

    /// Identity precision IDTP / (IDTP + IDFP).
    pub fn idp(&self) -> Option<f64> {
        ratio(self.idtp, self.idtp + self.idfp)
    }

    /// Identity recall IDTP / (IDTP + IDFN).
    pub fn idr(&self) -> Option<f64> {
        ratio(self.idtp, self.idtp + self.idfn)
    }

    /// IDF1 = 2 IDTP / (2 IDTP + IDFP + IDFN).
    pub fn idf1(&self) -> Option<f64> {
        ratio(2 * self.idtp, 2 * self.idtp + self.idfp + self.idfn)
    }

    /// Recall: matched ground-truth boxes over ground-truth boxes (`None` without ground
    /// truth).
    pub fn recall(&self) -> Option<f64> {
        ratio(self.matches, self.gt)
    }

    /// The counts with the derived metrics, for reports.
    pub fn summary(&self) -> MotSummary {
        MotSummary {
            recall: self.recall(),
            mota: self.mota(),
            motp_m: self.motp_m(),
            idf1: self.idf1(),
            idp: self.idp(),
            idr: self.idr(),
            counts: *self,
        }
    }
}

/// [`MotCounts`] with the metrics derived from them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct MotSummary {
    /// [`MotCounts::recall`].
    pub recall: Option<f64>,
    /// [`MotCounts::mota`].
    pub mota: Option<f64>,
    /// [`MotCounts::motp_m`].
    pub motp_m: Option<f64>,
    /// [`MotCounts::idf1`].
    pub idf1: Option<f64>,
    /// [`MotCounts::idp`].
    pub idp: Option<f64>,
    /// [`MotCounts::idr`].
    pub idr: Option<f64>,
    /// The counts.
    #[serde(flatten)]
    pub counts: MotCounts,
}

/// The life of one ground-truth trajectory.
#[derive(Debug, Default)]
struct Trajectory {
    present: u64,
    matched: u64,
    tracked_before: bool,
    interrupted: bool,
    fragmentations: u64,
    spread: breakdown::Spread,
}

/// The evaluation of one class over one sequence.
struct ClassRun {
    thr: f64,
    /// Ground-truth id → its most recent hypothesis, and the reverse.
    last_gt: HashMap<u64, u64>,
    last_hyp: HashMap<u64, u64>,
    trajectories: BTreeMap<u64, Trajectory>,
    /// Frames where (gt, hyp) are both present and within the threshold.
    pairs: HashMap<(u64, u64), u64>,
    gt_boxes: BTreeMap<u64, u64>,
    hyp_boxes: BTreeMap<u64, u64>,
    counts: MotCounts,
}

fn dist(a: &MotObject, b: &MotObject) -> f64 {
    f64::from(a.x - b.x).hypot(f64::from(a.y - b.y))
}

impl ClassRun {
    fn new(thr: f32) -> Self {
        ClassRun {
            thr: f64::from(thr),
            last_gt: HashMap::new(),
            last_hyp: HashMap::new(),
            trajectories: BTreeMap::new(),
            pairs: HashMap::new(),
            gt_boxes: BTreeMap::new(),
            hyp_boxes: BTreeMap::new(),
            counts: MotCounts::default(),
        }
    }

    /// One frame: scored ground truth, this class's hypotheses, places to ignore.
    fn frame(
        &mut self,
        gt: &[&MotObject],
        hyp: &[&MotObject],
        ignore: &[[f32; 2]],
        area: &dyn Fn(f32, f32) -> bool,
    ) {
        let (n, m) = (gt.len(), hyp.len());
        let d: Vec<f64> = gt
            .iter()
            .flat_map(|g| hyp.iter().map(move |h| dist(g, h)))
            .collect();
        let mut gt_to = vec![None::<usize>; n];
        let mut hyp_taken = vec![false; m];
        // 1. Correspondences still current, where still within the threshold.
        for (i, g) in gt.iter().enumerate() {
            let Some(&h) = self.last_gt.get(&g.id) else {
                continue;
            };
            if self.last_hyp.get(&h) != Some(&g.id) {
                continue;
            }
            if let Some(j) = (0..m).find(|&j| hyp[j].id == h && !hyp_taken[j])
                && d[i * m + j] <= self.thr
            {
                gt_to[i] = Some(j);
                hyp_taken[j] = true;
            }
        }
        // 2. The optimal assignment of the rest.
        let rows: Vec<usize> = (0..n).filter(|&i| gt_to[i].is_none()).collect();
        let cols: Vec<usize> = (0..m).filter(|&j| !hyp_taken[j]).collect();
        let costs: Vec<f64> = rows
            .iter()
            .flat_map(|&i| cols.iter().map(move |&j| (i, j)))
            .map(|(i, j)| d[i * m + j])
            .collect();
        for (r, c) in assign(&costs, rows.len(), cols.len(), self.thr) {
            gt_to[rows[r]] = Some(cols[c]);
            hyp_taken[cols[c]] = true;
        }
        // Count.
        self.counts.gt += n as u64;
        for (i, g) in gt.iter().enumerate() {
            let traj = self.trajectories.entry(g.id).or_default();
            traj.present += 1;
            traj.spread.see(g.x, g.y);
            self.counts
                .breakdown
                .count_box(g.x, g.y, gt_to[i].is_some());
            *self.gt_boxes.entry(g.id).or_default() += 1;
            match gt_to[i] {
                Some(j) => {
                    let h = hyp[j].id;
                    self.counts.matches += 1;
                    self.counts.distance_sum += d[i * m + j];
                    if self.last_gt.get(&g.id).is_some_and(|&prev| prev != h) {
                        self.counts.id_switches += 1;
                    }
                    self.last_gt.insert(g.id, h);
                    self.last_hyp.insert(h, g.id);
                    traj.matched += 1;
                    if traj.interrupted {
                        traj.fragmentations += 1;
                        traj.interrupted = false;
                    }
                    traj.tracked_before = true;
                }
                None => {
                    self.counts.misses += 1;
                    if traj.tracked_before {
                        traj.interrupted = true;
                    }
                }
            }
        }
        let mut counted = vec![false; m];
        for (j, h) in hyp.iter().enumerate() {
            if hyp_taken[j] {
                counted[j] = true;
                continue;
            }
            let near =
                |p: &[f32; 2]| f64::from(h.x - p[0]).hypot(f64::from(h.y - p[1])) <= self.thr;
            if area(h.x, h.y) && !ignore.iter().any(near) {
                self.counts.false_positives += 1;
                counted[j] = true;
            }
        }
        // Identity bookkeeping over the counted hypotheses.
        for (j, h) in hyp.iter().enumerate().filter(|(j, _)| counted[*j]) {
            *self.hyp_boxes.entry(h.id).or_default() += 1;
            for (i, g) in gt.iter().enumerate() {
                if d[i * m + j] <= self.thr {
                    *self.pairs.entry((g.id, h.id)).or_default() += 1;
                }
            }
        }
    }

    /// The counts of the finished sequence.
    fn finish(mut self, cfg: &MotConfig) -> MotCounts {
        for t in self.trajectories.values() {
            self.counts.gt_tracks += 1;
            self.counts.fragmentations += t.fragmentations;
            self.counts
                .breakdown
                .count_trajectory(t.present, t.matched, t.spread.parked());
            let r = t.matched as f64 / t.present.max(1) as f64;
            if r >= f64::from(cfg.mostly_tracked) {
                self.counts.mostly_tracked += 1;
            } else if r < f64::from(cfg.mostly_lost) {
                self.counts.mostly_lost += 1;
            } else {
                self.counts.partly_tracked += 1;
            }
        }
        self.counts.hyp_tracks = self.hyp_boxes.len() as u64;
        let gts: Vec<u64> = self.gt_boxes.keys().copied().collect();
        let hyps: Vec<u64> = self.hyp_boxes.keys().copied().collect();
        let best = self.pairs.values().copied().max().unwrap_or(0);
        // Every pair is allowed, so the assignment is complete on the smaller side and
        // minimising Σ (best − shared) maximises the shared frames.
        let costs: Vec<f64> = gts
            .iter()
            .flat_map(|g| hyps.iter().map(move |h| (*g, *h)))
            .map(|k| (best - self.pairs.get(&k).copied().unwrap_or(0)) as f64)
            .collect();
        let idtp: u64 = assign(&costs, gts.len(), hyps.len(), f64::INFINITY)
            .into_iter()
            .map(|(i, j)| self.pairs.get(&(gts[i], hyps[j])).copied().unwrap_or(0))
            .sum();
        self.counts.idtp = idtp;
        self.counts.idfn = self.gt_boxes.values().sum::<u64>() - idtp;
        self.counts.idfp = self.hyp_boxes.values().sum::<u64>() - idtp;
        self.counts
    }
}

/// Checks a sequence's frames: finite positions, ids unique per frame.
fn check(frames: &[MotFrame]) -> Result<(), MotError> {
    for (k, f) in frames.iter().enumerate() {
        for (what, list) in [("ground truth", &f.gt), ("hypothesis", &f.hyp)] {
            let mut seen = BTreeSet::new();
            for o in list {
                if !(o.x.is_finite() && o.y.is_finite()) {
                    return Err(MotError::NonFinite {
                        frame: k,
                        what,
                        id: o.id,
                    });
                }
                if !seen.insert(o.id) {
                    return Err(MotError::DuplicateId {
                        frame: k,
                        what,
                        id: o.id,
                    });
                }
            }
        }
        if f.ignore
            .iter()
            .any(|p| !(p[0].is_finite() && p[1].is_finite()))
        {
            return Err(MotError::NonFinite {
                frame: k,
                what: "ignore",
                id: 0,
            });
        }
    }
    Ok(())
}

/// Evaluates one sequence, per class. Ground truth outside `area` (a BEV predicate,
/// e.g. the detector's region and the camera's view) is ignored rather than missed, and
/// a hypothesis outside it that matches nothing is not counted.
///
/// # Errors
///
/// [`MotError`] for a bad config, a non-finite position or an id twice in a frame.
pub fn evaluate_sequence(
    frames: &[MotFrame],
    cfg: &MotConfig,
    area: &dyn Fn(f32, f32) -> bool,
) -> Result<BTreeMap<String, MotCounts>, MotError> {
    cfg.validate()?;
    check(frames)?;
    let classes: BTreeSet<&str> = frames
        .iter()
        .flat_map(|f| f.gt.iter().chain(&f.hyp))
        .map(|o| o.class.as_str())
        .collect();
    let mut out = BTreeMap::new();
    for class in classes {
        let mut run = ClassRun::new(cfg.threshold_m(class));
        for f in frames {
            let (scored, outside): (Vec<&MotObject>, Vec<&MotObject>) =
                f.gt.iter()
                    .filter(|o| o.class == class)
                    .partition(|o| area(o.x, o.y));
            let hyp: Vec<&MotObject> = f.hyp.iter().filter(|o| o.class == class).collect();
            let mut ignore = f.ignore.clone();
            ignore.extend(outside.iter().map(|o| [o.x, o.y]));
            run.frame(&scored, &hyp, &ignore, area);
        }
        out.insert(class.to_string(), run.finish(cfg));
    }
    Ok(out)
}

/// Sums per-class counts over sequences.
#[derive(Debug, Clone)]
pub struct MotEvaluator {
    config: MotConfig,
    per_class: BTreeMap<String, MotCounts>,
    sequences: usize,
    frames: usize,
}

impl MotEvaluator {
    /// An evaluator with nothing counted yet.
    ///
    /// # Errors
    ///
    /// [`MotError::Config`] for bad settings.
    pub fn new(config: MotConfig) -> Result<Self, MotError> {
        config.validate()?;
        Ok(MotEvaluator {
            config,
            per_class: BTreeMap::new(),
            sequences: 0,
            frames: 0,
        })
    }

    /// The settings.
    pub fn config(&self) -> &MotConfig {
        &self.config
    }

    /// Evaluates one sequence ([`evaluate_sequence`]), adds its counts and returns them.
    ///
    /// # Errors
    ///
    /// As [`evaluate_sequence`]; nothing is added then.
    pub fn add_sequence(
        &mut self,
        frames: &[MotFrame],
        area: &dyn Fn(f32, f32) -> bool,
    ) -> Result<BTreeMap<String, MotCounts>, MotError> {
        let counts = evaluate_sequence(frames, &self.config, area)?;
        for (class, c) in &counts {
            self.per_class.entry(class.clone()).or_default().add(c);
        }
        self.sequences += 1;
        self.frames += frames.len();
        Ok(counts)
    }

    /// Counts per class so far.
    pub fn per_class(&self) -> &BTreeMap<String, MotCounts> {
        &self.per_class
    }

    /// Every class summed.
    pub fn overall(&self) -> MotCounts {
        let mut all = MotCounts::default();
        for c in self.per_class.values() {
            all.add(c);
        }
        all
    }

    /// Sequences and frames added.
    pub fn size(&self) -> (usize, usize) {
        (self.sequences, self.frames)
    }
}

/// A Markdown table with one row per `(name, counts)`: MOTA and IDF1 (IDP, IDR) in
/// percent, MOTP in metres, then IDSW, Frag, FP, FN and the trajectories (GT, MT, PT,
/// ML). A metric without data prints as `—`.
pub fn markdown_table(rows: &[(String, MotCounts)]) -> String {
    let pct = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{:.1}", 100.0 * v));
    let mut s = String::from(
        "| class | MOTA % | MOTP m | IDF1 % | IDP % | IDR % | IDSW | Frag | FP | FN | GT boxes | \
         GT tracks | MT | PT | ML |\n|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|\n",
    );
    for (name, c) in rows {
        s.push_str(&format!(
            "| {name} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |\n",
            pct(c.mota()),
            c.motp_m().map_or("—".to_string(), |v| format!("{v:.3}")),
            pct(c.idf1()),
            pct(c.idp()),
            pct(c.idr()),
            c.id_switches,
            c.fragmentations,
            c.false_positives,
            c.misses,
            c.gt,
            c.gt_tracks,
            c.mostly_tracked,
            c.partly_tracked,
            c.mostly_lost,
        ));
    }
    s
}

#[cfg(test)]
mod tests;
