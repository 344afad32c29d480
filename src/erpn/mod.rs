//! Euler Region Proposal: raw head tensors → rotated BEV boxes → rotated NMS per
//! class → 3D boxes (thesis eq. 3.6–3.10), and the inverse encoding the trainer uses
//! for its targets.
//!
//! Channel layout (binding, see `model.rs`): a head output is `[A·(7+C), h, w]` per
//! batch item; anchor `a`, field `k` sits at channel `a·(7+C)+k` with `k` = 0 `t_x`
//! (along columns, `u`), 1 `t_y` (along rows, `v`), 2 `t_w`, 3 `t_l`, 4 `t_im`,
//! 5 `t_re`, 6 objectness, 7.. class logits. For head cell `(i, j)` (row, column):
//!
//! - `u = (σ(t_x) + j)·stride`, `v = (σ(t_y) + i)·stride` BEV pixels, → `(x, y)` by
//!   [`BevSpec::from_pixel`](crate::model::BevSpec::from_pixel);
//! - `w = anchor.w·e^{t_w}`, `l = anchor.l·e^{t_l}` metres;
//! - `yaw = atan2(t_im, t_re)` in the LiDAR frame, normalised to `(-π, π]`;
//! - `score = σ(conf)·max softmax(class logits)`.
//!
//! Decoding is threshold first: a cell/anchor whose `σ(conf)` is below the score
//! threshold is skipped before any other value of it is read, so the cost is one
//! pass over the objectness planes plus the work for the few candidates.

use crate::geometry::{Box3d, RotRect, iou_bev, normalize_angle};
use crate::kitti::{Calib, box_to_label};
use crate::model::{BOX_FIELDS, ModelMeta, Thresholds};
use ndarray::{ArrayView2, ArrayView3, Axis, s};
use serde::{Deserialize, Serialize};

#[cfg(test)]
mod tests;

/// One head's output for one batch item: `[A·(7+C) channels, h, w]` (any layout).
pub type HeadView<'a> = ArrayView3<'a, f32>;

/// A decoded BEV box.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Detection {
    /// Class index into `meta.classes`.
    pub class: usize,
    /// `σ(conf)·p(class)`.
    pub score: f32,
    /// The box, LiDAR frame.
    pub rect: RotRect,
}

/// A 3D detection in the LiDAR frame (x forward, y left, z up, metres; yaw
/// counter-clockwise from +x): a class, a score and a [`Box3d`], whose `z` (the box
/// centre) and `h` come from the class's [`ClassSpec`](crate::model::ClassSpec). On the
/// wire the box's fields sit beside `class` and `score`:
/// `{"class", "score", "x", "y", "z", "l", "w", "h", "yaw"}`.
#[derive(utoipa::ToSchema)]
#[schema(as = Detection)]
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Detection3d {
    /// Class name.
    pub class: String,
    /// Score in `[0, 1]`.
    pub score: f32,
    /// The box; its heading lies in `(-π, π]`.
    #[serde(flatten)]
    #[schema(inline)]
    pub box3d: Box3d,
}

impl Detection3d {
    /// A detection of `class` with `score` at box `b`.
    pub fn from_box3d(class: String, score: f32, b: &Box3d) -> Self {
        Detection3d {
            class,
            score,
            box3d: *b,
        }
    }
}

/// A training target: the head cell that owns a box and the regression values for
/// one anchor.
///
/// `tx`, `ty` are the **sigmoid-space** offsets of the centre inside the cell, in
/// `[0, 1)`: the target for `σ(t_x)` and `σ(t_y)`, not for the raw `t_x`, `t_y`
/// (whose target would be `logit(tx)`, infinite at 0). `tw = ln(w / anchor.w)`,
/// `tl = ln(l / anchor.l)` are raw-space targets for `t_w`, `t_l`;
/// `t_im = sin yaw`, `t_re = cos yaw`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct TargetCell {
    /// Head row.
    pub i: usize,
    /// Head column.
    pub j: usize,
    /// Target for `σ(t_x)` (along columns), `[0, 1)`.
    pub tx: f32,
    /// Target for `σ(t_y)` (along rows), `[0, 1)`.
    pub ty: f32,
    /// Target for `t_w`.
    pub tw: f32,
    /// Target for `t_l`.
    pub tl: f32,
    /// Target for `t_im`.
    pub t_im: f32,
    /// Target for `t_re`.
    pub t_re: f32,
}

/// A head tensor whose shape disagrees with the metadata.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ErpnError {
    /// Fewer or more head views than `meta.heads`.
    #[error("got {got} head tensors, the model has {want} heads")]
    HeadCount {
        /// Views given.
        got: usize,
        /// Heads in the metadata.
        want: usize,
    },
    /// One view's shape is wrong.
    #[error("head `{head}`: {reason}")]
    Shape {
        /// The head's output name.
        head: String,
        /// What is wrong.
        reason: String,
    },
}

/// Logistic sigmoid.
#[inline]
pub fn sigmoid(x: f32) -> f32 {
    1.0 / (1.0 + (-x).exp())
}

/// Checks that `heads` match `meta.heads` one for one: `A·(7+C)` channels and
/// `rows/stride × cols/stride` cells.
pub fn check_heads(meta: &ModelMeta, heads: &[HeadView]) -> Result<(), ErpnError> {
    if heads.len() != meta.heads.len() {
        return Err(ErpnError::HeadCount {
            got: heads.len(),
            want: meta.heads.len(),
        });
    }
    for (spec, view) in meta.heads.iter().zip(heads) {
        let bad = |reason: String| {
            Err(ErpnError::Shape {
                head: spec.output.clone(),
                reason,
            })
        };
        let channels = spec.channels(meta.classes.len());
        let (h, w) = (meta.bev.rows / spec.stride, meta.bev.cols / spec.stride);
        let (got_c, got_h, got_w) = view.dim();
        if got_c != channels {
            return bad(format!("{got_c} channels, expected {channels}"));
        }
        if (got_h, got_w) != (h, w) {
            return bad(format!("{got_h}x{got_w} cells, expected {h}x{w}"));
        }
    }
    Ok(())
}

/// Decodes every cell/anchor with score ≥ `score`, whatever its class (heads in
/// `meta.heads` order); [`decode_per_class`] with the same threshold for every class.
pub fn decode(meta: &ModelMeta, heads: &[HeadView], score: f32) -> Vec<Detection> {
    decode_per_class(meta, heads, &vec![score; meta.classes.len()])
}

/// Decodes every cell/anchor whose score reaches its best class's threshold
/// `class_score[class]` (heads in `meta.heads` order; the serving thresholds are
/// [`ModelMeta::class_score`]).
///
/// Threshold first: `σ(conf)` is computed and compared before anything else of the
/// cell is read; then the class softmax, the score check, and the box. Candidates
/// with a non-finite value are dropped, so the output never holds NaN. A head view
/// whose shape is inconsistent (see [`check_heads`]) is skipped, as are views beyond
/// `meta.heads`.
pub fn decode_per_class(
    meta: &ModelMeta,
    heads: &[HeadView],
    class_score: &[f32],
) -> Vec<Detection> {
    let classes = meta.classes.len();
    // The lowest threshold screens on σ(conf) before the class is known.
    let score = class_score.iter().copied().reduce(f32::min).unwrap_or(1.0);
    let min_of = |k: usize| class_score.get(k).copied().unwrap_or(score);
    let fields = BOX_FIELDS + classes;
    let mut out = Vec::new();
    for (spec, view) in meta.heads.iter().zip(heads) {
        if classes == 0 || view.len_of(Axis(0)) != spec.channels(classes) {
            continue;
        }
        let stride = spec.stride as f32;
        for (a, anchor) in spec.anchors.iter().enumerate() {
            // This anchor's planes, one `[h, w]` view a field: field k of cell (i, j) is
            // `planes[k][[i, j]]`.
            let anchor_view = view.slice(s![a * fields..(a + 1) * fields, .., ..]);
            let planes: Vec<ArrayView2<f32>> = anchor_view.outer_iter().collect();
            let at = |k: usize, cell: (usize, usize)| planes[k][cell];
            // Row by row: each row of the objectness plane is a contiguous run.
            for (cell, &c) in planes[6]
                .outer_iter()
                .enumerate()
                .flat_map(|(i, row)| row.into_iter().enumerate().map(move |(j, c)| ((i, j), c)))
            {
                let obj = sigmoid(c);
                if obj.is_nan() || obj < score {
                    continue;
                }
                // Softmax over the class logits: p(max) = 1 / Σ e^{l_k - l_max}.
                let mut best = 0;
                let mut max = f32::NEG_INFINITY;
                for k in 0..classes {
                    let v = at(BOX_FIELDS + k, cell);
                    if v > max {
                        max = v;
                        best = k;
                    }
                }
                if !max.is_finite() {
                    continue;
                }
                let sum: f32 = (0..classes)
                    .map(|k| (at(BOX_FIELDS + k, cell) - max).exp())
                    .sum();
                let s = obj / sum;
                if s.is_nan() || s < min_of(best) {
                    continue;
                }
                let (i, j) = cell;
                let u = (sigmoid(at(0, cell)) + j as f32) * stride;
                let v = (sigmoid(at(1, cell)) + i as f32) * stride;
                let (x, y) = meta.bev.from_pixel(u, v);
                let w = anchor.w * at(2, cell).exp();
                let l = anchor.l * at(3, cell).exp();
                let yaw = normalize_angle(at(4, cell).atan2(at(5, cell)));
                let rect = RotRect { x, y, l, w, yaw };
                if rect.is_valid() && s.is_finite() {
                    out.push(Detection {
                        class: best,
                        score: s,
                        rect,
                    });
                }
            }
        }
    }
    out
}

/// Rotated NMS per class: best score first, a box is dropped when its BEV IoU with
/// an already kept box of the same class exceeds `iou`; at most `max` boxes, sorted
/// by descending score. Boxes of different classes never suppress each other. Only the
/// `top_k` best-scoring candidates are looked at (selected in linear time), so the work
/// is at most `top_k · max` IoUs whatever the score threshold let through.
pub fn nms(mut dets: Vec<Detection>, iou: f32, max: usize, top_k: usize) -> Vec<Detection> {
    let best_first = |a: &Detection, b: &Detection| b.score.total_cmp(&a.score);
    if dets.len() > top_k {
        if top_k == 0 {
            return Vec::new();
        }
        dets.select_nth_unstable_by(top_k - 1, best_first);
        dets.truncate(top_k);
    }
    dets.sort_by(best_first);
    let mut kept: Vec<Detection> = Vec::with_capacity(max.min(dets.len()));
    for d in dets {
        if kept.len() >= max {
            break;
        }
        let suppressed = kept
            .iter()
            .any(|k| k.class == d.class && iou_bev(&k.rect, &d.rect) > iou);
        if !suppressed {
            kept.push(d);
        }
    }
    kept
}

/// Lifts a BEV detection to 3D with its class's fixed height and centre z. A class
/// index outside `meta.classes` (never produced by [`decode`]) gives the name
/// `class<N>`, z 0 and h 0.
pub fn lift(meta: &ModelMeta, det: &Detection) -> Detection3d {
    let (class, z, h) = match meta.classes.get(det.class) {
        Some(c) => (c.name.clone(), c.z_center, c.height),
        None => (format!("class{}", det.class), 0.0, 0.0),
    };
    let r = det.rect;
    let box3d = Box3d {
        x: r.x,
        y: r.y,
        z,
        l: r.l,
        w: r.w,
        h,
        yaw: r.yaw,
    };
    Detection3d::from_box3d(class, det.score, &box3d)
}

/// decode → nms → lift.
pub fn postprocess(meta: &ModelMeta, heads: &[HeadView], params: &Thresholds) -> Vec<Detection3d> {
    let class_score: Vec<f32> = (0..meta.classes.len())
        .map(|k| meta.class_score(k, params))
        .collect();
    let dets = decode_per_class(meta, heads, &class_score);
    nms(
        dets,
        params.nms_iou,
        params.max_detections,
        params.pre_nms_top_k,
    )
    .iter()
    .map(|d| lift(meta, d))
    .collect()
}

/// The trainer's target for a box on head `head` with anchor `anchor` (the inverse
/// of [`decode`]; see [`TargetCell`] for what each value is). `None` when the centre
/// falls outside the head's grid, the indices are out of range, or the box is
/// degenerate.
pub fn encode_box(
    meta: &ModelMeta,
    head: usize,
    anchor: usize,
    rect: &RotRect,
) -> Option<TargetCell> {
    let spec = meta.heads.get(head)?;
    let a = spec.anchors.get(anchor)?;
    if !rect.is_valid() || spec.stride == 0 {
        return None;
    }
    let (h, w) = (meta.bev.rows / spec.stride, meta.bev.cols / spec.stride);
    let (u, v) = meta.bev.to_pixel(rect.x, rect.y);
    let (gu, gv) = (u / spec.stride as f32, v / spec.stride as f32);
    if !(gu >= 0.0 && gv >= 0.0 && gu < w as f32 && gv < h as f32) {
        return None;
    }
    let (j, i) = (gu.floor(), gv.floor());
    let (s, c) = rect.yaw.sin_cos();
    Some(TargetCell {
        i: (i as usize).min(h - 1),
        j: (j as usize).min(w - 1),
        tx: (gu - j).clamp(0.0, 1.0 - f32::EPSILON),
        ty: (gv - i).clamp(0.0, 1.0 - f32::EPSILON),
        tw: (rect.w / a.w).ln(),
        tl: (rect.l / a.l).ln(),
        t_im: s,
        t_re: c,
    })
}

/// KITTI label lines (with scores, one a line, each ending in `\n`) for detections,
/// in the rectified camera frame of `calib`; `image_size` is `(width, height)` of
/// image_2, for the 2D boxes. See [`box_to_label`].
pub fn kitti_lines(dets: &[Detection3d], calib: &Calib, image_size: (u32, u32)) -> String {
    let mut out = String::new();
    for d in dets {
        let label = box_to_label(&d.box3d, &d.class, Some(d.score), calib, image_size);
        out.push_str(&label.to_line());
        out.push('\n');
    }
    out
}
