//! `cyolo ground`: estimate the ground plane a sensor sees and propose the pose that puts it
//! where the model expects it (level, `--sensor-height` below the sensor).
//!
//! Input is a Velodyne pcap capture (the first `--frames` complete rotations are decoded) or,
//! by its `.bin` extension, one KITTI frame. The printed pose string goes into
//! `cyolo serve --sensor NAME=udp://…,type=…,pose=<string>`.

use anyhow::{Context, bail};
use complex_yolo::mount::Pose;
use complex_yolo::mount::ground::{self, GroundConfig};
use complex_yolo::velodyne::{
    Calibration, Decoder, DecoderConfig, Packet, PcapReader, Rotation, RotationAssembler,
    RotationConfig, SensorType,
};
use std::path::{Path, PathBuf};

/// Arguments of `cyolo ground`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// A classic libpcap capture of the sensor's UDP data packets, or a KITTI `.bin` frame
    /// (x, y, z, reflectance as little-endian f32, in the sensor's frame).
    pub capture: PathBuf,
    /// Sensor model of a pcap capture: hdl-32e, vlp-16, vlp-32c or hdl-64e (not needed for
    /// a `.bin` frame).
    #[arg(long, env = "CYOLO_SENSOR_TYPE")]
    pub sensor_type: Option<SensorType>,
    /// Per-laser calibration YAML (the ROS velodyne driver's format); needed for hdl-64e.
    #[arg(long, env = "CYOLO_SENSOR_CALIBRATION")]
    pub calibration: Option<PathBuf>,
    /// UDP destination port of the data packets in the capture.
    #[arg(long, env = "CYOLO_SENSOR_PORT", default_value_t = 2368)]
    pub port: u16,
    /// Complete rotations of the capture to use (their points are pooled; a capture with
    /// fewer uses what it has, partial rotations if there is no complete one).
    #[arg(long, env = "CYOLO_GROUND_FRAMES", default_value_t = 5)]
    pub frames: usize,
    /// Height of the sensor above the road that the model expects, metres (KITTI: 1.73).
    #[arg(long, env = "CYOLO_GROUND_SENSOR_HEIGHT", default_value_t = 1.73)]
    pub sensor_height: f64,
    /// Only points within this horizontal distance of the sensor are used, metres (far
    /// ground is sparse and rarely flat).
    #[arg(long, env = "CYOLO_GROUND_MAX_RANGE", default_value_t = 40.0)]
    pub max_range: f64,
    /// Yaw (degrees, counter-clockwise seen from above) to keep in the proposed pose, for
    /// a sensor not facing the detector's forward.
    #[arg(
        long,
        env = "CYOLO_GROUND_YAW",
        default_value_t = 0.0,
        allow_hyphen_values = true
    )]
    pub yaw: f64,
    /// RANSAC candidate planes tried.
    #[arg(long, env = "CYOLO_GROUND_ITERATIONS", default_value_t = GroundConfig::default().iterations)]
    pub iterations: usize,
    /// Distance from the plane within which a point is ground, metres.
    #[arg(long, env = "CYOLO_GROUND_INLIER_DISTANCE", default_value_t = GroundConfig::default().inlier_distance_m)]
    pub inlier_distance: f64,
    /// Largest tilt of the ground from the sensor's level, degrees.
    #[arg(long, env = "CYOLO_GROUND_MAX_TILT", default_value_t = GroundConfig::default().max_tilt_deg)]
    pub max_tilt: f64,
    /// Seed of the RANSAC random generator (same input and seed: same plane).
    #[arg(long, env = "CYOLO_GROUND_SEED", default_value_t = 0)]
    pub seed: u64,
    /// Print the result as one JSON object instead of text.
    #[arg(long, env = "CYOLO_GROUND_JSON")]
    pub json: bool,
}

/// Runs `cyolo ground`.
pub fn run(args: Args) -> anyhow::Result<()> {
    if !(args.sensor_height.is_finite() && args.yaw.is_finite() && args.max_range > 0.0) {
        bail!("--sensor-height and --yaw must be finite numbers, --max-range positive");
    }
    let is_bin = args
        .capture
        .extension()
        .is_some_and(|e| e.eq_ignore_ascii_case("bin"));
    let (points, source) = if is_bin {
        let points = complex_yolo::pointcloud::read_bin(&args.capture)
            .with_context(|| format!("reading {}", args.capture.display()))?;
        let pts: Vec<[f32; 3]> = points.iter().map(|p| [p.x, p.y, p.z]).collect();
        (pts, "1 KITTI frame".to_string())
    } else {
        let Some(sensor_type) = args.sensor_type else {
            bail!("--sensor-type is needed to decode a pcap capture");
        };
        read_rotations(&args, sensor_type)?
    };
    let max_r2 = (args.max_range * args.max_range) as f32;
    let points: Vec<[f32; 3]> = points
        .into_iter()
        .filter(|p| p[0] * p[0] + p[1] * p[1] <= max_r2)
        .collect();
    let cfg = GroundConfig {
        iterations: args.iterations,
        inlier_distance_m: args.inlier_distance,
        max_tilt_deg: args.max_tilt,
        seed: args.seed,
        sensor_height_m: args.sensor_height,
        ..GroundConfig::default()
    };
    let plane = ground::estimate(&points, &cfg).with_context(|| {
        let hint = if args.max_tilt < 90.0 {
            "; is --sensor-type right? a sensor on its side needs --max-tilt 90"
        } else {
            "; is --sensor-type right?"
        };
        format!("{} ({source}{hint})", args.capture.display())
    })?;
    if plane.inlier_fraction() < 0.2 {
        eprintln!(
            "warning: only {:.1} % of the points lie on the plane; check the result \
             (a scene with little visible ground, or a wrong --sensor-type)",
            100.0 * plane.inlier_fraction()
        );
    }
    let pose = plane
        .pose(cfg.sensor_height_m)
        .then(&Pose::from_xyz_rpy([0.0; 3], [0.0, 0.0, args.yaw]));
    if args.json {
        let out = serde_json::json!({
            "source": source,
            "points": plane.points,
            "inliers": plane.inliers,
            "normal": plane.normal,
            "d": plane.d,
            "height_m": plane.height_m(),
            "tilt_deg": plane.tilt_deg(),
            "sensor_height_m": cfg.sensor_height_m,
            "pose": pose.to_string(),
        });
        outln!("{}", serde_json::to_string_pretty(&out)?)?;
        return Ok(());
    }
    let [nx, ny, nz] = plane.normal;
    let [roll, pitch, _] = plane.pose(cfg.sensor_height_m).rpy_deg();
    outln!(
        "ground plane from {source} ({} points within {} m):",
        plane.points,
        args.max_range
    )?;
    outln!(
        "  inliers  {} ({:.1} %, within {} m)",
        plane.inliers,
        100.0 * plane.inlier_fraction(),
        cfg.inlier_distance_m
    )?;
    outln!("  normal   ({nx:.5}, {ny:.5}, {nz:.5})")?;
    outln!(
        "  height   {:.3} m (sensor above the plane)",
        plane.height_m()
    )?;
    outln!(
        "  tilt     {:.2}° (leveled by roll {roll:.2}°, pitch {pitch:.2}°)",
        plane.tilt_deg()
    )?;
    outln!(
        "pose (ground level at z = -{} m{}):",
        cfg.sensor_height_m,
        if args.yaw == 0.0 {
            String::new()
        } else {
            format!(", yaw {}°", args.yaw)
        }
    )?;
    outln!("  {pose}")?;
    let sensor_type = args
        .sensor_type
        .map_or_else(|| "...".to_string(), |t| t.to_string());
    outln!("use: --sensor NAME=udp://HOST:PORT,type={sensor_type},pose={pose}")?;
    Ok(())
}

/// The points of the first `--frames` complete rotations of a capture (or of its partial
/// ones when it has no complete rotation), and a description.
fn read_rotations(args: &Args, sensor_type: SensorType) -> anyhow::Result<(Vec<[f32; 3]>, String)> {
    let decoder = decoder(sensor_type, args.calibration.as_deref())?;
    let reader = PcapReader::open(&args.capture)
        .with_context(|| format!("opening {}", args.capture.display()))?;
    let mut assembler = RotationAssembler::new(RotationConfig::default());
    let mut pool = Pool::default();
    let wanted = args.frames.max(1);
    for udp in reader {
        let udp = udp.with_context(|| format!("reading {}", args.capture.display()))?;
        if udp.dst_port != args.port {
            continue;
        }
        let Ok(packet) = Packet::parse(&udp.payload) else {
            continue;
        };
        if let Some(rotation) = assembler.push(decoder.decode(&packet)?) {
            pool.keep(rotation);
        }
        if pool.complete_frames >= wanted {
            break;
        }
    }
    if pool.complete_frames < wanted
        && let Some(rotation) = assembler.finish()
    {
        pool.keep(rotation);
    }
    if pool.complete_frames > 0 {
        let what = format!("{} complete rotation(s)", pool.complete_frames);
        Ok((pool.complete, what))
    } else if pool.partial_frames > 0 {
        eprintln!("warning: no complete rotation in the capture; using partial ones");
        let what = format!("{} partial rotation(s)", pool.partial_frames);
        Ok((pool.partial, what))
    } else {
        bail!(
            "{}: no Velodyne data packets to port {}",
            args.capture.display(),
            args.port
        )
    }
}

/// Points of the rotations read so far, complete and partial ones apart.
#[derive(Default)]
struct Pool {
    complete: Vec<[f32; 3]>,
    partial: Vec<[f32; 3]>,
    complete_frames: usize,
    partial_frames: usize,
}

impl Pool {
    fn keep(&mut self, rotation: Rotation) {
        let points = rotation.points.iter().map(|p| [p.x, p.y, p.z]);
        if rotation.complete {
            self.complete.extend(points);
            self.complete_frames += 1;
        } else {
            self.partial.extend(points);
            self.partial_frames += 1;
        }
    }
}

fn decoder(sensor_type: SensorType, calibration: Option<&Path>) -> anyhow::Result<Decoder> {
    let config = DecoderConfig::default();
    Ok(match calibration {
        Some(path) => {
            let calib = Calibration::from_yaml_file(path)
                .with_context(|| format!("calibration {}", path.display()))?;
            Decoder::with_calibration(sensor_type, calib, config)?
        }
        None => Decoder::new(sensor_type, config)?,
    })
}
