//! `cyolo synth`: simulated LiDAR street scenes (a Velodyne HDL-64E like KITTI's by
//! default, or an HDL-32E, VLP-32C or VLP-16, 1.73 m above the road) written as a
//! KITTI-format data set: `velodyne/`, `label_2/`, `calib/`, `ImageSets/{train,val}.txt`
//! and `synth.json`. Frames are deterministic in (seed, frame index) and do not depend
//! on the thread count.
//!
//! With `--sequence` it writes tracking sequences instead: `--sequences` streets, each
//! seen from a roadside pole for `--frames` frames `--dt` apart while its road users
//! move, in the KITTI tracking layout (`training/velodyne/SSSS/FFFFFF.bin`,
//! `training/label_02/SSSS.txt` with track ids, `training/calib/SSSS.txt`, `synth.json`),
//! deterministic in (seed, sequence, frame).
//!
//! With `--mount pole[:HEIGHT]` (frames or sequences) the sensor stands on a roadside
//! pole HEIGHT metres up (default 5), slightly tilted, road users all around it, every
//! road user within 40 m labelled (see [`complex_yolo::synth::Mount`]).
//!
//! With `--sequence --pcap OUT.pcap` the sequence is also (or, without `--out`, only)
//! written as its sensor's capture: the UDP data packets a real HDL-32E, VLP-16 or
//! VLP-32C standing there would have sent, for `cyolo replay` into `cyolo serve --sensor`
//! (see [`complex_yolo::synth::write_capture`]).
//!
//! With `--sensor-spec FILE.yaml` any spinning LiDAR stands in for the built-in models:
//! its lasers, step, rotation rate, range and intensity behaviour from the file (format in
//! `docs/sensor-spec.md`, examples in `configs/sensors/`), the whole spec recorded in
//! synth.json. Frames and sequences; no `--pcap` (a spec has no packet format).

use anyhow::{Context, bail};
use complex_yolo::synth::{self, SensorSpec, SequenceConfig, SpecError, SynthConfig};
use complex_yolo::velodyne::SensorType;
use std::path::PathBuf;

/// Arguments of `cyolo synth`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Output directory (created); the KITTI layout is written under it. Optional with
    /// --pcap.
    #[arg(long, env = "CYOLO_SYNTH_OUT", required_unless_present = "pcap")]
    pub out: Option<PathBuf>,
    /// With --sequence --sequences 1: write the sequence as a capture of its sensor to
    /// this pcap file, the UDP data packets (port 2368) a real sensor there would send at
    /// its packet rate, spinning once a frame (1 / --dt Hz), for `cyolo replay`. Sensors
    /// hdl-32e, vlp-16, vlp-32c.
    #[arg(long, env = "CYOLO_SYNTH_PCAP")]
    pub pcap: Option<PathBuf>,
    /// Number of frames to simulate (with --sequence: frames per sequence).
    #[arg(long, env = "CYOLO_SYNTH_FRAMES", default_value_t = 100)]
    pub frames: usize,
    /// Write tracking sequences in the KITTI tracking layout instead of single frames:
    /// a static sensor on a roadside pole, road users moving between frames (cars in the
    /// lanes at 30-60 km/h, pedestrians and cyclists on the pavements), track ids in
    /// label_02/; objects with fewer than --min-points points are DontCare (id -1).
    #[arg(long, env = "CYOLO_SYNTH_SEQUENCE")]
    pub sequence: bool,
    /// Number of sequences with --sequence (each a different street).
    #[arg(long, env = "CYOLO_SYNTH_SEQUENCES", default_value_t = 4)]
    pub sequences: usize,
    /// Seconds between two frames of a sequence with --sequence (0.1: 10 Hz).
    #[arg(long, env = "CYOLO_SYNTH_DT", default_value_t = 0.1)]
    pub dt: f64,
    /// Random seed: frame i depends only on (seed, i).
    #[arg(long, env = "CYOLO_SYNTH_SEED", default_value_t = 0)]
    pub seed: u64,
    /// Worker threads (frames are simulated in parallel); 0 = one per core.
    #[arg(long, env = "CYOLO_SYNTH_THREADS", default_value_t = 0)]
    pub threads: usize,
    /// Fraction of the frames listed in ImageSets/val.txt (deterministic shuffle by
    /// seed); the rest go to train.txt. Not used with --sequence.
    #[arg(long, env = "CYOLO_SYNTH_VAL_FRACTION", default_value_t = 0.2)]
    pub val_fraction: f32,
    /// Simulated sensor: hdl-64e (KITTI's, 64 lasers +2° to −24.9°), hdl-32e (32 lasers
    /// +10.67° to −30.67°), vlp-32c (32 lasers +15° to −25°, non-uniform) or vlp-16
    /// (16 lasers ±15° at 2°). Written to synth.json.
    #[arg(long, env = "CYOLO_SYNTH_SENSOR", default_value_t = SensorType::Hdl64e)]
    pub sensor: SensorType,
    /// Simulate the sensor described in this YAML file instead of a built-in model:
    /// laser elevations (and azimuth offsets), azimuth step or firing rate, rotation
    /// rate, range window, range noise, dropout and intensity behaviour (format:
    /// docs/sensor-spec.md; examples: configs/sensors/). Unknown fields and bad values
    /// are refused, naming the field. The spec replaces --sensor, --azimuth-step,
    /// --max-range, --range-noise and --dropout; synth.json records it whole. Not with
    /// --pcap.
    #[arg(long, env = "CYOLO_SYNTH_SENSOR_SPEC", conflicts_with_all = ["sensor", "azimuth_step", "max_range", "range_noise", "dropout"])]
    pub sensor_spec: Option<PathBuf>,
    /// Horizontal angle between two firings of one laser, degrees. Default: the sensor's
    /// step at 10 Hz (HDL-64E 0.17, HDL-32E 0.16, VLP-32C and VLP-16 0.2); 0.08 is the
    /// HDL-64E's 5 Hz step.
    #[arg(long, env = "CYOLO_SYNTH_AZIMUTH_STEP")]
    pub azimuth_step: Option<f32>,
    /// Maximum range of a return, metres. Default: the sensor's (HDL-64E 120, HDL-32E
    /// and VLP-16 100, VLP-32C 200).
    #[arg(long, env = "CYOLO_SYNTH_MAX_RANGE")]
    pub max_range: Option<f32>,
    /// Where the sensor is mounted: `roof` (single frames' default: level on a car's
    /// roof at --sensor-height, labels only in the camera's view ahead) or
    /// `pole[:HEIGHT]` (a roadside pole at the kerb, HEIGHT metres above the road, default
    /// 5, HEIGHT in [1, 20]; a seeded roll and pitch of up to ±1.5° per frame or per
    /// sequence; road users all around; every road user within 40 m labelled, no
    /// camera-view filter, `"labels": "all-round"` in synth.json, for the trainer's
    /// `fov=all`). Points are written in the tilted sensor's frame, labels in the levelled
    /// frame; synth.json's `level_poses` (x,y,z,roll,pitch,yaw, as --sensor pose=) take
    /// the points there. Without it, --sequence writes today's low level roadside
    /// sensor at --sensor-height with camera-view labels, unchanged.
    #[arg(long, env = "CYOLO_SYNTH_MOUNT")]
    pub mount: Option<complex_yolo::synth::Mount>,
    /// Sensor height above the road, metres (not used with --mount pole).
    #[arg(long, env = "CYOLO_SYNTH_SENSOR_HEIGHT", default_value_t = complex_yolo::model::SENSOR_HEIGHT)]
    pub sensor_height: f32,
    /// Standard deviation of the range noise, metres.
    #[arg(long, env = "CYOLO_SYNTH_RANGE_NOISE", default_value_t = 0.02)]
    pub range_noise: f32,
    /// Probability that a return is lost at random (on top of weak far echoes).
    #[arg(long, env = "CYOLO_SYNTH_DROPOUT", default_value_t = 0.07)]
    pub dropout: f32,
    /// Objects with fewer LiDAR points get no label (DontCare inside the image).
    #[arg(long, env = "CYOLO_SYNTH_MIN_POINTS", default_value_t = 10)]
    pub min_points: usize,
    /// Parked cars and cyclists face either way with equal chance (about 40 % of the
    /// cars ahead oncoming) instead of mostly the sensor's way (20 %, the street data
    /// the released models were trained on).
    #[arg(long, env = "CYOLO_SYNTH_BALANCED_HEADINGS")]
    pub balanced_headings: bool,
}

impl Args {
    /// The library config these arguments describe (the spec file read and checked).
    pub fn config(&self) -> anyhow::Result<SynthConfig> {
        let sensor_spec = match &self.sensor_spec {
            // Read and parse errors name the file already; a bad value names its field.
            Some(path) => Some(SensorSpec::load(path).map_err(|e| match e {
                SpecError::Field { .. } => {
                    anyhow::Error::new(e).context(format!("sensor spec {}", path.display()))
                }
                other => other.into(),
            })?),
            None => None,
        };
        Ok(SynthConfig {
            out: self.out.clone().unwrap_or_default(),
            frames: self.frames,
            seed: self.seed,
            threads: self.threads,
            val_fraction: self.val_fraction,
            sensor: self.sensor,
            sensor_spec,
            azimuth_step_deg: self.azimuth_step,
            max_range: self.max_range,
            sensor_height: self.sensor_height,
            range_noise: self.range_noise,
            dropout: self.dropout,
            min_points: self.min_points,
            traffic: if self.balanced_headings {
                complex_yolo::synth::Traffic::BALANCED
            } else {
                complex_yolo::synth::Traffic::STREET
            },
            mount: self.mount.unwrap_or_default(),
        })
    }
}

/// Runs `cyolo synth`: generates the data set and prints a summary with frames per
/// second and mean points per frame.
pub fn run(args: Args) -> anyhow::Result<()> {
    if args.pcap.is_some() && !(args.sequence && args.sequences == 1) {
        bail!(
            "--pcap writes one sensor's capture of one sequence: use it with --sequence --sequences 1"
        );
    }
    if let (Some(_), Some(spec)) = (&args.pcap, &args.sensor_spec) {
        bail!(
            "--pcap writes a built-in Velodyne model's UDP packets (--sensor hdl-32e, vlp-16 or \
             vlp-32c); the sensor spec {} has no packet format: leave out --pcap, or use --sensor",
            spec.display()
        );
    }
    if args.sequence {
        return run_sequences(&args);
    }
    let cfg = args.config()?;
    let report = synth::generate(&cfg)
        .with_context(|| format!("generating synthetic frames into {}", cfg.out.display()))?;
    let labels: Vec<String> = report
        .labels
        .iter()
        .map(|(c, n)| format!("{c} {n}"))
        .collect();
    outln!(
        "wrote {} {} frames to {} (train {}, val {}) in {:.2} s: {:.1} frames/s, {:.0} points/frame; labels: {}, DontCare {}",
        report.frames,
        cfg.sensor_name(),
        cfg.out.display(),
        report.train,
        report.val,
        report.seconds,
        report.frames_per_second,
        report.mean_points(),
        labels.join(", "),
        report.dont_care
    )?;
    Ok(())
}

/// `cyolo synth --sequence`: writes the tracking sequences and prints a summary.
fn run_sequences(args: &Args) -> anyhow::Result<()> {
    let cfg = SequenceConfig {
        synth: args.config()?,
        sequences: args.sequences,
        dt_s: args.dt,
    };
    if let Some(pcap) = &args.pcap {
        write_capture(&cfg, pcap)?;
        if args.out.is_none() {
            return Ok(());
        }
    }
    let report = synth::generate_sequences(&cfg).with_context(|| {
        format!(
            "generating synthetic sequences into {}",
            cfg.synth.out.display()
        )
    })?;
    // Per-class totals over the sequences of one column of their summaries.
    let column = |pick: fn(&synth::SequenceSummary) -> &[(String, usize)]| -> String {
        synth::SimClass::ALL
            .iter()
            .enumerate()
            .map(|(k, c)| {
                let n: usize = report
                    .sequences
                    .iter()
                    .map(|s| pick(s).get(k).map_or(0, |p| p.1))
                    .sum();
                format!("{c} {n}")
            })
            .collect::<Vec<_>>()
            .join(", ")
    };
    let dont_care: usize = report.sequences.iter().map(|s| s.dont_care).sum();
    outln!(
        "wrote {} {} sequences of {} frames ({} s apart) to {} in {:.2} s: {:.1} frames/s, {:.0} points/frame; tracks: {}; labels: {}, DontCare {}",
        cfg.sequences,
        cfg.synth.sensor_name(),
        cfg.synth.frames,
        cfg.dt_s,
        cfg.synth.out.display(),
        report.seconds,
        report.frames_per_second,
        report.points as f64 / report.frames.max(1) as f64,
        column(|s| &s.tracks),
        column(|s| &s.labels),
        dont_care
    )?;
    Ok(())
}

/// `cyolo synth --sequence --pcap`: writes sequence 0 as its sensor's capture and prints
/// what it holds and how to replay it.
fn write_capture(cfg: &SequenceConfig, pcap: &std::path::Path) -> anyhow::Result<()> {
    let r = synth::write_capture(cfg, 0, pcap)
        .with_context(|| format!("writing the simulated capture {}", pcap.display()))?;
    let seen: Vec<String> = r.seen.iter().map(|(c, n)| format!("{c} {n}")).collect();
    outln!(
        "wrote {}: {} {} data packets, {} rotations ({:.1} s at {:.0} Hz), {:.0} returns/rotation, in {:.2} s; road users seen: {}",
        pcap.display(),
        r.packets,
        cfg.synth.sensor,
        r.frames,
        r.span_s,
        1.0 / cfg.dt_s,
        r.returns as f64 / r.frames.max(1) as f64,
        r.seconds,
        seen.join(", ")
    )?;
    let pose = if r.pose.iter().all(|v| *v == 0.0) {
        String::new()
    } else {
        let p: Vec<String> = r.pose.iter().map(|v| format!("{v}")).collect();
        format!(",pose={}", p.join(","))
    };
    outln!(
        "replay it into a sensor: cyolo serve --sensor demo=udp://0.0.0.0:2368,type={}{pose}, then cyolo replay {} --to 127.0.0.1:2368 --loop",
        cfg.synth.sensor,
        pcap.display()
    )?;
    Ok(())
}
