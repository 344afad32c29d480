//! `cyolo track-eval`: tracking accuracy on a KITTI tracking-layout directory
//! (`training/velodyne/SSSS/FFFFFF.bin`, `training/label_02/SSSS.txt`,
//! `training/calib/SSSS.txt`: the official KITTI tracking files or the output of
//! `cyolo synth --sequence`, read by [`TrackingDataset`]). Every frame
//! of a sequence goes through the model ([`Detector`]) and one [`Tracker`] per sequence
//! (timestamps `frame × dt`, dt from the dataset's `synth.json`, else 0.1 s); the tracks
//! are scored against the labelled trajectories with the bird's-eye MOT metrics of
//! [`complex_yolo::track::mot`]: MOTA, MOTP, IDF1 (IDP, IDR), ID switches,
//! fragmentations, FP, FN, mostly tracked / lost, per class and overall, printed as a
//! Markdown table; `--out` also writes `track_eval.json` and `track_eval.md`.
//!
//! Ground truth counts inside the model's BEV region and the camera's field of view
//! (labels exist only there); `DontCare` boxes, ground truth outside, and classes not
//! evaluated are places where an unmatched track is not a false positive. `Van` counts
//! as `Car`, `Person_sitting` (and KITTI tracking's `Person`) as `Pedestrian` (the
//! usual 3-class mapping, [`complex_yolo::kitti::class_map`]).
//!
//! Roadside sequences (`cyolo synth --sequence --mount pole:H`): `--level synth` levels
//! every frame by its sequence's synth.json pose and raises it to the model's road, as a
//! served pole sensor's `pose=` does; `--cover surround` runs the network on the views
//! ahead and behind, and ground truth then counts in the whole circle of `--range-m`
//! (40 m) around the sensor with no camera-view filter (`--region circle --fov false`,
//! the defaults with surround); `--background learn` runs what a live sensor with
//! `background=learn` runs ([`super::track_eval_roadside`]: the learned background,
//! static marks, clusters no detection explains, classed by size and speed, one sensor's
//! tracker). Besides the MOT table it reports recall per class and the persistent false
//! tracks on static structure ([`FalseTracks`]) after the first
//! [`FALSE_TRACK_WARMUP`] frames of each sequence; `track_eval.json` says which cover,
//! background, region and levelling were used.

use super::eval::LevelChoice;
use super::track_eval_roadside::{FalseTracks, SensorPath};
use super::{DEFAULT_MODEL, RuntimeArgs};
use anyhow::Context;
use complex_yolo::engine::EngineConfig;
use complex_yolo::kitti::{Calib, CameraFov, TrackingDataset, TrackingLabel};
use complex_yolo::model::Region;
use complex_yolo::mount::Cover;
use complex_yolo::pipeline::Detector;
use complex_yolo::pointcloud;
use complex_yolo::sensor::BackgroundMode;
use complex_yolo::synth::{IMAGE_SIZE, Levelling};
use complex_yolo::track::TrackerConfig;
use complex_yolo::track::mot::{
    MotConfig, MotCounts, MotEvaluator, MotFrame, MotObject, PARKED_M, markdown_breakdown,
    markdown_table,
};
use complex_yolo::velodyne::SensorType;
use std::collections::BTreeMap;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// Arguments of `cyolo track-eval`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// KITTI tracking-layout directory: it or its training/ holds velodyne/SSSS/*.bin,
    /// label_02/SSSS.txt and calib/SSSS.txt (e.g. the --out of `cyolo synth --sequence`).
    #[arg(long, env = "CYOLO_TRACK_EVAL_DATA")]
    pub data: PathBuf,
    /// ONNX model file with `complex_yolo` metadata.
    #[arg(long, env = "CYOLO_MODEL", default_value = DEFAULT_MODEL)]
    pub model: PathBuf,
    /// Sequences to evaluate, comma separated (e.g. 0000,0003); default: every one.
    #[arg(long, env = "CYOLO_TRACK_EVAL_SEQUENCES", value_delimiter = ',')]
    pub sequences: Vec<String>,
    /// Evaluate only the first N frames of each sequence (0: all).
    #[arg(long, env = "CYOLO_TRACK_EVAL_LIMIT", default_value_t = 0)]
    pub limit: usize,
    /// Seconds between frames (default: `dt_s` from synth.json in the directory or its
    /// parent, else 0.1, KITTI's 10 Hz).
    #[arg(long, env = "CYOLO_TRACK_EVAL_DT")]
    pub dt: Option<f64>,
    /// Classes to evaluate, comma separated.
    #[arg(
        long,
        env = "CYOLO_TRACK_EVAL_CLASSES",
        value_delimiter = ',',
        default_value = "Car,Pedestrian,Cyclist"
    )]
    pub classes: Vec<String>,
    /// Largest BEV centre distance of a match for Car, metres.
    #[arg(long, env = "CYOLO_TRACK_EVAL_CAR_M", default_value_t = 2.0)]
    pub car_m: f32,
    /// Largest BEV centre distance of a match for Pedestrian and Cyclist, metres.
    #[arg(long, env = "CYOLO_TRACK_EVAL_VRU_M", default_value_t = 1.0)]
    pub vru_m: f32,
    /// Where ground truth counts: `model` (inside the regions of the cover's views of the
    /// model's BEV region), `circle` (within --range-m of the sensor, every direction) or
    /// `all`. Default: `circle` with --cover surround, else `model`.
    #[arg(long, env = "CYOLO_TRACK_EVAL_REGION", value_enum)]
    pub region: Option<Area>,
    /// Radius of `--region circle`, metres (BEV distance from the sensor).
    #[arg(long, env = "CYOLO_TRACK_EVAL_RANGE_M", default_value_t = 40.0)]
    pub range_m: f32,
    /// Also limit ground truth to the camera's field of view (labels exist only there):
    /// `true` or `false`. Default: `false` with --cover surround, else `true`.
    #[arg(long, env = "CYOLO_TRACK_EVAL_FOV", action = clap::ArgAction::Set)]
    pub fov: Option<bool>,
    /// The views the network runs on: `front` (the model's region ahead) or `surround`
    /// (ahead and turned by 180°, one batch), as a sensor's `cover=`.
    #[arg(long, env = "CYOLO_TRACK_EVAL_COVER", default_value_t = Cover::Front)]
    pub cover: Cover,
    /// `learn`: the path of a live sensor with `background=learn` (the learned
    /// background, static marks, clusters of the foreground no detection explains,
    /// classed by size and speed); `off`: the network and the tracker alone.
    #[arg(long, env = "CYOLO_TRACK_EVAL_BACKGROUND", default_value_t = BackgroundMode::Off)]
    pub background: BackgroundMode,
    /// `synth`: level each sequence's frames by its synth.json pose and raise them to the
    /// model's 1.73 m road before the network (a pole-mounted `cyolo synth --sequence`
    /// folder, as a served pole sensor's pose= does); `off`: frames as read.
    #[arg(long, env = "CYOLO_TRACK_EVAL_LEVEL", value_enum, default_value_t = LevelChoice::Off)]
    pub level: LevelChoice,
    /// More sensor spec keys for the roadside path, comma separated, as in `cyolo serve
    /// --sensor` (e.g. `bg_margin_m=0.3,cluster_cycle_max_mps=10`; the `bg_*`,
    /// `static_fraction` and `cluster_*` keys need --background learn).
    #[arg(long, env = "CYOLO_TRACK_EVAL_SENSOR_KEYS", default_value = "")]
    pub sensor_keys: String,
    /// The sensor's model for --background learn (its lasers' elevations give each
    /// point its laser); default: synth.json's `lidar.sensor`, else hdl-64e.
    #[arg(long, env = "CYOLO_TRACK_EVAL_SENSOR_TYPE")]
    pub sensor_type: Option<SensorType>,
    /// Detector score threshold: lower-scoring detections never reach the tracker
    /// (default: the tracker's --low-score).
    #[arg(long, env = "CYOLO_TRACK_EVAL_SCORE")]
    pub score: Option<f32>,
    /// Tracker: matched frames before a track is confirmed and reported
    /// (`--sensor-keys track_min_hits=N` overrides it).
    #[arg(long, env = "CYOLO_TRACK_EVAL_MIN_HITS", default_value_t = TrackerConfig::default().min_hits)]
    pub min_hits: u32,
    /// Tracker: consecutive frames without a match that end a track (`--sensor-keys
    /// track_max_misses=N` overrides it).
    #[arg(long, env = "CYOLO_TRACK_EVAL_MAX_MISSES", default_value_t = TrackerConfig::default().max_misses)]
    pub max_misses: u32,
    /// Tracker: score from which a detection may start a track.
    #[arg(long, env = "CYOLO_TRACK_EVAL_HIGH_SCORE", default_value_t = TrackerConfig::default().high_score)]
    pub high_score: f32,
    /// Tracker: score from which a detection may extend a track.
    #[arg(long, env = "CYOLO_TRACK_EVAL_LOW_SCORE", default_value_t = TrackerConfig::default().low_score)]
    pub low_score: f32,
    /// Output directory for track_eval.json and track_eval.md (nothing written when
    /// absent).
    #[arg(long, env = "CYOLO_TRACK_EVAL_OUT")]
    pub out: Option<PathBuf>,
    /// Also write every frame's ground truth, ignored places and reported tracks (with
    /// their source, static flag and velocity) to this file, one JSON object a line, for
    /// an analysis of where the misses and false tracks come from; with `--background
    /// learn` also each ground-truth object's `stages` (its points, their background
    /// labels and heights, the nearest foreground cluster and whether a box explains it)
    /// and the same figures for each track's box (its `points`).
    #[arg(long, env = "CYOLO_TRACK_EVAL_DUMP")]
    pub dump: Option<PathBuf>,
    /// Count ground truth and tracks from the Nth frame of each sequence on (the detector,
    /// the background and the tracker still run on every frame): a fixed sensor's first
    /// frames, while every track is being born and the background is still learning, are
    /// not its steady state. 0 counts every frame (the standard figure).
    #[arg(long, env = "CYOLO_TRACK_EVAL_SCORE_FROM", default_value_t = 0)]
    pub score_from: usize,
    #[command(flatten)]
    pub engine: RuntimeArgs,
}

/// Where `cyolo track-eval` counts ground truth.
#[derive(clap::ValueEnum, Debug, Clone, Copy, PartialEq, Eq)]
pub enum Area {
    /// Inside the model's BEV region (each view's, with --cover surround).
    Model,
    /// Within --range-m of the sensor, in every direction.
    Circle,
    /// Everywhere.
    All,
}

impl Area {
    fn as_str(self) -> &'static str {
        match self {
            Area::Model => "model",
            Area::Circle => "circle",
            Area::All => "all",
        }
    }
}

/// Frames at the start of each sequence (the background's learning, 2 s at 10 Hz) before
/// [`FalseTracks`] counts.
pub const FALSE_TRACK_WARMUP: usize = 20;

/// The synth.json in `data` or its parent, if any (read once: `dt_s` and `lidar.sensor`).
fn manifest(data: &Path, root: &Path) -> Option<serde_json::Value> {
    [data, root, root.parent().unwrap_or(root)]
        .iter()
        .map(|d| d.join("synth.json"))
        .find(|p| p.is_file())
        .and_then(|p| std::fs::read(p).ok())
        .and_then(|b| serde_json::from_slice(&b).ok())
}

/// `lidar.sensor` of a synth.json.
fn manifest_sensor(m: Option<&serde_json::Value>) -> Option<SensorType> {
    m.and_then(|v| v["lidar"]["sensor"].as_str().and_then(|s| s.parse().ok()))
}

/// `dt_s` of a synth.json, when positive.
fn manifest_dt(m: Option<&serde_json::Value>) -> Option<f64> {
    m.and_then(|v| v.get("dt_s").and_then(|d| d.as_f64()))
        .filter(|d| d.is_finite() && *d > 0.0)
}

/// Runs `cyolo track-eval`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let data = TrackingDataset::open(&args.data)?;
    let root = data.root().to_path_buf();
    let manifest = manifest(&args.data, &root);
    let dt = args
        .dt
        .or_else(|| manifest_dt(manifest.as_ref()))
        .unwrap_or(0.1);
    anyhow::ensure!(dt.is_finite() && dt > 0.0, "--dt must be positive");
    let mut seqs = data.sequences()?;
    if !args.sequences.is_empty() {
        for s in &args.sequences {
            anyhow::ensure!(seqs.contains(s), "no sequence {s} under {}", root.display());
        }
        seqs.retain(|s| args.sequences.contains(s));
    }
    anyhow::ensure!(!seqs.is_empty(), "{} has no sequences", root.display());
    let mot = MotConfig {
        vehicle_m: args.car_m,
        vru_m: args.vru_m,
        ..MotConfig::default()
    };
    let mut evaluator = MotEvaluator::new(mot.clone())?;
    let tracker_cfg = TrackerConfig {
        min_hits: args.min_hits,
        max_misses: args.max_misses,
        high_score: args.high_score,
        low_score: args.low_score,
        ..TrackerConfig::default()
    };

    args.engine.init_runtime()?;
    let engine = EngineConfig {
        workers: 1,
        ..args.engine.config()
    };
    let score = args.score.unwrap_or(args.low_score);
    // What the sensors' trackers ran with (`--sensor-keys` track_* applied).
    let mut used_cfg = tracker_cfg.clone();
    let det = Detector::load(&args.model, &engine)
        .with_context(|| format!("loading model {}", args.model.display()))?
        .with_min_score(Some(score));
    let det = det.with_cover(args.cover);
    let surround = args.cover == Cover::Surround;
    let area_kind = args
        .region
        .unwrap_or(if surround { Area::Circle } else { Area::Model });
    let use_fov = args.fov.unwrap_or(!surround);
    anyhow::ensure!(
        args.range_m.is_finite() && args.range_m > 0.0,
        "--range-m must be positive"
    );
    let region: Option<Region> = (area_kind == Area::Model).then(|| det.meta().bev.region);
    let model_name = det.meta().name.clone();
    let meta = det.meta().clone();
    let mut det = det;
    let levelling = match args.level {
        LevelChoice::Off => None,
        LevelChoice::Synth => Some(Levelling::load(&root)?.with_context(|| {
            format!(
                "--level synth: {} has no level_poses in synth.json",
                root.display()
            )
        })?),
    };
    let dz = levelling.as_ref().map_or(0.0, |l| l.dz());
    let sensor_type = args
        .sensor_type
        .or_else(|| manifest_sensor(manifest.as_ref()))
        .unwrap_or(SensorType::Hdl64e);
    let mut false_tracks = FalseTracks::default();
    eprintln!(
        "tracking {} sequences of {} with {} ({}), dt {dt} s",
        seqs.len(),
        root.display(),
        args.model.display(),
        det.backend().device()
    );

    let mut dump = match &args.dump {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("creating {}", p.display()))?,
        )),
        None => None,
    };
    let mut per_sequence = Vec::new();
    let (mut frames_run, mut seconds) = (0usize, 0.0f64);
    for seq in &seqs {
        let calib = match data.calib(seq)? {
            Some(calib) => calib,
            None => {
                eprintln!(
                    "warning: no {}; using the typical KITTI calibration",
                    data.calib_path(seq).display()
                );
                Calib::typical()
            }
        };
        let mut files = data.frames(seq)?;
        if args.limit > 0 {
            files.truncate(args.limit);
        }
        // The camera's image size from the sequence's first image (real KITTI
        // tracking), else KITTI's usual size (the simulator's).
        let image_size = files
            .first()
            .and_then(|(n, _)| data.image_size(seq, *n).ok())
            .unwrap_or(IMAGE_SIZE);
        let fov = CameraFov::new(&calib, image_size);
        let labels = data.labels(seq)?;
        let mut by_frame: BTreeMap<usize, Vec<&TrackingLabel>> = BTreeMap::new();
        for l in &labels {
            by_frame.entry(l.frame).or_default().push(l);
        }
        let pose = match &levelling {
            Some(l) => Some(
                l.pose(seq)
                    .with_context(|| format!("levelling sequence {seq}"))?,
            ),
            None => None,
        };
        let mut sensor = SensorPath::new(
            sensor_type,
            args.cover,
            args.background,
            &args.sensor_keys,
            tracker_cfg.clone(),
            dt,
            dz,
        )?;
        used_cfg = sensor.tracker_config();
        let area = |x: f32, y: f32| {
            let inside = match area_kind {
                Area::Model => region.is_none_or(|r| args.cover.covers(&r, x, y)),
                Area::Circle => x.hypot(y) <= args.range_m,
                Area::All => true,
            };
            inside && (!use_fov || fov.contains_bev(x, y))
        };
        let mut frames = Vec::with_capacity(files.len());
        for (k, (n, path)) in files.iter().enumerate() {
            let mut points = pointcloud::read_bin(path)
                .with_context(|| format!("reading {}", path.display()))?;
            if let Some(p) = &pose {
                p.transform_points(&mut points);
            }
            let start = Instant::now();
            let detections = det
                .detect(&points)
                .with_context(|| format!("detecting in {}", path.display()))?
                .detections;
            let shown =
                |d: &complex_yolo::erpn::Detection3d| d.score >= meta.default_score(&d.class);
            let tracks = sensor.step(*n, &points, dz, detections, shown);
            seconds += start.elapsed().as_secs_f64();
            frames_run += 1;
            let mut frame = MotFrame::from_tracking_labels(
                by_frame.get(n).into_iter().flatten().copied(),
                &calib,
                &args.classes,
            );
            if *n >= FALSE_TRACK_WARMUP {
                let labelled: Vec<[f32; 2]> = frame
                    .gt
                    .iter()
                    .map(|o| [o.x, o.y])
                    .chain(frame.ignore.iter().copied())
                    .collect();
                false_tracks.observe(&tracks, &labelled, |t| {
                    args.classes.contains(&t.object.class)
                        && area(t.object.box3d.x, t.object.box3d.y)
                });
            }
            frame.hyp = tracks
                .iter()
                .filter(|t| args.classes.contains(&t.object.class))
                .map(|t| MotObject {
                    id: t.track_id,
                    class: t.object.class.clone(),
                    x: t.object.box3d.x,
                    y: t.object.box3d.y,
                })
                .collect();
            if let Some(w) = dump.as_mut() {
                use std::io::Write;
                let truth = super::track_eval_roadside::truth_boxes(
                    by_frame.get(n).into_iter().flatten().copied(),
                    &calib,
                    &args.classes,
                    dz,
                );
                // One pass for the ground truth and the tracks' boxes: the clustering
                // behind the stages runs once a frame.
                let boxes: Vec<_> = truth
                    .iter()
                    .copied()
                    .chain(tracks.iter().map(|t| (t.track_id, t.object.box3d)))
                    .collect();
                let mut stages = sensor.stages(&boxes);
                let track_stages = stages.split_off(truth.len().min(stages.len()));
                let line = super::track_eval_roadside::dump_line(
                    seq,
                    *n,
                    &frame,
                    &tracks,
                    &stages,
                    &track_stages,
                );
                writeln!(w, "{line}").context("writing the --dump file")?;
            }
            if k >= args.score_from {
                frames.push(frame);
            }
        }
        false_tracks.end_sequence();
        if let Some(f) = sensor.learned_fraction() {
            eprintln!("sequence {seq}: background {:.1} % learned", 100.0 * f);
        }
        let counts = evaluator.add_sequence(&frames, &area)?;
        per_sequence.push((seq.clone(), files.len(), counts));
    }

    if let Some(mut w) = dump.take() {
        use std::io::Write;
        w.flush().context("writing the --dump file")?;
    }
    let mut rows: Vec<(String, MotCounts)> = args
        .classes
        .iter()
        .map(|c| {
            let counts = evaluator.per_class().get(c).copied().unwrap_or_default();
            (c.clone(), counts)
        })
        .collect();
    rows.push(("overall".to_string(), evaluator.overall()));
    let region_text = match area_kind {
        Area::Model if surround => "inside the model's BEV region ahead and behind".to_string(),
        Area::Model => "inside the model's BEV region".to_string(),
        Area::Circle => format!("within {} m of the sensor in every direction", args.range_m),
        Area::All => "everywhere".to_string(),
    };
    let header = format!(
        "Tracking {} frames in {} sequences of `{}` with `{}`, cover {}, background {}{}, \
         and the tracker (min hits {}, max misses {}, scores {} / {}, detector threshold \
         {score}), dt {dt} s. Ground truth counts {}{}{}; a match is a BEV centre within {} m \
         (Car) / {} m (Pedestrian, Cyclist).\n\n",
        frames_run,
        seqs.len(),
        root.display(),
        model_name,
        args.cover.as_str(),
        args.background,
        if levelling.is_some() {
            ", frames levelled by synth.json"
        } else {
            ""
        },
        used_cfg.min_hits,
        used_cfg.max_misses,
        used_cfg.high_score,
        used_cfg.low_score,
        region_text,
        if use_fov {
            " and the camera's view"
        } else {
            ""
        },
        if args.score_from > 0 {
            format!(", from frame {} of each sequence on", args.score_from)
        } else {
            String::new()
        },
        mot.vehicle_m,
        mot.vru_m,
    );
    let recalls = rows
        .iter()
        .map(|(c, n)| {
            let r = n.recall().map_or("—".to_string(), |r| format!("{r:.3}"));
            format!("{c} {r}")
        })
        .collect::<Vec<_>>()
        .join(", ");
    let markdown = format!(
        "{header}{}\nRecall: {recalls}.\n\nPersistent false tracks (reported in at least {} \
         frames after frame {FALSE_TRACK_WARMUP}, never within {} m of a labelled object): {}; \
         of them on static structure (centre within {} m of where it was first seen): {} \
         counted as traffic, {} marked static.\n\nRecall by the ground truth's distance from \
         the sensor and by motion (parked: its centre stays within {PARKED_M} m of where it \
         was first scored), matched / boxes:\n\n{}",
        markdown_table(&rows),
        FalseTracks::MIN_FRAMES,
        FalseTracks::NEAR_M,
        false_tracks.any,
        FalseTracks::STILL_M,
        false_tracks.moving,
        false_tracks.flagged,
        markdown_breakdown(
            &rows
                .iter()
                .map(|(c, n)| (c.clone(), n.breakdown))
                .collect::<Vec<_>>()
        ),
    );
    out!("{markdown}")?;
    let fps = (seconds > 0.0).then(|| frames_run as f64 / seconds);
    if let Some(fps) = fps {
        outln!("\n{fps:.1} frames/s (detector and tracker)")?;
    }
    if let Some(dir) = &args.out {
        let summary = |c: &MotCounts| serde_json::to_value(c.summary()).unwrap_or_default();
        let json = serde_json::json!({
            "data": root.display().to_string(),
            "model": model_name,
            "model_path": args.model.display().to_string(),
            "dt_s": dt,
            "frames": frames_run,
            "frames_per_second": fps,
            "region": area_kind.as_str(),
            "range_m": (area_kind == Area::Circle).then_some(args.range_m),
            "camera_fov": use_fov,
            "cover": args.cover.as_str(),
            "background": args.background.as_str(),
            "levelled": levelling.is_some(),
            "sensor_type": (args.background == BackgroundMode::Learn).then(|| sensor_type.name()),
            "sensor_keys": args.sensor_keys,
            "score_from_frame": args.score_from,
            "false_tracks": {
                "persistent": false_tracks.any,
                "static_structure_counted": false_tracks.moving,
                "static_structure_marked_static": false_tracks.flagged,
                "min_frames": FalseTracks::MIN_FRAMES,
                "after_frame": FALSE_TRACK_WARMUP,
                "near_m": FalseTracks::NEAR_M,
                "still_m": FalseTracks::STILL_M,
            },
            "match_m": { "Car": mot.vehicle_m, "Pedestrian": mot.vru_m, "Cyclist": mot.vru_m },
            "tracker": {
                "min_hits": used_cfg.min_hits,
                "max_misses": used_cfg.max_misses,
                "high_score": used_cfg.high_score,
                "class_high_score": used_cfg.class_high_score,
                "low_score": used_cfg.low_score,
                "detector_score": score,
            },
            "classes": rows[..rows.len() - 1]
                .iter()
                .map(|(c, n)| (c.clone(), summary(n)))
                .collect::<serde_json::Map<_, _>>(),
            "overall": summary(&evaluator.overall()),
            "sequences": per_sequence
                .iter()
                .map(|(s, n, counts)| serde_json::json!({
                    "sequence": s,
                    "frames": n,
                    "classes": counts
                        .iter()
                        .map(|(c, v)| (c.clone(), summary(v)))
                        .collect::<serde_json::Map<_, _>>(),
                }))
                .collect::<Vec<_>>(),
        });
        write_report(dir, "track_eval", &json, &markdown)?;
    }
    Ok(())
}

/// Writes `STEM.json` (pretty) and `STEM.md` into `dir`, creating it, and says so on
/// stderr (`track-eval --out`, `track-pool --out`).
pub(super) fn write_report(
    dir: &Path,
    stem: &str,
    json: &serde_json::Value,
    markdown: &str,
) -> anyhow::Result<()> {
    std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    let path = dir.join(format!("{stem}.json"));
    std::fs::write(&path, serde_json::to_string_pretty(json)? + "\n")
        .with_context(|| format!("writing {}", path.display()))?;
    let path = dir.join(format!("{stem}.md"));
    std::fs::write(&path, markdown).with_context(|| format!("writing {}", path.display()))?;
    eprintln!("wrote {stem}.json and {stem}.md to {}", dir.display());
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn finds_the_manifest_dt() {
        let dir = tempfile::tempdir().unwrap();
        let t = dir.path().join("training");
        std::fs::create_dir_all(&t).unwrap();
        assert_eq!(manifest_dt(manifest(dir.path(), &t).as_ref()), None);
        std::fs::write(dir.path().join("synth.json"), r#"{"dt_s": 0.05}"#).unwrap();
        assert_eq!(manifest_dt(manifest(&t, &t).as_ref()), Some(0.05));
    }
}
