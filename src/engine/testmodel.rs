//! A tiny ONNX model for tests: one strided `Conv` per head, so the engine can be tested
//! without the real network. Written with [`crate::onnx::GraphBuilder`], the exporter's own
//! writer. Its metadata is the fake's ([`super::fake::meta`]), the one test-model builder.

use crate::onnx::{self, Dim, GraphBuilder, attr_ints};
use prost::Message;

use crate::model::ModelMeta;

/// The ONNX bytes of a model computing each head as a `stride × stride`, stride-`stride`
/// convolution of the input. `metadata` is stored under `complex_yolo` when given.
pub(crate) fn model_bytes(meta: &ModelMeta, metadata: Option<&str>) -> Vec<u8> {
    heads_model(meta, metadata, false)
}

/// As [`model_bytes`], with an ONNX `Mish` applied to each head's convolution.
pub(crate) fn mish_model_bytes(meta: &ModelMeta, metadata: Option<&str>) -> Vec<u8> {
    heads_model(meta, metadata, true)
}

fn heads_model(meta: &ModelMeta, metadata: Option<&str>, mish: bool) -> Vec<u8> {
    let (rows, cols) = (meta.bev.rows as i64, meta.bev.cols as i64);
    let batch = || Dim::Param("batch".into());
    let mut g = GraphBuilder::new("test");
    g.input(
        "bev",
        &[batch(), Dim::Fixed(3), Dim::Fixed(rows), Dim::Fixed(cols)],
    );
    for (hi, head) in meta.heads.iter().enumerate() {
        let s = head.stride as i64;
        let c_out = head.channels(meta.classes.len()) as i64;
        let n = (c_out * 3 * s * s) as usize;
        let w: Vec<f32> = (0..n)
            .map(|i| (((i * 7919 + hi * 31) % 1000) as f32 / 1000.0 - 0.5) * 0.1)
            .collect();
        let b: Vec<f32> = (0..c_out).map(|i| (i % 5) as f32 * 0.1 - 0.2).collect();
        let w = g.initializer_f32(&format!("w{hi}"), &[c_out, 3, s, s], &w);
        let b = g.initializer_f32(&format!("b{hi}"), &[c_out], &b);
        let conv = g.fresh("conv");
        g.node(
            "Conv",
            &["bev", &w, &b],
            &[&conv],
            vec![
                attr_ints("kernel_shape", &[s, s]),
                attr_ints("strides", &[s, s]),
            ],
        );
        let y = if mish {
            g.op("Mish", &[&conv], vec![])
        } else {
            conv
        };
        g.rename(&y, &head.output);
        let grid = [Dim::Fixed(rows / s), Dim::Fixed(cols / s)];
        g.output(
            &head.output,
            &[batch(), Dim::Fixed(c_out), grid[0].clone(), grid[1].clone()],
        );
    }
    let props: Vec<(&str, &str)> = metadata
        .map(|json| (crate::model::METADATA_KEY, json))
        .into_iter()
        .collect();
    onnx::model(g.build(), "cyolo-test", "", &props).encode_to_vec()
}
