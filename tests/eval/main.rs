//! The KITTI metric on hand-built cases whose AP follows by hand from the devkit's
//! rules, and the evaluation outputs (Markdown, JSON, PR-curve PNGs).
//!
//! The devkit turns the true positives' scores into at most 41 thresholds that
//! approximate recall 0, 1/40, …, 1 (`getThresholds`), and precision index `i` is the
//! `i`-th threshold. With 41 ground-truth cars all found there are 41 thresholds, so
//! perfect detections give 100; most cases below therefore use 41 frames of one easy
//! car each ([`base`]) and add one twist.
//!
//! - [`filters`]: the region and camera field-of-view filters, false positives per frame.
//! - [`real`]: the real KITTI frames (prediction dirs, a detector run, `cyolo eval`).

use complex_yolo::eval::kitti_ap::{self, camera_box};
use complex_yolo::eval::{
    self, Difficulty, DontCarePolicy, EvalConfig, EvalReport, Frame, IouSet, Metric, Object,
    RunInfo,
};
use complex_yolo::geometry::{iou_3d, iou_bev};
use complex_yolo::kitti::Label;

mod filters;
mod real;

const E: Difficulty = Difficulty::Easy;
const M: Difficulty = Difficulty::Moderate;
const H: Difficulty = Difficulty::Hard;

/// A fully visible car `z` metres ahead, 2D box 60 px high.
fn label(kind: &str, z: f32, score: Option<f32>) -> Label {
    Label {
        kind: kind.into(),
        truncated: 0.0,
        occluded: 0,
        alpha: 0.3,
        bbox: [500.0, 150.0, 600.0, 210.0],
        h: 1.5,
        w: 1.6,
        l: 3.9,
        location: [1.0, 1.7, z],
        rotation_y: 0.2,
        score,
    }
}

fn gt(kind: &str) -> Label {
    label(kind, 20.0, None)
}

fn det(kind: &str, score: f32) -> Label {
    label(kind, 20.0, Some(score))
}

/// A detection far from everything (a false positive), with its own 2D box.
fn stray(score: f32) -> Label {
    let mut l = label("Car", 35.0, Some(score));
    l.location[0] = -8.0;
    l.bbox = [100.0, 150.0, 160.0, 200.0];
    l
}

fn obj(l: &Label) -> Object {
    Object::from_label(l)
}

/// 41 frames, each one easy car detected perfectly, scores 1.00, 0.99, …, 0.60.
fn base() -> Vec<Frame> {
    (0..41)
        .map(|i| Frame {
            gt: vec![obj(&gt("Car"))],
            det: vec![obj(&det("Car", 1.0 - i as f32 * 0.01))],
        })
        .collect()
}

fn run(frames: Vec<Frame>) -> EvalReport {
    run_with(frames, DontCarePolicy::Devkit)
}

fn run_with(frames: Vec<Frame>, dontcare: DontCarePolicy) -> EvalReport {
    let cfg = EvalConfig {
        dontcare,
        ..EvalConfig::default()
    };
    eval::evaluate(frames, &cfg, RunInfo::default())
}

/// `(R11, R40)` of Car at the official IoU.
fn car(r: &EvalReport, m: Metric, d: Difficulty) -> (f64, f64) {
    let e = r.entry("Car", m, IouSet::Official, d).expect("entry");
    (e.curve.ap_r11.expect("r11"), e.curve.ap_r40.expect("r40"))
}

fn close(got: (f64, f64), want: (f64, f64)) {
    assert!(
        (got.0 - want.0).abs() < 1e-9 && (got.1 - want.1).abs() < 1e-9,
        "got {got:?}, want {want:?}"
    );
}

const PERFECT: (f64, f64) = (100.0, 100.0);
/// Every threshold sees one extra false positive: precision (i+1)/(i+2), whose maximum
/// to the right is 41/42 everywhere.
const ONE_FP: (f64, f64) = (100.0 * 41.0 / 42.0, 100.0 * 41.0 / 42.0);

#[test]
fn perfect_detections_score_100_in_every_metric_and_difficulty() {
    let r = run(base());
    assert!(r.has_2d);
    for m in Metric::ALL {
        for d in Difficulty::ALL {
            close(car(&r, m, d), PERFECT);
        }
    }
    // Pedestrian has no ground truth: undefined, not 0.
    let p = r
        .entry("Pedestrian", Metric::Bev, IouSet::Official, E)
        .unwrap();
    assert_eq!((p.curve.n_gt, p.curve.ap_r40), (0, None));
    // Perfect orientation: AOS equals AP.
    let e = r.entry("Car", Metric::Image, IouSet::Official, M).unwrap();
    assert!((e.curve.aos_r40.unwrap() - 100.0).abs() < 1e-9);
}

#[test]
fn few_ground_truth_objects_hit_the_devkit_threshold_quirk() {
    // 2 cars, both found: only 2 thresholds, precision [1, 1, 0, …]:
    // R11 = 1/11 (index 0), R40 = 1/40 (index 1).
    let frames = vec![
        Frame {
            gt: vec![obj(&gt("Car"))],
            det: vec![obj(&det("Car", 0.9))],
        },
        Frame {
            gt: vec![obj(&gt("Car"))],
            det: vec![obj(&det("Car", 0.8))],
        },
    ];
    let r = run(frames);
    close(car(&r, Metric::Bev, M), (100.0 / 11.0, 2.5));
    // The recall-sampled AP of the report is not capped: both cars found, no FP.
    let s = r.sampled("Car", M).unwrap();
    close((s.ap_r11.unwrap(), s.ap_r40.unwrap()), (100.0, 100.0));
    let md = complex_yolo::eval::tables::markdown(&r, &[]);
    assert!(md.contains("recall-sampled AP"), "{md}");
    // No bootstrap unless asked for (the default config): no interval columns.
    assert!(
        s.interval_r40.is_none() && !md.contains("% interval"),
        "{md}"
    );
}

#[test]
fn bootstrap_intervals_join_the_report_when_asked_for() {
    // 6 frames, one car each: 4 found, one found below a confident false box in another
    // frame, one missed.
    let mut frames: Vec<Frame> = (0..6)
        .map(|i| Frame {
            gt: vec![obj(&gt("Car"))],
            det: if i < 5 {
                vec![obj(&det("Car", 0.9 - i as f32 * 0.1))]
            } else {
                vec![]
            },
        })
        .collect();
    let mut ghost = det("Car", 0.95);
    ghost.location[0] = -6.0;
    ghost.bbox = [200.0, 150.0, 300.0, 210.0];
    frames[0].det.push(obj(&ghost));
    let cfg = EvalConfig {
        bootstrap: 500,
        ..EvalConfig::default()
    };
    let r = eval::evaluate(frames, &cfg, RunInfo::default());
    let s = r.sampled("Car", M).unwrap();
    let (ap, i) = (s.ap_r40.unwrap(), s.interval_r40.unwrap());
    assert!(i.lo <= ap && ap <= i.hi && i.hi - i.lo > 10.0, "{ap} {i:?}");
    assert!(i.draws > 0 && i.draws <= 500);
    let fp = r.fp_per_frame("Car").unwrap();
    let fi = fp.interval.unwrap();
    assert!(
        fi.lo <= fp.fp_per_frame && fp.fp_per_frame <= fi.hi,
        "{fp:?}"
    );
    let md = complex_yolo::eval::tables::markdown(&r, &[]);
    assert!(
        md.contains("90 % interval") && md.contains("500 draws of 6 frames"),
        "{md}"
    );
    // The intervals survive a JSON round trip.
    let back: EvalReport = serde_json::from_str(&serde_json::to_string(&r).unwrap()).unwrap();
    assert_eq!(back.sampled("Car", M).unwrap().interval_r40, Some(i));
}

#[test]
fn one_missed_car_of_two() {
    // 82 cars, 41 found: recall reaches 1/2, so the thresholds approximate recall
    // 0, 1/40, …, 20/40: 21 thresholds at precision 1, then 0.
    // R40 = 20/40 = 50; R11 = indices 0, 4, …, 20 = 6/11.
    let mut frames = base();
    for f in &mut frames {
        let mut other = gt("Car");
        other.location[0] = -6.0;
        other.bbox = [200.0, 150.0, 300.0, 210.0];
        f.gt.push(obj(&other));
    }
    let r = run(frames);
    let e = r.entry("Car", Metric::Bev, IouSet::Official, M).unwrap();
    assert_eq!((e.curve.n_gt, e.curve.thresholds.len()), (82, 21));
    close(car(&r, Metric::Bev, M), (600.0 / 11.0, 50.0));
    close(car(&r, Metric::Box3d, H), (600.0 / 11.0, 50.0));
    // Table 4.1 at score 0.5: everything detected is right, half is found.
    let row = r
        .table41
        .iter()
        .find(|t| t.class == "Car" && t.difficulty == M)
        .unwrap();
    assert_eq!((row.tp, row.fp, row.fn_), (41, 0, 41));
    assert!((row.precision - 1.0).abs() < 1e-12 && (row.recall - 0.5).abs() < 1e-12);
    assert!((row.f1 - 2.0 / 3.0).abs() < 1e-12);
}

#[test]
fn a_false_positive_costs_only_when_it_outscores_true_positives() {
    let mut low = base();
    low[0].det.push(obj(&stray(0.1)));
    close(car(&run(low), Metric::Bev, M), PERFECT);

    let mut high = base();
    high[7].det.push(obj(&stray(1.5)));
    let r = run(high);
    for m in Metric::ALL {
        close(car(&r, m, M), ONE_FP);
    }
    let row = r
        .table41
        .iter()
        .find(|t| t.class == "Car" && t.difficulty == E)
        .unwrap();
    assert_eq!((row.tp, row.fp, row.fn_), (41, 1, 0));
}

#[test]
fn a_duplicate_detection_is_a_false_positive() {
    // Frame 0's car is detected twice: 1.00 and, slightly off, 0.995. The ground truth
    // takes the better one; from the second threshold (0.99) on the duplicate is a
    // false positive: precision [1, 41/42, …] after interpolation.
    let mut frames = base();
    let mut dup = det("Car", 0.995);
    dup.location[2] += 0.2;
    frames[0].det.push(obj(&dup));
    let r = run(frames);
    let r11 = (1.0 + 10.0 * 41.0 / 42.0) / 11.0 * 100.0;
    close(car(&r, Metric::Bev, M), (r11, 100.0 * 41.0 / 42.0));

    // One ground truth, two identical detections: one TP, one FP.
    let f = vec![Frame {
        gt: vec![obj(&gt("Car"))],
        det: vec![obj(&det("Car", 0.9)), obj(&det("Car", 0.8))],
    }];
    let prepared: Vec<_> = f.into_iter().map(kitti_ap::PreparedFrame::new).collect();
    let q = kitti_ap::Query {
        class: "Car",
        metric: Metric::Bev,
        difficulty: M,
        min_overlap: 0.7,
        dontcare: DontCarePolicy::Devkit,
    };
    let s = kitti_ap::counts_at(&prepared, &q, 0.0);
    assert_eq!((s.tp, s.fp, s.fn_), (1, 1, 0));
}

#[test]
fn a_detection_on_a_dontcare_region_is_ignored() {
    let mut frames = base();
    let fp = stray(1.5);
    let mut dc = gt("DontCare");
    dc.bbox = [90.0, 140.0, 170.0, 205.0]; // contains the stray detection's 2D box
    dc.location = [-1000.0; 3];
    dc.h = -1.0;
    dc.w = -1.0;
    dc.l = -1.0;
    frames[3].gt.push(obj(&dc));
    frames[3].det.push(obj(&fp));
    // Devkit: the 2D metric ignores it; BEV and 3D (placeholder DontCare boxes) do not.
    let r = run(frames.clone());
    close(car(&r, Metric::Image, M), PERFECT);
    close(car(&r, Metric::Bev, M), ONE_FP);
    // The 2D image rule in every metric.
    let r = run_with(frames, DontCarePolicy::AllMetrics);
    close(car(&r, Metric::Bev, M), PERFECT);
    close(car(&r, Metric::Box3d, M), PERFECT);
}

#[test]
fn difficulty_filters_ground_truth() {
    // A 42nd car, largely occluded and missed: ignored in Easy and Moderate, a false
    // negative in Hard, where 41 of 42 found gives thresholds for recall 0..39/40:
    // 40 thresholds, R40 = 39/40, R11 = 10/11.
    let mut frames = base();
    let mut hidden = gt("Car");
    hidden.occluded = 2;
    frames.push(Frame {
        gt: vec![obj(&hidden)],
        det: vec![],
    });
    let r = run(frames);
    close(car(&r, Metric::Bev, E), PERFECT);
    close(car(&r, Metric::Bev, M), PERFECT);
    close(car(&r, Metric::Bev, H), (1000.0 / 11.0, 97.5));
    let n = |d| {
        r.entry("Car", Metric::Bev, IouSet::Official, d)
            .unwrap()
            .curve
            .n_gt
    };
    assert_eq!((n(E), n(M), n(H)), (41, 41, 42));

    // A car 30 px high is too small for Easy but counts in Moderate; detecting it is no
    // false positive in Easy (both it and its detection are ignored there).
    let mut frames = base();
    let mut small = gt("Car");
    small.bbox = [500.0, 150.0, 540.0, 180.0];
    let mut small_det = small.clone();
    small_det.score = Some(1.5);
    frames.push(Frame {
        gt: vec![obj(&small)],
        det: vec![obj(&small_det)],
    });
    let r = run(frames);
    let n = |d| {
        r.entry("Car", Metric::Bev, IouSet::Official, d)
            .unwrap()
            .curve
            .n_gt
    };
    assert_eq!((n(E), n(M), n(H)), (41, 42, 42));
    close(car(&r, Metric::Bev, E), PERFECT);
    close(car(&r, Metric::Bev, M), PERFECT);
}

#[test]
fn neighbouring_classes_are_ignored_not_missed() {
    // A Van with a Car detection on it, outscoring every true positive: neither a
    // false negative nor a false positive for Car.
    let mut frames = base();
    frames.push(Frame {
        gt: vec![obj(&gt("Van"))],
        det: vec![obj(&det("Car", 1.5))],
    });
    close(car(&run(frames), Metric::Bev, M), PERFECT);
    // A Truck is not a neighbour: the same detection is a false positive.
    let mut frames = base();
    frames.push(Frame {
        gt: vec![obj(&gt("Truck"))],
        det: vec![obj(&det("Car", 1.5))],
    });
    close(car(&run(frames), Metric::Bev, M), ONE_FP);
    // Person_sitting for Pedestrian: a missed one does not count.
    let mut frames: Vec<Frame> = (0..41)
        .map(|i| Frame {
            gt: vec![obj(&gt("Pedestrian"))],
            det: vec![obj(&det("Pedestrian", 1.0 - i as f32 * 0.01))],
        })
        .collect();
    let mut sitting = gt("Person_sitting");
    sitting.location[0] = 5.0;
    frames[0].gt.push(obj(&sitting));
    let r = run(frames);
    let e = r
        .entry("Pedestrian", Metric::Bev, IouSet::Official, M)
        .unwrap();
    assert_eq!((e.curve.n_gt, e.curve.ap_r40), (41, Some(100.0)));
}

#[test]
fn three_d_needs_the_heights_to_overlap() {
    // Same footprint, lifted 3 m: BEV IoU 1, 3D IoU 0.
    let g = gt("Car");
    let mut d = det("Car", 0.9);
    d.location[1] -= 3.0;
    assert!((iou_bev(&camera_box(&g).bev(), &camera_box(&d).bev()) - 1.0).abs() < 1e-5);
    assert_eq!(iou_3d(&camera_box(&g), &camera_box(&d)), 0.0);
    let frames: Vec<Frame> = (0..41)
        .map(|i| {
            let mut d = det("Car", 1.0 - i as f32 * 0.01);
            d.location[1] -= 3.0;
            Frame {
                gt: vec![obj(&g)],
                det: vec![obj(&d)],
            }
        })
        .collect();
    let r = run(frames);
    close(car(&r, Metric::Bev, M), PERFECT);
    close(car(&r, Metric::Box3d, M), (0.0, 0.0));
}

#[test]
fn orientation_similarity_halves_for_a_quarter_turn() {
    let mut frames = base();
    for f in &mut frames {
        f.det[0].alpha += std::f32::consts::FRAC_PI_2;
    }
    let r = run(frames);
    let e = r.entry("Car", Metric::Image, IouSet::Official, M).unwrap();
    assert!((e.curve.ap_r40.unwrap() - 100.0).abs() < 1e-9);
    assert!(
        (e.curve.aos_r40.unwrap() - 50.0).abs() < 1e-4,
        "{:?}",
        e.curve.aos_r40
    );
}

#[test]
fn the_car_overlap_is_stricter_in_the_official_set() {
    // Shifted 0.8 m along the car: BEV IoU = 3.1/4.7 ≈ 0.66, a hit at 0.5 only.
    let frames: Vec<Frame> = (0..41)
        .map(|i| {
            let mut d = det("Car", 1.0 - i as f32 * 0.01);
            let (s, c) = 0.2f32.sin_cos();
            d.location[0] += 0.8 * c;
            d.location[2] -= 0.8 * s;
            Frame {
                gt: vec![obj(&gt("Car"))],
                det: vec![obj(&d)],
            }
        })
        .collect();
    let r = run(frames);
    assert_eq!(car(&r, Metric::Bev, M), (0.0, 0.0));
    let e = r.entry("Car", Metric::Bev, IouSet::Iou50, M).unwrap();
    assert_eq!(e.curve.ap_r40, Some(100.0));
}

#[test]
fn outputs_are_written_and_read_back() {
    let mut frames = base();
    frames[0].det.push(obj(&stray(1.5)));
    let r = eval::evaluate(
        frames,
        &EvalConfig::default(),
        RunInfo {
            model: "test-model".into(),
            frames: 41,
            fps: Some(25.0),
            mean_ms: Some(40.0),
        },
    );
    let dir = tempfile::tempdir().unwrap();
    let written = eval::write_outputs(&r, std::slice::from_ref(&r), dir.path()).unwrap();
    let names: Vec<String> = written
        .iter()
        .map(|p| p.file_name().unwrap().to_string_lossy().into_owned())
        .collect();
    for want in [
        "eval.md",
        "eval.json",
        "pr_car.png",
        "pr3d_car.png",
        "pr_pedestrian.png",
    ] {
        assert!(
            names.iter().any(|n| n == want),
            "{want} missing from {names:?}"
        );
    }
    let md = std::fs::read_to_string(dir.path().join("eval.md")).unwrap();
    assert!(md.contains("| BEV | Car | 97.62 (97.62) |"), "{md}");
    assert!(md.contains("Table 4.1") && md.contains("Table 4.2"));
    assert!(md.contains("| test-model | 25.0 |"), "{md}");
    let back =
        eval::tables::from_json(&std::fs::read_to_string(dir.path().join("eval.json")).unwrap())
            .unwrap();
    assert_eq!(back.entries.len(), r.entries.len());
    assert_eq!(
        back.ap_r40("Car", Metric::Bev, IouSet::Official, M),
        r.ap_r40("Car", Metric::Bev, IouSet::Official, M)
    );
    let png = std::fs::read(dir.path().join("pr_car.png")).unwrap();
    let img = complex_yolo::render::decode_png(&png).unwrap();
    assert_eq!(
        (img.width, img.height),
        (eval::plot::WIDTH, eval::plot::HEIGHT)
    );
}

/// Table 4.1's `(TP, FP, FN)` of `class` at difficulty `d`.
fn prf(r: &EvalReport, class: &str, d: Difficulty) -> (usize, usize, usize) {
    let row = r
        .table41
        .iter()
        .find(|t| t.class == class && t.difficulty == d)
        .unwrap();
    (row.tp, row.fp, row.fn_)
}
