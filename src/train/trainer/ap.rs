//! Plain BEV average precision at an IoU threshold, per class: detections over the whole
//! validation set sorted by score, greedy matching to the best unmatched ground truth of
//! the same frame and class by [`iou_bev`], then all-points (VOC 2010+) or 11-point
//! interpolation of the precision/recall curve. A stand-in until the official KITTI metric.

use crate::geometry::{RotRect, iou_bev};

/// Interpolation of the precision/recall curve.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interpolation {
    /// Area under the monotone precision envelope at every recall step.
    AllPoints,
    /// Mean of the envelope at recall 0, 0.1, …, 1.
    ElevenPoint,
}

/// One detection of one frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ScoredBox {
    /// Index of the frame in the evaluation set.
    pub frame: usize,
    /// Class index.
    pub class: usize,
    /// Confidence.
    pub score: f32,
    /// BEV box.
    pub rect: RotRect,
}

/// Accumulates detections and ground truth over an evaluation set.
#[derive(Debug, Clone, Default)]
pub struct ApAccumulator {
    classes: usize,
    dets: Vec<ScoredBox>,
    /// Ground truth per frame: (class, rect).
    gt: Vec<Vec<(usize, RotRect)>>,
}

impl ApAccumulator {
    /// An empty accumulator for `classes` classes.
    pub fn new(classes: usize) -> Self {
        Self {
            classes,
            ..Default::default()
        }
    }

    /// Adds one frame: its ground truth and its detections. Returns the frame index.
    pub fn add_frame(
        &mut self,
        gt: impl IntoIterator<Item = (usize, RotRect)>,
        dets: impl IntoIterator<Item = (usize, f32, RotRect)>,
    ) -> usize {
        let frame = self.gt.len();
        self.gt.push(gt.into_iter().collect());
        self.dets
            .extend(dets.into_iter().map(|(class, score, rect)| ScoredBox {
                frame,
                class,
                score,
                rect,
            }));
        frame
    }

    /// Frames added.
    pub fn frames(&self) -> usize {
        self.gt.len()
    }

    /// Ground-truth boxes of class `class`.
    pub fn gt_count(&self, class: usize) -> usize {
        self.gt.iter().flatten().filter(|g| g.0 == class).count()
    }

    /// AP per class at `iou`; `None` for a class with no ground truth.
    pub fn ap(&self, iou: f32, interp: Interpolation) -> Vec<Option<f32>> {
        (0..self.classes)
            .map(|c| self.class_ap(c, iou, interp))
            .collect()
    }

    fn class_ap(&self, class: usize, iou: f32, interp: Interpolation) -> Option<f32> {
        let n_gt = self.gt_count(class);
        if n_gt == 0 {
            return None;
        }
        let mut dets: Vec<&ScoredBox> = self.dets.iter().filter(|d| d.class == class).collect();
        dets.sort_by(|a, b| b.score.total_cmp(&a.score));
        let mut used: Vec<Vec<bool>> = self.gt.iter().map(|g| vec![false; g.len()]).collect();
        let (mut tp, mut fp) = (0usize, 0usize);
        let mut curve = Vec::with_capacity(dets.len());
        for d in dets {
            let mut best: Option<(usize, f32)> = None;
            for (k, (c, g)) in self.gt[d.frame].iter().enumerate() {
                if *c != class || used[d.frame][k] {
                    continue;
                }
                let o = iou_bev(&d.rect, g);
                if o >= iou && best.is_none_or(|(_, b)| o > b) {
                    best = Some((k, o));
                }
            }
            match best {
                Some((k, _)) => {
                    used[d.frame][k] = true;
                    tp += 1;
                }
                None => fp += 1,
            }
            curve.push((tp as f32 / n_gt as f32, tp as f32 / (tp + fp) as f32));
        }
        Some(average_precision(&curve, interp))
    }
}

/// AP of a precision/recall curve given as `(recall, precision)` points in detection order.
pub fn average_precision(curve: &[(f32, f32)], interp: Interpolation) -> f32 {
    if curve.is_empty() {
        return 0.0;
    }
    // Monotone envelope: precision at recall r = max precision at recall ≥ r.
    let mut env: Vec<(f32, f32)> = curve.to_vec();
    for k in (0..env.len().saturating_sub(1)).rev() {
        env[k].1 = env[k].1.max(env[k + 1].1);
    }
    match interp {
        Interpolation::AllPoints => {
            let mut ap = 0.0;
            let mut prev_r = 0.0;
            for &(r, p) in &env {
                if r > prev_r {
                    ap += (r - prev_r) * p;
                    prev_r = r;
                }
            }
            ap
        }
        Interpolation::ElevenPoint => {
            let mut sum = 0.0;
            for t in 0..=10 {
                let r = t as f32 / 10.0;
                sum += env
                    .iter()
                    .filter(|e| e.0 >= r - 1e-6)
                    .map(|e| e.1)
                    .fold(0.0, f32::max);
            }
            sum / 11.0
        }
    }
}

/// Mean over the classes that have ground truth.
pub fn mean_ap(ap: &[Option<f32>]) -> Option<f32> {
    let v: Vec<f32> = ap.iter().flatten().copied().collect();
    (!v.is_empty()).then(|| v.iter().sum::<f32>() / v.len() as f32)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn r(x: f32, y: f32) -> RotRect {
        RotRect {
            x,
            y,
            l: 4.0,
            w: 2.0,
            yaw: 0.0,
        }
    }

    #[test]
    fn perfect_detections_give_ap_one_and_misses_lower_it() {
        let mut acc = ApAccumulator::new(2);
        acc.add_frame(
            [(0, r(10.0, 0.0)), (0, r(20.0, 5.0))],
            [(0, 0.9, r(10.0, 0.0)), (0, 0.8, r(20.2, 5.0))],
        );
        acc.add_frame([(0, r(15.0, -3.0))], [(0, 0.7, r(15.0, -3.0))]);
        let ap = acc.ap(0.5, Interpolation::AllPoints);
        assert_eq!(ap[1], None);
        assert!((ap[0].unwrap() - 1.0).abs() < 1e-6, "{ap:?}");

        // A confident false positive first, one miss: precision 0, 1/2, 2/3 at recall 0, 1/3, 2/3.
        let mut acc = ApAccumulator::new(1);
        acc.add_frame(
            [(0, r(10.0, 0.0)), (0, r(20.0, 5.0)), (0, r(30.0, 5.0))],
            [
                (0, 0.95, r(10.0, 20.0)),
                (0, 0.9, r(10.0, 0.0)),
                (0, 0.8, r(20.0, 5.0)),
            ],
        );
        let all = acc.ap(0.5, Interpolation::AllPoints)[0].unwrap();
        assert!(
            (all - (1.0 / 3.0) * (2.0 / 3.0) * 2.0).abs() < 1e-5,
            "{all}"
        );
        let eleven = acc.ap(0.5, Interpolation::ElevenPoint)[0].unwrap();
        // Recall levels 0..0.6 (7 of 11) see precision 2/3; 0.7.. none.
        assert!((eleven - 7.0 * (2.0 / 3.0) / 11.0).abs() < 1e-5, "{eleven}");
    }

    #[test]
    fn duplicates_and_wrong_class_are_false_positives() {
        let mut acc = ApAccumulator::new(2);
        acc.add_frame(
            [(0, r(10.0, 0.0))],
            [
                (0, 0.9, r(10.0, 0.0)),
                (0, 0.8, r(10.0, 0.0)),
                (1, 0.99, r(10.0, 0.0)),
            ],
        );
        let ap = acc.ap(0.5, Interpolation::AllPoints);
        assert!((ap[0].unwrap() - 1.0).abs() < 1e-6);
        assert_eq!(ap[1], None);
        assert_eq!(mean_ap(&ap), Some(1.0));
        // Nothing detected.
        let mut acc = ApAccumulator::new(1);
        acc.add_frame([(0, r(10.0, 0.0))], []);
        assert_eq!(acc.ap(0.5, Interpolation::AllPoints), vec![Some(0.0)]);
    }
}
