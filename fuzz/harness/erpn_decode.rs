//! `erpn_decode`: head checks, decoding, NMS and post-processing of the E-RPN heads.

use super::byte;
use complex_yolo::engine::{self, HeadOutput, fake};
use complex_yolo::erpn::{self, Detection, HeadView};
use complex_yolo::geometry::iou_bev;
use complex_yolo::model::{ModelMeta, Thresholds};
use ndarray::s;

/// Head tensors for a fake model: decode, NMS, postprocess.
///
/// Input: byte 0 picks the grid and heads (bits 0–1) and the batch size (bit 2);
/// bytes 1–4 the score threshold, NMS IoU, max detections and pre-NMS top-k; byte 5 a
/// shape fault (`% 8`: 0–3 none, 4 wrong channels, 5 swapped h/w, 6 one view short,
/// 7 one row short); the rest little-endian f32s filling the head tensors
/// (cycled when short; NaN, ±∞ and huge logits welcome).
pub fn erpn_decode(data: &[u8]) {
    let config = byte(data, 0);
    let meta = match config % 4 {
        0 => fake::meta(16, 32, &[8]),
        1 => fake::meta(16, 32, &[4, 8]),
        2 => fake::meta(32, 64, &[8, 16]),
        _ => fake::meta(8, 8, &[8]),
    };
    let batch = 1 + usize::from((config >> 2) & 1);
    let score = f32::from(byte(data, 1)) / 255.0;
    let params = Thresholds {
        score,
        nms_iou: f32::from(byte(data, 2)) / 255.0,
        max_detections: usize::from(byte(data, 3) % 64),
        pre_nms_top_k: usize::from(byte(data, 4)),
        per_class: (config >> 3) & 1 == 1,
    };
    let fault = byte(data, 5) % 8;
    let values: Vec<f32> = data
        .get(6..)
        .unwrap_or(&[])
        .chunks_exact(4)
        .map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]]))
        .collect();
    let mut next = 0usize;
    let mut fill = |len: usize| -> Vec<f32> {
        (0..len)
            .map(|_| {
                let v = values
                    .get(next % values.len().max(1))
                    .copied()
                    .unwrap_or(0.0);
                next += 1;
                v
            })
            .collect()
    };

    let classes = meta.classes.len();
    let shapes: Vec<[usize; 4]> = meta
        .heads
        .iter()
        .map(|h| {
            [
                batch,
                h.channels(classes),
                meta.bev.rows / h.stride,
                meta.bev.cols / h.stride,
            ]
        })
        .collect();
    let heads: Vec<HeadOutput> = shapes
        .iter()
        .map(|&s| HeadOutput::from_shape_vec(s, fill(s.iter().product())).expect("shape"))
        .collect();
    let item = batch - 1;
    let views: Vec<HeadView> = heads
        .iter()
        .map(|h| engine::view(h, item).expect("the tensor holds the item"))
        .collect();
    assert!(
        heads.iter().all(|h| engine::view(h, batch).is_none()),
        "a view past the batch"
    );
    erpn::check_heads(&meta, &views).expect("well-shaped heads");

    // The faulty variant: check_heads refuses it and decode must not panic on it.
    let mut bad = views.clone();
    let broken = match fault {
        4 => {
            bad[0] = views[0].slice_move(s![1.., .., ..]);
            true
        }
        5 if views[0].dim().1 != views[0].dim().2 => {
            bad[0].swap_axes(1, 2);
            true
        }
        6 => {
            bad.pop();
            true
        }
        7 => {
            bad[0] = views[0].slice_move(s![.., 1.., ..]);
            true
        }
        _ => false,
    };
    if broken {
        assert!(
            erpn::check_heads(&meta, &bad).is_err(),
            "check_heads accepted a broken shape (fault {fault})"
        );
        check_detections(&meta, &erpn::decode(&meta, &bad, score), score, false);
    }

    let dets = erpn::decode(&meta, &views, score);
    check_detections(&meta, &dets, score, true);

    let kept = erpn::nms(
        dets.clone(),
        params.nms_iou,
        params.max_detections,
        params.pre_nms_top_k,
    );
    check_nms(&dets, &kept, &params);

    let lifted = erpn::postprocess(&meta, &views, &params);
    assert_eq!(
        lifted.len(),
        kept.len(),
        "postprocess is not decode → nms → lift"
    );
    for (d3, d) in lifted.iter().zip(&kept) {
        assert_eq!(
            *d3,
            erpn::lift(&meta, d),
            "postprocess is not decode → nms → lift"
        );
        assert!(
            [
                d3.box3d.x,
                d3.box3d.y,
                d3.box3d.z,
                d3.box3d.l,
                d3.box3d.w,
                d3.box3d.h,
                d3.box3d.yaw,
                d3.score
            ]
            .iter()
            .all(|v| v.is_finite()),
            "non-finite 3D detection {d3:?}"
        );
        assert!((0.0..=1.0).contains(&d3.score), "score {}", d3.score);
        assert!(meta.classes.iter().any(|c| c.name == d3.class));
    }
}

fn check_detections(meta: &ModelMeta, dets: &[Detection], score: f32, well_shaped: bool) {
    let r = &meta.bev.region;
    let slack = 1e-3;
    for d in dets {
        let rect = d.rect;
        assert!(d.class < meta.classes.len(), "class {}", d.class);
        assert!(
            d.score.is_finite() && d.score >= score && d.score <= 1.0,
            "score {} (threshold {score})",
            d.score
        );
        assert!(rect.is_valid(), "invalid box {rect:?}");
        assert!(
            rect.yaw >= -std::f32::consts::PI - 1e-6 && rect.yaw <= std::f32::consts::PI + 1e-6,
            "yaw {}",
            rect.yaw
        );
        if well_shaped {
            assert!(
                rect.x >= r.x_min - slack
                    && rect.x <= r.x_max + slack
                    && rect.y >= r.y_min - slack
                    && rect.y <= r.y_max + slack,
                "centre outside the region: {rect:?}"
            );
        }
    }
}

fn check_nms(dets: &[Detection], kept: &[Detection], params: &Thresholds) {
    assert!(kept.len() <= params.max_detections, "more than max");
    assert!(kept.len() <= params.pre_nms_top_k, "more than top_k");
    assert!(kept.len() <= dets.len());
    for w in kept.windows(2) {
        assert!(w[0].score >= w[1].score, "NMS output not sorted by score");
    }
    for k in kept {
        assert!(dets.contains(k), "NMS invented a box {k:?}");
    }
    // Only the top_k best scores are looked at.
    if dets.len() > params.pre_nms_top_k && params.pre_nms_top_k > 0 {
        let mut scores: Vec<f32> = dets.iter().map(|d| d.score).collect();
        scores.sort_by(|a, b| b.total_cmp(a));
        let cut = scores[params.pre_nms_top_k - 1];
        assert!(
            kept.iter().all(|k| k.score >= cut),
            "a box below the top_k cut"
        );
    }
    // No kept box suppresses a later one of its class (same IoU order as the code).
    for (i, a) in kept.iter().enumerate() {
        for b in &kept[i + 1..] {
            if a.class == b.class {
                let iou = iou_bev(&a.rect, &b.rect);
                assert!(
                    iou <= params.nms_iou,
                    "kept boxes overlap: IoU {iou} > {}",
                    params.nms_iou
                );
            }
        }
    }
}
