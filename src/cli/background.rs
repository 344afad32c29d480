//! `cyolo background`: learn a fixed sensor's background from a Velodyne pcap capture and
//! show what it makes of every rotation (learned cells, background / foreground points),
//! then the objects clustered from the last rotation's foreground.
//!
//! The capture is decoded with the same decoder and rotation cut as `cyolo decode` and the
//! sensor ingest. The model ([`complex_yolo::background`]) learns from every complete
//! rotation in order, at the capture's own pace (packet timestamps). The clusters
//! ([`complex_yolo::cluster`]) are found above the ground plane fitted to that rotation
//! ([`complex_yolo::mount::ground`]) or above `--ground-z`.
//!
//! The last line says what fraction of the points is background after the cells were
//! learned; `--json FILE` writes the same figures (every rotation's fractions, the
//! objects of the last rotation) for scripts and tests.

use anyhow::{Context, bail};
use complex_yolo::background::{BackgroundConfig, BackgroundModel, Label};
use complex_yolo::cluster::{self, ClusterConfig, Ground};
use complex_yolo::mount::ground::{self, GroundConfig};
use complex_yolo::velodyne::{
    Calibration, Decoder, DecoderConfig, Packet, PcapReader, Rotation, RotationAssembler,
    RotationConfig, SensorPoint, SensorType,
};
use std::path::PathBuf;

/// Arguments of `cyolo background`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Classic libpcap capture (Ethernet) of a fixed Velodyne's UDP data packets.
    #[arg(long, env = "CYOLO_BACKGROUND_PCAP")]
    pub pcap: PathBuf,
    /// Sensor model: hdl-32e, vlp-16, vlp-32c or hdl-64e. Checked against the packets'
    /// product byte (a mismatch is reported once); the configured model wins.
    #[arg(long, alias = "sensor-type", env = "CYOLO_SENSOR_TYPE")]
    pub sensor: SensorType,
    /// Per-laser calibration YAML (the ROS velodyne driver's format); needed for hdl-64e.
    #[arg(long, env = "CYOLO_SENSOR_CALIBRATION")]
    pub calibration: Option<PathBuf>,
    /// UDP destination port of the data packets in the capture.
    #[arg(long, env = "CYOLO_SENSOR_PORT", default_value_t = 2368)]
    pub port: u16,
    /// Azimuth, degrees clockwise from forward, where one rotation ends and the next begins.
    #[arg(long, env = "CYOLO_CUT_AZIMUTH", default_value_t = 180.0)]
    pub cut_azimuth: f32,
    /// Complete rotations to use (default: all in the capture).
    #[arg(long, env = "CYOLO_BACKGROUND_ROTATIONS")]
    pub rotations: Option<usize>,
    /// Start from this saved background state instead of an empty model.
    #[arg(long, env = "CYOLO_BACKGROUND_STATE_IN")]
    pub state_in: Option<PathBuf>,
    /// Save the learned background state here at the end.
    #[arg(long, env = "CYOLO_BACKGROUND_STATE_OUT")]
    pub state_out: Option<PathBuf>,
    /// Write each rotation's foreground points here as a KITTI `.bin` (x, y, z, intensity;
    /// `000000.bin`, … by rotation; the directory is created).
    #[arg(long, env = "CYOLO_BACKGROUND_FOREGROUND_OUT")]
    pub foreground_out: Option<PathBuf>,
    /// Azimuth bins in one rotation (cells are lasers × bins).
    #[arg(long, env = "CYOLO_BACKGROUND_BINS", default_value_t = BackgroundConfig::default().bins)]
    pub bins: usize,
    /// Rotations a cell must be seen in before it is learned (1–16).
    #[arg(long, env = "CYOLO_BACKGROUND_LEARN_ROTATIONS", default_value_t = BackgroundConfig::default().learn_rotations)]
    pub learn_rotations: usize,
    /// Seconds a nearer surface must stay before it becomes background.
    #[arg(long, env = "CYOLO_BACKGROUND_ABSORB_S", default_value_t = BackgroundConfig::default().absorb_s)]
    pub absorb_s: f64,
    /// Seconds a farther background must stay before a cell moves out to it.
    #[arg(long, env = "CYOLO_BACKGROUND_RELEASE_S", default_value_t = BackgroundConfig::default().release_s)]
    pub release_s: f64,
    /// Smallest margin (m) by which a foreground point is closer than the background.
    #[arg(long, env = "CYOLO_BACKGROUND_MARGIN_M", default_value_t = BackgroundConfig::default().margin_m)]
    pub margin_m: f32,
    /// The margin as a fraction of the range, where larger than --margin-m.
    #[arg(long, env = "CYOLO_BACKGROUND_MARGIN_FRACTION", default_value_t = BackgroundConfig::default().margin_fraction)]
    pub margin_fraction: f32,
    /// Cells on either side (same laser) whose background a foreground point must be closer
    /// than as well (tolerance to the firing azimuths' jitter; 0: its own cell only).
    #[arg(long, env = "CYOLO_BACKGROUND_NEIGHBOUR_BINS", default_value_t = BackgroundConfig::default().neighbour_bins)]
    pub neighbour_bins: usize,
    /// Ground for the clusters: a level z (m, sensor frame); default: the plane fitted to
    /// the last rotation.
    #[arg(long, env = "CYOLO_CLUSTER_GROUND_Z", allow_hyphen_values = true)]
    pub ground_z: Option<f32>,
    /// Largest tilt (degrees) of the fitted ground from the sensor's level (90 for a sensor
    /// on its side).
    #[arg(long, env = "CYOLO_CLUSTER_GROUND_MAX_TILT", default_value_t = 45.0)]
    pub ground_max_tilt: f64,
    /// Points lower than this above the ground are ground (m).
    #[arg(long, env = "CYOLO_CLUSTER_MIN_HEIGHT", default_value_t = ClusterConfig::default().min_height_m)]
    pub min_height: f32,
    /// BEV grid cell of the clustering (m).
    #[arg(long, env = "CYOLO_CLUSTER_CELL", default_value_t = ClusterConfig::default().cell_m)]
    pub cell: f32,
    /// Fewest points of a cluster.
    #[arg(long, env = "CYOLO_CLUSTER_MIN_POINTS", default_value_t = ClusterConfig::default().min_points)]
    pub min_points: usize,
    /// Also write the figures as JSON here: per rotation the learned fraction of the
    /// cells and the background / foreground / unknown fractions of the points, the
    /// mean background fraction once learned, and the last rotation's objects.
    #[arg(long, env = "CYOLO_BACKGROUND_JSON")]
    pub json: Option<PathBuf>,
}

/// One rotation's figures (`--json`).
#[derive(serde::Serialize)]
struct RotationFigures {
    rotation: usize,
    time_s: f64,
    points: usize,
    learned_fraction: f64,
    background_fraction: f64,
    foreground_fraction: f64,
    unknown_fraction: f64,
}

/// Runs `cyolo background`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let config = BackgroundConfig {
        bins: args.bins,
        learn_rotations: args.learn_rotations,
        absorb_s: args.absorb_s,
        release_s: args.release_s,
        margin_m: args.margin_m,
        margin_fraction: args.margin_fraction,
        neighbour_bins: args.neighbour_bins,
        ..BackgroundConfig::default()
    };
    let mut model = match &args.state_in {
        Some(path) => {
            let m = BackgroundModel::load(path, args.sensor, config)?;
            outln!(
                "loaded {}: {} rotations, {:.1} % learned, age {:.1} s",
                path.display(),
                m.rotations(),
                100.0 * m.learned_fraction(),
                m.age_s()
            )?;
            m
        }
        None => BackgroundModel::new(args.sensor, config)?,
    };
    let rotations = read_rotations(&args)?;
    if rotations.is_empty() {
        bail!("{} holds no complete rotation", args.pcap.display());
    }
    outln!(
        "{}: {} complete rotations of a {} ({} lasers × {} bins)",
        args.pcap.display(),
        rotations.len(),
        args.sensor,
        args.sensor.num_lasers(),
        config.bins
    )?;
    if let Some(dir) = &args.foreground_out {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    outln!("rotation  time_s  points  learned  background  foreground  unknown")?;
    let mut figures = Vec::with_capacity(rotations.len());
    // Model time: continues from a loaded state's last rotation.
    let mut t = model.last_time_s().map_or(0.0, |t| t + 0.1);
    let mut prev: Option<u32> = None;
    for (k, rotation) in rotations.iter().enumerate() {
        if let Some(p) = prev {
            // µs past the hour: wraps at the hour.
            t += (rotation.start_time_us as i64 - p as i64).rem_euclid(3_600_000_000) as f64 * 1e-6;
        }
        prev = Some(rotation.start_time_us);
        model.update(&rotation.points, t);
        let labels = model.classify(&rotation.points);
        if let Some(dir) = &args.foreground_out {
            write_foreground(&dir.join(format!("{k:06}.bin")), &rotation.points, &labels)?;
        }
        let n = labels.len().max(1) as f64;
        let count = |l: Label| labels.iter().filter(|&&x| x == l).count() as f64 / n;
        let f = RotationFigures {
            rotation: k,
            time_s: t,
            points: rotation.points.len(),
            learned_fraction: model.learned_fraction(),
            background_fraction: count(Label::Background),
            foreground_fraction: count(Label::Foreground),
            unknown_fraction: count(Label::Unknown),
        };
        outln!(
            "{k:>8}  {t:>6.2}  {:>6}  {:>6.1} %  {:>8.1} %  {:>8.1} %  {:>5.1} %",
            f.points,
            100.0 * f.learned_fraction,
            100.0 * f.background_fraction,
            100.0 * f.foreground_fraction,
            100.0 * f.unknown_fraction
        )?;
        figures.push(f);
    }
    let last = rotations.last().expect("not empty");
    let objects = report_clusters(&args, &model, last, rotations.len() - 1)?;
    // Once learned: the rotations from the first with no unknown cell left to learn
    // (learned fraction at its end value within a point), the mean background fraction.
    let learned: Vec<&RotationFigures> = figures
        .iter()
        .filter(|f| f.unknown_fraction < 0.05)
        .collect();
    let mean_background = (!learned.is_empty())
        .then(|| learned.iter().map(|f| f.background_fraction).sum::<f64>() / learned.len() as f64);
    match (learned.first(), mean_background) {
        (Some(first), Some(mean)) => outln!(
            "learned after {} rotations ({:.1} s): {:.1} % of the cells; then {:.1} % of the \
             points background on average over {} rotations, {:.1} % in the last",
            first.rotation + 1,
            first.time_s,
            100.0 * first.learned_fraction,
            100.0 * mean,
            learned.len(),
            100.0 * figures.last().map_or(0.0, |f| f.background_fraction)
        ),
        _ => outln!(
            "not learned: the capture ends before the cells are ({} rotations needed)",
            config.learn_rotations
        ),
    }?;
    if let Some(path) = &args.json {
        let json = serde_json::json!({
            "pcap": args.pcap.display().to_string(),
            "sensor": args.sensor.name(),
            "bins": config.bins,
            "learn_rotations": config.learn_rotations,
            "rotations": figures,
            "learned_after_rotations": learned.first().map(|f| f.rotation + 1),
            "mean_background_fraction_learned": mean_background,
            "objects": objects
                .iter()
                .map(|o| {
                    let b = o.detection.box3d;
                    serde_json::json!({
                        "class": o.detection.class,
                        "points": o.points,
                        "x": b.x, "y": b.y, "z": b.z, "l": b.l, "w": b.w, "h": b.h, "yaw": b.yaw,
                    })
                })
                .collect::<Vec<_>>(),
        });
        std::fs::write(path, serde_json::to_string_pretty(&json)? + "\n")
            .with_context(|| format!("writing {}", path.display()))?;
    }
    if let Some(path) = &args.state_out {
        model.save(path)?;
        outln!(
            "background state saved to {} ({} rotations, age {:.1} s)",
            path.display(),
            model.rotations(),
            model.age_s()
        )?;
    }
    Ok(())
}

/// Clusters the foreground of `rotation`, prints the objects and returns them.
fn report_clusters(
    args: &Args,
    model: &BackgroundModel,
    rotation: &Rotation,
    index: usize,
) -> anyhow::Result<Vec<cluster::ClusterObject>> {
    let xyz = |p: &SensorPoint| [p.x, p.y, p.z];
    let ground = match args.ground_z {
        Some(z_m) => Ground::Level { z_m },
        None => {
            let all: Vec<[f32; 3]> = rotation.points.iter().map(xyz).collect();
            let cfg = GroundConfig {
                max_tilt_deg: args.ground_max_tilt,
                ..GroundConfig::default()
            };
            let plane = ground::estimate(&all, &cfg).with_context(|| {
                format!("fitting the ground of rotation {index} (give --ground-z instead)")
            })?;
            outln!(
                "ground plane of rotation {index}: sensor {:.2} m above it, tilt {:.1}°, {:.0} % of the points on it",
                plane.height_m(),
                plane.tilt_deg(),
                100.0 * plane.inlier_fraction()
            )?;
            Ground::Plane(plane)
        }
    };
    let cfg = ClusterConfig {
        ground,
        min_height_m: args.min_height,
        cell_m: args.cell,
        min_points: args.min_points,
        ..ClusterConfig::default()
    };
    let mask = model.foreground_mask(&rotation.points);
    let fg: Vec<[f32; 3]> = rotation
        .points
        .iter()
        .zip(&mask)
        .filter(|(_, f)| **f)
        .map(|(p, _)| xyz(p))
        .collect();
    let objects = cluster::extract(&fg, &cfg)?;
    outln!(
        "rotation {index}: {} foreground points, {} clusters",
        fg.len(),
        objects.len()
    )?;
    for o in &objects {
        let b = o.detection.box3d;
        outln!(
            "  {:<10} {:>5} points  x {:>6.2} y {:>6.2} z {:>5.2}  l {:.2} w {:.2} h {:.2}  yaw {:>6.1}°",
            o.detection.class,
            o.points,
            b.x,
            b.y,
            b.z,
            b.l,
            b.w,
            b.h,
            b.yaw.to_degrees()
        )?;
    }
    Ok(objects)
}

/// Writes the foreground points as a KITTI `.bin`.
fn write_foreground(
    path: &std::path::Path,
    points: &[SensorPoint],
    labels: &[Label],
) -> anyhow::Result<()> {
    let mut bytes = Vec::new();
    for (p, _) in points
        .iter()
        .zip(labels)
        .filter(|(_, l)| **l == Label::Foreground)
    {
        for v in [p.x, p.y, p.z, p.intensity] {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    std::fs::write(path, bytes).with_context(|| format!("writing {}", path.display()))
}

/// The capture's complete rotations (at most `--rotations`).
fn read_rotations(args: &Args) -> anyhow::Result<Vec<Rotation>> {
    let dconfig = DecoderConfig::default();
    let decoder = match &args.calibration {
        Some(path) => {
            let calib = Calibration::from_yaml_file(path)
                .with_context(|| format!("calibration {}", path.display()))?;
            Decoder::with_calibration(args.sensor, calib, dconfig)?
        }
        None => Decoder::new(args.sensor, dconfig)?,
    };
    let reader =
        PcapReader::open(&args.pcap).with_context(|| format!("opening {}", args.pcap.display()))?;
    let mut assembler = RotationAssembler::new(RotationConfig {
        cut_azimuth_deg: args.cut_azimuth,
        ..RotationConfig::default()
    });
    let limit = args.rotations.unwrap_or(usize::MAX);
    let (mut out, mut told) = (Vec::new(), false);
    for udp in reader {
        let udp = udp.with_context(|| format!("reading {}", args.pcap.display()))?;
        if udp.dst_port != args.port {
            continue;
        }
        let Ok(packet) = Packet::parse(&udp.payload) else {
            continue;
        };
        if !told
            && let Some(product) = packet.product()
            && product != args.sensor
        {
            eprintln!(
                "warning: the packets say {product}, decoding as the configured {}",
                args.sensor
            );
            told = true;
        }
        if let Some(r) = assembler.push(decoder.decode(&packet)?)
            && r.complete
        {
            out.push(r);
            if out.len() >= limit {
                break;
            }
        }
    }
    if out.len() < limit
        && let Some(r) = assembler.finish()
        && r.complete
    {
        out.push(r);
    }
    Ok(out)
}
