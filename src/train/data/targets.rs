//! Dense per-head training targets: best-anchor assignment over both heads, encoding with
//! [`erpn::encode_box`] (the decoder's own inverse), objectness / ignore masks.

use crate::erpn;
use crate::geometry::RotRect;
use crate::model::{Anchor, ModelMeta};

/// One ground-truth box in the LiDAR frame with its class index (into `meta.classes`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct GtBox {
    /// Class index in logit order.
    pub class: usize,
    /// BEV footprint, LiDAR frame.
    pub rect: RotRect,
}

/// Host-side dense targets of one head for a whole batch. Layouts are row-major:
/// masks `[B, A, h, w]`, `boxes` `[B, A, 6, h, w]`, `class_onehot` `[B, A, C, h, w]`.
#[derive(Debug, Clone, PartialEq)]
pub struct HeadBatch {
    /// Batch size B.
    pub batch: usize,
    /// Anchors A of this head.
    pub anchors: usize,
    /// Grid rows h.
    pub h: usize,
    /// Grid columns w.
    pub w: usize,
    /// Classes C.
    pub classes: usize,
    /// 1 at the responsible anchor cell of each box.
    pub obj: Vec<f32>,
    /// 1 where the no-object confidence term applies (not an object, not ignored).
    pub noobj: Vec<f32>,
    /// `t_x, t_y` (σ-space, [0, 1)), `t_w, t_l`, `sin ψ`, `cos ψ`.
    pub boxes: Vec<f32>,
    /// One-hot class at object cells.
    pub class_onehot: Vec<f32>,
}

impl HeadBatch {
    /// All-zero targets (no object, and `noobj` zero too: call [`Self::reset_item`]).
    pub fn zeros(batch: usize, anchors: usize, h: usize, w: usize, classes: usize) -> Self {
        let cells = batch * anchors * h * w;
        Self {
            batch,
            anchors,
            h,
            w,
            classes,
            obj: vec![0.0; cells],
            noobj: vec![0.0; cells],
            boxes: vec![0.0; cells * 6],
            class_onehot: vec![0.0; cells * classes],
        }
    }

    /// Empty targets for `batch` items of head `head` of `meta` (`noobj` all 1).
    pub fn for_head(meta: &ModelMeta, head: usize, batch: usize) -> Self {
        let spec = &meta.heads[head];
        let mut t = Self::zeros(
            batch,
            spec.anchors.len(),
            meta.bev.rows / spec.stride,
            meta.bev.cols / spec.stride,
            meta.classes.len(),
        );
        t.noobj.fill(1.0);
        t
    }

    /// Index of mask cell `(b, a, i, j)`.
    pub fn cell(&self, b: usize, a: usize, i: usize, j: usize) -> usize {
        ((b * self.anchors + a) * self.h + i) * self.w + j
    }

    /// Index of field `k` of `nk` fields at `(b, a, i, j)` in a `[B, A, nk, h, w]` array.
    pub fn field(&self, b: usize, a: usize, k: usize, i: usize, j: usize, nk: usize) -> usize {
        (((b * self.anchors + a) * nk + k) * self.h + i) * self.w + j
    }

    /// Number of object cells.
    pub fn objects(&self) -> usize {
        self.obj.iter().filter(|&&v| v > 0.0).count()
    }
}

/// IoU of an anchor and a box size when both are centred together with the same heading
/// (the anchor's `l` along the box's `l`).
pub fn size_iou(anchor: &Anchor, w: f32, l: f32) -> f32 {
    let inter = anchor.w.min(w).max(0.0) * anchor.l.min(l).max(0.0);
    let union = anchor.w * anchor.l + w * l - inter;
    if union > 0.0 { inter / union } else { 0.0 }
}

/// The `(head, anchor, iou)` over all heads whose anchor best fits a `w × l` box.
pub fn best_anchor(meta: &ModelMeta, w: f32, l: f32) -> Option<(usize, usize, f32)> {
    let mut best: Option<(usize, usize, f32)> = None;
    for (h, head) in meta.heads.iter().enumerate() {
        for (a, anchor) in head.anchors.iter().enumerate() {
            let iou = size_iou(anchor, w, l);
            if best.is_none_or(|(_, _, b)| iou > b) {
                best = Some((h, a, iou));
            }
        }
    }
    best
}

/// Every `(head, anchor, iou)` for a `w × l` box, best fitting first (ties keep the
/// heads' order).
pub fn ranked_anchors(meta: &ModelMeta, w: f32, l: f32) -> Vec<(usize, usize, f32)> {
    let mut all: Vec<(usize, usize, f32)> = meta
        .heads
        .iter()
        .enumerate()
        .flat_map(|(h, head)| {
            head.anchors
                .iter()
                .enumerate()
                .map(move |(a, anchor)| (h, a, size_iou(anchor, w, l)))
        })
        .collect();
    all.sort_by(|x, y| y.2.total_cmp(&x.2));
    all
}

/// Writes the targets of batch item `item` for `boxes` into `heads` (one per `meta.heads`,
/// from [`HeadBatch::for_head`]). Each box goes to its best anchor over all heads; when
/// an earlier box of the same frame already holds that anchor at that cell (two
/// pedestrians side by side), it takes the next best free one, so no box overwrites
/// another. Other anchors whose size IoU exceeds `ignore_iou` (when `Some`) are excluded
/// from the no-object term at the box's cell. Returns how many boxes got a target (the
/// rest fall outside the grid or find no free anchor).
pub fn write_targets(
    meta: &ModelMeta,
    boxes: &[GtBox],
    ignore_iou: Option<f32>,
    heads: &mut [HeadBatch],
    item: usize,
) -> usize {
    let mut written = 0;
    for gt in boxes {
        if gt.class >= meta.classes.len() {
            continue;
        }
        let ranked = ranked_anchors(meta, gt.rect.w, gt.rect.l);
        let Some((bh, ba, c)) = ranked.iter().find_map(|&(h, a, _)| {
            let c = erpn::encode_box(meta, h, a, &gt.rect)?;
            let t = &heads[h];
            (t.obj[t.cell(item, a, c.i, c.j)] == 0.0).then_some((h, a, c))
        }) else {
            continue;
        };
        if let Some(thr) = ignore_iou {
            for &(h, a, iou) in &ranked {
                if (h, a) == (bh, ba) || iou <= thr {
                    continue;
                }
                if let Some(c) = erpn::encode_box(meta, h, a, &gt.rect) {
                    let t = &mut heads[h];
                    let idx = t.cell(item, a, c.i, c.j);
                    t.noobj[idx] = 0.0;
                }
            }
        }
        let t = &mut heads[bh];
        let idx = t.cell(item, ba, c.i, c.j);
        t.obj[idx] = 1.0;
        t.noobj[idx] = 0.0;
        for (k, v) in [c.tx, c.ty, c.tw, c.tl, c.t_im, c.t_re]
            .into_iter()
            .enumerate()
        {
            let f = t.field(item, ba, k, c.i, c.j, 6);
            t.boxes[f] = v;
        }
        for k in 0..t.classes {
            let f = t.field(item, ba, k, c.i, c.j, t.classes);
            t.class_onehot[f] = if k == gt.class { 1.0 } else { 0.0 };
        }
        written += 1;
    }
    written
}

/// Clears the no-object term of batch item `item` where the sample's labels say nothing:
/// head cells whose centre lies outside the labelled area ([`Sample::labelled_at`], the
/// camera's view on real frames) or inside a `DontCare` footprint (grown by half a
/// cell). Object cells keep their targets. Returns the cells cleared, over all heads.
///
/// [`Sample::labelled_at`]: super::Sample::labelled_at
pub fn mask_unlabelled(
    meta: &ModelMeta,
    sample: &super::Sample,
    heads: &mut [HeadBatch],
    item: usize,
) -> usize {
    if sample.fov.is_none() && sample.ignore.is_empty() {
        return 0;
    }
    let r = &meta.bev.region;
    let (res_x, res_y) = (meta.bev.res_x(), meta.bev.res_y());
    let mut cleared = 0;
    for (h, spec) in meta.heads.iter().enumerate() {
        let t = &mut heads[h];
        let (sx, sy) = (res_x * spec.stride as f32, res_y * spec.stride as f32);
        let margin = 0.5 * sx.max(sy);
        for i in 0..t.h {
            let x = r.x_max - (i as f32 + 0.5) * sx;
            for j in 0..t.w {
                let y = r.y_max - (j as f32 + 0.5) * sy;
                let unlabelled = !sample.labelled_at(x, y)
                    || sample.ignore.iter().any(|d| d.contains(x, y, margin));
                if !unlabelled {
                    continue;
                }
                for a in 0..t.anchors {
                    let idx = t.cell(item, a, i, j);
                    if t.obj[idx] == 0.0 && t.noobj[idx] != 0.0 {
                        t.noobj[idx] = 0.0;
                        cleared += 1;
                    }
                }
            }
        }
    }
    cleared
}
