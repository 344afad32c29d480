//! Simulated tracking sequences (`cyolo synth --sequence`) and tracking on them.
//!
//! The simulator: paths interpolate, road users never overlap, frames are deterministic,
//! the KITTI tracking layout is written and read back, and road users move at their
//! speeds and keep their identities in the written labels. The tracker, fed the
//! ground-truth boxes with a little noise, scores MOTA above 0.9 with hardly any ID
//! switches, estimates a 50 km/h car's speed within 0.5 m/s, and keeps the identity of a
//! car that a van hides for a few frames. `cyolo track-eval` runs a pole-mounted
//! sequence through the live sensor's roadside path (`--cover surround --background
//! learn`) and finds more cars in the 40 m circle than the front view alone.

use complex_yolo::erpn::Detection3d;
use complex_yolo::geometry::{Box3d, RotRect, intersection_area};
use complex_yolo::kitti::{self, Calib, CameraFov, TrackingLabel, parse_tracking_labels};
use complex_yolo::model::Region;
use complex_yolo::pointcloud;
use complex_yolo::synth::{
    Actor, IMAGE_SIZE, POLE_FROM_KERB, SeqFrame, SequenceConfig, SimClass, SimSequence,
    SynthConfig, SynthError, Waypoint, generate_sequences, tracking_labels,
};
use complex_yolo::track::mot::{MotConfig, MotEvaluator, MotFrame, MotObject};
use complex_yolo::track::{Tracker, TrackerConfig};
use complex_yolo::velodyne::SensorType;
use std::collections::BTreeMap;
use std::f32::consts::FRAC_PI_2;

/// Deterministic noise in `[-a, a]`.
struct Lcg(u64);
impl Lcg {
    fn noise(&mut self, a: f32) -> f32 {
        self.0 = self
            .0
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let u = (self.0 >> 40) as f32 / (1u64 << 24) as f32;
        (2.0 * u - 1.0) * a
    }
}

fn config(frames: usize, sequences: usize, seed: u64) -> SequenceConfig {
    SequenceConfig {
        synth: SynthConfig {
            frames,
            seed,
            threads: 2,
            ..SynthConfig::default()
        },
        sequences,
        dt_s: 0.1,
    }
}

/// The labelled objects of a frame as detections (their true boxes plus up to `noise`
/// metres on the centre), with the 3-class names.
fn detections(
    frame: &SeqFrame,
    labels: &[TrackingLabel],
    rng: &mut Lcg,
    noise: f32,
) -> Vec<Detection3d> {
    labels
        .iter()
        .filter(|l| l.track_id >= 0)
        .filter_map(|l| {
            frame
                .objects
                .iter()
                .find(|o| i64::from(o.track_id) == l.track_id)
        })
        .filter_map(|o| {
            let b = o.object.box3d;
            Some(Detection3d {
                class: kitti::class_map(o.object.class.name())?.to_string(),
                score: 0.9,
                box3d: Box3d {
                    x: b.x + rng.noise(noise),
                    y: b.y + rng.noise(noise),
                    ..b
                },
            })
        })
        .collect()
}

/// Ground truth of a frame from its label lines, as `cyolo track-eval` reads them.
fn ground_truth(labels: &[TrackingLabel], calib: &Calib) -> MotFrame {
    let classes = ["Car", "Pedestrian", "Cyclist"].map(String::from);
    MotFrame::from_tracking_labels(labels, calib, &classes)
}

#[test]
fn ground_truth_boxes_with_noise_track_with_mota_above_0_9() {
    let cfg = config(80, 2, 11);
    let calib = Calib::typical();
    let fov = CameraFov::new(&calib, IMAGE_SIZE);
    let area = |x: f32, y: f32| Region::THESIS.contains_xy(x, y) && fov.contains_bev(x, y);
    let mut eval = MotEvaluator::new(MotConfig::default()).unwrap();
    let mut rng = Lcg(17);
    for s in 0..cfg.sequences {
        let seq = SimSequence::sample(&cfg, s);
        let mut tracker = Tracker::new(TrackerConfig::default());
        let mut frames = Vec::new();
        for f in 0..cfg.synth.frames {
            let frame = seq.frame(&cfg, f);
            let labels = tracking_labels(&frame, &calib, cfg.synth.min_points);
            let dets = detections(&frame, &labels, &mut rng, 0.1);
            let out = tracker.update(&dets, frame.timestamp_s);
            let mut m = ground_truth(&labels, &calib);
            m.hyp = out
                .tracks
                .iter()
                .map(|t| MotObject {
                    id: t.track_id,
                    class: t.object.class.clone(),
                    x: t.object.box3d.x,
                    y: t.object.box3d.y,
                })
                .collect();
            frames.push(m);
        }
        eval.add_sequence(&frames, &area).unwrap();
    }
    let c = eval.overall();
    let (mota, idf1) = (c.mota().unwrap(), c.idf1().unwrap());
    eprintln!("{c:?}\nMOTA {mota:.3} IDF1 {idf1:.3}");
    assert!(
        c.gt >= 300 && c.gt_tracks >= 15,
        "too little to track: {c:?}"
    );
    assert!(mota > 0.9, "MOTA {mota}: {c:?}");
    assert!(idf1 > 0.85, "IDF1 {idf1}: {c:?}");
    // The few switches there are come from objects that stay hidden, or flicker about
    // the labelling threshold (10 points), for longer than the tracker's `max_misses`
    // (3 frames), mostly parked cars behind passing traffic: their track ends, a new
    // one begins.
    assert!(
        c.id_switches * 50 <= c.matches,
        "{} ID switches in {} matches",
        c.id_switches,
        c.matches
    );
    assert!(c.motp_m().unwrap() < 0.2);
}

#[test]
fn simulated_road_users_move_at_their_speed_and_keep_their_ids() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = config(30, 2, 3);
    cfg.synth.out = dir.path().to_path_buf();
    generate_sequences(&cfg).unwrap();
    let calib = Calib::typical();
    let (mut moving_cars, mut walkers, mut entering, mut leaving) = (0, 0, 0, 0);
    for s in 0..cfg.sequences {
        let seq = SimSequence::sample(&cfg, s);
        let path = dir.path().join(format!("training/label_02/{s:04}.txt"));
        let labels = parse_tracking_labels(&std::fs::read_to_string(path).unwrap()).unwrap();
        assert!(
            labels
                .iter()
                .all(|l| (l.track_id < 0) == (l.label.kind == "DontCare"))
        );
        let mut tracks: BTreeMap<i64, Vec<&TrackingLabel>> = BTreeMap::new();
        for l in labels.iter().filter(|l| l.track_id >= 0) {
            tracks.entry(l.track_id).or_default().push(l);
        }
        assert!(tracks.len() >= 5, "sequence {s}: {} tracks", tracks.len());
        for (id, track) in &tracks {
            let actor = &seq.actors()[*id as usize];
            assert!(track.iter().all(|l| l.label.kind == actor.class.name()));
            assert!(
                track.windows(2).all(|w| w[0].frame < w[1].frame),
                "one box a frame"
            );
            entering += usize::from(track[0].frame > 0);
            leaving += usize::from(track.last().unwrap().frame < cfg.synth.frames - 1);
            for w in track.windows(2).filter(|w| w[1].frame == w[0].frame + 1) {
                let (a, b) = (
                    kitti::label_to_box(&w[0].label, &calib),
                    kitti::label_to_box(&w[1].label, &calib),
                );
                let dt = cfg.dt_s as f32;
                let measured = (b.x - a.x).hypot(b.y - a.y) / dt;
                let (p, q) = (
                    actor.position(cfg.time(w[0].frame)),
                    actor.position(cfg.time(w[1].frame)),
                );
                let truth = (q[0] - p[0]).hypot(q[1] - p[1]) / dt;
                assert!(
                    (measured - truth).abs() < 0.05,
                    "track {id} ({}): {measured} m/s in the labels, {truth} m/s simulated",
                    actor.class
                );
                let ok = match actor.class {
                    SimClass::Car | SimClass::Van => truth < 0.01 || (3.9..17.6).contains(&truth),
                    SimClass::Pedestrian => truth <= 1.85,
                    SimClass::Cyclist => (3.3..7.0).contains(&truth),
                };
                assert!(ok, "{} at {truth} m/s", actor.class);
                moving_cars += usize::from(actor.class == SimClass::Car && truth > 30.0 / 3.6);
                walkers += usize::from(actor.class == SimClass::Pedestrian && truth > 0.5);
            }
        }
    }
    assert!(moving_cars > 20, "{moving_cars} car steps at 30-60 km/h");
    assert!(walkers > 0, "no walking pedestrian seen");
    assert!(
        entering > 0 && leaving > 0,
        "entering {entering}, leaving {leaving}"
    );
}

/// Detections of the scripted objects seen with at least `min_points` points.
fn seen(frame: &SeqFrame, min_points: usize, rng: &mut Lcg) -> Vec<(u32, Detection3d)> {
    frame
        .objects
        .iter()
        .filter(|o| o.object.points_on >= min_points)
        .map(|o| {
            let b = o.object.box3d;
            let det = Detection3d {
                class: kitti::class_map(o.object.class.name())
                    .unwrap_or("Car")
                    .to_string(),
                score: 0.9,
                box3d: Box3d {
                    x: b.x + rng.noise(0.05),
                    y: b.y + rng.noise(0.05),
                    ..b
                },
            };
            (o.track_id, det)
        })
        .collect()
}

/// The tracker's id for each scripted object, per frame (nearest reported track within
/// 1.5 m of its true centre).
fn follow(
    seq: &SimSequence,
    cfg: &SequenceConfig,
    tracker: &mut Tracker,
) -> Vec<BTreeMap<u32, (u64, f32)>> {
    let mut rng = Lcg(5);
    (0..cfg.synth.frames)
        .map(|f| {
            let frame = seq.frame(cfg, f);
            let dets: Vec<Detection3d> = seen(&frame, cfg.synth.min_points, &mut rng)
                .into_iter()
                .map(|(_, d)| d)
                .collect();
            let out = tracker.update(&dets, frame.timestamp_s);
            frame
                .objects
                .iter()
                .filter_map(|o| {
                    let b = o.object.box3d;
                    let t = out
                        .tracks
                        .iter()
                        .find(|t| (t.object.box3d.x - b.x).hypot(t.object.box3d.y - b.y) < 1.5)?;
                    Some((o.track_id, (t.track_id, t.speed())))
                })
                .collect()
        })
        .collect()
}

#[test]
fn a_50_kmh_car_is_tracked_at_its_speed() {
    let cfg = config(50, 1, 1);
    let v = 50.0 / 3.6;
    let car = Actor::constant(
        0,
        SimClass::Car,
        [3.9, 1.6, 1.5],
        [-5.0, 4.0],
        [v, 0.0],
        5.0,
    );
    let seq = SimSequence::scripted(&cfg, 0, vec![car]);
    let mut tracker = Tracker::new(TrackerConfig::default());
    let ids = follow(&seq, &cfg, &mut tracker);
    let tracked: Vec<(usize, u64, f32)> = ids
        .iter()
        .enumerate()
        .filter_map(|(f, m)| m.get(&0).map(|&(id, speed)| (f, id, speed)))
        .collect();
    assert!(tracked.len() >= 25, "tracked in {} frames", tracked.len());
    assert!(
        tracked.iter().all(|t| t.1 == tracked[0].1),
        "one id: {tracked:?}"
    );
    for &(f, _, speed) in &tracked[10..] {
        assert!((speed - v).abs() < 0.5, "frame {f}: {speed} m/s, truth {v}");
    }
}

#[test]
fn a_car_hidden_behind_a_van_keeps_its_id() {
    let cfg = config(40, 1, 2);
    // The van drives away from the sensor in the near lane at 50 km/h; an oncoming car
    // in the far lane at 43 km/h passes behind it and is hidden for a few frames.
    let van = Actor::constant(
        0,
        SimClass::Van,
        [5.2, 2.0, 2.4],
        [-20.0, 3.5],
        [14.0, 0.0],
        4.0,
    );
    let car = Actor::constant(
        1,
        SimClass::Car,
        [4.0, 1.7, 1.5],
        [36.0, 9.0],
        [-12.0, 0.0],
        4.0,
    );
    let seq = SimSequence::scripted(&cfg, 0, vec![van, car]);
    let points: Vec<usize> = (0..cfg.synth.frames)
        .map(|f| {
            let frame = seq.frame(&cfg, f);
            frame
                .objects
                .iter()
                .find(|o| o.track_id == 1)
                .map_or(0, |o| o.object.points_on)
        })
        .collect();
    let hidden: Vec<usize> = (0..points.len())
        .filter(|&f| points[f] < cfg.synth.min_points)
        .collect();
    eprintln!("car points per frame: {points:?}");
    let max_misses = 5;
    assert!(
        hidden.len() >= 2 && hidden.len() < max_misses as usize,
        "hidden in frames {hidden:?}"
    );
    assert!(
        hidden.windows(2).all(|w| w[1] == w[0] + 1),
        "one gap: {hidden:?}"
    );
    let (first, last) = (hidden[0], hidden[hidden.len() - 1]);
    let mut tracker = Tracker::new(TrackerConfig {
        max_misses,
        ..TrackerConfig::default()
    });
    let ids = follow(&seq, &cfg, &mut tracker);
    let before = ids[first - 1].get(&1).map(|t| t.0);
    let after = ids[last + 1].get(&1).map(|t| t.0);
    assert!(before.is_some(), "not tracked before the gap");
    assert_eq!(before, after, "the car's id changed behind the van");
    assert!(
        ids[last + 1..]
            .iter()
            .all(|m| m.get(&1).map(|t| t.0) == before)
    );
}

/// A quick sensor: 16 beams at 0.4°.
fn quick(frames: usize, sequences: usize) -> SequenceConfig {
    let mut cfg = config(frames, sequences, 5);
    cfg.synth.sensor = SensorType::Vlp16;
    cfg.synth.azimuth_step_deg = Some(0.4);
    cfg
}

#[test]
fn paths_interpolate_and_face_their_motion() {
    let w = |t, u, v| Waypoint { t, u, v };
    let a = Actor {
        id: 0,
        class: SimClass::Pedestrian,
        size: [0.8, 0.6, 1.7],
        path: vec![w(0.0, 5.0, 0.0), w(2.0, 5.0, 0.0), w(4.0, 5.0, 3.0)],
        rest_yaw: 1.0,
    };
    // Waiting: faces the way it will walk.
    assert_eq!((a.position(1.0), a.velocity(1.0)), ([5.0, 0.0], [0.0, 0.0]));
    assert!((a.yaw(1.0) - FRAC_PI_2).abs() < 1e-6);
    // Crossing at 1.5 m/s.
    assert_eq!((a.position(3.0), a.velocity(3.0)), ([5.0, 1.5], [0.0, 1.5]));
    // Arrived: stands, still facing the way it walked.
    assert_eq!((a.position(9.0), a.speed(9.0)), ([5.0, 3.0], 0.0));
    assert!((a.yaw(9.0) - FRAC_PI_2).abs() < 1e-6);
    let parked = Actor::parked(1, SimClass::Car, [4.0, 1.7, 1.5], [1.0, 2.0], 3.0);
    assert_eq!((parked.yaw(5.0), parked.position(5.0)), (3.0, [1.0, 2.0]));
    // The swept rectangles cover the crossing.
    let mid = RotRect {
        x: 5.0,
        y: 1.5,
        l: 0.1,
        w: 0.1,
        yaw: 0.0,
    };
    assert!(a.sweep().iter().any(|r| intersection_area(r, &mid) > 0.0));
}

#[test]
fn road_users_never_overlap_and_move_at_plausible_speeds() {
    let cfg = quick(100, 3);
    let times: Vec<f32> = (0..cfg.synth.frames).map(|f| cfg.time(f)).collect();
    let mut moving_cars = 0;
    for s in 0..cfg.sequences {
        let seq = SimSequence::sample(&cfg, s);
        let actors = seq.actors();
        assert!(actors.len() > 15, "{} actors", actors.len());
        for (k, a) in actors.iter().enumerate() {
            assert_eq!(a.id as usize, k);
            let speed = a.speed(1.0);
            let ok = match a.class {
                SimClass::Car | SimClass::Van => speed == 0.0 || (3.9..17.6).contains(&speed),
                SimClass::Pedestrian => speed <= 1.8,
                SimClass::Cyclist => (3.3..7.0).contains(&speed),
            };
            assert!(ok, "{:?} at {speed} m/s", a.class);
            moving_cars += usize::from(a.class == SimClass::Car && speed > 30.0 / 3.6);
            // Vehicles keep to the road, left of the pole on the right pavement.
            if a.class == SimClass::Car && speed > 0.0 {
                assert!(times.iter().all(|&t| a.position(t)[1] > POLE_FROM_KERB));
            }
        }
        for &t in &times {
            for (i, a) in actors.iter().enumerate() {
                for b in &actors[i + 1..] {
                    let (fa, fb) = (a.footprint(t), b.footprint(t));
                    assert!(intersection_area(&fa, &fb) <= 0.0, "{a:?} and {b:?} at {t}");
                }
            }
        }
    }
    assert!(moving_cars >= 10, "{moving_cars} cars at 30-60 km/h");
}

#[test]
fn frames_are_deterministic() {
    let cfg = quick(20, 2);
    let a = SimSequence::sample(&cfg, 1);
    assert_eq!(a, SimSequence::sample(&cfg, 1));
    let f7 = a.frame(&cfg, 7);
    assert_eq!(f7, SimSequence::sample(&cfg, 1).frame(&cfg, 7));
    assert_ne!(f7.points, a.frame(&cfg, 8).points);
    assert_ne!(
        f7.points,
        SimSequence::sample(&cfg, 0).frame(&cfg, 7).points
    );
    assert!((f7.timestamp_s - 0.7).abs() < 1e-9 && f7.points.len() > 1000);
}

#[test]
fn label_lines_round_trip() {
    let cfg = quick(3, 1);
    let seq = SimSequence::sample(&cfg, 0);
    let calib = Calib::typical();
    let labels = tracking_labels(&seq.frame(&cfg, 2), &calib, 10);
    assert!(labels.iter().any(|l| l.track_id >= 0), "{labels:?}");
    let text: String = labels.iter().map(|l| l.to_line() + "\n").collect();
    let back = parse_tracking_labels(&text).unwrap();
    assert_eq!(back.len(), labels.len());
    for (a, b) in labels.iter().zip(&back) {
        assert_eq!(
            (a.frame, a.track_id, &a.label.kind),
            (b.frame, b.track_id, &b.label.kind)
        );
        assert!((a.label.location[2] - b.label.location[2]).abs() < 1e-5);
        assert!([0.0, 1.0, 2.0, -1.0].contains(&b.label.truncated));
    }
    let mut dc = back.iter().filter(|l| l.label.kind == "DontCare");
    assert!(dc.all(|l| l.track_id == -1 && l.label.h > 0.0));
    let err = parse_tracking_labels("0 x Car 0 0 0 0 0 1 1 1 1 1 0 0 5 0").unwrap_err();
    assert!(err.to_string().contains("track_id"), "{err}");
    assert!(parse_tracking_labels("3 1 Car 0 0").is_err());
}

#[test]
fn writes_the_kitti_tracking_layout() {
    let dir = tempfile::tempdir().unwrap();
    let mut cfg = quick(4, 2);
    cfg.synth.out = dir.path().to_path_buf();
    let report = generate_sequences(&cfg).unwrap();
    assert_eq!((report.frames, report.sequences.len()), (8, 2));
    let t = dir.path().join("training");
    for s in ["0000", "0001"] {
        for f in 0..4 {
            let bin = t.join(format!("velodyne/{s}/{f:06}.bin"));
            assert!(!pointcloud::read_bin(&bin).unwrap().is_empty());
        }
        let text = std::fs::read_to_string(t.join(format!("label_02/{s}.txt"))).unwrap();
        assert!(
            parse_tracking_labels(&text)
                .unwrap()
                .iter()
                .all(|l| l.frame < 4)
        );
        Calib::load(&t.join(format!("calib/{s}.txt"))).unwrap();
        let data = kitti::TrackingDataset::open(dir.path()).unwrap();
        assert_eq!(
            data.labels(s).unwrap(),
            parse_tracking_labels(&text).unwrap()
        );
        assert_eq!(data.calib(s).unwrap(), Some(Calib::typical()));
        assert_eq!(data.frames(s).unwrap().len(), 4);
    }
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("synth.json")).unwrap()).unwrap();
    assert_eq!(json["dt_s"].as_f64(), Some(0.1));
    assert_eq!(json["sequences"].as_array().unwrap().len(), 2);
    // The same files from one thread.
    let one = tempfile::tempdir().unwrap();
    let mut single = cfg.clone();
    (single.synth.out, single.synth.threads) = (one.path().to_path_buf(), 1);
    generate_sequences(&single).unwrap();
    for f in ["label_02/0001.txt", "velodyne/0001/000003.bin"] {
        assert_eq!(
            std::fs::read(t.join(f)).unwrap(),
            std::fs::read(one.path().join("training").join(f)).unwrap()
        );
    }
    let bad = SequenceConfig {
        dt_s: 0.0,
        ..cfg.clone()
    };
    assert!(matches!(
        generate_sequences(&bad),
        Err(SynthError::Config(_))
    ));
}

/// `cyolo track-eval` on a pole-mounted sequence through the live sensor's path (issue 25):
/// front-only and the network alone against surround with the learned background and
/// clusters, ground truth in the 40 m circle; `track_eval.json` says which was used.
#[test]
fn track_eval_runs_the_roadside_path_on_a_pole_sequence() {
    let dir = tempfile::tempdir().unwrap();
    let data = dir.path().join("pole");
    let mut cfg = config(40, 1, 43);
    cfg.synth.out = data.clone();
    cfg.synth.sensor = SensorType::Hdl32e;
    cfg.synth.mount = complex_yolo::synth::Mount::Pole { height: 5.0 };
    generate_sequences(&cfg).unwrap();
    // Each run counts from frame `from` (`--score-from`) and writes its own dump.
    let dumps = |cover: &str, background: &str, from: usize| {
        dir.path()
            .join(format!("{cover}-{background}-{from}.jsonl"))
    };
    let run_from = |cover: &str, background: &str, from: usize| -> (serde_json::Value, String) {
        let out = dir.path().join(format!("{cover}-{background}-{from}"));
        let mut cmd = std::process::Command::new(env!("CARGO_BIN_EXE_cyolo"));
        cmd.arg("track-eval")
            .arg("--data")
            .arg(&data)
            .args([
                "--level",
                "synth",
                "--cover",
                cover,
                "--background",
                background,
            ])
            .args(["--region", "circle", "--fov", "false", "--score-from"])
            .arg(from.to_string())
            .arg("--out")
            .arg(&out)
            .arg("--dump")
            .arg(dumps(cover, background, from))
            .current_dir(env!("CARGO_MANIFEST_DIR"));
        let o = cmd.output().expect("cyolo track-eval runs");
        let stdout = String::from_utf8_lossy(&o.stdout).into_owned();
        assert!(
            o.status.success(),
            "{stdout}\n{}",
            String::from_utf8_lossy(&o.stderr)
        );
        assert!(stdout.contains(&format!("cover {cover}, background {background}")));
        assert!(stdout.contains("within 40 m of the sensor in every direction"));
        assert!(stdout.contains("Persistent false tracks"), "{stdout}");
        assert!(stdout.contains("| class | 0–10 m | 10–20 m |"), "{stdout}");
        let text = std::fs::read_to_string(out.join("track_eval.json")).unwrap();
        (serde_json::from_str(&text).unwrap(), stdout)
    };
    let run = |cover: &str, background: &str| run_from(cover, background, 0).0;
    let plain = run("front", "off");
    let roadside = run("surround", "learn");
    // Two runs on the same frames give the same dump to the byte (the tracker's clock is
    // the frames' own, not the wall clock).
    let first = std::fs::read(dumps("surround", "learn", 0)).unwrap();
    let again = run("surround", "learn");
    assert!(
        first == std::fs::read(dumps("surround", "learn", 0)).unwrap(),
        "two runs gave different dumps"
    );
    assert_eq!(again["classes"], roadside["classes"]);
    // `--score-from 10`: the same run, its first ten frames not counted.
    let (later, stdout) = run_from("surround", "learn", 10);
    assert!(stdout.contains("from frame 10 of each sequence on"));
    assert_eq!(later["score_from_frame"], 10);
    assert_eq!(
        later["frames"], roadside["frames"],
        "every frame still runs"
    );
    let car_gt = |j: &serde_json::Value| j["classes"]["Car"]["gt"].as_u64().unwrap();
    assert!(car_gt(&later) < car_gt(&roadside) && car_gt(&later) > car_gt(&roadside) / 2);
    for (j, cover, background) in [(&plain, "front", "off"), (&roadside, "surround", "learn")] {
        assert_eq!(j["cover"], cover);
        assert_eq!(j["background"], background);
        assert_eq!(j["region"], "circle");
        assert_eq!(j["range_m"], 40.0);
        assert_eq!(j["camera_fov"], false);
        assert_eq!(j["levelled"], true);
        assert!(j["false_tracks"]["persistent"].is_u64(), "{j}");
        assert!(j["classes"]["Car"]["recall"].is_f64(), "{j}");
        // The breakdown splits the same boxes and matches by range band and by motion.
        let car = &j["classes"]["Car"];
        let b = &car["breakdown"];
        let sum = |key: &str| -> u64 {
            b["range"]
                .as_array()
                .unwrap()
                .iter()
                .map(|t| t[key].as_u64().unwrap())
                .sum()
        };
        let both =
            |key: &str| b["parked"][key].as_u64().unwrap() + b["moving"][key].as_u64().unwrap();
        for key in ["gt", "matches"] {
            assert_eq!(sum(key), car[key].as_u64().unwrap(), "{b}");
            assert_eq!(both(key), car[key].as_u64().unwrap(), "{b}");
        }
    }
    assert_eq!(roadside["sensor_type"], "hdl-32e", "from synth.json");
    // `--dump`: a line a frame; with the learned background every track's box carries its
    // point figures (the height bands add up to its points) and the ground truth its
    // stages; without, neither.
    let lines = |cover: &str, background: &str| -> Vec<serde_json::Value> {
        std::fs::read_to_string(dumps(cover, background, 0))
            .unwrap()
            .lines()
            .map(|l| serde_json::from_str(l).unwrap())
            .collect()
    };
    let (learn, off) = (lines("surround", "learn"), lines("front", "off"));
    assert_eq!((learn.len(), off.len()), (40, 40));
    let tracks: Vec<&serde_json::Value> = learn
        .iter()
        .flat_map(|l| l["tracks"].as_array().unwrap())
        .collect();
    assert!(tracks.len() > 40, "{}", tracks.len());
    for t in tracks {
        let p = &t["points"];
        let bands: u64 = p["h_bands"]
            .as_array()
            .unwrap()
            .iter()
            .map(|b| b.as_u64().unwrap())
            .sum();
        assert_eq!(bands, p["in_box"].as_u64().unwrap(), "{t}");
    }
    assert!(
        learn
            .iter()
            .any(|l| !l["stages"].as_array().unwrap().is_empty())
    );
    for l in &off {
        assert!(l["stages"].as_array().unwrap().is_empty());
        assert!(
            l["tracks"]
                .as_array()
                .unwrap()
                .iter()
                .all(|t| t["points"].is_null())
        );
    }
    // The same ground truth for both; the front view sees at most half the circle, so the
    // roadside path finds clearly more of the cars.
    let gt = |j: &serde_json::Value| j["classes"]["Car"]["gt"].as_u64().unwrap();
    assert_eq!(gt(&plain), gt(&roadside));
    assert!(gt(&plain) > 100, "{}", gt(&plain));
    let recall = |j: &serde_json::Value| j["classes"]["Car"]["recall"].as_f64().unwrap();
    assert!(
        recall(&roadside) > recall(&plain) + 0.1,
        "Car recall: surround + learn {} against front {}",
        recall(&roadside),
        recall(&plain)
    );
}
