//! A tiny ONNX model writer for tests: one strided `Conv` per head, so the engine can be
//! tested without the real network (a few hand-encoded protobuf messages).

use crate::model::{
    Anchor, BevSpec, ClassSpec, HeadSpec, ModelMeta, Provenance, Region, SCHEMA_VERSION, Thresholds,
};

fn varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}
fn key(out: &mut Vec<u8>, field: u32, wire: u32) {
    varint(out, ((field << 3) | wire) as u64);
}
fn int(out: &mut Vec<u8>, field: u32, v: i64) {
    key(out, field, 0);
    varint(out, v as u64);
}
fn bytes(out: &mut Vec<u8>, field: u32, b: &[u8]) {
    key(out, field, 2);
    varint(out, b.len() as u64);
    out.extend_from_slice(b);
}
fn msg(out: &mut Vec<u8>, field: u32, f: impl FnOnce(&mut Vec<u8>)) {
    let mut m = Vec::new();
    f(&mut m);
    bytes(out, field, &m);
}

fn value_info(out: &mut Vec<u8>, field: u32, name: &str, dims: &[Option<i64>]) {
    msg(out, field, |v| {
        bytes(v, 1, name.as_bytes());
        msg(v, 2, |t| {
            msg(t, 1, |tt| {
                int(tt, 1, 1); // FLOAT
                msg(tt, 2, |s| {
                    for d in dims {
                        msg(s, 1, |dim| match d {
                            Some(n) => int(dim, 1, *n),
                            None => bytes(dim, 2, b"batch"),
                        });
                    }
                });
            });
        });
    });
}

fn tensor(out: &mut Vec<u8>, field: u32, name: &str, dims: &[i64], data: &[f32]) {
    msg(out, field, |t| {
        for d in dims {
            int(t, 1, *d);
        }
        int(t, 2, 1);
        bytes(t, 8, name.as_bytes());
        let raw: Vec<u8> = data.iter().flat_map(|f| f.to_le_bytes()).collect();
        bytes(t, 9, &raw);
    });
}

fn ints_attr(out: &mut Vec<u8>, name: &str, v: &[i64]) {
    msg(out, 5, |a| {
        bytes(a, 1, name.as_bytes());
        for x in v {
            int(a, 8, *x);
        }
        int(a, 20, 7); // INTS
    });
}

/// Metadata for a small test model: `rows × cols` grid, the three KITTI classes, one head per stride.
pub(crate) fn meta(rows: usize, cols: usize, strides: &[usize]) -> ModelMeta {
    ModelMeta {
        schema: SCHEMA_VERSION,
        name: "test-conv".into(),
        version: "0.0.1".into(),
        bev: BevSpec::new(Region::THESIS, rows, cols),
        classes: ClassSpec::kitti(),
        heads: strides
            .iter()
            .map(|&s| HeadSpec {
                output: format!("head{s}"),
                stride: s,
                anchors: vec![Anchor { w: 1.6, l: 3.9 }, Anchor { w: 0.6, l: 0.8 }],
            })
            .collect(),
        defaults: Thresholds {
            score: 0.5,
            nms_iou: 0.3,
            max_detections: 50,
            pre_nms_top_k: crate::model::DEFAULT_PRE_NMS_TOP_K,
        },
        provenance: Provenance::default(),
    }
}

/// The ONNX bytes of a model computing each head as a `stride × stride`, stride-`stride`
/// convolution of the input. `metadata` is stored under `complex_yolo` when given.
pub(crate) fn model_bytes(meta: &ModelMeta, metadata: Option<&str>) -> Vec<u8> {
    let (rows, cols) = (meta.bev.rows as i64, meta.bev.cols as i64);
    let mut out = Vec::new();
    int(&mut out, 1, 8); // ir_version
    bytes(&mut out, 2, b"cyolo-test");
    msg(&mut out, 7, |g| {
        for (hi, head) in meta.heads.iter().enumerate() {
            let s = head.stride as i64;
            let c_out = head.channels(meta.classes.len()) as i64;
            let n = (c_out * 3 * s * s) as usize;
            let w: Vec<f32> = (0..n)
                .map(|i| (((i * 7919 + hi * 31) % 1000) as f32 / 1000.0 - 0.5) * 0.1)
                .collect();
            let b: Vec<f32> = (0..c_out).map(|i| (i % 5) as f32 * 0.1 - 0.2).collect();
            msg(g, 1, |node| {
                bytes(node, 1, b"bev");
                bytes(node, 1, format!("w{hi}").as_bytes());
                bytes(node, 1, format!("b{hi}").as_bytes());
                bytes(node, 2, head.output.as_bytes());
                bytes(node, 3, format!("conv{hi}").as_bytes());
                bytes(node, 4, b"Conv");
                ints_attr(node, "kernel_shape", &[s, s]);
                ints_attr(node, "strides", &[s, s]);
            });
            tensor(g, 5, &format!("w{hi}"), &[c_out, 3, s, s], &w);
            tensor(g, 5, &format!("b{hi}"), &[c_out], &b);
        }
        bytes(g, 2, b"test");
        value_info(g, 11, "bev", &[None, Some(3), Some(rows), Some(cols)]);
        for head in &meta.heads {
            let s = head.stride as i64;
            let c_out = head.channels(meta.classes.len()) as i64;
            value_info(
                g,
                12,
                &head.output,
                &[None, Some(c_out), Some(rows / s), Some(cols / s)],
            );
        }
    });
    msg(&mut out, 8, |o| {
        bytes(o, 1, b"");
        int(o, 2, 17);
    });
    if let Some(json) = metadata {
        msg(&mut out, 14, |kv| {
            bytes(kv, 1, crate::model::METADATA_KEY.as_bytes());
            bytes(kv, 2, json.as_bytes());
        });
    }
    out
}
