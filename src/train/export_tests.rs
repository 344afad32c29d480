//! Tests of [`super`]: batch-norm folding, the exported graph, dates.

use super::*;
use burn::tensor::Distribution;

#[test]
fn iso8601_dates() {
    assert_eq!(iso8601(0), "1970-01-01T00:00:00Z");
    assert_eq!(iso8601(951_782_400), "2000-02-29T00:00:00Z");
    assert_eq!(iso8601(1_700_000_000), "2023-11-14T22:13:20Z");
}

#[test]
fn folding_matches_batch_norm() {
    let d = Device::flex();
    let cfg = NetConfig::new(32, 32).with_width(0.5);
    let x = Tensor::<4>::random([2, 3, 32, 32], Distribution::Default, &d);
    let m = cfg.init(&d).randomize_batch_norms(x.clone(), 1);
    let stem = &m.stem;
    let FoldedConv {
        weight: w,
        bias: b,
        dims,
    } = fold_conv(&stem.conv, Some(&stem.bn), "stem").unwrap();
    let folded = burn::tensor::module::conv2d(
        x.clone(),
        Tensor::<1>::from_floats(w.as_slice(), &d).reshape(dims),
        Some(Tensor::<1>::from_floats(b.as_slice(), &d)),
        burn::tensor::ops::ConvOptions::new([2, 2], [1, 1], [1, 1], 1),
    );
    let want = stem.bn.forward(stem.conv.forward(x));
    let diff = (folded - want).abs().max().into_scalar::<f32>();
    assert!(diff < 1e-4, "max abs diff {diff}");
}

#[test]
fn graph_has_the_contract_io_and_ops() {
    let d = Device::flex();
    let cfg = NetConfig::new(64, 128);
    let m = cfg.init(&d);
    let (proto, meta) = to_onnx(&m, &cfg, Provenance::default()).unwrap();
    let info = ModelInfo::from_proto(&proto).unwrap();
    assert_eq!(info.onnx_opset(), Some(18));
    assert_eq!(info.producer_name, "complex-yolo");
    assert_eq!(info.inputs.len(), 1);
    assert_eq!(info.inputs[0].name, "bev");
    assert_eq!(
        info.inputs[0].shape.as_ref().unwrap()[0],
        Dim::Param("batch".into())
    );
    let outs: Vec<_> = info.outputs.iter().map(|o| o.name.as_str()).collect();
    assert_eq!(outs, ["out_s8", "out_s16"]);
    assert_eq!(
        info.outputs[0].model_shape(),
        vec![None, Some(30), Some(8), Some(16)]
    );
    let back = ModelMeta::from_json(&info.metadata[METADATA_KEY]).unwrap();
    assert_eq!(back, meta);
    // 20 conv layers, 17 with a folded batch norm and Mish.
    assert_eq!(info.ops["Conv"], 20);
    assert_eq!(info.ops["Mish"], 17);
    assert!(!info.ops.contains_key("LeakyRelu") && !info.ops.contains_key("Relu"));
    assert_eq!(info.ops["Split"], 3);
    assert_eq!(info.ops["Resize"], 1);
    assert_eq!(info.ops["MaxPool"], 2);
    assert_eq!(info.ops["GlobalAveragePool"], 2);
    assert!(!info.ops.contains_key("BatchNormalization"));
    assert!(meta.provenance.architecture.contains("parameters"));
}

#[test]
fn each_activation_exports_as_its_operator() {
    let d = Device::flex();
    for act in Activation::ALL {
        let cfg = NetConfig::new(32, 64).with_width(0.5).with_activation(act);
        let m = cfg.init(&d);
        let (proto, meta) = to_onnx(&m, &cfg, Provenance::default()).unwrap();
        let info = ModelInfo::from_proto(&proto).unwrap();
        assert_eq!(info.ops["Conv"], 20, "{act}");
        assert_eq!(info.ops[act.onnx_op()], 17, "{act}");
        // No other activation; no Softplus / Tanh either.
        for other in ["Mish", "LeakyRelu", "Relu", "Softplus", "Tanh"] {
            if other != act.onnx_op() {
                assert!(!info.ops.contains_key(other), "{act}: {other}");
            }
        }
        let leaky: Vec<_> = proto
            .graph
            .as_ref()
            .unwrap()
            .node
            .iter()
            .filter(|n| n.op_type == "LeakyRelu")
            .collect();
        for n in &leaky {
            assert_eq!(n.attribute.len(), 1);
            assert_eq!(n.attribute[0].name, "alpha");
            assert_eq!(n.attribute[0].f, Some(0.1));
        }
        assert_eq!(leaky.len(), if act == Activation::Leaky { 17 } else { 0 });
        let arch = &meta.provenance.architecture;
        assert_eq!(
            arch.contains("LeakyReLU 0.1"),
            act == Activation::Leaky,
            "{arch}"
        );
        assert_eq!(arch.contains("ReLU"), act != Activation::Mish, "{arch}");
    }
    // A network whose blocks disagree with its config is refused.
    let cfg = NetConfig::new(32, 64).with_width(0.5);
    let m = cfg.clone().with_activation(Activation::Relu).init(&d);
    let err = to_onnx(&m, &cfg, Provenance::default()).unwrap_err();
    assert!(err.to_string().contains("activation"), "{err}");
}

#[test]
fn mish_checkpoint_loads_as_another_activation() {
    let d = Device::flex();
    let cfg = NetConfig::new(32, 64).with_width(0.5);
    let x = Tensor::<4>::random([1, 3, 32, 64], Distribution::Default, &d);
    let m = cfg.init(&d).randomize_batch_norms(x.clone(), 5);
    let dir = tempfile::tempdir().unwrap();
    save_checkpoint(&m, &cfg, None, dir.path()).unwrap();
    // A config.json written before the setting existed.
    let path = dir.path().join(CHECKPOINT_CONFIG);
    let mut json: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_eq!(json["activation"], "mish");
    json.as_object_mut().unwrap().remove("activation");
    std::fs::write(&path, json.to_string()).unwrap();
    assert_eq!(
        read_checkpoint_config(dir.path()).unwrap().activation,
        Activation::Mish
    );
    let (leaky, lcfg, _) = load_checkpoint_as(dir.path(), &d, Some(Activation::Leaky)).unwrap();
    assert_eq!(lcfg.activation, Activation::Leaky);
    assert_eq!(leaky.csp8.fuse.act, Activation::Leaky);
    // Same weights, other activation: the stem's pre-activation output is the same,
    // the activated one is not.
    let (a, b) = (&m.stem, &leaky.stem);
    let pre = |s: &ConvBnAct| s.bn.forward(s.conv.forward(x.clone()));
    assert_eq!((pre(a) - pre(b)).abs().max().into_scalar::<f32>(), 0.0);
    let diff = (a.forward(x.clone()) - b.forward(x)).abs().max();
    assert!(diff.into_scalar::<f32>() > 1e-3);
}

#[test]
fn checkpoint_round_trip_and_errors() {
    let d = Device::flex();
    let cfg = NetConfig::new(32, 64).with_width(0.5);
    let x = Tensor::<4>::random([1, 3, 32, 64], Distribution::Default, &d);
    let m = cfg.init(&d).randomize_batch_norms(x.clone(), 3);
    let dir = tempfile::tempdir().unwrap();
    let prov = Provenance {
        data: "test".into(),
        ..Default::default()
    };
    save_checkpoint(&m, &cfg, Some(&prov), dir.path()).unwrap();
    let (back, cfg2, p2) = load_checkpoint(dir.path(), &d).unwrap();
    assert_eq!(cfg2.channels(), cfg.channels());
    assert_eq!(p2.unwrap().data, "test");
    for (a, b) in m.forward(x.clone()).into_iter().zip(back.forward(x)) {
        let diff = (a - b).abs().max().into_scalar::<f32>();
        assert_eq!(diff, 0.0);
    }
    let out = dir.path().join("m.onnx");
    let over = ProvenanceOverrides {
        epochs: Some(7),
        ..Default::default()
    };
    let meta = export_checkpoint(dir.path(), &out, &over).unwrap();
    assert_eq!(meta.provenance.epochs, 7);
    assert_eq!(meta.provenance.data, "test");
    assert!(!meta.provenance.created.is_empty());
    assert!(
        ModelInfo::read(&out)
            .unwrap()
            .metadata
            .contains_key(METADATA_KEY)
    );
    // Missing weights: an error naming the file.
    std::fs::remove_file(dir.path().join(CHECKPOINT_WEIGHTS)).unwrap();
    let err = load_checkpoint(dir.path(), &d).unwrap_err();
    assert!(err.to_string().contains(CHECKPOINT_WEIGHTS), "{err}");
    let err = load_checkpoint("/nonexistent", &d).unwrap_err();
    assert!(err.to_string().contains("config.json"), "{err}");
}
