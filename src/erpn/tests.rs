//! Decoder, NMS and target-encoding tests on hand-made head tensors.

use super::*;
use crate::model::{
    Anchor, BevSpec, ClassSpec, DEFAULT_PRE_NMS_TOP_K, HeadSpec, Provenance, Region,
    SCHEMA_VERSION, Thresholds,
};
use std::f32::consts::{FRAC_PI_2, PI};

/// 64×128 grid over x ∈ [0, 40], y ∈ [−40, 40] (0.625 m per cell), KITTI classes;
/// head 0 stride 8 (8×16 cells, 2 anchors), head 1 stride 16 (4×8 cells, 1 anchor).
fn meta() -> ModelMeta {
    ModelMeta {
        schema: SCHEMA_VERSION,
        name: "test".into(),
        version: "0".into(),
        bev: BevSpec::new(Region::THESIS, 64, 128),
        classes: ClassSpec::kitti(),
        heads: vec![
            HeadSpec {
                output: "head8".into(),
                stride: 8,
                anchors: vec![Anchor { w: 1.6, l: 3.9 }, Anchor { w: 0.6, l: 0.8 }],
            },
            HeadSpec {
                output: "head16".into(),
                stride: 16,
                anchors: vec![Anchor { w: 1.6, l: 3.9 }],
            },
        ],
        defaults: Thresholds {
            score: 0.5,
            nms_iou: 0.3,
            max_detections: 50,
            pre_nms_top_k: DEFAULT_PRE_NMS_TOP_K,
            per_class: true,
        },
        provenance: Provenance::default(),
        quantization: None,
    }
}

/// (head, anchor, row, column) of one cell/anchor.
type At = (usize, usize, usize, usize);

/// Head tensors with every objectness at −20 (σ ≈ 2e−9) and everything else 0.
struct Heads {
    fields: usize,
    bufs: Vec<Vec<f32>>,
    shapes: Vec<(usize, usize, usize)>,
}

impl Heads {
    fn new(m: &ModelMeta) -> Heads {
        let c = m.classes.len();
        let mut bufs = Vec::new();
        let mut shapes = Vec::new();
        for h in &m.heads {
            let shape = (h.channels(c), m.bev.rows / h.stride, m.bev.cols / h.stride);
            let plane = shape.1 * shape.2;
            let mut buf = vec![0.0; shape.0 * plane];
            for a in 0..h.anchors.len() {
                let ch = a * (BOX_FIELDS + c) + 6;
                buf[ch * plane..(ch + 1) * plane].fill(-20.0);
            }
            bufs.push(buf);
            shapes.push(shape);
        }
        Heads {
            fields: BOX_FIELDS + c,
            bufs,
            shapes,
        }
    }

    /// Sets field `k` of anchor `a` at cell `(i, j)` of head `head`.
    fn set(&mut self, (head, a, i, j): At, k: usize, v: f32) {
        let (_, h, w) = self.shapes[head];
        let ch = a * self.fields + k;
        self.bufs[head][ch * h * w + i * w + j] = v;
    }

    /// Writes a whole cell: raw t_x..t_re, objectness logit, class logits.
    fn cell(&mut self, at: At, t: [f32; 6], conf: f32, logits: &[f32]) {
        for (k, v) in t.iter().enumerate() {
            self.set(at, k, *v);
        }
        self.set(at, 6, conf);
        for (k, v) in logits.iter().enumerate() {
            self.set(at, BOX_FIELDS + k, *v);
        }
    }

    /// Writes the encoding of `rect` as a confident detection of `class`.
    fn put(&mut self, m: &ModelMeta, head: usize, a: usize, rect: &RotRect, class: usize) {
        let t = encode_box(m, head, a, rect).expect("inside the grid");
        let mut logits = vec![-10.0; m.classes.len()];
        logits[class] = 10.0;
        self.cell(
            (head, a, t.i, t.j),
            [logit(t.tx), logit(t.ty), t.tw, t.tl, t.t_im, t.t_re],
            10.0,
            &logits,
        );
    }

    fn views(&self) -> Vec<HeadView<'_>> {
        self.bufs
            .iter()
            .zip(&self.shapes)
            .map(|(data, &shape)| HeadView::from_shape(shape, data).expect("consistent test heads"))
            .collect()
    }
}

fn logit(p: f32) -> f32 {
    let p = p.clamp(1e-6, 1.0 - 1e-6);
    (p / (1.0 - p)).ln()
}

fn rect(x: f32, y: f32, l: f32, w: f32, yaw: f32) -> RotRect {
    RotRect { x, y, l, w, yaw }
}

fn assert_rect_close(got: &RotRect, want: &RotRect) {
    let ok = (got.x - want.x).abs() < 1e-3
        && (got.y - want.y).abs() < 1e-3
        && (got.l - want.l).abs() < 1e-4
        && (got.w - want.w).abs() < 1e-4
        && normalize_angle(got.yaw - want.yaw).abs() < 1e-4;
    assert!(ok, "got {got:?}, want {want:?}");
}

#[test]
fn encode_then_decode_gives_the_boxes_back() {
    let m = meta();
    let boxes = [
        (0, 0, rect(12.3, 4.56, 4.1, 1.7, 0.4), 0),
        (0, 1, rect(30.0, -17.0, 0.9, 0.7, -2.9), 1),
        (1, 0, rect(5.2, 25.0, 1.8, 0.6, PI), 2),
        // Exactly on a cell corner: σ(t) targets of 0.
        (0, 0, rect(35.0, 20.0, 3.9, 1.6, -FRAC_PI_2), 0),
        // Just short of a cell border: σ(t) targets near 1.
        (1, 0, rect(30.0001, -29.9999, 4.0, 1.7, 1.0), 0),
    ];
    let mut heads = Heads::new(&m);
    for (h, a, r, c) in &boxes {
        heads.put(&m, *h, *a, r, *c);
    }
    let mut dets = decode(&m, &heads.views(), 0.5);
    assert_eq!(dets.len(), boxes.len(), "{dets:?}");
    dets.sort_by(|a, b| a.rect.x.total_cmp(&b.rect.x));
    let mut want: Vec<_> = boxes.iter().map(|(_, _, r, c)| (*r, *c)).collect();
    want.sort_by(|a, b| a.0.x.total_cmp(&b.0.x));
    for (d, (r, c)) in dets.iter().zip(&want) {
        assert_rect_close(&d.rect, r);
        assert_eq!(d.class, *c);
        assert!(d.score > 0.99, "{d:?}");
    }
}

#[test]
fn encode_box_targets() {
    let m = meta();
    // Head 0: 5 m per cell in x (rows), 5 m per cell in y (columns).
    // x = 12.3 → v = (40 − 12.3)/0.625 = 44.32 px → 5.54 cells: i 5, ty 0.54.
    // y = 4.56 → u = (40 − 4.56)/0.625 = 56.704 px → 7.088 cells: j 7, tx 0.088.
    let t = encode_box(&m, 0, 0, &rect(12.3, 4.56, 3.9 * 2.0, 1.6, 0.5)).unwrap();
    assert_eq!((t.i, t.j), (5, 7));
    assert!(
        (t.ty - 0.54).abs() < 1e-4 && (t.tx - 0.088).abs() < 1e-4,
        "{t:?}"
    );
    assert!(
        (t.tl - 2f32.ln()).abs() < 1e-6 && t.tw.abs() < 1e-6,
        "{t:?}"
    );
    assert!((t.t_im - 0.5f32.sin()).abs() < 1e-6 && (t.t_re - 0.5f32.cos()).abs() < 1e-6);
    // Outside the grid, bad indices, degenerate boxes.
    assert!(encode_box(&m, 0, 0, &rect(-0.1, 0.0, 4.0, 1.6, 0.0)).is_none());
    // As for BEV cells, x_max and y_max are inside, x_min and y_min outside.
    assert!(encode_box(&m, 0, 0, &rect(0.0, 0.0, 4.0, 1.6, 0.0)).is_none());
    assert!(encode_box(&m, 0, 0, &rect(40.0, 40.0, 4.0, 1.6, 0.0)).is_some());
    assert!(encode_box(&m, 0, 0, &rect(10.0, 40.5, 4.0, 1.6, 0.0)).is_none());
    assert!(encode_box(&m, 0, 0, &rect(10.0, -40.0, 4.0, 1.6, 0.0)).is_none());
    assert!(encode_box(&m, 2, 0, &rect(10.0, 0.0, 4.0, 1.6, 0.0)).is_none());
    assert!(encode_box(&m, 1, 1, &rect(10.0, 0.0, 4.0, 1.6, 0.0)).is_none());
    assert!(encode_box(&m, 0, 0, &rect(10.0, 0.0, 0.0, 1.6, 0.0)).is_none());
    assert!(encode_box(&m, 0, 0, &rect(f32::NAN, 0.0, 4.0, 1.6, 0.0)).is_none());
    // The far-left, farthest-ahead corner belongs to cell (0, 0).
    let t = encode_box(&m, 0, 0, &rect(40.0 - 1e-3, 40.0 - 1e-3, 4.0, 1.6, 0.0)).unwrap();
    assert_eq!((t.i, t.j), (0, 0));
    assert!(t.tx < 1e-3 && t.ty < 1e-3);
}

#[test]
fn hand_computed_decode() {
    let m = meta();
    let mut heads = Heads::new(&m);
    // Head 0, anchor 1 (0.6 × 0.8), cell (2, 3): σ(0) = 0.5 → u = 3.5·8 = 28 px,
    // v = 2.5·8 = 20 px → x = 40 − 20·0.625 = 27.5, y = 40 − 28·0.625 = 22.5.
    // w = 0.6·e^{ln 2} = 1.2, l = 0.8·e^0 = 0.8, yaw = atan2(1, 1) = π/4.
    // score = σ(2)·softmax([1, 0, 0])[0] = 0.880797·(e/(e+2)) = 0.880797·0.576117.
    heads.cell(
        (0, 1, 2, 3),
        [0.0, 0.0, 2f32.ln(), 0.0, 1.0, 1.0],
        2.0,
        &[1.0, 0.0, 0.0],
    );
    let dets = decode(&m, &heads.views(), 0.3);
    assert_eq!(dets.len(), 1, "{dets:?}");
    let d = dets[0];
    assert_eq!(d.class, 0);
    assert!((d.score - 0.880797 * 0.576117).abs() < 1e-5, "{}", d.score);
    assert_rect_close(&d.rect, &rect(27.5, 22.5, 0.8, 1.2, PI / 4.0));
    // The score threshold applies to σ(conf)·p, not σ(conf) alone.
    assert!(decode(&m, &heads.views(), 0.6).is_empty());
}

#[test]
fn boxes_crossing_cell_borders() {
    let m = meta();
    let mut heads = Heads::new(&m);
    // Cell (2, 3) with σ(t_x), σ(t_y) ≈ 1 and cell (3, 4) with ≈ 0 name the same point,
    // the corner between them: u = 32 px, v = 24 px → x = 25, y = 20.
    heads.cell(
        (0, 0, 2, 3),
        [12.0, 12.0, 0.0, 0.0, 0.0, 1.0],
        5.0,
        &[5.0, 0.0, 0.0],
    );
    heads.cell(
        (0, 0, 3, 4),
        [-12.0, -12.0, 0.0, 0.0, 0.0, 1.0],
        4.0,
        &[5.0, 0.0, 0.0],
    );
    let dets = decode(&m, &heads.views(), 0.5);
    assert_eq!(dets.len(), 2);
    for d in &dets {
        assert!(
            (d.rect.x - 25.0).abs() < 1e-3 && (d.rect.y - 20.0).abs() < 1e-3,
            "{d:?}"
        );
    }
    // They are the same box: NMS keeps the more confident one.
    let kept = nms(dets, 0.3, 10, 500);
    assert_eq!(kept.len(), 1);
    assert!((kept[0].score - sigmoid(5.0) * (1.0 / (1.0 + 2.0 * (-5f32).exp()))).abs() < 1e-5);
}

#[test]
fn yaw_near_the_branch_cut() {
    let m = meta();
    let mut heads = Heads::new(&m);
    heads.cell(
        (0, 0, 1, 1),
        [0.0, 0.0, 0.0, 0.0, 0.01, -1.0],
        5.0,
        &[5.0, 0.0, 0.0],
    );
    heads.cell(
        (0, 0, 1, 5),
        [0.0, 0.0, 0.0, 0.0, -0.01, -1.0],
        5.0,
        &[5.0, 0.0, 0.0],
    );
    heads.cell(
        (0, 0, 1, 9),
        [0.0, 0.0, 0.0, 0.0, -0.0, -1.0],
        5.0,
        &[5.0, 0.0, 0.0],
    );
    heads.cell(
        (0, 0, 1, 13),
        [0.0, 0.0, 0.0, 0.0, 0.0, 0.0],
        5.0,
        &[5.0, 0.0, 0.0],
    );
    let mut dets = decode(&m, &heads.views(), 0.5);
    dets.sort_by(|a, b| b.rect.y.total_cmp(&a.rect.y));
    let yaws: Vec<f32> = dets.iter().map(|d| d.rect.yaw).collect();
    assert_eq!(yaws.len(), 4);
    assert!((yaws[0] - (PI - 0.01)).abs() < 1e-4, "{yaws:?}");
    assert!((yaws[1] - (-PI + 0.01)).abs() < 1e-4, "{yaws:?}");
    // −0 against −1 is −π by atan2, normalised to +π.
    assert_eq!(yaws[2], PI);
    // A zero vector decodes to yaw 0, not NaN.
    assert_eq!(yaws[3], 0.0);
    assert!(yaws.iter().all(|y| *y > -PI && *y <= PI));
    // ±π − 0.01 describe nearly the same box: NMS treats them as one.
    let a = rect(10.0, 0.0, 4.0, 1.6, PI - 0.01);
    let b = rect(10.0, 0.0, 4.0, 1.6, -PI + 0.01);
    assert!(iou_bev(&a, &b) > 0.95);
}

fn det(class: usize, score: f32, r: RotRect) -> Detection {
    Detection {
        class,
        score,
        rect: r,
    }
}

#[test]
fn nms_per_class() {
    let a = rect(10.0, 0.0, 4.0, 1.6, 0.0);
    let b = rect(10.3, 0.1, 4.0, 1.6, 0.05);
    let far = rect(20.0, 5.0, 4.0, 1.6, 0.0);
    assert!(iou_bev(&a, &b) > 0.5);
    // Same class: the best of the overlapping pair survives, the far box too.
    let kept = nms(
        vec![det(0, 0.7, b), det(0, 0.9, a), det(0, 0.6, far)],
        0.3,
        10,
        500,
    );
    assert_eq!(kept.len(), 2);
    assert_eq!(kept[0], det(0, 0.9, a));
    assert_eq!(kept[1], det(0, 0.6, far));
    // Different classes never suppress each other.
    let kept = nms(vec![det(0, 0.9, a), det(1, 0.7, b)], 0.3, 10, 500);
    assert_eq!(kept.len(), 2);
    // A lax threshold keeps both of the same class, in score order.
    let kept = nms(vec![det(0, 0.7, b), det(0, 0.9, a)], 0.95, 10, 500);
    assert_eq!(kept.iter().map(|d| d.score).collect::<Vec<_>>(), [0.9, 0.7]);
    assert!(nms(Vec::new(), 0.3, 10, 500).is_empty());
}

#[test]
fn max_detections() {
    let dets: Vec<Detection> = (0..20)
        .map(|k| {
            det(
                k % 3,
                k as f32 / 20.0,
                rect(5.0 + 2.0 * k as f32, 0.0, 1.0, 1.0, 0.0),
            )
        })
        .collect();
    let kept = nms(dets, 0.3, 5, 500);
    assert_eq!(kept.len(), 5);
    let scores: Vec<f32> = kept.iter().map(|d| d.score).collect();
    assert_eq!(scores, [0.95, 0.9, 0.85, 0.8, 0.75]);
    assert!(nms(kept, 0.3, 0, 500).is_empty());
}

#[test]
fn only_the_top_k_candidates_enter_nms() {
    // 2,000 disjoint boxes in random score order: the cap keeps the best `k`, exactly
    // what the uncapped NMS keeps first.
    let mut scores: Vec<f32> = (0..2000).map(|k| k as f32 / 2000.0).collect();
    let mut state = 12345u64;
    for i in (1..scores.len()).rev() {
        state = state
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        scores.swap(i, (state >> 33) as usize % (i + 1));
    }
    let dets: Vec<Detection> = scores
        .iter()
        .enumerate()
        .map(|(k, &s)| {
            det(
                0,
                s,
                rect((k % 50) as f32 * 3.0, (k / 50) as f32 * 3.0, 1.0, 1.0, 0.0),
            )
        })
        .collect();
    let capped = nms(dets.clone(), 0.3, 2000, 100);
    let full = nms(dets.clone(), 0.3, 2000, usize::MAX);
    assert_eq!(capped.len(), 100);
    assert_eq!(full.len(), 2000);
    assert_eq!(capped[..], full[..100]);
    assert!(nms(dets, 0.3, 10, 0).is_empty());
}

#[test]
fn threshold_first_skips_garbage_below_threshold() {
    let m = meta();
    let mut heads = Heads::new(&m);
    let nan = f32::NAN;
    // Below threshold: garbage box values and logits must not matter.
    heads.cell(
        (0, 0, 0, 0),
        [nan, nan, f32::INFINITY, nan, nan, nan],
        -3.0,
        &[nan, nan, nan],
    );
    heads.cell(
        (1, 0, 3, 7),
        [nan, 1e30, 1e30, nan, nan, nan],
        -1.0,
        &[f32::INFINITY, 0.0, 0.0],
    );
    // NaN objectness: never passes.
    heads.cell((0, 1, 4, 4), [0.0; 6], nan, &[5.0, 0.0, 0.0]);
    assert!(decode(&m, &heads.views(), 0.5).is_empty());
    // Above threshold but with a NaN or overflowing box: dropped, not NaN.
    heads.cell(
        (0, 0, 5, 5),
        [nan, 0.0, 0.0, 0.0, 0.0, 1.0],
        5.0,
        &[5.0, 0.0, 0.0],
    );
    heads.cell(
        (0, 0, 6, 6),
        [0.0, 0.0, 200.0, 0.0, 0.0, 1.0],
        5.0,
        &[5.0, 0.0, 0.0],
    );
    heads.cell(
        (0, 0, 7, 7),
        [0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
        5.0,
        &[nan, 0.0, 0.0],
    );
    // And one good cell.
    heads.cell(
        (0, 1, 2, 2),
        [0.0, 0.0, 0.0, 0.0, 0.0, 1.0],
        5.0,
        &[0.0, 5.0, 0.0],
    );
    let dets = decode(&m, &heads.views(), 0.5);
    assert_eq!(dets.len(), 1, "{dets:?}");
    assert_eq!(dets[0].class, 1);
    let out = postprocess(&m, &heads.views(), &m.defaults);
    assert_eq!(out.len(), 1);
    assert!(out[0].score.is_finite() && out[0].box3d.x.is_finite());
}

#[test]
fn postprocess_lifts_with_class_height() {
    let m = meta();
    let mut heads = Heads::new(&m);
    let car = rect(15.0, 2.0, 4.0, 1.7, 0.2);
    let ped = rect(8.0, -3.0, 0.8, 0.6, 1.0);
    heads.put(&m, 0, 0, &car, 0);
    heads.put(&m, 0, 1, &ped, 1);
    // A weaker duplicate of the car on the coarse head.
    let dup = rect(15.1, 2.0, 4.0, 1.7, 0.2);
    heads.put(&m, 1, 0, &dup, 0);
    let t = encode_box(&m, 1, 0, &dup).unwrap();
    heads.set((1, 0, t.i, t.j), 6, 0.5); // lower objectness: σ(0.5) ≈ 0.62
    let heads_ = heads.views();
    let out = postprocess(&m, &heads_, &m.defaults);
    assert_eq!(out.len(), 2, "{out:?}");
    let c = out.iter().find(|d| d.class == "Car").unwrap();
    let p = out.iter().find(|d| d.class == "Pedestrian").unwrap();
    assert!(c.score > p.score - 1e-3);
    assert!(
        (c.box3d.h - 1.53).abs() < 1e-6 && (c.box3d.z - (-1.73 + 0.765)).abs() < 1e-5,
        "{c:?}"
    );
    assert!(
        (p.box3d.h - 1.76).abs() < 1e-6 && (p.box3d.z - (-1.73 + 0.88)).abs() < 1e-5,
        "{p:?}"
    );
    assert!((c.box3d.x - 15.0).abs() < 1e-3 && (c.box3d.yaw - 0.2).abs() < 1e-4);
    let json = serde_json::to_string(c).unwrap();
    assert!(json.contains("\"class\":\"Car\""), "{json}");
    // max_detections applies after NMS.
    let one = postprocess(
        &m,
        &heads_,
        &Thresholds {
            score: 0.5,
            nms_iou: 0.3,
            max_detections: 1,
            pre_nms_top_k: DEFAULT_PRE_NMS_TOP_K,
            per_class: true,
        },
    );
    assert_eq!(one.len(), 1);
    // Lifting an unknown class index does not panic.
    let d = lift(&m, &det(9, 0.5, car));
    assert_eq!((d.class.as_str(), d.box3d.h), ("class9", 0.0));
}

#[test]
fn inconsistent_heads_are_reported_and_skipped() {
    let m = meta();
    let heads = Heads::new(&m);
    let views = heads.views();
    check_heads(&m, &views).unwrap();
    assert!(matches!(
        check_heads(&m, &views[..1]),
        Err(ErpnError::HeadCount { got: 1, want: 2 })
    ));
    let mut bad = views.clone();
    let fewer = views[1].len_of(ndarray::Axis(0)) - 1;
    bad[1] = views[1].slice_move(ndarray::s![..fewer, .., ..]);
    let err = check_heads(&m, &bad).unwrap_err().to_string();
    assert!(
        err.contains("head16") && err.contains(&format!("{fewer} channels")),
        "{err}"
    );
    let mut bad = views.clone();
    bad[0] = views[0].slice_move(ndarray::s![.., .., 1..]);
    let err = check_heads(&m, &bad).unwrap_err().to_string();
    assert!(err.contains("cells"), "{err}");
    assert!(decode(&m, &bad, 0.0).iter().all(|d| d.score.is_finite()));
}

#[test]
fn kitti_lines_with_scores() {
    let m = meta();
    let calib = Calib::typical();
    let d = lift(&m, &det(0, 0.87, rect(15.0, 1.0, 3.9, 1.6, 0.0)));
    let text = kitti_lines(std::slice::from_ref(&d), &calib, (1242, 375));
    assert!(text.ends_with('\n') && text.lines().count() == 1, "{text}");
    let label = crate::kitti::Label::parse_line(text.trim()).unwrap();
    assert_eq!(label.kind, "Car");
    assert_eq!(label.score, Some(0.87));
    assert!((label.rotation_y + FRAC_PI_2).abs() < 0.01, "{label:?}");
    // Round trip through the camera frame (to the 2 decimals of the format).
    let back = crate::kitti::label_to_box(&label, &calib);
    assert!(
        (back.x - d.box3d.x).abs() < 0.02 && (back.y - d.box3d.y).abs() < 0.02,
        "{back:?}"
    );
    assert!((back.z - d.box3d.z).abs() < 0.02, "{back:?} vs {d:?}");
    assert!(
        label.bbox[0] < label.bbox[2] && label.truncated == 0.0,
        "{label:?}"
    );
    assert!(kitti_lines(&[], &calib, (1242, 375)).is_empty());
}

#[test]
fn a_detection_is_flat_on_the_wire() {
    let box3d = Box3d {
        x: 1.5,
        y: -2.0,
        z: -1.0,
        l: 3.9,
        w: 1.6,
        h: 1.5,
        yaw: 0.25,
    };
    let d = Detection3d::from_box3d("Car".into(), 0.75, &box3d);
    let json = serde_json::to_string(&d).unwrap();
    assert_eq!(
        json,
        r#"{"class":"Car","score":0.75,"x":1.5,"y":-2.0,"z":-1.0,"l":3.9,"w":1.6,"h":1.5,"yaw":0.25}"#
    );
    assert_eq!(serde_json::from_str::<Detection3d>(&json).unwrap(), d);
}
