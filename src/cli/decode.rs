//! `cyolo decode`: a Velodyne pcap capture → one KITTI `.bin` per rotation (x, y, z in
//! the LiDAR frame, reflectance 0–1), the same decoder, rotation cut and (`--pose`) pose
//! the sensor ingest uses.

use anyhow::Context;
use complex_yolo::mount::Pose;
use complex_yolo::pointcloud::{self, Point};
use complex_yolo::velodyne::{
    Calibration, Decoder, DecoderConfig, Packet, PcapReader, RotationAssembler, RotationConfig,
    SensorType,
};
use std::io::Write;
use std::path::PathBuf;

/// Arguments of `cyolo decode`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// Classic libpcap capture (Ethernet) of a Velodyne's UDP data packets.
    pub capture: PathBuf,
    /// Sensor model: hdl-32e, vlp-16, vlp-32c or hdl-64e. Checked against the packets'
    /// product byte (a mismatch is reported once); the configured model wins.
    #[arg(long, env = "CYOLO_SENSOR_TYPE")]
    pub sensor_type: SensorType,
    /// Per-laser calibration YAML (the ROS velodyne driver's format); needed for hdl-64e,
    /// optional for the others (their fixed tables are built in).
    #[arg(long, env = "CYOLO_SENSOR_CALIBRATION")]
    pub calibration: Option<PathBuf>,
    /// Output directory for 000000.bin, 000001.bin, … (created).
    #[arg(long, env = "CYOLO_DECODE_OUT")]
    pub out: PathBuf,
    /// UDP destination port of the data packets in the capture.
    #[arg(long, env = "CYOLO_SENSOR_PORT", default_value_t = 2368)]
    pub port: u16,
    /// Azimuth, degrees clockwise from forward, where one rotation ends and the next
    /// begins (180: behind the sensor, as KITTI cuts).
    #[arg(long, env = "CYOLO_CUT_AZIMUTH", default_value_t = 180.0)]
    pub cut_azimuth: f32,
    /// The sensor's pose, as `pose=` of `cyolo serve --sensor` (`x,y,z,roll,pitch,yaw`,
    /// metres and degrees, or a row-major 4×4 matrix; `cyolo ground` prints it): the
    /// points are moved by it, as a live sensor's rotations are, so a live result
    /// reproduces offline.
    #[arg(long, env = "CYOLO_POSE", allow_hyphen_values = true)]
    pub pose: Option<Pose>,
    /// Also write the partial rotations at the start and end of the capture.
    #[arg(long, env = "CYOLO_DECODE_KEEP_PARTIAL")]
    pub keep_partial: bool,
}

/// Runs `cyolo decode`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let config = DecoderConfig::default();
    let decoder = match &args.calibration {
        Some(path) => {
            let calib = Calibration::from_yaml_file(path)
                .with_context(|| format!("calibration {}", path.display()))?;
            Decoder::with_calibration(args.sensor_type, calib, config)?
        }
        None => Decoder::new(args.sensor_type, config)?,
    };
    let reader = PcapReader::open(&args.capture)
        .with_context(|| format!("opening {}", args.capture.display()))?;
    std::fs::create_dir_all(&args.out)
        .with_context(|| format!("creating {}", args.out.display()))?;
    let mut assembler = RotationAssembler::new(RotationConfig {
        cut_azimuth_deg: args.cut_azimuth,
        ..RotationConfig::default()
    });
    let (mut written, mut skipped, mut bad, mut mismatch_told) = (0usize, 0usize, 0usize, false);
    // UDP datagrams to other ports, by port: what a capture on the wrong port holds.
    let mut elsewhere = std::collections::BTreeMap::<u16, usize>::new();
    let mut write = |rotation: complex_yolo::velodyne::Rotation| -> anyhow::Result<()> {
        if !rotation.complete && !args.keep_partial {
            skipped += 1;
            return Ok(());
        }
        let path = args.out.join(format!("{written:06}.bin"));
        let mut out = std::io::BufWriter::new(
            std::fs::File::create(&path).with_context(|| format!("creating {}", path.display()))?,
        );
        let mut points: Vec<Point> = rotation
            .points
            .iter()
            .map(|p| Point::new(p.x, p.y, p.z, p.intensity))
            .collect();
        if let Some(pose) = &args.pose {
            pose.transform_points(&mut points);
        }
        out.write_all(&pointcloud::to_bytes(&points))?;
        out.flush()?;
        outln!(
            "{} {} points, {} packets, {} gaps{}",
            path.display(),
            rotation.points.len(),
            rotation.packets,
            rotation.gaps,
            if rotation.complete { "" } else { " (partial)" }
        )?;
        written += 1;
        Ok(())
    };
    for udp in reader {
        let udp = udp.with_context(|| format!("reading {}", args.capture.display()))?;
        if udp.dst_port != args.port {
            *elsewhere.entry(udp.dst_port).or_default() += 1;
            continue;
        }
        let packet = match Packet::parse(&udp.payload) {
            Ok(p) => p,
            Err(e) => {
                bad += 1;
                tracing::debug!(error = %e, "packet skipped");
                continue;
            }
        };
        if !mismatch_told
            && let Some(product) = packet.product()
            && product != args.sensor_type
        {
            eprintln!(
                "warning: the packets say {product}, decoding as the configured {}",
                args.sensor_type
            );
            mismatch_told = true;
        }
        let decoded = decoder.decode(&packet)?;
        if let Some(rotation) = assembler.push(decoded) {
            write(rotation)?;
        }
    }
    if let Some(rotation) = assembler.finish() {
        write(rotation)?;
    }
    let stats = assembler.stats();
    outln!(
        "{written} rotations written to {} ({skipped} partial skipped); {} packets, {} points, {} gaps, {bad} unreadable packets",
        args.out.display(),
        stats.packets,
        stats.points,
        stats.gaps
    )?;
    if written == 0 {
        eprintln!(
            "{}",
            why_nothing(&args, stats.packets, skipped, bad, &elsewhere)
        );
    }
    Ok(())
}

/// Why a decode wrote no rotation, and what to do about it.
fn why_nothing(
    args: &Args,
    packets: u64,
    skipped: usize,
    bad: usize,
    elsewhere: &std::collections::BTreeMap<u16, usize>,
) -> String {
    if packets == 0 && bad == 0 {
        let Some((port, n)) = elsewhere.iter().max_by_key(|(_, n)| **n) else {
            return format!(
                "note: {} holds no UDP datagram at all",
                args.capture.display()
            );
        };
        return format!(
            "note: no UDP datagram to port {} in the capture; most go to port {port} ({n}): \
             try --port {port}",
            args.port
        );
    }
    if packets == 0 {
        return format!(
            "note: none of the {bad} datagrams to port {} is a Velodyne data packet (1206 \
             bytes, 0xFFEE blocks); run with RUST_LOG=debug to see why each was skipped",
            args.port
        );
    }
    format!(
        "note: the capture holds less than one whole rotation ({skipped} partial, cut at \
         {}°): pass --keep-partial to write them",
        args.cut_azimuth
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use clap::Parser;

    fn args(extra: &[&str]) -> Args {
        let mut argv = vec![
            "cyolo",
            "decode",
            "c.pcap",
            "--sensor-type",
            "vlp-16",
            "--out",
            "o",
        ];
        argv.extend_from_slice(extra);
        match super::super::Cli::try_parse_from(argv).unwrap().command {
            super::super::Command::Decode(a) => a,
            _ => unreachable!(),
        }
    }

    #[test]
    fn nothing_written_says_why_and_what_to_try() {
        let a = args(&["--port", "9999"]);
        let ports = std::collections::BTreeMap::from([(2368u16, 84usize), (8308, 3)]);
        let why = why_nothing(&a, 0, 0, 0, &ports);
        assert!(
            why.contains("port 9999") && why.contains("--port 2368"),
            "{why}"
        );
        let why = why_nothing(&a, 0, 0, 0, &Default::default());
        assert!(why.contains("no UDP datagram at all"), "{why}");
        let why = why_nothing(&a, 0, 0, 12, &Default::default());
        assert!(why.contains("none of the 12 datagrams"), "{why}");
        let why = why_nothing(&args(&[]), 84, 2, 0, &Default::default());
        assert!(
            why.contains("2 partial") && why.contains("--keep-partial"),
            "{why}"
        );
    }
}
