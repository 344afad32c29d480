//! The training loop: Adam with warm-up + cosine learning rate on the autodiff Flex backend,
//! a prefetching data loader, per-step CSV log and loss-curve PNG, a checkpoint every
//! epoch (resumable), validation after each epoch with the official KITTI metric
//! ([`validate::METRIC`]: BEV AP at IoU 0.5 for every class, Moderate, AP|R40, inside
//! the model's BEV region, as fractions in 0..1), and export of the best epoch to ONNX with provenance.
//!
//! Run directory layout:
//!
//! | path | content |
//! |------|---------|
//! | `train_config.json` | the [`TrainConfig`] |
//! | `state.json` | [`RunState`]: epochs done, best epoch, per-epoch history |
//! | `log.csv` | one row per step (`kind=train`) and per validation (`kind=val`: `val_map` and `ap_<class>`, [`validate::METRIC`] in 0..1) |
//! | `loss.png` | loss curve (grey/blue) and validation mAP (red) |
//! | `checkpoints/epoch-NNN/` | `model.bpk`, `config.json`, `provenance.json`, `optim.bpk` |
//! | `model.onnx` | the exported best epoch (unless `--out` says elsewhere) |

pub mod bench;
pub mod log;
mod run;
pub mod validate;

use run::run_epochs;

use std::collections::BTreeMap;
use std::io::{IsTerminal, Write};
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use burn::config::Config;
use burn::module::Module;
use burn::optim::{AdamConfig, GradientsParams, ModuleOptimizer, decay::WeightDecayConfig};
use burn::tensor::{Device, Tensor, TensorData};
use serde::{Deserialize, Serialize};

use super::data::mix::SourceConfig;
use super::data::{
    AugmentConfig, Batch, DataError, FrameSource, GtDatabase, Loader, LoaderConfig, Mix,
    PasteConfig,
};
use super::export::{self, ExportError, ProvenanceOverrides};
use super::loss::{HeadTargets, LossConfig, LossError, LossParts, yolo_euler_loss};
use super::net::{ComplexYolo, NetConfig, NetError};
use crate::model::{ModelMeta, Provenance};
use log::{CsvLog, LogRow};

/// Everything that defines a training run (saved as `train_config.json` in the run dir).
#[derive(Config, Debug)]
pub struct TrainConfig {
    /// The network.
    pub net: NetConfig,
    /// KITTI-format dataset root (holding `training/` and `ImageSets/`), the one source
    /// when `sources` is empty.
    pub data: String,
    /// Data sources with sampling weights (empty: `data` with `train_split` and
    /// `val_split`).
    #[config(default = "Vec::new()")]
    pub sources: Vec<SourceConfig>,
    /// Frames an epoch (0: every training frame of every source once).
    #[config(default = 0)]
    pub epoch_frames: usize,
    /// Ground-truth pasting.
    #[config(default = "PasteConfig::new()")]
    pub paste: PasteConfig,
    /// A checkpoint directory whose weights start the run (empty: a fresh network).
    #[config(default = "String::new()")]
    pub init_from: String,
    /// Training split (`ImageSets/<name>.txt`; empty: every velodyne frame).
    #[config(default = "String::from(\"train\")")]
    pub train_split: String,
    /// Validation split (empty, missing or without frames: no validation).
    #[config(default = "String::from(\"val\")")]
    pub val_split: String,
    /// Human description of the data for the model's provenance (empty: derived).
    #[config(default = "String::new()")]
    pub data_description: String,
    /// Epochs.
    #[config(default = 30)]
    pub epochs: usize,
    /// Frames per batch.
    #[config(default = 4)]
    pub batch_size: usize,
    /// Peak learning rate.
    #[config(default = 1e-3)]
    pub lr: f64,
    /// Linear warm-up, in epochs (fractions allowed), then cosine decay.
    #[config(default = 1.0)]
    pub warmup_epochs: f64,
    /// The cosine ends at `lr · min_lr_ratio`.
    #[config(default = 0.02)]
    pub min_lr_ratio: f64,
    /// Adam β1.
    #[config(default = 0.9)]
    pub beta1: f32,
    /// Adam β2.
    #[config(default = 0.999)]
    pub beta2: f32,
    /// L2 weight decay.
    #[config(default = 5e-4)]
    pub weight_decay: f32,
    /// Seed of initialisation, shuffling and augmentation.
    #[config(default = 7)]
    pub seed: u64,
    /// Training augmentation.
    #[config(default = "AugmentConfig::new()")]
    pub augment: AugmentConfig,
    /// Loss weights.
    #[config(default = "LossConfig::new()")]
    pub loss: LossConfig,
    /// Non-best anchors above this size IoU are left out of the no-object term (≤ 0: off).
    #[config(default = 0.5)]
    pub ignore_iou: f32,
    /// Data-loading threads.
    #[config(default = 2)]
    pub workers: usize,
    /// Validate every this many epochs (0: never; the last epoch always validates).
    #[config(default = 1)]
    pub val_every: usize,
    /// Validate on at most this many frames (0: all).
    #[config(default = 0)]
    pub val_max_frames: usize,
    /// Stop each epoch after this many steps (0: the whole split); for smoke tests.
    #[config(default = 0)]
    pub max_steps_per_epoch: usize,
    /// Score threshold of the detections that enter the validation AP ([`validate::METRIC`]);
    /// the default is `cyolo eval --min-score`'s, so both report the same AP.
    #[config(default = 0.01)]
    pub val_score: f32,
    /// Initial objectness probability: the heads' confidence biases start at its logit, so
    /// the thousands of empty cells do not dominate the first steps (0: keep the random init).
    #[config(default = 0.01)]
    pub conf_prior: f32,
}

impl TrainConfig {
    /// The run's data sources: `sources`, or `data` with the two splits.
    pub fn data_sources(&self) -> Vec<SourceConfig> {
        if !self.sources.is_empty() {
            return self.sources.clone();
        }
        vec![
            SourceConfig::new(self.data.clone())
                .with_train_split(self.train_split.clone())
                .with_val_split(if self.val_split.is_empty() {
                    "-".into()
                } else {
                    self.val_split.clone()
                }),
        ]
    }
}

/// Validation of one source in one epoch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SourceVal {
    /// The source's path and split.
    pub source: String,
    /// Mean AP over its classes with ground truth ([`validate::METRIC`], 0..1).
    pub map: Option<f32>,
    /// AP per class.
    pub ap: Vec<Option<f32>>,
    /// False positives per frame at the model's default score.
    #[serde(default)]
    pub fp_per_frame: Option<f32>,
    /// AP per class with the recall points sampled from the curve (not capped on small
    /// sets, see [`crate::eval::sampled`]).
    #[serde(default)]
    pub sampled_ap: Vec<Option<f32>>,
}

/// What happened in one epoch.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EpochSummary {
    /// Epoch, from 1.
    pub epoch: usize,
    /// Global step at the end of the epoch.
    pub step: usize,
    /// Mean training loss of the epoch.
    pub train_loss: f32,
    /// Training throughput.
    pub frames_per_s: f64,
    /// Validation mean AP, [`validate::METRIC`] in 0..1 (None: not validated or no
    /// ground truth that counts).
    pub val_map: Option<f32>,
    /// Validation AP per class (class order of the model), [`validate::METRIC`] in 0..1;
    /// with several validated sources, the mean over the sources that have the class.
    pub val_ap: Vec<Option<f32>>,
    /// Per validated source (`val_map` is the mean of their `map`s).
    #[serde(default)]
    pub val_sources: Vec<SourceVal>,
}

/// Progress of a run (`state.json`), enough to resume it.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
pub struct RunState {
    /// Completed epochs.
    pub epochs_done: usize,
    /// Optimiser steps taken.
    pub step: usize,
    /// The epoch with the best validation mAP (else the last one).
    pub best_epoch: Option<usize>,
    /// Per-epoch history.
    pub history: Vec<EpochSummary>,
    /// `(step, loss)` of every step, for the loss curve.
    pub step_losses: Vec<(usize, f32)>,
    /// Steps skipped because the loss was not finite.
    pub skipped_steps: usize,
}

/// Why training failed.
#[derive(Debug, thiserror::Error)]
pub enum TrainError {
    /// Reading the data failed.
    #[error(transparent)]
    Data(#[from] DataError),
    /// The loss could not be computed.
    #[error(transparent)]
    Loss(#[from] LossError),
    /// A checkpoint or export failed.
    #[error(transparent)]
    Export(#[from] ExportError),
    /// The network config is invalid.
    #[error(transparent)]
    Net(#[from] NetError),
    /// Validation could not read a frame's labels or calibration for the KITTI metric.
    #[error("validation: {0}")]
    Eval(#[from] crate::eval::EvalError),
    /// Validation inference (the network through the detector) failed.
    #[error("validation inference: {0}")]
    Inference(#[from] crate::engine::EngineError),
    /// A run-directory file could not be read or written.
    #[error("{path}: {msg}")]
    File {
        /// The file.
        path: PathBuf,
        /// What went wrong.
        msg: String,
    },
    /// The configuration is unusable.
    #[error("invalid training config: {0}")]
    Config(String),
    /// The loss diverged.
    #[error("loss is not finite for {0} consecutive steps (last at step {1}); lower --lr")]
    Diverged(usize, usize),
}

fn file_err(path: &Path) -> impl FnOnce(std::io::Error) -> TrainError + '_ {
    move |e| TrainError::File {
        path: path.to_path_buf(),
        msg: e.to_string(),
    }
}

/// Options of one invocation that are not part of the run's identity.
#[derive(Debug, Clone, Default)]
pub struct RunOptions {
    /// Where the best epoch's ONNX goes (default `RUN_DIR/model.onnx`).
    pub out: Option<PathBuf>,
    /// Print a progress bar with loss, speed and ETA to stderr (redrawn in place on a
    /// terminal, a line every 10 s otherwise).
    pub progress: bool,
}

/// The result of a finished run.
#[derive(Debug, Clone)]
pub struct TrainReport {
    /// The run's state at the end.
    pub state: RunState,
    /// The ONNX file written.
    pub onnx: PathBuf,
    /// Its metadata.
    pub meta: ModelMeta,
}

/// The learning rate at optimiser step `step` (0-based) of `total`: linear warm-up over
/// `warmup` steps from `base / warmup` to `base`, then a cosine to `base · min_ratio`.
pub fn lr_at(step: usize, total: usize, warmup: usize, base: f64, min_ratio: f64) -> f64 {
    if step < warmup {
        return base * (step + 1) as f64 / warmup as f64;
    }
    let span = total.saturating_sub(warmup).max(1);
    let t = ((step - warmup) as f64 / span as f64).clamp(0.0, 1.0);
    let min = base * min_ratio;
    min + (base - min) * 0.5 * (1.0 + (std::f64::consts::PI * t).cos())
}

/// The checkpoint directory of `epoch`.
pub fn checkpoint_dir(run_dir: &Path, epoch: usize) -> PathBuf {
    run_dir
        .join("checkpoints")
        .join(format!("epoch-{epoch:03}"))
}

/// Optimiser state file inside a checkpoint directory.
pub const OPTIMIZER_FILE: &str = "optim.bpk";

/// `git rev-parse HEAD` of the working directory, if there is one.
pub fn git_revision() -> Option<String> {
    let out = std::process::Command::new("git")
        .args(["rev-parse", "HEAD"])
        .output()
        .ok()?;
    let rev = String::from_utf8(out.stdout).ok()?.trim().to_string();
    (out.status.success() && !rev.is_empty()).then_some(rev)
}

fn adam(cfg: &TrainConfig) -> ModuleOptimizer {
    adam_with(cfg.beta1, cfg.beta2, cfg.weight_decay)
}

/// Adam with the default β1 0.9, β2 0.999 and weight decay 5e-4.
pub fn adam_default() -> ModuleOptimizer {
    adam_with(0.9, 0.999, 5e-4)
}

fn adam_with(beta1: f32, beta2: f32, weight_decay: f32) -> ModuleOptimizer {
    let mut adam = AdamConfig::new()
        .with_beta_1(beta1)
        .with_beta_2(beta2)
        .with_epsilon(1e-8);
    if weight_decay > 0.0 {
        adam = adam.with_weight_decay(Some(WeightDecayConfig::new(weight_decay)));
    }
    adam.init()
}

/// Uploads a batch's input and targets to `device`.
pub fn batch_tensors(
    batch: &Batch,
    meta: &ModelMeta,
    device: &Device,
) -> (Tensor<4>, Vec<HeadTargets>) {
    let dims = [batch.len(), 3, meta.bev.rows, meta.bev.cols];
    let input = Tensor::<4>::from_data(TensorData::new(batch.input.clone(), dims), device);
    let targets = batch
        .heads
        .iter()
        .map(|h| HeadTargets::from_batch(h, device))
        .collect();
    (input, targets)
}

/// One optimiser step on `batch`. Returns the updated model and the loss parts; a
/// non-finite loss skips the update (`None`).
pub fn train_step(
    model: ComplexYolo,
    optim: &mut ModuleOptimizer,
    input: Tensor<4>,
    targets: &[HeadTargets],
    loss_cfg: &LossConfig,
    lr: f64,
) -> Result<(ComplexYolo, LossParts, bool), LossError> {
    let outputs = model.forward(input);
    let loss = yolo_euler_loss(&outputs, targets, loss_cfg)?;
    let parts = loss.parts();
    if !parts.total.is_finite() {
        return Ok((model, parts, false));
    }
    let grads = GradientsParams::from_grads(loss.total.backward(), &model);
    let model = optim.step(lr, model, grads);
    Ok((model, parts, true))
}

/// Sets the confidence-channel biases of both heads' output convolutions to
/// `logit(prior)` (a fresh model only; `prior` outside (0, 1) leaves the model unchanged).
pub fn with_objectness_prior(mut model: ComplexYolo, net: &NetConfig, prior: f32) -> ComplexYolo {
    if !(prior > 0.0 && prior < 1.0) {
        return model;
    }
    let logit = (prior / (1.0 - prior)).ln();
    let fields = crate::model::BOX_FIELDS + net.num_classes;
    let set = |conv: &mut burn::nn::conv::Conv2d, anchors: usize| {
        if let Some(bias) = conv.bias.take() {
            let t = bias.val();
            let device = t.device();
            let mut v = t
                .into_data()
                .convert::<f32>()
                .try_to_vec::<f32>()
                .unwrap_or_default();
            for a in 0..anchors {
                if let Some(b) = v.get_mut(a * fields + 6) {
                    *b = logit;
                }
            }
            let n = v.len();
            conv.bias = Some(burn::module::Param::from_data(
                TensorData::new(v, [n]),
                &device,
            ));
        }
    };
    set(&mut model.head8.out, net.anchors[0].len());
    set(&mut model.head16.out, net.anchors[1].len());
    model
}

fn save_json<T: Serialize>(path: &Path, value: &T) -> Result<(), TrainError> {
    let json = serde_json::to_string_pretty(value).map_err(|e| TrainError::File {
        path: path.to_path_buf(),
        msg: e.to_string(),
    })?;
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, json).map_err(file_err(&tmp))?;
    std::fs::rename(&tmp, path).map_err(file_err(path))
}

/// Reads `RUN_DIR/train_config.json` and `RUN_DIR/state.json`.
pub fn load_run(run_dir: &Path) -> Result<(TrainConfig, RunState), TrainError> {
    let cfg_path = run_dir.join("train_config.json");
    let cfg = TrainConfig::load(&cfg_path).map_err(|e| TrainError::File {
        path: cfg_path.clone(),
        msg: e.to_string(),
    })?;
    let state_path = run_dir.join("state.json");
    let state = match std::fs::read_to_string(&state_path) {
        Ok(text) => serde_json::from_str(&text).map_err(|e| TrainError::File {
            path: state_path.clone(),
            msg: e.to_string(),
        })?,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => RunState::default(),
        Err(e) => return Err(file_err(&state_path)(e)),
    };
    Ok((cfg, state))
}

fn check_config(cfg: &TrainConfig) -> Result<(), TrainError> {
    cfg.net.validate()?;
    if cfg.batch_size == 0 || cfg.epochs == 0 {
        return Err(TrainError::Config(
            "epochs and batch size must be positive".into(),
        ));
    }
    if !(cfg.lr.is_finite() && cfg.lr > 0.0) {
        return Err(TrainError::Config(format!(
            "lr {} must be positive",
            cfg.lr
        )));
    }
    Ok(())
}

/// Starts a new run in `run_dir` (which must not hold a run already) and trains it to the end.
pub fn train(
    cfg: TrainConfig,
    run_dir: &Path,
    opts: &RunOptions,
) -> Result<TrainReport, TrainError> {
    check_config(&cfg)?;
    if run_dir.join("state.json").exists() {
        return Err(TrainError::Config(format!(
            "{} already holds a run; pass --resume to continue it or pick another --run-dir",
            run_dir.display()
        )));
    }
    std::fs::create_dir_all(run_dir).map_err(file_err(run_dir))?;
    let cfg_path = run_dir.join("train_config.json");
    cfg.save(&cfg_path).map_err(file_err(&cfg_path))?;
    run_epochs(cfg, RunState::default(), run_dir, opts)
}

/// Continues the run in `run_dir` from its last checkpoint; `epochs` (if given) replaces the
/// configured total.
pub fn resume(
    run_dir: &Path,
    epochs: Option<usize>,
    opts: &RunOptions,
) -> Result<TrainReport, TrainError> {
    let (mut cfg, state) = load_run(run_dir)?;
    if let Some(e) = epochs {
        cfg.epochs = e;
        let cfg_path = run_dir.join("train_config.json");
        cfg.save(&cfg_path).map_err(file_err(&cfg_path))?;
    }
    check_config(&cfg)?;
    run_epochs(cfg, state, run_dir, opts)
}

fn best_epoch(history: &[EpochSummary]) -> Option<usize> {
    let validated = history
        .iter()
        .filter_map(|h| h.val_map.map(|m| (h.epoch, m)))
        .max_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)));
    validated.map(|v| v.0).or(history.last().map(|h| h.epoch))
}

/// Provenance AP entries `bev_ap50_moderate_r40/<class>`: [`validate::METRIC`] in 0..1 (classes
/// without ground truth are left out).
pub fn ap_map(classes: &[&str], ap: &[Option<f32>]) -> BTreeMap<String, f32> {
    classes
        .iter()
        .zip(ap)
        .filter_map(|(c, a)| a.map(|a| (format!("bev_ap50_moderate_r40/{c}"), a)))
        .collect()
}

fn ap_summary(classes: &[&str], ap: &[Option<f32>]) -> String {
    classes
        .iter()
        .zip(ap)
        .map(|(c, a)| match a {
            Some(a) => format!("{c} {a:.3}"),
            None => format!("{c} -"),
        })
        .collect::<Vec<_>>()
        .join(", ")
}

fn provenance_for(
    cfg: &TrainConfig,
    meta: &ModelMeta,
    description: &str,
    epoch: usize,
    ap: &[Option<f32>],
) -> Provenance {
    Provenance {
        trained: true,
        data: description.to_string(),
        epochs: epoch as u32,
        seed: Some(cfg.seed),
        git_revision: git_revision().unwrap_or_else(|| "unknown".into()),
        architecture: String::new(),
        ap: ap_map(&meta.class_names(), ap),
        created: export::now_iso8601(),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn lr_warms_up_then_follows_a_cosine() {
        let (total, warm, base) = (100, 10, 1e-3);
        assert!((lr_at(0, total, warm, base, 0.0) - 1e-4).abs() < 1e-12);
        assert!((lr_at(9, total, warm, base, 0.0) - 1e-3).abs() < 1e-12);
        assert!((lr_at(10, total, warm, base, 0.0) - 1e-3).abs() < 1e-12);
        assert!((lr_at(55, total, warm, base, 0.0) - 5e-4).abs() < 1e-9);
        assert!((lr_at(100, total, warm, base, 0.1) - 1e-4).abs() < 1e-12);
        let lrs: Vec<f64> = (10..100)
            .map(|s| lr_at(s, total, warm, base, 0.1))
            .collect();
        assert!(lrs.windows(2).all(|w| w[1] <= w[0]));
        assert!((lr_at(0, 10, 0, base, 0.0) - base).abs() < 1e-12);
    }

    #[test]
    fn best_epoch_prefers_validation_then_the_last() {
        let e = |epoch, m| EpochSummary {
            epoch,
            step: epoch * 10,
            train_loss: 1.0,
            frames_per_s: 1.0,
            val_map: m,
            val_ap: vec![],
            val_sources: vec![],
        };
        assert_eq!(
            best_epoch(&[e(1, Some(0.2)), e(2, Some(0.5)), e(3, Some(0.4))]),
            Some(2)
        );
        assert_eq!(best_epoch(&[e(1, None), e(2, None)]), Some(2));
        assert_eq!(best_epoch(&[]), None);
        let m = ap_map(&["Car", "Pedestrian"], &[Some(0.5), None]);
        assert_eq!(
            m.into_iter().collect::<Vec<_>>(),
            vec![("bev_ap50_moderate_r40/Car".to_string(), 0.5)]
        );
    }

    #[test]
    fn objectness_prior_sets_conf_biases_and_stays_trainable() {
        let net = NetConfig::new(32, 64).with_width(0.25);
        let device = Device::flex().autodiff();
        let model = with_objectness_prior(net.init(&device), &net, 0.01);
        let bias = |m: &ComplexYolo| -> Vec<f32> {
            let b = m.head16.out.bias.as_ref().unwrap().val();
            b.into_data().convert::<f32>().try_to_vec::<f32>().unwrap()
        };
        let b = bias(&model);
        let fields = 7 + net.num_classes;
        for a in 0..3 {
            assert!((b[a * fields + 6] - (0.01f32 / 0.99).ln()).abs() < 1e-5);
            assert!(b[a * fields].abs() < 1.0);
        }
        let meta = net.meta(Default::default());
        let mut optim = adam_default();
        let input = Tensor::<4>::ones([1, 3, 32, 64], &device);
        let targets: Vec<HeadTargets> = (0..2)
            .map(|h| {
                HeadTargets::from_batch(
                    &super::super::data::HeadBatch::for_head(&meta, h, 1),
                    &device,
                )
            })
            .collect();
        let (model, _, stepped) =
            train_step(model, &mut optim, input, &targets, &LossConfig::new(), 0.1).unwrap();
        assert!(stepped);
        assert_ne!(bias(&model), b, "the bias did not train");
    }

    #[test]
    fn train_config_round_trips_through_json() {
        let cfg = TrainConfig::new(
            NetConfig::new(64, 128).with_width(0.25),
            "data/synth".into(),
        )
        .with_epochs(3)
        .with_lr(2e-3);
        let text = burn::config::config_to_json(&cfg);
        let back: TrainConfig = serde_json::from_str(&text).unwrap();
        assert_eq!(back.epochs, 3);
        assert_eq!(back.net.rows, 64);
        assert_eq!(back.augment, cfg.augment);
        assert!((back.weight_decay - 5e-4).abs() < 1e-9);
    }
}
