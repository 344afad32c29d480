//! The trainer end to end on a tiny synthetic KITTI-format dataset and a tiny network:
//! loss falls on a fixed batch, a run writes checkpoints, logs and an ONNX model the
//! server's reader accepts, a run resumes from its last checkpoint, its epochs
//! average into a checkpoint that exports, and a Mish checkpoint fine-tunes as a
//! LeakyReLU network.
#![cfg(feature = "train")]

use std::path::Path;
use std::sync::Arc;

use burn::tensor::Device;
use complex_yolo::onnx::ModelInfo;
use complex_yolo::synth::{self, SynthConfig};
use complex_yolo::train::average::average_checkpoints;
use complex_yolo::train::data::{BatchBuilder, FrameSource, Sample};
use complex_yolo::train::export::{ProvenanceOverrides, export_checkpoint, save_checkpoint};
use complex_yolo::train::loss::LossConfig;
use complex_yolo::train::net::{Activation, NetConfig};
use complex_yolo::train::trainer::{
    self, RunOptions, TrainConfig, adam_default, batch_tensors, train_step,
};

fn dataset(dir: &Path) {
    let cfg = SynthConfig {
        out: dir.to_path_buf(),
        frames: 8,
        seed: 3,
        threads: 2,
        val_fraction: 0.25,
        ..Default::default()
    };
    let report = synth::generate(&cfg).unwrap();
    assert_eq!(report.frames, 8);
}

fn tiny_net() -> NetConfig {
    NetConfig::new(64, 128).with_width(0.25)
}

#[test]
fn loss_falls_on_a_fixed_batch() {
    let tmp = tempfile::tempdir().unwrap();
    dataset(tmp.path());
    let net = tiny_net();
    let meta = net.meta(Default::default());
    let src = FrameSource::open(tmp.path(), Some("train"), &meta).unwrap();
    let samples: Vec<Sample> = (0..2).map(|i| src.load(i).unwrap()).collect();
    let batch = BatchBuilder::new(&meta, Some(0.5)).build(&samples);
    assert!(
        batch.heads.iter().map(|h| h.objects()).sum::<usize>() > 0,
        "no objects in the batch"
    );
    let device = Device::flex().autodiff();
    device.seed(5);
    let mut model = net.init(&device);
    let mut optim = adam_default();
    let (input, targets) = batch_tensors(&batch, &meta, &device);
    let mut losses = Vec::new();
    for _ in 0..8 {
        let (m, parts, stepped) = train_step(
            model,
            &mut optim,
            input.clone(),
            &targets,
            &LossConfig::new(),
            3e-3,
        )
        .unwrap();
        assert!(stepped);
        model = m;
        losses.push(parts.total);
    }
    assert!(losses[7] < 0.8 * losses[0], "loss did not fall: {losses:?}");
}

#[test]
fn trains_checkpoints_exports_and_resumes() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("synth");
    dataset(&data);
    let run_dir = tmp.path().join("run");
    let out = tmp.path().join("model.onnx");
    let cfg = TrainConfig::new(tiny_net(), data.to_string_lossy().into_owned())
        .with_epochs(2)
        .with_batch_size(2)
        .with_max_steps_per_epoch(2)
        .with_workers(1)
        .with_lr(2e-3);
    let opts = RunOptions {
        out: Some(out.clone()),
        progress: false,
    };
    let report = trainer::train(cfg, &run_dir, &opts).unwrap();
    assert_eq!(report.state.epochs_done, 2);
    assert_eq!(report.state.step, 4);
    assert_eq!(report.state.history.len(), 2);
    assert!(
        report
            .state
            .history
            .iter()
            .all(|h| h.train_loss.is_finite())
    );
    // Every epoch validated with KITTI BEV AP@0.5, Moderate, R40, as fractions in 0..1.
    for h in &report.state.history {
        assert_eq!(h.val_ap.len(), 3, "{h:?}");
        assert!(
            h.val_map.is_some(),
            "no Moderate ground truth in val: {h:?}"
        );
        assert!(
            h.val_ap.iter().flatten().all(|a| (0.0..=1.0).contains(a)),
            "{h:?}"
        );
    }
    for f in ["train_config.json", "state.json", "log.csv", "loss.png"] {
        assert!(run_dir.join(f).is_file(), "{f} missing");
    }
    for e in 1..=2 {
        let dir = trainer::checkpoint_dir(&run_dir, e);
        for f in ["model.bpk", "config.json", "optim.bpk"] {
            assert!(dir.join(f).is_file(), "epoch {e}: {f} missing");
        }
    }
    let csv = std::fs::read_to_string(run_dir.join("log.csv")).unwrap();
    assert_eq!(
        csv.lines().filter(|l| l.contains(",train,")).count(),
        4,
        "{csv}"
    );
    assert_eq!(
        csv.lines().filter(|l| l.contains(",val,")).count(),
        2,
        "{csv}"
    );

    // The server's reader accepts the model and its metadata.
    let info = ModelInfo::read(&out).unwrap();
    let meta = &report.meta;
    meta.check_io(&info.input_shapes(), &info.output_shapes())
        .unwrap();
    assert!(meta.provenance.trained);
    assert!(
        meta.provenance.data.contains("seed=3"),
        "{}",
        meta.provenance.data
    );
    assert_eq!(meta.provenance.seed, Some(7));
    assert!(!meta.provenance.git_revision.is_empty());
    assert!(!meta.provenance.ap.is_empty());
    assert!(
        meta.provenance
            .ap
            .iter()
            .all(|(k, v)| k.starts_with("bev_ap50_moderate_r40/") && (0.0..=1.0).contains(v)),
        "{:?}",
        meta.provenance.ap
    );
    assert_eq!((meta.bev.rows, meta.bev.cols), (64, 128));

    // A second `train` into the same run dir is refused; resume continues it.
    let again = TrainConfig::new(tiny_net(), data.to_string_lossy().into_owned());
    assert!(trainer::train(again, &run_dir, &opts).is_err());
    let resumed = trainer::resume(&run_dir, Some(3), &RunOptions::default()).unwrap();
    assert_eq!(resumed.state.epochs_done, 3);
    assert_eq!(resumed.state.step, 6);
    assert_eq!(resumed.state.history.len(), 3);
    assert!(
        trainer::checkpoint_dir(&run_dir, 3)
            .join("model.bpk")
            .is_file()
    );
    assert!(run_dir.join("model.onnx").is_file());
    let src = Arc::new(FrameSource::open(&data, Some("val"), meta).unwrap());
    assert_eq!(src.len(), 2);

    // The run's epochs average into a checkpoint that exports like any other.
    let epochs: Vec<_> = (1..=3)
        .map(|e| trainer::checkpoint_dir(&run_dir, e))
        .collect();
    let avg = average_checkpoints(&epochs, &Device::flex()).unwrap();
    let soup = tmp.path().join("soup");
    save_checkpoint(&avg.model, &avg.config, avg.provenance.as_ref(), &soup).unwrap();
    let soup_onnx = tmp.path().join("soup.onnx");
    let soup_meta = export_checkpoint(&soup, &soup_onnx, &ProvenanceOverrides::default()).unwrap();
    let soup_info = ModelInfo::read(&soup_onnx).unwrap();
    soup_meta
        .check_io(&soup_info.input_shapes(), &soup_info.output_shapes())
        .unwrap();
    assert_eq!(soup_info.parameters, info.parameters);
}

#[test]
fn mish_checkpoint_fine_tunes_with_leaky_relu() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("synth");
    dataset(&data);
    // A Mish checkpoint whose config.json predates the activation setting.
    let ckpt = tmp.path().join("mish.ckpt");
    let mish = tiny_net().init(&Device::flex());
    save_checkpoint(&mish, &tiny_net(), None, &ckpt).unwrap();
    let config = ckpt.join("config.json");
    let text = std::fs::read_to_string(&config).unwrap();
    let mut json: serde_json::Value = serde_json::from_str(&text).unwrap();
    json.as_object_mut().unwrap().remove("activation");
    std::fs::write(&config, json.to_string()).unwrap();

    let run = |net: NetConfig, dir: &str| {
        let cfg = TrainConfig::new(net, data.to_string_lossy().into_owned())
            .with_epochs(1)
            .with_batch_size(2)
            .with_max_steps_per_epoch(1)
            .with_val_max_frames(1)
            .with_workers(1)
            .with_init_from(ckpt.to_string_lossy().into_owned());
        trainer::train(cfg, &tmp.path().join(dir), &RunOptions::default())
    };
    let leaky = tiny_net().with_activation(Activation::Leaky);
    let report = run(leaky, "leaky").unwrap();
    let info = ModelInfo::read(&report.onnx).unwrap();
    assert_eq!(info.ops.get("LeakyRelu"), Some(&17), "{:?}", info.ops);
    assert!(!info.ops.contains_key("Mish"), "{:?}", info.ops);
    assert!(
        report
            .meta
            .provenance
            .architecture
            .contains("LeakyReLU 0.1"),
        "{}",
        report.meta.provenance.architecture
    );
    let saved = trainer::checkpoint_dir(&tmp.path().join("leaky"), 1).join("config.json");
    let saved = std::fs::read_to_string(saved).unwrap();
    assert!(saved.contains("\"activation\": \"leaky\""), "{saved}");
    // Nor is the grid: the same weights fine-tune on twice as many cells, and the run's
    // checkpoint and model say the new grid.
    let report = run(NetConfig::new(128, 256).with_width(0.25), "grid").unwrap();
    let saved = trainer::checkpoint_dir(&tmp.path().join("grid"), 1).join("config.json");
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(saved).unwrap()).unwrap();
    assert_eq!(
        (saved["rows"].as_u64(), saved["cols"].as_u64()),
        (Some(128), Some(256))
    );
    assert_eq!((report.meta.bev.rows, report.meta.bev.cols), (128, 256));
    // Another width is refused, with the reason.
    let err = run(NetConfig::new(64, 128).with_width(0.5), "width")
        .unwrap_err()
        .to_string();
    assert!(err.contains("is not this run's"), "{err}");
}

/// Training throughput at the shipped grid (run with `--ignored --nocapture`; set
/// `CYOLO_BENCH_WIDTH`, `CYOLO_BENCH_BATCH`, `CYOLO_BENCH_ROWS`, `CYOLO_BENCH_COLS`).
#[test]
#[ignore = "slow: a benchmark"]
fn bench_training_throughput() {
    let env = |k: &str, d: f32| {
        std::env::var(k)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(d)
    };
    let net = NetConfig::new(
        env("CYOLO_BENCH_ROWS", 256.0) as usize,
        env("CYOLO_BENCH_COLS", 512.0) as usize,
    )
    .with_width(env("CYOLO_BENCH_WIDTH", 1.0));
    let batch = env("CYOLO_BENCH_BATCH", 4.0) as usize;
    let r = trainer::bench::bench(&net, batch, 3, 1).unwrap();
    println!(
        "{}x{} width {} batch {batch}: {} params, {:.3} s/step, {:.2} frames/s ({})",
        net.rows, net.cols, net.width, r.params, r.step_s, r.frames_per_s, r.backend
    );
    assert!(r.frames_per_s > 0.0);
}
