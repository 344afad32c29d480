//! `cyolo export`: a training checkpoint (or a randomly initialised network) → ONNX model
//! file with the `complex_yolo` metadata.
//!
//! ```text
//! cyolo export --checkpoint runs/exp1/best --out models/trained.onnx
//! cyolo export --random --seed 0 --out models/complex-yolo-v1.onnx
//! ```

use anyhow::{Context, bail};
use complex_yolo::model::Provenance;
use complex_yolo::onnx::ModelInfo;
use complex_yolo::train::export::{
    ProvenanceOverrides, export_checkpoint, export_onnx, now_iso8601, save_checkpoint,
};
use complex_yolo::train::net::NetConfig;
use std::path::PathBuf;

/// Arguments of `cyolo export`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Checkpoint directory to export (`model.bpk` + `config.json` [+ `provenance.json`]).
    #[arg(
        long,
        env = "CYOLO_EXPORT_CHECKPOINT",
        conflicts_with = "random",
        required_unless_present = "random"
    )]
    pub checkpoint: Option<PathBuf>,
    /// Export a randomly initialised (untrained) network instead of a checkpoint.
    #[arg(long, env = "CYOLO_EXPORT_RANDOM")]
    pub random: bool,
    /// Seed of the random initialisation (with --random).
    #[arg(long, env = "CYOLO_EXPORT_SEED", default_value_t = 0)]
    pub seed: u64,
    /// BEV grid rows of the random network (a multiple of 16).
    #[arg(long, env = "CYOLO_EXPORT_ROWS", default_value_t = 256)]
    pub rows: usize,
    /// BEV grid columns of the random network (a multiple of 16).
    #[arg(long, env = "CYOLO_EXPORT_COLS", default_value_t = 512)]
    pub cols: usize,
    /// Channel multiplier of the random network.
    #[arg(long, env = "CYOLO_EXPORT_WIDTH", default_value_t = 1.0)]
    pub width: f32,
    /// Also save the random network as a checkpoint directory (for parity tests or fine-tuning).
    #[arg(long, env = "CYOLO_EXPORT_SAVE_CHECKPOINT")]
    pub save_checkpoint: Option<PathBuf>,
    /// Output ONNX file.
    #[arg(long, env = "CYOLO_EXPORT_OUT")]
    pub out: PathBuf,
    /// Git revision recorded in the provenance (default: `git rev-parse --short HEAD`, else "unknown").
    #[arg(long, env = "CYOLO_EXPORT_GIT_REVISION")]
    pub git_revision: Option<String>,
    /// Override the training-data description recorded in the provenance (checkpoints only).
    #[arg(long, env = "CYOLO_EXPORT_DATA")]
    pub data: Option<String>,
    /// Override the epoch count recorded in the provenance (checkpoints only).
    #[arg(long, env = "CYOLO_EXPORT_EPOCHS")]
    pub epochs: Option<u32>,
    /// Mark the checkpoint's weights as trained (true) or not (false) in the provenance.
    #[arg(long, env = "CYOLO_EXPORT_TRAINED")]
    pub trained: Option<bool>,
    /// Measured AP to record, `METRIC=VALUE` (e.g. `bev_ap50_moderate_r40/Car=0.71`); repeatable.
    #[arg(long = "ap", env = "CYOLO_EXPORT_AP", value_delimiter = ',')]
    pub ap: Vec<String>,
}

fn git_revision() -> String {
    std::process::Command::new("git")
        .args(["rev-parse", "--short", "HEAD"])
        .output()
        .ok()
        .filter(|o| o.status.success())
        .and_then(|o| String::from_utf8(o.stdout).ok())
        .map(|s| s.trim().to_string())
        .filter(|s| !s.is_empty())
        .unwrap_or_else(|| "unknown".into())
}

/// Runs `cyolo export`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let rev = args.git_revision.clone().unwrap_or_else(git_revision);
    let meta = if args.random {
        let cfg = NetConfig::new(args.rows, args.cols).with_width(args.width);
        cfg.validate()?;
        let device = burn::tensor::Device::flex();
        device.seed(args.seed);
        // Seed-determined random weights; batch norms get random affine parts and running
        // statistics from one pass over a seed-determined random BEV batch.
        let model = cfg.init(&device);
        let calib = burn::tensor::Tensor::<4>::random(
            [2, 3, cfg.rows, cfg.cols],
            burn::tensor::Distribution::Default,
            &device,
        );
        let model = model.randomize_batch_norms(calib, args.seed);
        let provenance = Provenance {
            trained: false,
            data: format!("none (random initialisation, seed {})", args.seed),
            epochs: 0,
            seed: Some(args.seed),
            git_revision: rev,
            created: now_iso8601(),
            ..Default::default()
        };
        if let Some(dir) = &args.save_checkpoint {
            save_checkpoint(&model, &cfg, Some(&provenance), dir)
                .with_context(|| format!("saving checkpoint {}", dir.display()))?;
        }
        export_onnx(&model, &cfg, provenance, &args.out)
            .with_context(|| format!("exporting {}", args.out.display()))?
    } else {
        let Some(dir) = &args.checkpoint else {
            bail!("give --checkpoint DIR or --random");
        };
        let mut ap = std::collections::BTreeMap::new();
        for entry in &args.ap {
            let (k, v) = entry
                .split_once('=')
                .with_context(|| format!("--ap {entry:?}: expected METRIC=VALUE"))?;
            let v: f32 = v
                .trim()
                .parse()
                .with_context(|| format!("--ap {entry:?}: {v:?} is not a number"))?;
            ap.insert(k.trim().to_string(), v);
        }
        let overrides = ProvenanceOverrides {
            trained: args.trained,
            data: args.data.clone(),
            epochs: args.epochs,
            seed: None,
            git_revision: Some(rev),
            ap,
        };
        export_checkpoint(dir, &args.out, &overrides)
            .with_context(|| format!("exporting checkpoint {}", dir.display()))?
    };
    let info = ModelInfo::read(&args.out)?;
    let size = std::fs::metadata(&args.out).map(|m| m.len()).unwrap_or(0);
    outln!(
        "wrote {} ({} bytes): {} nodes, {} parameters, heads {:?}, trained={}",
        args.out.display(),
        size,
        info.node_count(),
        info.parameters,
        meta.heads
            .iter()
            .map(|h| h.output.as_str())
            .collect::<Vec<_>>(),
        meta.provenance.trained
    )?;
    Ok(())
}
