//! The pose on a real, tilted capture: the HDL-32E capture's rotations tipped by a known
//! roll and pitch, then levelled again by the pose that `cyolo ground` would print.

use super::common::{data_packets, frames_of};
use complex_yolo::mount::Pose;
use complex_yolo::mount::ground::{GroundConfig, estimate};
use complex_yolo::pointcloud::Point;
use complex_yolo::sensor::ingest::to_point;
use complex_yolo::velodyne::SensorType;

fn first_rotations(n: usize) -> Option<Vec<Point>> {
    let packets = data_packets("hdl32_example.pcap")?;
    let (frames, _) = frames_of(&packets, SensorType::Hdl32e);
    let points = frames
        .iter()
        .filter(|f| f.complete)
        .take(n)
        .flat_map(|f| f.points.iter())
        .filter(|p| (p.x * p.x + p.y * p.y).sqrt() < 40.0)
        .map(to_point)
        .collect();
    Some(points)
}

fn xyz(points: &[Point]) -> Vec<[f32; 3]> {
    points.iter().map(|p| [p.x, p.y, p.z]).collect()
}

#[test]
fn a_tilted_capture_is_levelled_to_the_model_height() {
    let Some(mut points) = first_rotations(2) else {
        return;
    };
    let cfg = GroundConfig::default();
    let mounted = estimate(&xyz(&points), &cfg).expect("the capture has a road");
    // Tip the sensor as if mounted 12° nose-down and rolled 5°.
    let tilt = Pose::from_xyz_rpy([0.0, 0.0, 0.0], [5.0, 12.0, 0.0]);
    tilt.transform_points(&mut points);
    let tilted = estimate(&xyz(&points), &cfg).expect("still a road");
    assert!(
        tilted.tilt_deg() > 10.0,
        "the tilt shows: {:.2}°",
        tilted.tilt_deg()
    );
    // A rotation about the sensor keeps its distance to the road.
    assert!((tilted.height_m() - mounted.height_m()).abs() < 0.05);
    // The pose from the tilted plane puts the road level at the model's 1.73 m below.
    let level = tilted.pose(1.73);
    level.transform_points(&mut points);
    let after = estimate(&xyz(&points), &cfg).unwrap();
    assert!(after.tilt_deg() < 0.3, "tilt {:.3}°", after.tilt_deg());
    assert!(
        (after.height_m() - 1.73).abs() < 0.02,
        "{:.3} m",
        after.height_m()
    );
    // The pose string round-trips through the `--sensor ...,pose=` form.
    let spec: complex_yolo::sensor::SensorSpec =
        format!("s=udp://127.0.0.1:1,type=hdl-32e,pose={level}")
            .parse()
            .unwrap();
    let [a, b] = [
        spec.pose.apply([10.0, 2.0, -1.0]),
        level.apply([10.0, 2.0, -1.0]),
    ];
    for k in 0..3 {
        assert!((a[k] - b[k]).abs() < 1e-4);
    }
}
