//! Oracle test: our decoder and frame assembler against the `velodyne-decoder` reference.
//!
//! Produce the reference output first (see `scripts/velodyne_reference.py`):
//!
//! ```sh
//! python3 scripts/velodyne_reference.py $DATA/hdl32_example.pcap hdl-32e $REF/hdl32_example
//! python3 scripts/velodyne_reference.py $DATA/velodyne_example.pcap vlp-16 $REF/velodyne_example
//! VELODYNE_REFERENCE_DIR=$REF cargo test --test oracle -- --nocapture
//! ```
//!
//! Both use the same conventions (x forward, y left, z up; cut at 180°), so the points are
//! compared directly: same rotations, same point count per rotation, same order, every
//! point within 1 cm and the same raw intensity.

use std::path::Path;

use complex_yolo::velodyne::{Rotation, SensorType};

/// Floats per reference point: x, y, z, intensity, time, column, ring, return type.
const FIELDS: usize = 8;
const TOLERANCE_M: f32 = 0.01;

/// Reference rotations: point count per rotation and all points.
pub fn read_reference(dir: &Path) -> (Vec<usize>, Vec<[f32; FIELDS]>) {
    let index = std::fs::read_to_string(dir.join("rotations.csv"))
        .unwrap_or_else(|e| panic!("{}: {e}", dir.join("rotations.csv").display()));
    let counts = index
        .lines()
        .skip(1)
        .filter(|l| !l.trim().is_empty())
        .map(|l| {
            l.split(',')
                .nth(1)
                .and_then(|c| c.parse().ok())
                .unwrap_or_else(|| panic!("bad line {l:?}"))
        })
        .collect();
    let raw = std::fs::read(dir.join("points.f32")).expect("points.f32");
    assert_eq!(raw.len() % (4 * FIELDS), 0);
    let points = raw
        .chunks_exact(4 * FIELDS)
        .map(|c| {
            std::array::from_fn(|i| {
                f32::from_le_bytes([c[4 * i], c[4 * i + 1], c[4 * i + 2], c[4 * i + 3]])
            })
        })
        .collect();
    (counts, points)
}

fn compare(file: &str, stem: &str, sensor: SensorType, reference_dir: &Path) {
    let Some(payloads) = crate::common::data_packets(file) else {
        return;
    };
    let (frames, _) = crate::common::frames_of(&payloads, sensor);
    compare_frames(file, &frames, &reference_dir.join(stem), 0.0);
}

/// Our rotations `frames` of `file` against the reference's output in `dir`: the same
/// rotations, point counts and order, every point within 1 cm (plus the arc of
/// `angle_deg` at its range: the two decoders interpolate firing azimuths between the
/// packet's 0.01° block azimuths each its own way), the same intensity and return kind.
pub fn compare_frames(file: &str, frames: &[Rotation], dir: &Path, angle_deg: f32) {
    let (ref_counts, ref_points) = read_reference(dir);
    let counts: Vec<usize> = frames.iter().map(|f| f.points.len()).collect();
    assert_eq!(counts, ref_counts, "{file}: points per rotation");

    let ours = frames.iter().flat_map(|f| f.points.iter());
    let mut max_err = 0f32;
    let mut sum_err = 0f64;
    for (i, (p, r)) in ours.zip(&ref_points).enumerate() {
        let err = ((p.x - r[0]).powi(2) + (p.y - r[1]).powi(2) + (p.z - r[2]).powi(2)).sqrt();
        let range = (p.x * p.x + p.y * p.y + p.z * p.z).sqrt();
        assert!(
            err <= TOLERANCE_M + range * angle_deg.to_radians(),
            "{file}: point {i} off by {err} m: ours {p:?}, reference {r:?}"
        );
        assert!(
            (p.intensity * 255.0 - r[3]).abs() < 0.01,
            "{file}: point {i} intensity: ours {p:?}, reference {r:?}"
        );
        assert_eq!(
            p.return_kind as u8 as f32, r[7],
            "{file}: point {i} return kind"
        );
        max_err = max_err.max(err);
        sum_err += f64::from(err);
    }
    eprintln!(
        "{file}: {} rotations, {} points, max error {:.2} mm, mean {:.3} mm",
        counts.len(),
        ref_points.len(),
        max_err * 1000.0,
        sum_err / ref_points.len() as f64 * 1000.0
    );
}

#[test]
fn matches_reference_decoder() {
    let Some(dir) = std::env::var_os("VELODYNE_REFERENCE_DIR") else {
        crate::input::missing(
            "the reference decoder's output (VELODYNE_REFERENCE_DIR)",
            "run `make velodyne-ref` (scripts/velodyne-reference.sh) and set \
             VELODYNE_REFERENCE_DIR to its output, as `make unit` does",
        );
        return;
    };
    let dir = Path::new(&dir);
    compare(
        "hdl32_example.pcap",
        "hdl32_example",
        SensorType::Hdl32e,
        dir,
    );
    compare(
        "velodyne_example.pcap",
        "velodyne_example",
        SensorType::Vlp16,
        dir,
    );
}
