//! `cyolo eval`: the official KITTI object metric (2D / BEV / 3D, AP|R11 and AP|R40,
//! easy / moderate / hard, official and 0.5 IoU) over a KITTI-format directory, with
//! the detections read from a directory of KITTI label files (`--pred`) or produced by
//! running a model on every velodyne frame (`--model`, timed for the FPS column).
//! Writes `eval.md`, `eval.json` and PR-curve PNGs into `--out` (and, with `--model`,
//! the detections as KITTI labels under `--out/pred/`), and prints the Markdown.
//! `--region` picks the objects that count: every labelled one (the official metric) or
//! only those inside the model's BEV region; `--fov` also limits them to the camera's
//! field of view (by default on real data, off on simulator output). Besides AP the report
//! gives false positives per frame at the model's default score.

use anyhow::Context;
use complex_yolo::engine::{Device, EngineConfig};
use complex_yolo::eval::{self, DontCarePolicy, EvalConfig, Fov, RunInfo};
use complex_yolo::kitti::Dataset;
use complex_yolo::pipeline::Detector;
use complex_yolo::synth::Levelling;
use std::path::PathBuf;

/// Arguments of `cyolo eval`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// KITTI-format directory with velodyne/, label_2/, calib/ (image_2/ and
    /// ImageSets/ optional), e.g. data/kitti/training.
    #[arg(long, env = "CYOLO_EVAL_DATA")]
    pub data: PathBuf,
    /// Split: frame ids from ImageSets/<SPLIT>.txt; every velodyne frame when absent.
    #[arg(long, env = "CYOLO_EVAL_SPLIT")]
    pub split: Option<String>,
    /// Directory of KITTI label files with a 16th score field, one `<id>.txt` per frame
    /// (a missing file counts as no detections). Excludes --model; one of the two that
    /// comes from the environment gives way to the other given as a flag.
    #[arg(long, env = "CYOLO_EVAL_PRED", required_unless_present = "model")]
    pub pred: Option<PathBuf>,
    /// ONNX model (with complex_yolo metadata) to run on every velodyne frame (CYOLO_MODEL,
    /// as for the other commands; no default, since --pred may be given instead).
    #[arg(long, env = "CYOLO_MODEL")]
    pub model: Option<PathBuf>,
    /// Output directory for eval.md, eval.json and pr_<class>.png.
    #[arg(long, env = "CYOLO_EVAL_OUT", default_value = "eval-out")]
    pub out: PathBuf,
    /// Decode score threshold when running a model: low, so the PR curves are complete.
    #[arg(long, env = "CYOLO_EVAL_MIN_SCORE", default_value_t = 0.01)]
    pub min_score: f32,
    /// Score threshold of the precision / recall / F1 table (Table 4.1); default: the
    /// model's default score threshold, or 0.5 with --pred.
    #[arg(long, env = "CYOLO_EVAL_SCORE_THRESHOLD")]
    pub score_threshold: Option<f32>,
    /// Apply the DontCare rule (2D image overlap) in the BEV and 3D metrics too; the
    /// devkit applies it in the 2D metric only.
    #[arg(long, env = "CYOLO_EVAL_DONTCARE_ALL_METRICS")]
    pub dontcare_all_metrics: bool,
    /// Which objects count: `all` (every labelled object, the official devkit metric) or
    /// `model` (only ground truth and detections whose LiDAR-frame centre lies inside the
    /// model's BEV region from its metadata; the rest are ignored, as the devkit ignores
    /// objects that fail the difficulty filter). Default: `model` with --model, `all` with
    /// --pred; `model` needs --model. eval.md's header line states the region used.
    #[arg(long, env = "CYOLO_EVAL_REGION", value_enum)]
    pub region: Option<RegionChoice>,
    /// Camera field of view: `camera` counts only ground truth and detections whose
    /// centre lies inside the horizontal extent of the left camera's image (about ±40°
    /// around ahead; KITTI labels nothing outside it, so there a detection is neither hit
    /// nor miss; `cyolo synth` labels by the same rule), the default; `all` every
    /// direction, for data labelled all round. Needs the frames' calib/ files; eval.md's
    /// header line states the choice.
    #[arg(long, env = "CYOLO_EVAL_FOV", value_enum, default_value_t = FovChoice::Camera)]
    pub fov: FovChoice,
    /// `synth`: level each frame of a pole-mounted `cyolo synth` folder by its synth.json
    /// pose and raise it to the model's 1.73 m before running the model, as a served pole
    /// sensor is (boxes go back to the labels' frame); `off`, the default: frames as read.
    /// With --pred it only checks that the folder has levelling poses.
    #[arg(long, env = "CYOLO_EVAL_LEVEL", value_enum, default_value_t = LevelChoice::Off)]
    pub level: LevelChoice,
    /// Classes to evaluate, comma separated.
    #[arg(
        long,
        env = "CYOLO_EVAL_CLASSES",
        value_delimiter = ',',
        default_value = "Car,Pedestrian,Cyclist"
    )]
    pub classes: Vec<String>,
    /// Earlier eval.json files whose rows join the comparison table (Table 4.2), comma
    /// separated or repeated.
    #[arg(long, env = "CYOLO_EVAL_COMPARE", value_delimiter = ',')]
    pub compare: Vec<PathBuf>,
    /// Name of this run in the comparison table (default: the model or prediction path).
    #[arg(long, env = "CYOLO_EVAL_NAME")]
    pub name: Option<String>,
    /// Frame draws of the bootstrap intervals beside the false positives per frame and the
    /// recall-sampled AP (the 5th–95th percentile over draws of the frames with
    /// replacement: how far a figure on a small set could move); 0: none. Sets of more
    /// than 1000 frames get none.
    #[arg(long, env = "CYOLO_EVAL_BOOTSTRAP", default_value_t = 1000)]
    pub bootstrap: usize,
    /// Evaluate only the first N frames of the split (0: all).
    #[arg(long, env = "CYOLO_EVAL_LIMIT", default_value_t = 0)]
    pub limit: usize,
    /// Inference device with --model: cpu, cuda or auto.
    #[arg(long, env = "CYOLO_EVAL_DEVICE", default_value = "auto")]
    pub device: Device,
    /// ONNX Runtime intra-op threads with --model (0: the runtime's default).
    #[arg(long, env = "CYOLO_EVAL_THREADS", default_value_t = 0)]
    pub threads: usize,
}

/// Which objects `cyolo eval` counts.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum RegionChoice {
    /// Only objects inside the model's BEV region.
    Model,
    /// Every labelled object (the official metric).
    All,
}

/// Whether `cyolo eval` levels a pole-mounted data set's frames.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum LevelChoice {
    /// Frames as read.
    Off,
    /// Levelled by synth.json's poses and raised to the model's sensor height.
    Synth,
}

/// Whether `cyolo eval` limits the objects to the camera's field of view.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum FovChoice {
    /// Only objects inside the camera image's horizontal extent.
    Camera,
    /// Every direction.
    All,
}

impl From<FovChoice> for Fov {
    fn from(choice: FovChoice) -> Fov {
        match choice {
            FovChoice::Camera => Fov::Camera,
            FovChoice::All => Fov::All,
        }
    }
}

/// Whether `value` is what environment variable `var` holds (so the flag was not given).
fn from_env(var: &str, value: &std::path::Path) -> bool {
    std::env::var_os(var).is_some_and(|v| std::path::Path::new(&v) == value)
}

/// `--pred` and `--model` exclude each other; one set only in the environment (a
/// `CYOLO_MODEL` exported for the other commands) gives way to the other.
fn one_source(mut args: Args) -> anyhow::Result<Args> {
    if let (Some(pred), Some(model)) = (&args.pred, &args.model) {
        match (
            from_env("CYOLO_EVAL_PRED", pred),
            from_env("CYOLO_MODEL", model),
        ) {
            (false, true) => args.model = None,
            (true, false) => args.pred = None,
            _ => anyhow::bail!("--pred and --model exclude each other: give one"),
        }
    }
    Ok(args)
}

/// Runs `cyolo eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let args = one_source(args)?;
    let mut ds = Dataset::open(&args.data, args.split.as_deref())
        .with_context(|| format!("opening dataset {}", args.data.display()))?;
    if args.limit > 0 {
        ds.ids.truncate(args.limit);
    }
    anyhow::ensure!(!ds.ids.is_empty(), "{} has no frames", args.data.display());
    let level = match args.level {
        LevelChoice::Off => None,
        LevelChoice::Synth => Some(Levelling::load(&ds.root)?.with_context(|| {
            format!("{} has no levelling poses in synth.json", ds.root.display())
        })?),
    };
    let mut config = EvalConfig {
        classes: args.classes.clone(),
        dontcare: if args.dontcare_all_metrics {
            DontCarePolicy::AllMetrics
        } else {
            DontCarePolicy::Devkit
        },
        score_threshold: args.score_threshold.unwrap_or(0.5),
        class_thresholds: Default::default(),
        region: None,
        fov: args.fov.into(),
        bootstrap: args.bootstrap,
    };
    let (frames, run) = if let Some(model) = &args.model {
        let engine = EngineConfig {
            device: args.device,
            intra_threads: args.threads,
            ..EngineConfig::default()
        };
        let mut det = Detector::load(model, &engine)
            .with_context(|| format!("loading model {}", model.display()))?
            .with_min_score(Some(args.min_score));
        if args.score_threshold.is_none() {
            let meta = det.meta();
            config.score_threshold = meta.defaults.score;
            config.class_thresholds = meta
                .classes
                .iter()
                .filter_map(|c| Some((c.name.clone(), c.score?)))
                .collect();
        }
        if args.region.unwrap_or(RegionChoice::Model) == RegionChoice::Model {
            config.region = Some(det.meta().bev.region);
        }
        eprintln!(
            "running {} on {} frames ({})",
            model.display(),
            ds.ids.len(),
            det.backend().device()
        );
        let eval::data::DetectorRun {
            frames,
            mut run,
            labels,
        } = eval::data::run_detector(&ds, level.as_ref(), |p| det.detect(p).map(|d| d.detections))?;
        let pred_dir = args.out.join("pred");
        std::fs::create_dir_all(&pred_dir)
            .with_context(|| format!("creating {}", pred_dir.display()))?;
        for (id, labels) in ds.ids.iter().zip(&labels) {
            let text: String = labels.iter().map(|l| l.to_line() + "\n").collect();
            let path = pred_dir.join(format!("{id}.txt"));
            std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
        }
        run.model = args.name.clone().unwrap_or_else(|| det.meta().name.clone());
        (frames, run)
    } else {
        let pred = args
            .pred
            .as_ref()
            .context("give --pred DIR or --model FILE")?;
        anyhow::ensure!(
            args.region != Some(RegionChoice::Model),
            "--region model takes the BEV region from the model's metadata and needs \
             --model; with --pred use --region all"
        );
        let p = eval::data::load_prediction_dir(&ds, pred)?;
        if !p.missing.is_empty() {
            eprintln!(
                "warning: {} of {} frames have no prediction file (counted as no detections), e.g. {}",
                p.missing.len(),
                ds.ids.len(),
                p.missing[0]
            );
        }
        if p.projected > 0 {
            eprintln!(
                "note: {} detections had no 2D box; used the projection of their 3D box",
                p.projected
            );
        }
        let run = RunInfo {
            model: args
                .name
                .clone()
                .unwrap_or_else(|| pred.display().to_string()),
            ..RunInfo::default()
        };
        (p.frames, run)
    };
    if config.fov == Fov::Camera {
        let blind = frames
            .iter()
            .filter(|f| f.has_unfilterable(Fov::Camera))
            .count();
        if blind > 0 {
            eprintln!(
                "warning: {blind} of {} frames have no calib file: the camera field of view \
                 cannot be applied to their objects, which all count",
                frames.len()
            );
        }
    }
    let report = eval::evaluate(frames, &config, run);
    let compare = args
        .compare
        .iter()
        .map(|path| {
            let text = std::fs::read_to_string(path)
                .with_context(|| format!("reading {}", path.display()))?;
            eval::tables::from_json(&text).with_context(|| format!("parsing {}", path.display()))
        })
        .collect::<anyhow::Result<Vec<_>>>()?;
    let written = eval::write_outputs(&report, &compare, &args.out)?;
    out!("{}", eval::tables::markdown(&report, &compare))?;
    outln!("\n{}", eval::tables::summary(&report))?;
    eprintln!("wrote {} files to {}", written.len(), args.out.display());
    Ok(())
}
