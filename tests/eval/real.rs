//! The real KITTI frames in `../shared/data/kitti/training`: their ground truth as a
//! prediction directory and as a detector, and `cyolo eval` on the real validation split.

use super::*;

const TRAINING: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/kitti/training");

/// How many `velodyne/*.bin` frames the real training folder holds.
fn training_frames() -> usize {
    std::fs::read_dir(format!("{TRAINING}/velodyne"))
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .is_ok_and(|e| e.path().extension().is_some_and(|x| x == "bin"))
        })
        .count()
}

/// The real training folder, every frame listed, then cut to frames 000000-000005, on
/// which the counts below were worked out by hand.
fn first_six_real_frames() -> complex_yolo::kitti::Dataset {
    let mut ds = complex_yolo::kitti::Dataset::open(TRAINING, None).unwrap();
    assert_eq!(ds.ids.len(), training_frames());
    ds.ids.retain(|id| id.as_str() < "000006");
    assert_eq!(ds.ids.len(), 6);
    ds
}

/// The real frames' ground truth written back as predictions (score 0.9): every car
/// that counts is found. Cars per difficulty in frames 000000-000005: 000003's (103 px)
/// is easy; 000002's (33 px) and 000004's first (30 px) are moderate; 000001's and
/// 000004's second car are under 25 px and ignored everywhere.
#[test]
fn prediction_dir_of_the_real_ground_truth() {
    let ds = first_six_real_frames();
    let dir = tempfile::tempdir().unwrap();
    for id in &ds.ids[1..] {
        let mut text = String::new();
        for mut l in ds.labels(id).unwrap() {
            if l.kind == "DontCare" {
                continue;
            }
            l.score = Some(0.9);
            if id == "000003" {
                l.bbox = [0.0; 4]; // filled in from the 3D box
            }
            text += &(l.to_line() + "\n");
        }
        std::fs::write(dir.path().join(format!("{id}.txt")), text).unwrap();
    }
    let p = eval::data::load_prediction_dir(&ds, dir.path()).unwrap();
    assert_eq!(p.missing, vec!["000000".to_string()]);
    assert_eq!(p.projected, 1);
    let r = eval::evaluate(p.frames, &EvalConfig::default(), RunInfo::default());
    let n = |d| {
        r.entry("Car", Metric::Bev, IouSet::Official, d)
            .unwrap()
            .curve
            .n_gt
    };
    assert_eq!((n(E), n(M), n(H)), (1, 3, 3));
    assert_eq!(prf(&r, "Car", M), (3, 0, 0));
    // 000000's pedestrian has no prediction file: missed.
    assert_eq!(prf(&r, "Pedestrian", M), (1, 0, 1));
    // 000001's cyclist is occlusion 3: ignored, and so is its detection.
    assert_eq!(prf(&r, "Cyclist", H), (0, 0, 0));

    // A prediction without a score is refused, naming the file and line.
    std::fs::write(dir.path().join("000000.txt"), gt_line_without_score()).unwrap();
    let err = eval::data::load_prediction_dir(&ds, dir.path()).unwrap_err();
    assert!(
        err.to_string().contains("000000.txt") && err.to_string().contains("line 1"),
        "{err}"
    );
}

fn gt_line_without_score() -> String {
    gt("Car").to_line() + "\n"
}

/// A "detector" that returns each frame's ground truth as LiDAR boxes: after the
/// round trip through `box_to_label` every car that counts is a true positive.
#[test]
fn detector_run_on_real_frames() {
    use complex_yolo::erpn::Detection3d;
    use complex_yolo::kitti::{class_map, label_to_box};
    let ds = first_six_real_frames();
    let mut next = 0;
    let out = eval::data::run_detector(&ds, None, |points| {
        assert!(points.len() > 10_000);
        let id = &ds.ids[next];
        next += 1;
        let calib = ds.calib(id)?;
        let dets = ds
            .labels(id)?
            .iter()
            .filter_map(|l| {
                let class = class_map(&l.kind)?;
                let b = label_to_box(l, &calib);
                Some(Detection3d::from_box3d(class.into(), 0.8, &b))
            })
            .collect::<Vec<_>>();
        Ok::<_, complex_yolo::kitti::KittiError>(dets)
    })
    .unwrap();
    assert_eq!(out.frames.len(), 6);
    assert_eq!(out.run.frames, 5, "the first frame is a warm-up");
    assert!(out.run.fps.unwrap() > 0.0);
    let r = eval::evaluate(out.frames, &EvalConfig::default(), out.run);
    assert_eq!(prf(&r, "Car", M), (3, 0, 0));
    assert_eq!(prf(&r, "Pedestrian", H), (2, 0, 0));
    for m in [Metric::Bev, Metric::Box3d] {
        let e = r.entry("Car", m, IouSet::Official, M).unwrap();
        assert_eq!(e.curve.thresholds.len(), 3, "{m:?}");
    }
    // The detector's labels carry the projected 2D boxes: the image metric runs too.
    assert!(r.has_2d);
}

/// `cyolo eval` on the real validation split with the shipped model: the camera FOV is
/// on by default (no `synth.json`), and the report gives FP / frame.
#[test]
fn cli_eval_on_real_frames_scores_inside_the_camera_fov() {
    let manifest = env!("CARGO_MANIFEST_DIR");
    let split = format!("{manifest}/configs/splits/kitti-real-val.txt");
    let n = std::fs::read_to_string(&split)
        .unwrap()
        .lines()
        .filter(|l| !l.trim().is_empty())
        .count();
    let dir = tempfile::tempdir().unwrap();
    let cyolo = |args: &[&str], out: &str| {
        let o = std::process::Command::new(env!("CARGO_BIN_EXE_cyolo"))
            .args(["eval", "--data", TRAINING])
            .args(["--split", split.as_str()])
            .arg("--out")
            .arg(dir.path().join(out))
            .args(args)
            .current_dir(manifest)
            .output()
            .unwrap();
        let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
        assert!(
            o.status.success(),
            "{args:?}: {stdout}\n{}",
            String::from_utf8_lossy(&o.stderr)
        );
        let json = std::fs::read_to_string(dir.path().join(out).join("eval.json")).unwrap();
        (stdout, eval::tables::from_json(&json).unwrap())
    };
    let model = format!("{manifest}/models/complex-yolo-v1.onnx");
    let m = model.as_str();
    let (stdout, r) = cyolo(
        &["--model", m, "--device", "cpu", "--threads", "1"],
        "model",
    );
    assert_eq!(r.frames, n);
    assert_eq!(r.config.fov, eval::Fov::Camera);
    assert!(r.config.region.is_some());
    assert!(
        stdout.contains("field of view: camera image only"),
        "{stdout}"
    );
    assert!(stdout.contains("## False positives per frame"), "{stdout}");
    assert!(stdout.contains("field of view: camera:"), "{stdout}");
    let total = r.fp_per_frame("all").unwrap();
    let sum: usize = r
        .config
        .classes
        .iter()
        .map(|c| r.fp_per_frame(c).unwrap().fp)
        .sum();
    assert_eq!((total.frames, total.fp), (n, sum));
    assert!((total.fp_per_frame - sum as f64 / n as f64).abs() < 1e-12);

    // Its detections as a prediction dir: the camera FOV (auto) never counts more ground
    // truth or false positives than every direction.
    let pred = dir.path().join("model/pred");
    let pred = pred.to_str().unwrap();
    let (_, cam) = cyolo(&["--pred", pred], "cam");
    let (stdout, all) = cyolo(&["--pred", pred, "--fov", "all"], "all");
    assert_eq!(cam.config.fov, eval::Fov::Camera);
    assert_eq!(all.config.fov, eval::Fov::All);
    assert!(stdout.contains("field of view: all directions"), "{stdout}");
    let n_gt = |r: &EvalReport| {
        r.entry("Car", Metric::Bev, IouSet::Iou50, M)
            .unwrap()
            .curve
            .n_gt
    };
    assert!(n_gt(&cam) <= n_gt(&all), "{} {}", n_gt(&cam), n_gt(&all));
    let fp = |r: &EvalReport| r.fp_per_frame("all").unwrap().fp;
    assert!(fp(&cam) <= fp(&all), "{} {}", fp(&cam), fp(&all));
}
