//! Tests of [`super`]: the plan, the written QDQ graph, refusals.
use super::*;
use crate::onnx::{Dim, GraphBuilder, attr_ints, model};

/// bev → Conv → Relu → Mish → MaxPool → Conv (head `out`).
fn tiny() -> ModelProto {
    let mut g = GraphBuilder::new("t");
    g.input(
        "bev",
        &[Dim::Fixed(1), Dim::Fixed(1), Dim::Fixed(4), Dim::Fixed(4)],
    );
    let w1 = g.initializer_f32("w1", &[2, 1, 1, 1], &[0.5, -0.25]);
    let b1 = g.initializer_f32("b1", &[2], &[0.1, 0.0]);
    let c1 = g.op(
        "Conv",
        &["bev", &w1, &b1],
        vec![attr_ints("kernel_shape", &[1, 1])],
    );
    let r1 = g.op("Relu", &[&c1], vec![]);
    let m = g.op("Mish", &[&r1], vec![]);
    let p = g.op(
        "MaxPool",
        &[&m],
        vec![
            attr_ints("kernel_shape", &[2, 2]),
            attr_ints("strides", &[2, 2]),
        ],
    );
    let w2 = g.initializer_f32("w2", &[1, 2, 1, 1], &[1.0, 0.0]);
    let c2 = g.op("Conv", &[&p, &w2], vec![attr_ints("kernel_shape", &[1, 1])]);
    g.rename(&c2, "out");
    g.output(
        "out",
        &[Dim::Fixed(1), Dim::Fixed(1), Dim::Fixed(2), Dim::Fixed(2)],
    );
    model(g.build(), "t", "", &[])
}

fn settings(first: bool, heads: bool) -> Settings {
    Settings {
        activations: ActType::Int8,
        reduce_range: false,
        keep: Keep { first, heads },
    }
}

#[test]
fn plans_islands_folds_relus_and_keeps_layers() {
    let m = tiny();
    let p = plan(&m, &settings(false, false)).unwrap();
    assert_eq!(p.folded_relus, 1);
    // bev, the Relu's output (the Conv's after folding), Mish's output; MaxPool's
    // output inherits Mish's; the head output stays float.
    assert_eq!(p.tensors, ["bev", "relu_2", "mish_3"]);
    assert_eq!(
        p.inherit.get("maxpool_4").map(String::as_str),
        Some("mish_3")
    );
    let kept = plan(&m, &settings(true, true)).unwrap();
    // Nothing around the first and last Conv is quantized: only Mish → MaxPool
    // would be, and nothing asks for that.
    assert!(kept.tensors.is_empty(), "{:?}", kept.tensors);
}

#[test]
fn writes_per_channel_weights_int32_bias_and_one_pair_per_tensor() {
    let m = tiny();
    let s = settings(false, false);
    let p = plan(&m, &s).unwrap();
    let ranges: HashMap<String, (f32, f32)> = [
        ("bev".to_string(), (0.0, 1.0)),
        ("relu_2".to_string(), (0.0, 0.6)),
        ("mish_3".to_string(), (-0.3, 0.6)),
    ]
    .into();
    let (q, summary) = quantize(&m, &p, &ranges, &s).unwrap();
    assert_eq!(summary.qdq_pairs, 4, "bev, relu_2, mish_3 and maxpool_4");
    assert_eq!(summary.quantized["Conv"], 2);
    assert_eq!(summary.quantized["MaxPool"], 1);
    assert_eq!(summary.float["Mish"], 1);
    let g = q.graph.as_ref().unwrap();
    let init = |n: &str| g.initializer.iter().find(|t| t.name == n).unwrap();
    // w1: channel scales 0.5/127 and 0.25/127, both weights at ±127.
    assert_eq!(init("w1_quantized").raw_data, vec![127u8, (-127i8) as u8]);
    assert_eq!(
        f32_values(init("w1_scale")).unwrap(),
        vec![0.5 / 127.0, 0.25 / 127.0]
    );
    // b1 = 0.1 over (bev scale 1/255 × 0.5/127).
    let bias = &init("b1_quantized").raw_data;
    let b0 = i32::from_le_bytes([bias[0], bias[1], bias[2], bias[3]]);
    assert_eq!(b0, (0.1f32 / (1.0 / 255.0 * (0.5 / 127.0))).round() as i32);
    assert!(
        !g.initializer.iter().any(|t| t.name == "w1"),
        "float weights dropped"
    );
    // The Relu is gone and every consumer reads a dequantized value.
    assert!(!g.node.iter().any(|n| n.op_type == "Relu"));
    let mish = g.node.iter().find(|n| n.op_type == "Mish").unwrap();
    assert_eq!(mish.input, ["relu_2_dequantized"]);
    let head = g.node.iter().find(|n| n.output == ["out"]).unwrap();
    assert_eq!(head.input[0], "maxpool_4_dequantized");
    // MaxPool's pair has Mish's scale and zero point.
    let scale = |t: &str| f32_values(init(&format!("{t}_scale"))).unwrap();
    assert_eq!(scale("maxpool_4"), scale("mish_3"));
    // Reduced range: weights within ±63.
    let r = Settings {
        reduce_range: true,
        ..s
    };
    let (q, _) = quantize(&m, &plan(&m, &r).unwrap(), &ranges, &r).unwrap();
    let w = &q
        .graph
        .unwrap()
        .initializer
        .into_iter()
        .find(|t| t.name == "w1_quantized")
        .unwrap()
        .raw_data;
    assert_eq!(w, &vec![63u8, (-63i8) as u8]);
}

#[test]
fn refuses_what_it_cannot_quantize() {
    let m = tiny();
    let s = settings(false, false);
    let p = plan(&m, &s).unwrap();
    assert_eq!(
        quantize(&m, &p, &HashMap::new(), &s).unwrap_err(),
        QuantizeError::MissingRange("bev".into())
    );
    assert_eq!(
        plan(&ModelProto::default(), &s).unwrap_err(),
        QuantizeError::NoGraph
    );
    let mut old = m.clone();
    old.opset_import[0].version = 11;
    assert_eq!(plan(&old, &s).unwrap_err(), QuantizeError::Opset(11));
    let mut q = m.clone();
    q.graph.as_mut().unwrap().node[0].op_type = "QuantizeLinear".into();
    assert!(matches!(
        plan(&q, &s),
        Err(QuantizeError::AlreadyQuantized(_))
    ));
    let mut bad = m;
    bad.graph.as_mut().unwrap().initializer[0].raw_data.pop();
    let p = plan(&bad, &s).unwrap();
    let ranges = p.tensors.iter().map(|t| (t.clone(), (0.0, 1.0))).collect();
    assert!(matches!(
        quantize(&bad, &p, &ranges, &s),
        Err(QuantizeError::Initializer { .. })
    ));
}

#[test]
fn activation_parameters_cover_the_range_and_zero() {
    assert_eq!(act_params(0.0, 2.55, ActType::Uint8), (0.01, 0));
    let (s, z) = act_params(0.0, 2.55, ActType::Int8);
    assert!((s - 0.01).abs() < 1e-7 && z == -128);
    let (s, z) = act_params(-1.0, 1.0, ActType::Int8);
    assert!((s - 2.0 / 255.0).abs() < 1e-7);
    assert_eq!((-1.0 / s).round() as i32 + z, -128);
    assert!(act_params(0.0, 0.0, ActType::Int8).0 > 0.0);
}
