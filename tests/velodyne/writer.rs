//! The packet writer against the real peer: a simulated capture of each model written by
//! `synth::write_capture` (`cyolo synth --sequence --pcap`), decoded by the PyPI
//! `velodyne-decoder` reference (`scripts/velodyne_reference.py`, installed into
//! `third_party/velodyne-decoder-site` by `make velodyne-ref`, or `VELODYNE_DECODER_SITE`)
//! and by our decoder: the same rotations, point for point within 1 cm (and the 0.01°
//! azimuth unit's arc at long range), the same intensities.

use std::path::{Path, PathBuf};
use std::process::Command;

use complex_yolo::synth::{SequenceConfig, SynthConfig, write_capture};
use complex_yolo::velodyne::{PcapReader, SensorType};

/// The reference decoder's site-packages folder, when `python3` can import it there.
fn reference_site() -> Option<PathBuf> {
    let manifest = Path::new(env!("CARGO_MANIFEST_DIR"));
    let site = std::env::var_os("VELODYNE_DECODER_SITE")
        .map(PathBuf::from)
        .unwrap_or_else(|| manifest.join("third_party/velodyne-decoder-site"));
    let ok = Command::new("python3")
        .args(["-c", "import velodyne_decoder"])
        .env("PYTHONPATH", &site)
        .output()
        .is_ok_and(|o| o.status.success());
    if !ok {
        crate::input::missing(
            &format!("the velodyne-decoder reference in {}", site.display()),
            "run `make velodyne-ref` (it installs velodyne-decoder 3.1.0 there) or set \
             VELODYNE_DECODER_SITE to a folder python3 imports velodyne_decoder from",
        );
        return None;
    }
    Some(site)
}

#[test]
fn the_reference_decoder_reads_written_captures_as_ours_does() {
    let Some(site) = reference_site() else {
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    for sensor in [SensorType::Hdl32e, SensorType::Vlp16, SensorType::Vlp32c] {
        let d = SequenceConfig::default();
        let cfg = SequenceConfig {
            sequences: 1,
            synth: SynthConfig {
                sensor,
                seed: 7,
                frames: 3,
                ..d.synth
            },
            ..d
        };
        let pcap = dir.path().join(format!("{sensor}.pcap"));
        let report = write_capture(&cfg, 0, &pcap).unwrap();
        let out = dir.path().join(sensor.name());
        let run = Command::new("python3")
            .arg(Path::new(env!("CARGO_MANIFEST_DIR")).join("scripts/velodyne_reference.py"))
            .args([pcap.as_os_str(), sensor.name().as_ref(), out.as_os_str()])
            .env("PYTHONPATH", &site)
            .output()
            .expect("python3 runs");
        assert!(
            run.status.success(),
            "{sensor}: {}",
            String::from_utf8_lossy(&run.stderr)
        );
        let payloads: Vec<Vec<u8>> = PcapReader::open(&pcap)
            .unwrap()
            .map(|p| p.unwrap())
            .filter(|p| p.dst_port == crate::common::DATA_PORT)
            .map(|p| p.payload)
            .collect();
        assert_eq!(payloads.len() as u64, report.packets);
        let (frames, stats) = crate::common::frames_of(&payloads, sensor);
        // One rotation a simulated frame, cut where the capture starts: behind the sensor.
        assert_eq!(frames.len(), 3, "{sensor}");
        assert_eq!((stats.gaps, stats.restarts), (0, 0), "{sensor}");
        assert!(frames.iter().all(|f| f.points.len() > 10_000), "{sensor}");
        // Within 1 cm, and 0.01° (the format's azimuth unit) at long range.
        crate::oracle::compare_frames(&format!("simulated {sensor}"), &frames, &out, 0.01);
    }
}
