//! `cover=surround` over time: a car driving past a pole-mounted sensor, from ahead of it
//! across the seam (x = 0) to behind it, through the library's detector (the deterministic
//! fake backend, which sees one car a view at the centroid of the view's points) and the
//! tracker the live sensors use. It must keep one box a rotation and one track.

use complex_yolo::engine::fake::{self, FakeBackend};
use complex_yolo::mount::Cover;
use complex_yolo::pipeline::Detector;
use complex_yolo::pointcloud::Point;
use complex_yolo::track::{Tracker, TrackerConfig};

/// A car's points: 4 m along x, 1.6 m across, centred at `(x, y)`.
fn car(x: f32, y: f32) -> Vec<Point> {
    (0..40)
        .flat_map(|i| {
            (0..16).map(move |j| Point {
                x: x - 1.95 + i as f32 * 0.1,
                y: y - 0.75 + j as f32 * 0.1,
                z: -1.0,
                r: 0.3,
            })
        })
        .collect()
}

#[test]
fn a_car_driving_behind_the_sensor_keeps_one_box_and_one_track() {
    let meta = fake::meta(64, 128, &[8, 16]);
    let mut det = Detector::new(FakeBackend::new(meta.clone())).with_cover(Cover::Surround);
    let mut front = Detector::new(FakeBackend::new(meta));
    let mut tracker = Tracker::new(TrackerConfig::default());
    let mut ids = std::collections::BTreeSet::new();
    let mut lost_by_front = 0;
    // 5 m/s at 10 Hz along −x, 3 m to the side: from 15 m ahead to 15 m behind.
    for k in 0..=60 {
        let x = 15.0 - 0.5 * k as f32;
        let points = car(x, 3.0);
        let out = det.detect(&points).unwrap();
        assert_eq!(out.detections.len(), 1, "x = {x}: {:?}", out.detections);
        let b = out.detections[0].box3d;
        // Near the seam each view sees part of the car; away from it the box is on it.
        let tolerance = if x.abs() < 3.0 { 2.5 } else { 0.5 };
        assert!(
            (b.x - x).abs() < tolerance && (b.y - 3.0).abs() < 0.5,
            "x = {x}: {b:?}"
        );
        if front.detect(&points).unwrap().detections.is_empty() {
            lost_by_front += 1;
        }
        let frame = tracker.update(&out.detections, k as f64 * 0.1);
        assert!(
            frame.ended.is_empty(),
            "x = {x}: a track ended: {:?}",
            frame.ended
        );
        ids.extend(frame.tracks.iter().map(|t| t.track_id));
    }
    assert_eq!(ids.len(), 1, "one track all the way round: {ids:?}");
    // Front alone loses the car once it is behind the sensor.
    assert!(lost_by_front >= 25, "{lost_by_front}");
}
