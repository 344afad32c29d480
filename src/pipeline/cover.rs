//! The views of a cover (see [`crate::mount::cover`]) through the pipeline's two halves:
//! one batch item a view before the backend ([`encode_views`]), and after it the views'
//! boxes turned back into the sensor frame and merged into one set ([`merge_views`]).
//!
//! The merge is rotated NMS per class over the boxes of every view, with one rule more
//! for the seam between the views (the line x = 0, where the region ahead meets the turned
//! one): an object that straddles it is seen in part by each view, as two boxes that may
//! overlap too little for the IoU threshold. Two boxes of the same class from different
//! views whose footprints both reach into the seam band ([`SEAM_BAND_M`] either side of
//! x = 0) and overlap at all are one object: the better-scoring box is kept. So a car
//! crossing behind the sensor has one box in every rotation, and one track.
//!
//! `front` takes none of this: it encodes and decodes exactly as before.

use crate::bev::{BevEncoder, BevStats, BevTensor};
use crate::engine::{EngineError, HeadOutput};
use crate::erpn::{self, Detection, Detection3d};
use crate::geometry::{RotRect, intersection_area, iou_bev};
use crate::model::{ModelMeta, Thresholds};
use crate::mount::{Cover, View};
use crate::pointcloud::Point;

/// Half-width of the seam band, metres: a box whose footprint comes within this of x = 0
/// lies on the seam between the views ahead and behind.
pub const SEAM_BAND_M: f32 = 1.0;

/// BEV-encodes the views of `cover` of `points` into `buf` with `encoder`, one batch item
/// a view in [`Cover::views`] order (`front`: `buf` becomes a one-frame tensor, encoded as
/// [`BevEncoder::encode`] does). `scratch` holds the turned points between frames.
/// Returns the points encoded, summed over the views.
pub(super) fn encode_views(
    encoder: &mut BevEncoder,
    points: &[Point],
    cover: Cover,
    scratch: &mut Vec<Point>,
    buf: &mut BevTensor,
) -> BevStats {
    match cover {
        Cover::Front => encoder.encode(points, buf),
        Cover::Surround => {
            View::Behind.turn_points(points, scratch);
            let stats = encoder.encode_batch(&[points, scratch.as_slice()], buf);
            BevStats {
                in_region: stats.iter().map(|s| s.in_region).sum(),
            }
        }
    }
}

/// Decodes the views of `cover` from batch items `first..first + views` of `heads` and
/// merges them into the sensor frame's detections (threshold, rotated NMS per class across
/// the seam, 3D lift). `front` is [`erpn::postprocess`] of item `first`. An item the
/// heads do not hold is an [`EngineError::Inference`].
pub(super) fn decode_views(
    meta: &ModelMeta,
    heads: &[HeadOutput],
    first: usize,
    cover: Cover,
    params: &Thresholds,
) -> Result<Vec<Detection3d>, EngineError> {
    let item = |b: usize| {
        crate::engine::views(heads, b).ok_or_else(|| {
            EngineError::Inference(format!("the backend answered no batch item {b}"))
        })
    };
    if cover == Cover::Front {
        return Ok(erpn::postprocess(meta, &item(first)?, params));
    }
    let class_score: Vec<f32> = (0..meta.classes.len())
        .map(|k| meta.class_score(k, params))
        .collect();
    let mut seen = Vec::new();
    for (k, &view) in cover.views().iter().enumerate() {
        let dets = erpn::decode_per_class(meta, &item(first + k)?, &class_score);
        seen.push((view, dets));
    }
    Ok(merge_views(seen, params)
        .iter()
        .map(|d| erpn::lift(meta, d))
        .collect())
}

/// A candidate of the merge: a box in the sensor frame and the view that saw it.
struct Candidate {
    view: View,
    det: Detection,
}

/// Whether a footprint reaches into the seam band about x = 0.
fn on_seam(r: &RotRect) -> bool {
    let xs = r.corners().map(|c| c[0]);
    let lo = xs.iter().copied().fold(f32::INFINITY, f32::min);
    let hi = xs.iter().copied().fold(f32::NEG_INFINITY, f32::max);
    lo <= SEAM_BAND_M && hi >= -SEAM_BAND_M
}

/// The boxes each view found (in that view's frame), turned into the sensor frame and
/// merged: best score first, a box is dropped when a kept box of its class overlaps it by
/// more than `params.nms_iou` IoU, or when both come from different views, lie on the
/// seam and overlap at all. At most `params.max_detections` boxes, by descending score;
/// only the `params.pre_nms_top_k` best of each view are looked at.
pub fn merge_views(views: Vec<(View, Vec<Detection>)>, params: &Thresholds) -> Vec<Detection> {
    let best_first = |a: &Candidate, b: &Candidate| b.det.score.total_cmp(&a.det.score);
    let mut all: Vec<Candidate> = Vec::new();
    for (view, dets) in views {
        let mut these: Vec<Candidate> = dets
            .into_iter()
            .map(|d| Candidate {
                view,
                det: Detection {
                    rect: view.rect_to_sensor(&d.rect),
                    ..d
                },
            })
            .collect();
        let top_k = params.pre_nms_top_k;
        if these.len() > top_k {
            if top_k == 0 {
                continue;
            }
            these.select_nth_unstable_by(top_k - 1, best_first);
            these.truncate(top_k);
        }
        all.extend(these);
    }
    all.sort_by(best_first);
    let mut kept: Vec<Candidate> = Vec::new();
    for c in all {
        if kept.len() >= params.max_detections {
            break;
        }
        let same_object = |k: &Candidate| {
            k.det.class == c.det.class
                && (iou_bev(&k.det.rect, &c.det.rect) > params.nms_iou
                    || (k.view != c.view
                        && on_seam(&k.det.rect)
                        && on_seam(&c.det.rect)
                        && intersection_area(&k.det.rect, &c.det.rect) > 0.0))
        };
        if !kept.iter().any(same_object) {
            kept.push(c);
        }
    }
    kept.into_iter().map(|c| c.det).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn params() -> Thresholds {
        Thresholds {
            score: 0.5,
            nms_iou: 0.3,
            max_detections: 50,
            pre_nms_top_k: 100,
            per_class: false,
        }
    }

    fn car(x: f32, y: f32, yaw: f32, score: f32) -> Detection {
        Detection {
            class: 0,
            score,
            rect: RotRect {
                x,
                y,
                l: 3.9,
                w: 1.6,
                yaw,
            },
        }
    }

    #[test]
    fn boxes_behind_turn_back_and_the_views_stay_apart_off_the_seam() {
        // Ahead: a car at (10, 2); behind, seen at (10, 2) in the turned view: (−10, −2).
        let out = merge_views(
            vec![
                (View::Ahead, vec![car(10.0, 2.0, 0.2, 0.9)]),
                (View::Behind, vec![car(10.0, 2.0, 0.2, 0.8)]),
            ],
            &params(),
        );
        assert_eq!(out.len(), 2, "{out:?}");
        let back = out[1].rect;
        assert_eq!((back.x, back.y), (-10.0, -2.0));
        assert!((back.yaw - (0.2 - std::f32::consts::PI)).abs() < 1e-6);
    }

    #[test]
    fn a_car_on_the_seam_keeps_one_box() {
        // A car 6 m long across x = 0 along +x: the view ahead sees its front half centred
        // at x = 1.5, the view behind its back half, which turns back to x = −1.5 (heading
        // π). Their IoU (0.13) is under the NMS threshold: only the seam rule merges them.
        let ahead = car(1.5, 5.0, 0.0, 0.9);
        let behind_seen = car(1.5, -5.0, 0.0, 0.7);
        let turned = View::Behind.rect_to_sensor(&behind_seen.rect);
        assert!(iou_bev(&ahead.rect, &turned) < 0.3);
        let out = merge_views(
            vec![
                (View::Ahead, vec![ahead]),
                (View::Behind, vec![behind_seen]),
            ],
            &params(),
        );
        assert_eq!(out.len(), 1, "{out:?}");
        assert_eq!(out[0].score, 0.9);
        // Another class at the same place is another object.
        let mut ped = behind_seen;
        ped.class = 1;
        let out = merge_views(
            vec![(View::Ahead, vec![ahead]), (View::Behind, vec![ped])],
            &params(),
        );
        assert_eq!(out.len(), 2);
        // Two cars side by side on the seam (lanes 3.5 m apart) do not touch: both stay.
        let out = merge_views(
            vec![
                (View::Ahead, vec![car(1.5, 5.0, 0.0, 0.9)]),
                (View::Behind, vec![car(1.5, -8.5, 0.0, 0.8)]),
            ],
            &params(),
        );
        assert_eq!(out.len(), 2, "{out:?}");
        // Within one view the ordinary IoU rule holds: two touching boxes stay.
        let out = merge_views(
            vec![(
                View::Ahead,
                vec![car(1.5, 5.0, 0.0, 0.9), car(4.5, 5.0, 0.0, 0.8)],
            )],
            &params(),
        );
        assert_eq!(out.len(), 2);
    }

    #[test]
    fn the_limits_hold_across_views() {
        let mut p = params();
        p.max_detections = 3;
        let row = |n: usize| {
            (0..n)
                .map(|i| car(5.0 + 6.0 * i as f32, 20.0, 0.0, 0.9))
                .collect()
        };
        let out = merge_views(vec![(View::Ahead, row(4)), (View::Behind, row(4))], &p);
        assert_eq!(out.len(), 3);
        p.max_detections = 50;
        p.pre_nms_top_k = 2;
        let out = merge_views(vec![(View::Ahead, row(4)), (View::Behind, row(4))], &p);
        assert_eq!(out.len(), 4, "two a view");
    }
}
