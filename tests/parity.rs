//! Parity of the exported ONNX graph with the Burn network: ONNX Runtime (through
//! `complex_yolo::engine::OnnxModel`) and `ComplexYolo::forward` agree within 1e-4 max
//! absolute error on the same random BEV tensor, at batch 1 and 2, for
//! - a random network with non-trivial batch-norm statistics, exported here, with each
//!   activation (Mish, LeakyReLU, ReLU), and
//! - each shipped model against its checkpoint loaded in Burn:
//!   `models/complex-yolo-v1.onnx` / `complex-yolo-v1.ckpt/` and the pole model
//!   `models/complex-yolo-v1-pole.onnx` / `complex-yolo-v1-pole.ckpt/`.
#![cfg(feature = "train")]

use burn::tensor::{Device, Distribution, Tensor, TensorData};
use complex_yolo::engine::{EngineConfig, OnnxModel};
use complex_yolo::model::{METADATA_KEY, ModelMeta, Provenance};
use complex_yolo::onnx::ModelInfo;
use complex_yolo::onnx::read_model;
use complex_yolo::train::export::{export_onnx, load_checkpoint, to_onnx};
use complex_yolo::train::net::{Activation, ComplexYolo, NetConfig};
use std::path::{Path, PathBuf};

const TOLERANCE: f32 = 1e-4;

fn models_dir() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("models")
}

/// Max |burn − ort| over all heads for `batch` random frames; also checks the shapes.
fn max_error(model: &ComplexYolo, cfg: &NetConfig, onnx: &Path, batch: usize, seed: u64) -> f32 {
    let device = Device::flex();
    device.seed(seed);
    let bev = Tensor::<4>::random(
        [batch, 3, cfg.rows, cfg.cols],
        Distribution::Default,
        &device,
    );
    let input = bev.to_data().try_to_vec::<f32>().unwrap();
    let want = model.forward(bev);
    let engine = OnnxModel::load(onnx, &EngineConfig::default()).unwrap();
    let view =
        ndarray::ArrayView4::from_shape((batch, 3, cfg.rows, cfg.cols), input.as_slice()).unwrap();
    let got = engine.run(view).unwrap();
    assert_eq!(got.len(), want.len());
    let mut worst = 0.0f32;
    for (g, w) in got.iter().zip(want) {
        assert_eq!(g.shape(), w.dims(), "head shape");
        let w: TensorData = w.into_data();
        let w = w.try_to_vec::<f32>().unwrap();
        let mut scale = 0.0f32;
        for (a, b) in g.iter().zip(&w) {
            assert!(a.is_finite() && b.is_finite());
            worst = worst.max((a - b).abs());
            scale = scale.max(b.abs());
        }
        // The comparison means something only if the outputs are not ~0.
        assert!(
            scale > 0.1,
            "head output magnitude {scale} too small to compare"
        );
    }
    eprintln!("{}: batch {batch}: max abs error {worst:e}", onnx.display());
    worst
}

#[test]
fn random_network_with_batch_norm_stats_matches() {
    random_network_matches(Activation::Mish);
}

#[test]
fn leaky_and_relu_networks_match() {
    for act in [Activation::Leaky, Activation::Relu] {
        random_network_matches(act);
    }
}

fn random_network_matches(act: Activation) {
    let device = Device::flex();
    device.seed(11);
    let cfg = NetConfig::new(64, 128).with_width(0.5).with_activation(act);
    let calib = Tensor::<4>::random([2, 3, cfg.rows, cfg.cols], Distribution::Default, &device);
    let model = cfg.init(&device).randomize_batch_norms(calib, 12);
    // Batch norms really are non-trivial.
    let bn = &model.stem.bn;
    let var = bn
        .running_var
        .value()
        .into_data()
        .try_to_vec::<f32>()
        .unwrap();
    assert!(var.iter().any(|v| (v - 1.0).abs() > 0.05), "{var:?}");
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("random.onnx");
    export_onnx(&model, &cfg, Provenance::default(), &path).unwrap();
    let ops = ModelInfo::read(&path).unwrap().ops;
    assert_eq!(ops.get(act.onnx_op()), Some(&17), "{act}: {ops:?}");
    for batch in [1, 2] {
        let err = max_error(&model, &cfg, &path, batch, 100 + batch as u64);
        assert!(err < TOLERANCE, "{act}: batch {batch}: max abs error {err}");
    }
}

#[test]
fn shipped_model_matches_its_checkpoint() {
    shipped_pair_matches("complex-yolo-v1", 200);
}

#[test]
fn shipped_pole_model_matches_its_checkpoint() {
    shipped_pair_matches("complex-yolo-v1-pole", 300);
}

/// `models/NAME.onnx` and `models/NAME.ckpt/` are the same weights.
fn shipped_pair_matches(name: &str, seed: u64) {
    let onnx = models_dir().join(format!("{name}.onnx"));
    let (model, cfg, provenance) =
        load_checkpoint(models_dir().join(format!("{name}.ckpt")), &Device::flex()).unwrap();
    let info = ModelInfo::read(&onnx).unwrap();
    let meta = ModelMeta::from_json(&info.metadata[METADATA_KEY]).unwrap();
    // The file and the checkpoint describe the same weights.
    let provenance = provenance.expect("the shipped checkpoint records its provenance");
    assert_eq!(meta.provenance.trained, provenance.trained);
    assert_eq!(meta.provenance.epochs, provenance.epochs);
    assert_eq!(meta.provenance.seed, provenance.seed);
    // Folded graph: conv weights + biases, BNCA scale/shift, split sizes, resize scales.
    assert_eq!(info.parameters, 590_519);
    assert_eq!(info.node_count(), 61);
    assert_eq!((meta.bev.rows, meta.bev.cols), (cfg.rows, cfg.cols));
    for batch in [1, 2] {
        let err = max_error(&model, &cfg, &onnx, batch, seed + batch as u64);
        assert!(
            err < TOLERANCE,
            "{name}: batch {batch}: max abs error {err}"
        );
    }
}

/// The Mish export is unchanged by the activation setting: the shipped checkpoint, exported
/// again with the shipped file's metadata, gives the shipped file's graph byte for byte.
#[test]
fn mish_export_reproduces_the_shipped_graph() {
    use prost::Message;
    let onnx = models_dir().join("complex-yolo-v1.onnx");
    let (model, cfg, _) =
        load_checkpoint(models_dir().join("complex-yolo-v1.ckpt"), &Device::flex()).unwrap();
    assert_eq!(cfg.activation, Activation::Mish);
    let info = ModelInfo::read(&onnx).unwrap();
    let meta = ModelMeta::from_json(&info.metadata[METADATA_KEY]).unwrap();
    let (proto, again) = to_onnx(&model, &cfg, meta.provenance.clone()).unwrap();
    assert_eq!(again.provenance.architecture, meta.provenance.architecture);
    let shipped = read_model(&onnx).unwrap();
    assert_eq!(
        proto.graph.unwrap().encode_to_vec(),
        shipped.graph.unwrap().encode_to_vec()
    );
}
