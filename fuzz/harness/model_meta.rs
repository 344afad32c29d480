//! `model_meta`: ONNX model files and the `complex_yolo` metadata JSON.

use complex_yolo::bev::BevEncoder;
use complex_yolo::engine::{self, HeadOutput};
use complex_yolo::erpn::{self, HeadView};
use complex_yolo::model::{METADATA_KEY, ModelMeta};
use complex_yolo::onnx::ModelInfo;
use complex_yolo::pointcloud::Point;

/// The input as an ONNX model file (`ModelInfo::from_bytes`) and, separately, as the
/// `complex_yolo` metadata JSON. Metadata that passes `ModelMeta::from_json` must
/// validate, re-serialise to an equal document, be checkable against any model's I/O,
/// give a BEV encoder, and decode (small grids: all-zero heads, its own thresholds).
pub fn model_meta(data: &[u8]) {
    if let Ok(info) = ModelInfo::from_bytes(data) {
        assert_eq!(info.node_count(), info.ops.values().sum::<usize>());
        let _ = info.onnx_opset();
        let (inputs, outputs) = (info.input_shapes(), info.output_shapes());
        if let Some(json) = info.metadata.get(METADATA_KEY) {
            check_meta_json(json, Some((&inputs, &outputs)));
        }
    }
    if let Ok(text) = std::str::from_utf8(data) {
        check_meta_json(text, None);
    }
}

type Io<'a> = (
    &'a [(String, complex_yolo::model::Shape)],
    &'a [(String, complex_yolo::model::Shape)],
);

fn check_meta_json(json: &str, io: Option<Io>) {
    let Ok(meta) = ModelMeta::from_json(json) else {
        return;
    };
    meta.validate()
        .expect("from_json returned metadata that does not validate");
    let back = ModelMeta::from_json(&meta.to_json())
        .unwrap_or_else(|e| panic!("to_json of valid metadata does not parse back: {e}"));
    assert_eq!(back, meta, "to_json → from_json changed the metadata");
    if let Some((inputs, outputs)) = io {
        let _ = meta.check_io(inputs, outputs);
    }
    let _ = meta.class_names();

    // The validated grid must be one the encoder takes.
    let mut enc = BevEncoder::new(&meta.bev);
    let classes = meta.classes.len();
    let shapes: Vec<[usize; 4]> = meta
        .heads
        .iter()
        .map(|h| {
            [
                1,
                h.channels(classes),
                meta.bev.rows / h.stride,
                meta.bev.cols / h.stride,
            ]
        })
        .collect();
    let total: usize = shapes.iter().map(|s| s.iter().product::<usize>()).sum();
    if meta.bev.frame_len() <= 1 << 16 {
        let mut out = enc.tensor(1);
        let _ = enc.encode(&[Point::new(1.0, 0.0, 0.0, 0.5)], &mut out);
    }
    if total <= 1 << 13 {
        // Logit 0 everywhere: σ = 0.5, anchors' own sizes, yaw atan2(0, 0).
        let heads: Vec<HeadOutput> = shapes.iter().map(|&s| HeadOutput::zeros(s)).collect();
        let views: Vec<HeadView> = heads
            .iter()
            .map(|h| engine::view(h, 0).expect("one item"))
            .collect();
        erpn::check_heads(&meta, &views).expect("heads shaped from the metadata");
        let mut params = meta.defaults;
        params.pre_nms_top_k = params.pre_nms_top_k.min(64);
        params.max_detections = params.max_detections.min(params.pre_nms_top_k);
        for d in erpn::postprocess(&meta, &views, &params) {
            assert!(d.score.is_finite() && (0.0..=1.0).contains(&d.score));
            assert!(
                [d.box3d.x, d.box3d.y, d.box3d.l, d.box3d.w, d.box3d.yaw]
                    .iter()
                    .all(|v| v.is_finite())
            );
        }
    }
}
