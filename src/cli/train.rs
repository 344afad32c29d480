//! `cyolo train`: train Complex-YOLOv1 on a KITTI-format directory (KITTI, `cyolo synth`
//! output, your own recordings), resume a run, or measure training throughput (`--bench`).
//! Needs the cargo feature `train`.

use std::path::PathBuf;

/// Arguments of `cyolo train`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// KITTI-format dataset root (holding `training/{velodyne,label_2,calib}` and `ImageSets/`).
    #[arg(long, env = "CYOLO_TRAIN_DATA")]
    pub data: Option<PathBuf>,
    /// A data source, repeatable:
    /// `PATH[,split=S][,val=S][,weight=W][,fov=camera|all][,level=synth|off]` (PATH in
    /// the KITTI object or tracking layout; splits are `ImageSets/<S>.txt` or a path to an
    /// ids file, for the tracking layout of sequences `SSSS` or frames `SSSS/FFFFFF`;
    /// `val=-`: not validated; `fov=camera`,
    /// the default: labelled only in the camera's view, as real KITTI frames and `cyolo
    /// synth` output are; `fov=all` for data labelled all round; `level=synth`: level each
    /// frame by its synth.json pose and raise it to the model's 1.73 m, as a served pole
    /// sensor is, for `cyolo synth --mount pole` output). Replaces `--data`. In the env
    /// var, separate sources with `;`.
    #[arg(
        long = "source",
        env = "CYOLO_TRAIN_SOURCES",
        value_delimiter = ';',
        value_name = "SPEC"
    )]
    pub sources: Vec<String>,
    /// Frames an epoch, drawn from the sources by weight (0: each training frame once).
    #[arg(long, env = "CYOLO_TRAIN_EPOCH_FRAMES", default_value_t = 0)]
    pub epoch_frames: usize,
    /// Start from this checkpoint directory's weights (e.g. `models/complex-yolo-v1.ckpt`)
    /// with a fresh optimiser and schedule. Its width must be this run's; its grid may
    /// differ (`--rows 512 --cols 1024` fine-tunes the 256 × 512 model at the thesis's grid).
    #[arg(long, env = "CYOLO_TRAIN_INIT_FROM", value_name = "CKPT_DIR")]
    pub init_from: Option<PathBuf>,
    /// Paste database objects (ground-truth sampling) into training frames.
    #[arg(long, env = "CYOLO_TRAIN_PASTE")]
    pub paste: bool,
    /// Most objects pasted per frame, per class in the model's order (Car, Pedestrian,
    /// Cyclist), comma-separated.
    #[arg(
        long,
        env = "CYOLO_TRAIN_PASTE_MAX",
        value_delimiter = ',',
        default_value = "8,5,5"
    )]
    pub paste_max: Vec<usize>,
    /// Probability that a pasted object is a real one, when the class has both.
    #[arg(long, env = "CYOLO_TRAIN_PASTE_REAL_FRACTION", default_value_t = 0.5)]
    pub paste_real_fraction: f32,
    /// At most this many frames per source feed the paste database.
    #[arg(long, env = "CYOLO_TRAIN_PASTE_DB_FRAMES", default_value_t = 400)]
    pub paste_db_frames: usize,
    /// Run directory: config, log.csv, loss.png, checkpoints/, model.onnx.
    #[arg(long, env = "CYOLO_TRAIN_RUN_DIR", default_value = "runs/train")]
    pub run_dir: PathBuf,
    /// Continue the run in this directory from its last checkpoint (its saved config is used;
    /// `--epochs` may raise the total).
    #[arg(long, env = "CYOLO_TRAIN_RESUME", value_name = "RUN_DIR")]
    pub resume: Option<PathBuf>,
    /// Where to write the best epoch's ONNX model (default `RUN_DIR/model.onnx`).
    #[arg(long, env = "CYOLO_TRAIN_OUT", value_name = "FILE.onnx")]
    pub out: Option<PathBuf>,
    /// Epochs.
    #[arg(long, env = "CYOLO_TRAIN_EPOCHS")]
    pub epochs: Option<usize>,
    /// Frames per batch.
    #[arg(long, env = "CYOLO_TRAIN_BATCH_SIZE", default_value_t = 4)]
    pub batch_size: usize,
    /// Peak learning rate (after the linear warm-up, before the cosine decay).
    #[arg(long, env = "CYOLO_TRAIN_LR", default_value_t = 1e-3)]
    pub lr: f64,
    /// Warm-up length in epochs (fractions allowed).
    #[arg(long, env = "CYOLO_TRAIN_WARMUP_EPOCHS", default_value_t = 1.0)]
    pub warmup_epochs: f64,
    /// Adam L2 weight decay.
    #[arg(long, env = "CYOLO_TRAIN_WEIGHT_DECAY", default_value_t = 5e-4)]
    pub weight_decay: f32,
    /// Seed of initialisation, shuffling and augmentation.
    #[arg(long, env = "CYOLO_TRAIN_SEED", default_value_t = 7)]
    pub seed: u64,
    /// BEV grid rows (multiple of 16).
    #[arg(long, env = "CYOLO_TRAIN_ROWS", default_value_t = 256)]
    pub rows: usize,
    /// BEV grid columns (multiple of 16).
    #[arg(long, env = "CYOLO_TRAIN_COLS", default_value_t = 512)]
    pub cols: usize,
    /// Channel width multiplier of the network.
    #[arg(long, env = "CYOLO_TRAIN_WIDTH", default_value_t = 1.0)]
    pub width: f32,
    /// Activation after every Conv → BatchNorm: `mish` (the thesis's), `leaky` (LeakyReLU,
    /// slope 0.1, as YOLOv4-tiny) or `relu`. ONNX Runtime has integer kernels for the last
    /// two, not for Mish, so an INT8 model wants one of them. With `--init-from`, the
    /// checkpoint's weights are fine-tuned with this activation whatever it was trained
    /// with; with `--resume` the run's saved config decides and this is ignored.
    #[arg(
        long,
        env = "CYOLO_TRAIN_ACTIVATION",
        default_value = "mish",
        value_parser = ["mish", "leaky", "relu"]
    )]
    pub activation: String,
    /// Training split name (`ImageSets/<name>.txt`); empty for every velodyne frame.
    #[arg(long, env = "CYOLO_TRAIN_TRAIN_SPLIT", default_value = "train")]
    pub train_split: String,
    /// Validation split name; empty (or a split the dataset lacks) for no validation.
    #[arg(long, env = "CYOLO_TRAIN_VAL_SPLIT", default_value = "val")]
    pub val_split: String,
    /// Validate every N epochs (the last epoch always validates).
    #[arg(long, env = "CYOLO_TRAIN_VAL_EVERY", default_value_t = 1)]
    pub val_every: usize,
    /// Validate on at most N frames (0: the whole split).
    #[arg(long, env = "CYOLO_TRAIN_VAL_MAX_FRAMES", default_value_t = 0)]
    pub val_max_frames: usize,
    /// Stop every epoch after N steps (0: the whole split).
    #[arg(long, env = "CYOLO_TRAIN_MAX_STEPS_PER_EPOCH", default_value_t = 0)]
    pub max_steps_per_epoch: usize,
    /// Data-loading threads.
    #[arg(long, env = "CYOLO_TRAIN_WORKERS", default_value_t = 2)]
    pub workers: usize,
    /// Turn augmentation off.
    #[arg(long, env = "CYOLO_TRAIN_NO_AUGMENT")]
    pub no_augment: bool,
    /// Global rotation about z, ± radians.
    #[arg(long, env = "CYOLO_TRAIN_ROTATION", default_value_t = std::f32::consts::FRAC_PI_4)]
    pub rotation: f32,
    /// Global rotation of the frames of `fov=all` sources (labelled all round: a pole's),
    /// ± radians, in place of `--rotation` (e.g. 3.14159 to turn them every way, so the
    /// part behind the sensor is seen too); unset: `--rotation`.
    #[arg(long, env = "CYOLO_TRAIN_ROTATION_ALL_ROUND")]
    pub rotation_all_round: Option<f32>,
    /// Per-object translation jitter, ± metres (0: off).
    #[arg(long, env = "CYOLO_TRAIN_JITTER", default_value_t = 0.0)]
    pub jitter: f32,
    /// Loss weight of the box and angle terms.
    #[arg(long, env = "CYOLO_TRAIN_LAMBDA_COORD", default_value_t = 5.0)]
    pub lambda_coord: f32,
    /// Loss weight of the no-object confidence term.
    #[arg(long, env = "CYOLO_TRAIN_LAMBDA_NOOBJ", default_value_t = 0.5)]
    pub lambda_noobj: f32,
    /// Per class in the model's order (Car, Pedestrian, Cyclist), comma-separated: the loss
    /// weight of that class's objects (box, angle, confidence and class terms; the
    /// no-object term is not weighted). Empty: 1 each.
    #[arg(long, env = "CYOLO_TRAIN_CLASS_WEIGHTS", value_delimiter = ',')]
    pub class_weights: Vec<f32>,
    /// Description of the data for the model's provenance (e.g. `synth seed=7 frames=2000`).
    #[arg(long, env = "CYOLO_TRAIN_DATA_DESCRIPTION", default_value = "")]
    pub data_description: String,
    /// No progress bar (loss, speed, ETA) on stderr.
    #[arg(long, env = "CYOLO_TRAIN_QUIET")]
    pub quiet: bool,
    /// Measure training throughput (frames/s) on synthetic input at --rows/--cols/--width/
    /// --batch-size instead of training.
    #[arg(long, env = "CYOLO_TRAIN_BENCH")]
    pub bench: bool,
    /// Timed steps of `--bench`.
    #[arg(long, env = "CYOLO_TRAIN_BENCH_STEPS", default_value_t = 5)]
    pub bench_steps: usize,
}

/// Runs `cyolo train`.
#[cfg(not(feature = "train"))]
pub fn run(_args: Args) -> anyhow::Result<()> {
    anyhow::bail!("cyolo was built without the `train` feature; rebuild with `--features train`")
}

/// Runs `cyolo train`.
#[cfg(feature = "train")]
pub fn run(args: Args) -> anyhow::Result<()> {
    use anyhow::Context;
    use complex_yolo::train::data::mix::SourceConfig;
    use complex_yolo::train::data::{AugmentConfig, PasteConfig};
    use complex_yolo::train::loss::LossConfig;
    use complex_yolo::train::net::NetConfig;
    use complex_yolo::train::trainer::{self, RunOptions, TrainConfig, bench};

    let activation = args.activation.parse().map_err(anyhow::Error::msg)?;
    let net = NetConfig::new(args.rows, args.cols)
        .with_width(args.width)
        .with_activation(activation);
    if args.bench {
        net.validate()?;
        let r = bench::bench(&net, args.batch_size, args.bench_steps.max(1), 1)?;
        outln!(
            "train bench {}x{} width {} {} batch {} ({} params): {}: {:.3} s/step, {:.2} frames/s",
            args.rows,
            args.cols,
            args.width,
            args.activation,
            r.batch,
            r.params,
            r.backend,
            r.step_s,
            r.frames_per_s
        )?;
        outln!("ndarray: not compiled in (the burn `ndarray` feature is off)")?;
        return Ok(());
    }
    let opts = RunOptions {
        out: args.out.clone(),
        progress: !args.quiet,
    };
    let report = if let Some(dir) = &args.resume {
        trainer::resume(dir, args.epochs, &opts)
            .with_context(|| format!("resuming the run in {}", dir.display()))?
    } else {
        let sources = args
            .sources
            .iter()
            .map(|spec| SourceConfig::parse(spec).map_err(anyhow::Error::msg))
            .collect::<anyhow::Result<Vec<_>>>()?;
        let data = match (&args.data, sources.first()) {
            (Some(d), _) => d.clone(),
            (None, Some(first)) => PathBuf::from(&first.path),
            (None, None) => anyhow::bail!(
                "--data DIR or --source SPEC is required (or --resume RUN_DIR, or --bench)"
            ),
        };
        if args.data.is_some() && !sources.is_empty() {
            anyhow::bail!("give either --data or --source, not both");
        }
        let paste = PasteConfig::new()
            .with_enabled(args.paste)
            .with_max_per_class(args.paste_max.clone())
            .with_real_fraction(args.paste_real_fraction)
            .with_db_frames_per_source(args.paste_db_frames);
        let augment = AugmentConfig::new()
            .with_enabled(!args.no_augment)
            .with_rotation(args.rotation)
            .with_rotation_all_round(args.rotation_all_round)
            .with_jitter_translation(args.jitter);
        let loss = LossConfig::new()
            .with_lambda_coord(args.lambda_coord)
            .with_lambda_noobj(args.lambda_noobj)
            .with_class_weights(
                (!args.class_weights.is_empty()).then(|| args.class_weights.clone()),
            );
        if let Some(w) = args
            .class_weights
            .iter()
            .find(|w| !w.is_finite() || **w < 0.0)
        {
            anyhow::bail!("--class-weights: {w} is not a finite weight ≥ 0");
        }
        let mut cfg = TrainConfig::new(net, data.to_string_lossy().into_owned())
            .with_batch_size(args.batch_size)
            .with_lr(args.lr)
            .with_warmup_epochs(args.warmup_epochs)
            .with_weight_decay(args.weight_decay)
            .with_seed(args.seed)
            .with_train_split(args.train_split.clone())
            .with_val_split(args.val_split.clone())
            .with_val_every(args.val_every)
            .with_val_max_frames(args.val_max_frames)
            .with_max_steps_per_epoch(args.max_steps_per_epoch)
            .with_workers(args.workers)
            .with_augment(augment)
            .with_loss(loss)
            .with_data_description(args.data_description.clone())
            .with_sources(sources)
            .with_epoch_frames(args.epoch_frames)
            .with_paste(paste)
            .with_init_from(
                args.init_from
                    .as_ref()
                    .map(|p| p.to_string_lossy().into_owned())
                    .unwrap_or_default(),
            );
        if let Some(e) = args.epochs {
            cfg = cfg.with_epochs(e);
        }
        trainer::train(cfg, &args.run_dir, &opts)
            .with_context(|| format!("training into {}", args.run_dir.display()))?
    };
    let best = report.state.best_epoch.unwrap_or(report.state.epochs_done);
    outln!(
        "trained {} epochs ({} steps); best epoch {best}; wrote {}",
        report.state.epochs_done,
        report.state.step,
        report.onnx.display()
    )?;
    for (k, v) in &report.meta.provenance.ap {
        outln!("  {k}: {v:.4}")?;
    }
    Ok(())
}
