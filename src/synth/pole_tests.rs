//! Tests of the pole mount (`--mount pole[:HEIGHT]`, module `pole`): the sensor's height
//! and tilt, all-round labels whose boxes hold their (levelled) points, and roof and
//! legacy sequence output byte for byte as before the mount existed.

use super::world::Ground;
use super::*;
use crate::geometry::Box3d;
use crate::kitti::{self, Calib};
use std::path::Path;

fn tmp(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("cyolo-pole-{name}-"))
        .tempdir()
        .expect("temp dir")
}

fn pole(height: f32, sensor: SensorType) -> SynthConfig {
    SynthConfig {
        seed: 11,
        frames: 2,
        threads: 2,
        sensor,
        mount: Mount::Pole { height },
        ..SynthConfig::default()
    }
}

fn inside(b: &Box3d, p: &Point, grow: f32) -> bool {
    let (s, c) = b.yaw.sin_cos();
    let (dx, dy) = (p.x - b.x, p.y - b.y);
    let (a, q) = (c * dx + s * dy, -s * dx + c * dy);
    a.abs() <= b.l / 2.0 + grow
        && q.abs() <= b.w / 2.0 + grow
        && (p.z - b.z).abs() <= b.h / 2.0 + grow
}

fn levelled(points: &[Point], tilt: Tilt) -> Vec<Point> {
    let mut p = points.to_vec();
    tilt.pose().transform_points(&mut p);
    p
}

/// In each 1 m BEV cell between `rmin` and `rmax` from the sensor, the lowest height of
/// a point above the true road surface `g` (0 on the road, the kerb's height on the
/// pavement, wherever a cell has a return from them), sorted.
fn cell_floors(points: &[Point], g: &Ground, (rmin, rmax): (f32, f32)) -> Vec<f32> {
    let mut cells = std::collections::HashMap::<(i32, i32), f32>::new();
    for p in points
        .iter()
        .filter(|p| (rmin..rmax).contains(&p.x.hypot(p.y)))
    {
        let z = cells
            .entry((p.x.floor() as i32, p.y.floor() as i32))
            .or_insert(f32::INFINITY);
        *z = z.min(p.z - g.height(p.x, p.y));
    }
    let mut z: Vec<f32> = cells.into_values().collect();
    z.sort_by(f32::total_cmp);
    z
}

/// FNV-1a over the bytes of every file under `root`, in sorted path order (the same
/// digest as the one taken of the output before `--mount` existed).
fn tree_hash(root: &Path) -> u64 {
    fn walk(dir: &Path, root: &Path, out: &mut Vec<String>) {
        for e in std::fs::read_dir(dir).expect("read dir") {
            let p = e.expect("entry").path();
            if p.is_dir() {
                walk(&p, root, out);
            } else {
                let rel = p.strip_prefix(root).expect("under root");
                out.push(rel.to_string_lossy().replace('\\', "/"));
            }
        }
    }
    let mut files = Vec::new();
    walk(root, root, &mut files);
    files.sort();
    let mut h: u64 = 0xcbf2_9ce4_8422_2325;
    for f in files {
        for b in std::fs::read(root.join(f)).expect("read") {
            h ^= u64::from(b);
            h = h.wrapping_mul(0x0100_0000_01b3);
        }
    }
    h
}

#[test]
fn a_pole_sensor_stands_at_its_height_once_levelled() {
    let cfg = pole(6.0, SensorType::Hdl32e);
    for i in 0..2 {
        let f = simulate_frame(&cfg, i);
        assert!(f.tilt.roll_deg.abs() <= MAX_TILT_DEG && f.tilt.pitch_deg.abs() <= MAX_TILT_DEG);
        assert!(f.tilt != Tilt::default(), "a pole sensor is tilted");
        // The scene the frame was cast in: its road 6 m (± 3 cm) below the sensor.
        let mut rng = frame_rng(cfg.seed, i);
        assert_eq!(Tilt::sample(&mut rng), f.tilt);
        let g = sample_pole(&mut rng, 6.0, cfg.traffic).world.ground;
        assert!(
            (g.height(0.0, 0.0) + 6.0).abs() < 0.05,
            "{}",
            g.height(0.0, 0.0)
        );
        // The HDL-32E's lowest beam (−30.7°) meets the road 10 m out from 6 m up.
        let level = levelled(&f.points, f.tilt);
        let near: Vec<f32> = cell_floors(
            &level,
            &Ground {
                gx: 0.0,
                gy: 0.0,
                ..g.clone()
            },
            (10.0, 14.0),
        );
        let near_median = near[near.len() / 2] + g.height(0.0, 0.0);
        assert!(
            (near_median + 6.0).abs() < 0.3,
            "frame {i}: ground at {near_median}"
        );
        let ground = cell_floors(&level, &g, (10.0, 30.0));
        assert!(ground.len() > 300, "{} ground cells", ground.len());
        let (lo, hi) = (ground[ground.len() / 10], ground[ground.len() * 6 / 10]);
        assert!(
            lo > -0.08 && hi < 0.22,
            "frame {i}: ground from {lo} to {hi} m off"
        );
        // Unlevelled, the road 30 m out is off by up to half a metre.
        let raw = cell_floors(&f.points, &g, (10.0, 30.0));
        let spread = |z: &[f32]| z[z.len() * 6 / 10] - z[z.len() / 10];
        assert!(
            spread(&raw) > spread(&ground) + 0.05,
            "{} vs {}",
            spread(&raw),
            spread(&ground)
        );
    }
}

#[test]
fn pole_labels_reach_all_round_and_hold_their_points() {
    let cfg = pole(6.0, SensorType::Vlp32c);
    let (mut behind, mut ahead, mut checked) = (0, 0, 0);
    let (mut in_level, mut in_raw) = (0usize, 0usize);
    for i in 0..2 {
        let f = simulate_frame(&cfg, i);
        let level = levelled(&f.points, f.tilt);
        for o in f.objects.iter().filter(|o| o.points_on >= cfg.min_points) {
            let b = &o.box3d;
            if b.x.hypot(b.y) > ALL_ROUND_RANGE {
                continue;
            }
            if b.x < -2.0 {
                behind += 1;
            } else if b.x > 2.0 {
                ahead += 1;
            }
            let n = level.iter().filter(|p| inside(b, p, 0.1)).count();
            assert!(
                n >= o.points_on * 95 / 100,
                "{} at ({:.1}, {:.1}): {n} of its {} points in its box",
                o.class,
                b.x,
                b.y,
                o.points_on
            );
            in_level += n;
            in_raw += f.points.iter().filter(|p| inside(b, p, 0.1)).count();
            checked += 1;
        }
    }
    assert!(behind >= 3 && ahead >= 3, "{behind} behind, {ahead} ahead");
    assert!(checked >= 10, "{checked} objects checked");
    assert!(
        in_raw < in_level,
        "the tilt matters: {in_raw} vs {in_level}"
    );

    // Written: every seen road user within 40 m gets a label, also behind the camera.
    let dir = tmp("frames");
    let cfg = SynthConfig {
        out: dir.path().to_path_buf(),
        ..cfg
    };
    let report = generate(&cfg).expect("generate");
    let calib = Calib::typical();
    let mut written_behind = 0;
    for i in 0..cfg.frames {
        let f = simulate_frame(&cfg, i);
        let text = std::fs::read_to_string(dir.path().join(format!("label_2/{:06}.txt", i)))
            .expect("labels");
        let labels = kitti::parse_labels(&text).expect("parse");
        let seen = f
            .objects
            .iter()
            .filter(|o| o.points_on >= cfg.min_points && o.box3d.x.hypot(o.box3d.y) <= 40.0)
            .count();
        let named: Vec<_> = labels.iter().filter(|l| l.kind != "DontCare").collect();
        assert_eq!(named.len(), seen, "frame {i}");
        for l in named {
            let b = kitti::label_to_box(l, &calib);
            assert!(b.x.hypot(b.y) <= 40.01);
            if b.x < -2.0 {
                written_behind += 1;
                let truth = f
                    .objects
                    .iter()
                    .find(|o| (o.box3d.x - b.x).abs() < 0.02 && (o.box3d.y - b.y).abs() < 0.02);
                assert!(
                    truth.is_some(),
                    "label at ({}, {}) is a road user",
                    b.x,
                    b.y
                );
            }
        }
    }
    assert!(
        written_behind >= 3,
        "{written_behind} labels behind the sensor"
    );
    assert!(report.labels.iter().map(|l| l.1).sum::<usize>() >= 10);
    let json: serde_json::Value =
        serde_json::from_slice(&std::fs::read(dir.path().join("synth.json")).expect("json"))
            .expect("parse json");
    assert_eq!(json["labels"], "all-round");
    assert_eq!(json["config"]["mount"], "pole:6");
    assert_eq!(json["height_m"], 6.0);
    let poses = json["level_poses"].as_array().expect("poses");
    assert_eq!(poses.len(), 2);
    let t = frame_tilt(&cfg, 1).expect("tilt");
    let parsed: crate::mount::Pose = poses[1].as_str().unwrap().parse().expect("pose");
    let [roll, pitch, yaw] = parsed.rpy_deg();
    assert!((roll - f64::from(t.roll_deg)).abs() < 1e-5 && yaw.abs() < 1e-9);
    assert!((pitch - f64::from(t.pitch_deg)).abs() < 1e-5);
}

#[test]
fn pole_sequences_are_labelled_all_round() {
    let cfg = SequenceConfig {
        synth: SynthConfig {
            frames: 3,
            sensor: SensorType::Vlp16,
            ..pole(5.0, SensorType::Vlp16)
        },
        sequences: 1,
        dt_s: 0.1,
    };
    let seq = SimSequence::sample(&cfg, 0);
    assert!(seq.tilt() != Tilt::default());
    assert_eq!(seq.tilt(), SimSequence::sample(&cfg, 0).tilt());
    let f = seq.frame(&cfg, 1);
    // The VLP-16's lowest beam (−15°) meets the road 19 m out from 5 m up.
    let g = seq.ground();
    assert!(
        (g.height(0.0, 0.0) + 5.0).abs() < 0.05,
        "{}",
        g.height(0.0, 0.0)
    );
    let ground = cell_floors(&levelled(&f.points, seq.tilt()), g, (19.0, 35.0));
    assert!(ground.len() > 100, "{} ground cells", ground.len());
    // Sparse rings far out: more of the cells are pavement, kerbs and structure.
    let (lo, hi) = (ground[ground.len() / 10], ground[ground.len() * 4 / 10]);
    assert!(lo > -0.08 && hi < 0.22, "ground from {lo} to {hi} m off");
    let labels = all_round_tracking_labels(&f, &Calib::typical(), cfg.synth.min_points);
    let camera = tracking_labels(&f, &Calib::typical(), cfg.synth.min_points);
    let back = |ls: &[kitti::TrackingLabel]| {
        ls.iter()
            .filter(|l| l.track_id >= 0 && l.label.location[2] < -2.0)
            .count()
    };
    assert!(back(&labels) >= 1, "labels behind the sensor");
    assert_eq!(back(&camera), 0);
    assert!(labels.len() > camera.len());
}

#[test]
fn roof_frames_and_legacy_sequences_are_unchanged() {
    // Digests of the output of the build before `--mount` (d68bcc6), same settings.
    let d = tmp("roof");
    let frames = SynthConfig {
        out: d.path().to_path_buf(),
        frames: 3,
        seed: 7,
        threads: 2,
        sensor: SensorType::Vlp16,
        ..SynthConfig::default()
    };
    generate(&frames).expect("frames");
    assert_eq!(tree_hash(d.path()), 0x1c5f_fa58_76f2_c442);
    let s = tmp("seq");
    let seq = SequenceConfig {
        synth: SynthConfig {
            out: s.path().to_path_buf(),
            ..frames.clone()
        },
        sequences: 1,
        dt_s: 0.1,
    };
    generate_sequences(&seq).expect("sequences");
    assert_eq!(tree_hash(s.path()), 0x28ff_c73a_de69_c2e7);
    let p = tmp("pcap");
    let pcap = p.path().join("c.pcap");
    let cap = SequenceConfig {
        synth: SynthConfig {
            frames: 2,
            ..seq.synth.clone()
        },
        ..seq
    };
    write_capture(&cap, 0, &pcap).expect("capture");
    assert_eq!(tree_hash(p.path()), 0xd84f_74db_9116_81c8);
}

#[test]
fn bad_pole_heights_are_refused() {
    for height in [-1.0, 0.0, 25.0, f32::NAN] {
        let e = pole(height, SensorType::Vlp16).validate().unwrap_err();
        assert!(e.to_string().contains("pole height"), "{e}");
    }
    assert!(pole(6.0, SensorType::Vlp16).validate().is_ok());
    let e = "tower".parse::<Mount>().unwrap_err().to_string();
    assert!(e.contains("tower") && e.contains("pole:HEIGHT"), "{e}");
    assert!("pole:-1".parse::<Mount>().is_err());
}

#[test]
fn a_pole_capture_decodes_to_a_levelled_road_under_its_pose() {
    use crate::velodyne::{Decoder, DecoderConfig, Packet, PcapReader};
    let d = tmp("capture");
    let pcap = d.path().join("pole.pcap");
    let cfg = SequenceConfig {
        synth: SynthConfig {
            frames: 2,
            ..pole(6.0, SensorType::Vlp32c)
        },
        sequences: 1,
        dt_s: 0.1,
    };
    let report = write_capture(&cfg, 0, &pcap).expect("capture");
    let seq = SimSequence::sample(&cfg, 0);
    let t = seq.tilt();
    assert_eq!(report.pose[3..5], [t.roll_deg, t.pitch_deg]);
    assert!((report.pose[2] - (6.0 - crate::model::SENSOR_HEIGHT)).abs() < 1e-6);
    let decoder = Decoder::new(SensorType::Vlp32c, DecoderConfig::default()).expect("decoder");
    let mut raw = Vec::new();
    for udp in PcapReader::open(&pcap).expect("open") {
        let udp = udp.expect("record");
        let packet = Packet::parse(&udp.payload).expect("packet");
        let points = decoder.decode(&packet).expect("decode").points;
        raw.extend(
            points
                .iter()
                .map(|p| Point::new(p.x, p.y, p.z, p.intensity)),
        );
    }
    assert!(raw.len() > 20_000, "{} returns", raw.len());
    // The VLP-32C's lowest beam (−25°) meets the road 13 m out from 6 m up.
    let g = seq.ground();
    let ground = cell_floors(&levelled(&raw, t), g, (13.0, 30.0));
    assert!(ground.len() > 200, "{} ground cells", ground.len());
    let (lo, hi) = (ground[ground.len() / 10], ground[ground.len() * 4 / 10]);
    assert!(lo > -0.1 && hi < 0.22, "ground from {lo} to {hi} m off");
    let tilted = cell_floors(&raw, g, (13.0, 30.0));
    let spread = |z: &[f32]| z[z.len() * 4 / 10] - z[z.len() / 10];
    assert!(spread(&tilted) > spread(&ground), "the capture is tilted");
}
