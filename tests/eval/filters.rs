//! Which objects count: the BEV region and the camera field-of-view filters; false
//! positives per frame at the default score.

use super::*;
use complex_yolo::kitti::Calib;
use complex_yolo::model::Region;

/// An object 50 m ahead: outside the thesis region (x < 40 m), 2D box 45 px high away
/// from the near car's.
fn far(score: Option<f32>) -> Label {
    let mut l = label("Car", 50.0, score);
    l.bbox = [700.0, 150.0, 760.0, 195.0];
    l
}

fn run_region(frames: Vec<Frame>, region: Option<Region>) -> EvalReport {
    let cfg = EvalConfig {
        region,
        ..EvalConfig::default()
    };
    eval::evaluate(frames, &cfg, RunInfo::default())
}

#[test]
fn ground_truth_outside_the_region_is_ignored_with_the_filter() {
    // 41 frames: a car 20 m ahead found, a car 50 m ahead (outside x ∈ [0, 40)) missed.
    let calib = Calib::typical();
    let frames: Vec<Frame> = (0..41)
        .map(|i| {
            Frame::from_labels_calib(
                &[gt("Car"), far(None)],
                &[det("Car", 1.0 - i as f32 * 0.01)],
                &calib,
            )
        })
        .collect();
    let near = frames[0].gt[0].lidar_xy.unwrap();
    assert!(Region::THESIS.contains_xy(near[0], near[1]), "{near:?}");
    assert!(frames[0].gt[1].lidar_xy.unwrap()[0] > 40.0);

    // Inside the region every car that counts is found: 100 everywhere, 41 GT.
    let r = run_region(frames.clone(), Some(Region::THESIS));
    for m in Metric::ALL {
        for d in Difficulty::ALL {
            close(car(&r, m, d), PERFECT);
        }
    }
    let e = r.entry("Car", Metric::Bev, IouSet::Official, M).unwrap();
    assert_eq!(e.curve.n_gt, 41);
    assert_eq!(r.config.region, Some(Region::THESIS));

    // Without it (the official metric) the far cars are misses: 41 of 82 found, as in
    // `one_missed_car_of_two`.
    let r = run_region(frames, None);
    let e = r.entry("Car", Metric::Bev, IouSet::Official, M).unwrap();
    assert_eq!(e.curve.n_gt, 82);
    close(car(&r, Metric::Bev, M), (100.0 * 6.0 / 11.0, 50.0));
}

#[test]
fn a_detection_outside_the_region_is_not_a_false_positive_with_the_filter() {
    // The base case, every object with its LiDAR centre, plus one confident detection
    // 50 m ahead where there is no ground truth.
    let calib = Calib::typical();
    let mut frames: Vec<Frame> = (0..41)
        .map(|i| {
            Frame::from_labels_calib(&[gt("Car")], &[det("Car", 1.0 - i as f32 * 0.01)], &calib)
        })
        .collect();
    frames[7]
        .det
        .push(Object::from_label_calib(&far(Some(1.5)), &calib));
    // Official: a false positive above every threshold.
    close(
        car(&run_region(frames.clone(), None), Metric::Bev, M),
        ONE_FP,
    );
    // Inside the region: ignored, the detections are perfect again.
    let r = run_region(frames, Some(Region::THESIS));
    for m in Metric::ALL {
        close(car(&r, m, M), PERFECT);
    }
    let t = r
        .table41
        .iter()
        .find(|row| row.class == "Car" && row.difficulty == M)
        .unwrap();
    assert_eq!((t.tp, t.fp, t.fn_), (41, 0, 0));
}

#[test]
fn the_markdown_header_states_the_region() {
    let md = eval::tables::markdown(&run_region(base(), None), &[]);
    assert!(md.contains("region: all labelled objects"), "{md}");
    let md = eval::tables::markdown(&run_region(base(), Some(Region::THESIS)), &[]);
    assert!(
        md.contains("region: inside x ∈ [0, 40), y ∈ (-40, 40] m"),
        "{md}"
    );
}

const CALIB_000000: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../shared/data/kitti/training/calib/000000.txt"
);

/// A car at LiDAR `(x, y)` as a KITTI label of `calib`, with a 60 px 2D box of its own
/// (a box beside or behind the camera projects to none), so that only the camera's field
/// of view decides whether it counts.
fn car_at(calib: &Calib, x: f32, y: f32, score: Option<f32>, bbox: [f32; 4]) -> Label {
    let b = complex_yolo::geometry::Box3d {
        x,
        y,
        z: -0.9,
        l: 3.9,
        w: 1.6,
        h: 1.5,
        yaw: 0.0,
    };
    let mut l = complex_yolo::kitti::box_to_label(&b, "Car", score, calib, (1242, 375));
    l.bbox = bbox;
    l.truncated = 0.0;
    l.occluded = 0;
    l
}

fn run_fov(frames: Vec<Frame>, fov: eval::Fov) -> EvalReport {
    let cfg = EvalConfig {
        fov,
        ..EvalConfig::default()
    };
    eval::evaluate(frames, &cfg, RunInfo::default())
}

#[test]
fn the_camera_fov_ignores_objects_beside_and_behind_the_camera() {
    use complex_yolo::kitti::CameraFov;
    let calib = Calib::load(std::path::Path::new(CALIB_000000)).unwrap();
    let fov = CameraFov::new(&calib, (1242, 375));
    let ahead = [500.0, 150.0, 600.0, 210.0];
    // 41 frames: a car 20 m ahead found; a car 15 m to the left (beside the camera,
    // 90° off its axis) missed; in frame 7 a confident detection 12 m behind.
    let frames: Vec<Frame> = (0..41)
        .map(|i| {
            let gt = [
                car_at(&calib, 20.0, 0.0, None, ahead),
                car_at(&calib, 3.0, 15.0, None, [10.0, 150.0, 90.0, 210.0]),
            ];
            let mut det = vec![car_at(
                &calib,
                20.0,
                0.0,
                Some(1.0 - i as f32 * 0.01),
                ahead,
            )];
            if i == 7 {
                det.push(car_at(
                    &calib,
                    -12.0,
                    1.0,
                    Some(1.5),
                    [700.0, 150.0, 800.0, 210.0],
                ));
            }
            eval::data::frame_with_calib(&gt, &det, &calib, (1242, 375))
        })
        .collect();
    assert_eq!(frames[0].gt[0].in_fov, Some(true));
    assert_eq!(frames[0].gt[1].in_fov, Some(false));
    assert_eq!(frames[7].det[1].in_fov, Some(false));
    let behind = frames[7].det[1].lidar_xy.unwrap();
    assert!(!fov.contains_bev(behind[0], behind[1]));

    // Camera: the car beside and the detection behind are ignored, as if not there.
    let r = run_fov(frames.clone(), eval::Fov::Camera);
    assert_eq!(r.config.fov, eval::Fov::Camera);
    for m in Metric::ALL {
        for d in Difficulty::ALL {
            close(car(&r, m, d), PERFECT);
        }
    }
    assert_eq!(prf(&r, "Car", M), (41, 0, 0));
    assert_eq!(r.fp_per_frame("all").unwrap().fp, 0);
    let md = eval::tables::markdown(&r, &[]);
    assert!(md.contains("field of view: camera image only"), "{md}");

    // Every direction: 41 of 82 cars found, and the detection behind is a false positive.
    let r = run_fov(frames, eval::Fov::All);
    let e = r.entry("Car", Metric::Bev, IouSet::Official, M).unwrap();
    assert_eq!(e.curve.n_gt, 82);
    assert_eq!(prf(&r, "Car", M), (41, 1, 41));
    assert_eq!(r.fp_per_frame("Car").unwrap().fp, 1);
    let md = eval::tables::markdown(&r, &[]);
    assert!(md.contains("field of view: all directions"), "{md}");
    let json = eval::tables::json(&r);
    assert!(json.contains("\"fov\": \"all\""), "{json}");
}

#[test]
fn false_positives_per_frame_at_the_default_score() {
    // Ten frames, threshold 0.5 (the default).
    let mut frames = vec![Frame::default(); 10];
    // 0: a car found (no FP). 1: a stray car (FP). 2: a stray below the threshold (not
    // counted). 3: a stray exactly at the threshold (FP).
    frames[0].gt.push(obj(&gt("Car")));
    frames[0].det.push(obj(&det("Car", 0.9)));
    frames[1].det.push(obj(&stray(0.9)));
    frames[2].det.push(obj(&stray(0.3)));
    frames[3].det.push(obj(&stray(0.5)));
    // 4: a car detection on a Van (neighbouring class: not counted).
    frames[4].gt.push(obj(&gt("Van")));
    frames[4].det.push(obj(&det("Car", 0.9)));
    // 5: a stray car on a DontCare region (not counted here, though a BEV FP in Table 4.1
    // under the devkit's DontCare policy).
    let mut dc = gt("DontCare");
    dc.bbox = [90.0, 140.0, 170.0, 205.0];
    dc.location = [-1000.0; 3];
    frames[5].gt.push(obj(&dc));
    frames[5].det.push(obj(&stray(0.9)));
    // 6: the car found twice (the duplicate is an FP). 7: a stray pedestrian (FP).
    frames[6].gt.push(obj(&gt("Car")));
    frames[6].det.push(obj(&det("Car", 0.9)));
    frames[6].det.push(obj(&det("Car", 0.8)));
    let mut ped = stray(0.7);
    ped.kind = "Pedestrian".into();
    frames[7].det.push(obj(&ped));
    // 8: a stray car 20 px high in the image (below Moderate's 25 px: not counted).
    let mut small = stray(0.9);
    small.bbox = [100.0, 150.0, 120.0, 170.0];
    frames[8].det.push(obj(&small));
    // 9: nothing; it still counts in the denominator.
    let r = run(frames.clone());
    let row = |c: &str| {
        let r = r.fp_per_frame(c).unwrap();
        assert_eq!((r.frames, r.difficulty, r.min_overlap), (10, M, 0.5));
        (r.fp, r.fp_per_frame)
    };
    assert_eq!(row("Car"), (3, 0.3));
    assert_eq!(row("Pedestrian"), (1, 0.1));
    assert_eq!(row("Cyclist"), (0, 0.0));
    assert_eq!(row("all"), (4, 0.4));
    assert_eq!(r.fp_per_frame.len(), 4);
    // Table 4.1 (devkit DontCare policy) counts the one on the DontCare region too.
    assert_eq!(prf(&r, "Car", M), (2, 4, 0));
    // Moderate and Hard count the same false positives.
    let prepared: Vec<_> = frames
        .into_iter()
        .map(kitti_ap::PreparedFrame::new)
        .collect();
    let fp_at = |difficulty| {
        let q = kitti_ap::Query {
            class: "Car",
            metric: Metric::Bev,
            difficulty,
            min_overlap: 0.5,
            dontcare: DontCarePolicy::AllMetrics,
        };
        kitti_ap::counts_at(&prepared, &q, 0.5).fp
    };
    assert_eq!((fp_at(M), fp_at(H)), (3, 3));
    // In eval.md beside AP, and in the one-line summary.
    let md = eval::tables::markdown(&r, &[]);
    assert!(
        md.contains("## False positives per frame, score ≥ 0.5"),
        "{md}"
    );
    assert!(md.contains("| Car | 3 | 0.30 |"), "{md}");
    assert!(md.contains("| all | 4 | 0.40 |"), "{md}");
    let line = eval::tables::summary(&r);
    assert!(
        line.contains("Car AP") && line.contains("all FP/frame 0.40"),
        "{line}"
    );
    // Reports written before the section existed still read.
    let mut old: serde_json::Value = serde_json::from_str(&eval::tables::json(&r)).unwrap();
    old.as_object_mut().unwrap().remove("fp_per_frame");
    old["config"].as_object_mut().unwrap().remove("fov");
    let back = eval::tables::from_json(&old.to_string()).unwrap();
    assert!(back.fp_per_frame.is_empty());
    assert_eq!(back.config.fov, eval::Fov::All);
}
