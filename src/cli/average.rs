//! `cyolo average`: the uniform mean of several checkpoints' weights, saved as a new
//! checkpoint directory (a "model soup" of fine-tunes of one start). Needs the cargo
//! feature `train`.
//!
//! ```text
//! cyolo average --checkpoint runs/a/checkpoints/epoch-002 --checkpoint runs/b/checkpoints/epoch-002 \
//!   --out runs/soup
//! cyolo export --checkpoint runs/soup --out models/soup.onnx
//! ```

use anyhow::Context;
use complex_yolo::train::average::average_checkpoints;
use complex_yolo::train::export::{now_iso8601, save_checkpoint};
use std::path::PathBuf;

/// Arguments of `cyolo average`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// A checkpoint directory (`model.bpk` + `config.json`), repeatable, at least two; all
    /// must have the same network config. In the env var, separate them with `,`.
    #[arg(
        long = "checkpoint",
        env = "CYOLO_AVERAGE_CHECKPOINTS",
        value_delimiter = ',',
        required = true,
        num_args = 1
    )]
    pub checkpoints: Vec<PathBuf>,
    /// Output checkpoint directory (created; its files are overwritten).
    #[arg(long, env = "CYOLO_AVERAGE_OUT")]
    pub out: PathBuf,
}

/// Runs `cyolo average`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let device = burn::tensor::Device::flex();
    let avg = average_checkpoints(&args.checkpoints, &device)?;
    let names: Vec<String> = args
        .checkpoints
        .iter()
        .map(|p| p.display().to_string())
        .collect();
    let mut provenance = avg.provenance.unwrap_or_default();
    provenance.trained = true;
    provenance.data = format!(
        "uniform weight average of {} checkpoints ({}); the first was trained on: {}",
        names.len(),
        names.join(", "),
        provenance.data
    );
    provenance.created = now_iso8601();
    save_checkpoint(&avg.model, &avg.config, Some(&provenance), &args.out)
        .with_context(|| format!("saving checkpoint {}", args.out.display()))?;
    outln!(
        "wrote {}: mean of {} checkpoints",
        args.out.display(),
        names.len()
    )?;
    Ok(())
}
