//! `cyolo quantize` end to end: a small network with the operators of the real ones
//! (Conv with LeakyRelu and Relu, Add, MaxPool, Mish, GlobalAveragePool, Sigmoid, Mul,
//! Concat, two heads) quantized on real KITTI training frames, then run by ONNX Runtime
//! beside its float original on a validation frame; the metadata kept; the kernels
//! ONNX Runtime's profiler saw; bad input refused with nothing written.

use complex_yolo::bev::{BevEncoder, BevTensor};
use complex_yolo::engine::{EngineConfig, OnnxModel, fake};
use complex_yolo::model::{METADATA_KEY, ModelMeta, Precision};
use complex_yolo::onnx::{self, Dim, GraphBuilder, ModelInfo, attr_float, attr_int, attr_ints};
use prost::Message;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

const KITTI: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/kitti/training");
const TRAIN: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/configs/splits/kitti-real-train.txt"
);
const ROWS: usize = 64;
const COLS: usize = 128;

/// Deterministic weights of fan-in `fan_in`, uniform in ±√(6 / fan_in).
fn weights(n: usize, fan_in: usize, seed: u64) -> Vec<f32> {
    let mut s = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    let bound = (6.0 / fan_in as f32).sqrt();
    (0..n)
        .map(|_| {
            s = s
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((s >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * bound
        })
        .collect()
}

fn conv(
    g: &mut GraphBuilder,
    x: &str,
    cin: i64,
    cout: i64,
    k: i64,
    stride: i64,
    seed: u64,
) -> String {
    let w = weights((cout * cin * k * k) as usize, (cin * k * k) as usize, seed);
    let b: Vec<f32> = (0..cout).map(|i| (i % 3) as f32 * 0.05 - 0.05).collect();
    let wn = g.initializer_f32(&format!("w{seed}"), &[cout, cin, k, k], &w);
    let bn = g.initializer_f32(&format!("b{seed}"), &[cout], &b);
    let p = k / 2;
    g.op(
        "Conv",
        &[x, &wn, &bn],
        vec![
            attr_ints("kernel_shape", &[k, k]),
            attr_ints("strides", &[stride, stride]),
            attr_ints("pads", &[p, p, p, p]),
        ],
    )
}

/// The small network, heads `head8` and `head16` of [`fake::meta`]'s layout.
fn small_model(meta: &ModelMeta) -> Vec<u8> {
    let batch = || Dim::Param("batch".into());
    let mut g = GraphBuilder::new("small");
    g.input(
        "bev",
        &[
            batch(),
            Dim::Fixed(3),
            Dim::Fixed(ROWS as i64),
            Dim::Fixed(COLS as i64),
        ],
    );
    let leaky =
        |g: &mut GraphBuilder, x: &str| g.op("LeakyRelu", &[x], vec![attr_float("alpha", 0.1)]);
    let c1 = conv(&mut g, "bev", 3, 8, 3, 2, 1);
    let a1 = leaky(&mut g, &c1);
    let c2 = conv(&mut g, &a1, 8, 8, 3, 1, 2);
    let r2 = g.op("Relu", &[&c2], vec![]);
    let s = g.op("Add", &[&a1, &r2], vec![]);
    let p = g.op(
        "MaxPool",
        &[&s],
        vec![
            attr_ints("kernel_shape", &[2, 2]),
            attr_ints("strides", &[2, 2]),
        ],
    );
    let m = g.op("Mish", &[&p], vec![]);
    let c3 = conv(&mut g, &m, 8, 16, 3, 2, 3);
    let gap = g.op("GlobalAveragePool", &[&c3], vec![]);
    let sg = g.op("Sigmoid", &[&gap], vec![]);
    let att = g.op("Mul", &[&c3, &sg], vec![]);
    let cat = g.op("Concat", &[&att, &c3], vec![attr_int("axis", 1)]);
    let h8 = conv(&mut g, &cat, 32, 20, 1, 1, 4);
    g.rename(&h8, "head8");
    let c4 = conv(&mut g, &cat, 32, 16, 3, 2, 5);
    let a4 = leaky(&mut g, &c4);
    let h16 = conv(&mut g, &a4, 16, 20, 1, 1, 6);
    g.rename(&h16, "head16");
    for (name, s) in [("head8", 8), ("head16", 16)] {
        let dims = [
            batch(),
            Dim::Fixed(20),
            Dim::Fixed((ROWS / s) as i64),
            Dim::Fixed((COLS / s) as i64),
        ];
        g.output(name, &dims);
    }
    let json = meta.to_json();
    onnx::model(g.build(), "cyolo-test", "", &[(METADATA_KEY, &json)]).encode_to_vec()
}

fn cyolo(args: &[&str]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cyolo"))
        .args(args)
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .env_remove("CYOLO_MODEL")
        .output()
        .expect("cyolo runs")
}

fn text(o: &Output) -> String {
    format!(
        "{}{}",
        String::from_utf8_lossy(&o.stdout),
        String::from_utf8_lossy(&o.stderr)
    )
}

fn bev(meta: &ModelMeta, id: &str) -> BevTensor {
    let points = complex_yolo::pointcloud::read_bin(format!("{KITTI}/velodyne/{id}.bin")).unwrap();
    let mut t = BevTensor::new(&meta.bev, 1);
    BevEncoder::new(&meta.bev).encode(&points, &mut t);
    t
}

fn quantize(model: &Path, out: &Path, extra: &[&str]) -> Output {
    let calib = format!("{KITTI},split={TRAIN},frames=6");
    let mut args = vec![
        "quantize",
        "--model",
        model.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--calib",
        &calib,
    ];
    args.extend_from_slice(extra);
    cyolo(&args)
}

#[test]
fn int8_model_is_close_to_fp32_keeps_its_metadata_and_runs_integer_kernels() {
    let dir = tempfile::tempdir().unwrap();
    let meta = fake::meta(ROWS, COLS, &[8, 16]);
    let fp32 = dir.path().join("small.onnx");
    std::fs::write(&fp32, small_model(&meta)).unwrap();
    let int8 = dir.path().join("small.int8.onnx");
    let profile = dir.path().join("profile");
    let out = quantize(
        &fp32,
        &int8,
        &[
            "--calibration",
            "minmax",
            "--profile",
            profile.to_str().unwrap(),
        ],
    );
    let log = text(&out);
    assert!(out.status.success(), "{log}");

    // The metadata: the float model's, plus the quantization entry.
    let info = ModelInfo::read(&int8).unwrap();
    let back = ModelMeta::from_json(&info.metadata[METADATA_KEY]).unwrap();
    let q = back.quantization.clone().expect("a quantization entry");
    assert_eq!(back.precision(), Precision::Int8);
    assert_eq!(q.calibration, "minmax");
    assert!(
        q.calibration_data.contains("kitti-real-train.txt"),
        "{}",
        q.calibration_data
    );
    assert_eq!(q.float_nodes.get("Mish"), Some(&1), "{:?}", q.float_nodes);
    assert_eq!(
        ModelMeta {
            quantization: None,
            ..back
        },
        meta
    );
    assert!(info.ops["QuantizeLinear"] > 0 && info.ops["DequantizeLinear"] > 0);
    assert!(
        !info.ops.contains_key("Relu"),
        "Conv → Relu folded: {:?}",
        info.ops
    );

    // ONNX Runtime runs both; the INT8 heads stay close to the float ones on a
    // validation frame (not calibrated on), but are not the same numbers.
    let config = EngineConfig::default();
    let a = OnnxModel::load(&fp32, &config).unwrap();
    let b = OnnxModel::load(&int8, &config).unwrap();
    assert_eq!(b.meta().precision(), Precision::Int8);
    let frame = bev(&meta, "000003");
    let (ha, hb) = (a.run(frame.view()).unwrap(), b.run(frame.view()).unwrap());
    for (x, y) in ha.iter().zip(&hb) {
        let (lo, hi) = x
            .iter()
            .fold((f32::MAX, f32::MIN), |(l, h), v| (l.min(*v), h.max(*v)));
        let range = hi - lo;
        let diffs: Vec<f32> = x.iter().zip(y.iter()).map(|(p, q)| (p - q).abs()).collect();
        let max = diffs.iter().cloned().fold(0.0, f32::max);
        let mean = diffs.iter().sum::<f32>() / diffs.len() as f32;
        assert!(range > 0.1, "the float head varies: {range}");
        assert!(max > 0.0, "the INT8 model computes in 8 bits");
        assert!(
            mean < 0.02 * range && max < 0.15 * range,
            "mean {mean}, max {max}, range {range}"
        );
    }

    // The profiler: the convolutions ran as QLinearConv, Mish stayed float.
    assert!(log.contains("| integer | QLinearConv |"), "{log}");
    assert!(
        log.contains("| float | Mish |") || log.contains("| float | Mul |"),
        "{log}"
    );
    assert!(std::fs::read_dir(&profile).unwrap().count() >= 2);

    // Keeping the first layer and the heads in FP32 leaves those convolutions float.
    let kept = dir.path().join("kept.int8.onnx");
    let out = quantize(
        &fp32,
        &kept,
        &["--keep-fp32", "first,heads", "--calibration", "entropy"],
    );
    assert!(out.status.success(), "{}", text(&out));
    let q = ModelMeta::from_json(&ModelInfo::read(&kept).unwrap().metadata[METADATA_KEY])
        .unwrap()
        .quantization
        .unwrap();
    assert_eq!(q.fp32_layers, ["first", "heads"]);
    assert_eq!(q.float_nodes.get("Conv"), Some(&3), "{:?}", q.float_nodes);
    OnnxModel::load(&kept, &config)
        .unwrap()
        .run(frame.view())
        .unwrap();

    // An INT8 model is not quantized again.
    let again = dir.path().join("again.onnx");
    let out = quantize(&int8, &again, &[]);
    assert!(!out.status.success());
    assert!(text(&out).contains("already int8"), "{}", text(&out));
    assert!(!again.exists());
}

#[test]
fn bad_models_and_empty_calibration_sets_are_refused_and_nothing_is_written() {
    let dir = tempfile::tempdir().unwrap();
    let out_path = dir.path().join("out.onnx");
    let garbage = dir.path().join("garbage.onnx");
    std::fs::write(&garbage, b"\xff\xff\xff not a model").unwrap();
    let out = quantize(&garbage, &out_path, &[]);
    assert!(!out.status.success());
    assert!(text(&out).contains("not an ONNX model"), "{}", text(&out));

    let meta = fake::meta(ROWS, COLS, &[8, 16]);
    let mut proto =
        complex_yolo::onnx::proto::ModelProto::decode(small_model(&meta).as_slice()).unwrap();
    proto.metadata_props.clear();
    let bare = dir.path().join("bare.onnx");
    complex_yolo::onnx::write_model(&proto, &bare).unwrap();
    let out = quantize(&bare, &out_path, &[]);
    assert!(!out.status.success());
    assert!(
        text(&out).contains("no `complex_yolo` metadata"),
        "{}",
        text(&out)
    );

    let good = dir.path().join("small.onnx");
    std::fs::write(&good, small_model(&meta)).unwrap();
    let empty: PathBuf = dir.path().join("empty");
    std::fs::create_dir_all(empty.join("velodyne")).unwrap();
    let out = cyolo(&[
        "quantize",
        "--model",
        good.to_str().unwrap(),
        "--out",
        out_path.to_str().unwrap(),
        "--calib",
        empty.to_str().unwrap(),
    ]);
    assert!(!out.status.success());
    assert!(
        text(&out).contains("calibration set is empty"),
        "{}",
        text(&out)
    );
    let out = quantize(&good, &out_path, &["--percentile", "20"]);
    assert!(!out.status.success());
    assert!(text(&out).contains("--percentile"), "{}", text(&out));
    assert!(!out_path.exists(), "nothing written");
}
