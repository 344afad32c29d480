//! Tests of the simulator: determinism, plausibility against KITTI's statistics,
//! occlusion, and the written KITTI files read back by the crate's own parsers.

use super::lidar::scan;
use super::scene::SceneBuilder;
use super::world::Ground;
use super::*;
use crate::geometry::{Box3d, intersection_area};
use crate::kitti::{self, Calib};
use crate::pointcloud;

fn points_in(b: &Box3d, points: &[Point], grow: f32) -> usize {
    let (s, c) = b.yaw.sin_cos();
    points
        .iter()
        .filter(|p| {
            let (dx, dy) = (p.x - b.x, p.y - b.y);
            let (a, q) = (c * dx + s * dy, -s * dx + c * dy);
            a.abs() <= b.l / 2.0 + grow
                && q.abs() <= b.w / 2.0 + grow
                && (p.z - b.z).abs() <= b.h / 2.0 + grow
        })
        .count()
}

fn tmp(name: &str) -> tempfile::TempDir {
    tempfile::Builder::new()
        .prefix(&format!("cyolo-synth-{name}-"))
        .tempdir()
        .expect("temp dir")
}

#[test]
fn same_seed_same_bytes_other_seed_other_bytes() {
    let cfg = SynthConfig {
        seed: 7,
        ..SynthConfig::default()
    };
    let a = simulate_frame(&cfg, 3);
    let b = simulate_frame(&cfg, 3);
    assert_eq!(
        pointcloud::to_bytes(&a.points),
        pointcloud::to_bytes(&b.points)
    );
    assert_eq!(a.objects, b.objects);
    let other_seed = simulate_frame(
        &SynthConfig {
            seed: 8,
            ..cfg.clone()
        },
        3,
    );
    assert_ne!(a.points, other_seed.points);
    let other_frame = simulate_frame(&cfg, 4);
    assert_ne!(a.points, other_frame.points);
}

#[test]
fn files_do_not_depend_on_the_thread_count() {
    let (d1, d2) = (tmp("t1"), tmp("t3"));
    let base = SynthConfig {
        frames: 4,
        seed: 11,
        ..SynthConfig::default()
    };
    let r1 = generate(&SynthConfig {
        out: d1.path().to_path_buf(),
        threads: 1,
        ..base.clone()
    })
    .expect("generate");
    let r3 = generate(&SynthConfig {
        out: d2.path().to_path_buf(),
        threads: 3,
        ..base
    })
    .expect("generate");
    assert_eq!(r1.points, r3.points);
    for rel in [
        "velodyne/000002.bin",
        "label_2/000003.txt",
        "calib/000000.txt",
        "ImageSets/train.txt",
        "ImageSets/val.txt",
        "synth.json",
    ] {
        let a = std::fs::read(d1.path().join(rel)).expect(rel);
        let b = std::fs::read(d2.path().join(rel)).expect(rel);
        assert!(a == b, "{rel} differs");
    }
}

#[test]
fn frames_are_plausible_like_kitti() {
    let cfg = SynthConfig {
        seed: 3,
        ..SynthConfig::default()
    };
    let mut labelled = 0;
    for i in 0..8 {
        let t = Instant::now();
        let f = simulate_frame(&cfg, i);
        // A frame well under a second even in the (lightly optimised) test build.
        assert!(
            t.elapsed().as_secs_f32() < 1.0,
            "frame {i}: {:?}",
            t.elapsed()
        );
        let n = f.points.len();
        assert!((60_000..=130_000).contains(&n), "frame {i}: {n} points");
        for p in &f.points {
            assert!(p.is_finite() && (0.0..=1.0).contains(&p.r), "{p:?}");
            let r = (p.x * p.x + p.y * p.y + p.z * p.z).sqrt();
            assert!(r <= cfg.range() + 0.1, "{p:?} at {r} m");
        }
        // The road: the most common height near the car is the road's (as in KITTI,
        // where 33–75 % of the points within 15 m are road), and nearly every low point
        // lies on it. Counted over the background (a van alongside can fill half the
        // frame's near points by itself).
        let on_object = |p: &Point| {
            f.objects
                .iter()
                .any(|o| points_in(&o.box3d, std::slice::from_ref(p), 0.05) > 0)
        };
        let near: Vec<&Point> = f
            .points
            .iter()
            .filter(|p| p.x.hypot(p.y) < 15.0 && !on_object(p))
            .collect();
        let mut bins = [0usize; 64];
        for p in &near {
            bins[((p.z + 4.0) * 10.0).clamp(0.0, 63.0) as usize] += 1;
        }
        let mode = (0..64).max_by_key(|&b| bins[b]).unwrap_or(0) as f32 / 10.0 - 4.0;
        assert!((-1.95..=-1.5).contains(&mode), "frame {i}: mode {mode}");
        let road = near.iter().filter(|p| (p.z + 1.73).abs() < 0.25).count();
        assert!(
            road * 3 > near.len(),
            "frame {i}: {road} of {} near",
            near.len()
        );
        // (The road may slope by up to ~2 %, i.e. ±0.25 m at 12 m.)
        let low: Vec<&&Point> = near
            .iter()
            .filter(|p| p.z < -1.3 && p.x.hypot(p.y) < 12.0)
            .collect();
        let on_road = low.iter().filter(|p| (p.z + 1.73).abs() < 0.3).count();
        assert!(
            on_road * 100 >= low.len() * 85,
            "frame {i}: {on_road} of {}",
            low.len()
        );
        for o in &f.objects {
            if o.points_on >= cfg.min_points {
                labelled += 1;
                let inside = points_in(&o.box3d, &f.points, 0.08);
                assert!(inside >= cfg.min_points, "{o:?}: {inside} inside");
            }
        }
        // No two road users overlap.
        for (a, oa) in f.objects.iter().enumerate() {
            for ob in &f.objects[a + 1..] {
                assert_eq!(intersection_area(&oa.box3d.bev(), &ob.box3d.bev()), 0.0);
            }
        }
    }
    assert!(labelled >= 40, "{labelled} labelled objects in 8 frames");
}

#[test]
fn reflectance_follows_kitti_statistics() {
    // Measured on the 12 real KITTI training frames inside the BEV region: car returns
    // read darker than the background (median 0.15 against 0.29), 39 % of them read 0
    // and 2.6 % above 0.6; cars at 30-40 m have a median of 0, and half the ground
    // returns beyond 30 m read 0. Before the calibration the simulator had cars
    // brighter than the background (15 % above 0.6) and almost no zeros at any range.
    let cfg = SynthConfig {
        seed: 5,
        ..SynthConfig::default()
    };
    let (mut car, mut far_car, mut far_ground, mut near_bg) = (vec![], vec![], vec![], vec![]);
    for i in 0..6 {
        let f = simulate_frame(&cfg, i);
        let cars: Vec<&Box3d> = f
            .objects
            .iter()
            .filter(|o| matches!(o.class, SimClass::Car | SimClass::Van))
            .map(|o| &o.box3d)
            .collect();
        for p in &f.points {
            let r = p.x.hypot(p.y);
            let on_car = cars
                .iter()
                .any(|b| points_in(b, std::slice::from_ref(p), 0.05) > 0);
            if on_car {
                car.push(p.r);
                if (30.0..40.0).contains(&r) {
                    far_car.push(p.r);
                }
            } else if p.z < -1.4 && r > 30.0 && r < 40.0 {
                far_ground.push(p.r);
            } else if r < 20.0 && p.z > -1.4 {
                near_bg.push(p.r);
            }
        }
    }
    let median = |v: &mut Vec<f32>| {
        v.sort_by(f32::total_cmp);
        v[v.len() / 2]
    };
    let share =
        |v: &[f32], f: fn(f32) -> bool| v.iter().filter(|&&r| f(r)).count() as f32 / v.len() as f32;
    assert!(
        car.len() > 5_000 && far_car.len() > 100 && far_ground.len() > 500,
        "{} {} {}",
        car.len(),
        far_car.len(),
        far_ground.len()
    );
    let (zero, bright) = (share(&car, |r| r == 0.0), share(&car, |r| r > 0.6));
    assert!(
        zero > 0.1 && bright < 0.06,
        "car returns: {zero} read 0, {bright} above 0.6"
    );
    let (m_car, m_bg) = (median(&mut car), median(&mut near_bg));
    assert!(m_car < m_bg, "median car {m_car} against background {m_bg}");
    assert!(median(&mut far_car) < 0.05, "far cars read bright");
    let zero_far = share(&far_ground, |r| r == 0.0);
    assert!(zero_far > 0.25, "{zero_far} of the far ground reads 0");
}

#[test]
fn sizes_follow_kitti_statistics() {
    let mut rng = ChaCha8Rng::seed_from_u64(5);
    for (class, (h, w, l)) in [
        (SimClass::Car, (1.53, 1.63, 3.88)),
        (SimClass::Pedestrian, (1.76, 0.66, 0.84)),
        (SimClass::Cyclist, (1.74, 0.6, 1.76)),
        (SimClass::Van, (2.2, 1.9, 5.1)),
    ] {
        let n = 2000;
        let mut sum = (0.0, 0.0, 0.0);
        for _ in 0..n {
            let s = scene::sample_size(&mut rng, class);
            sum = (sum.0 + s.0, sum.1 + s.1, sum.2 + s.2);
        }
        let m = (sum.0 / n as f32, sum.1 / n as f32, sum.2 / n as f32);
        assert!(
            (m.0 - h).abs() < 0.03 && (m.1 - w).abs() < 0.03 && (m.2 - l).abs() < 0.06,
            "{class}: {m:?}"
        );
    }
}

fn flat_ground() -> Ground {
    Ground {
        asphalt: 0.2,
        ..Ground::flat((-5.0, 5.0))
    }
}

#[test]
fn a_car_in_front_occludes_the_car_behind_it() {
    let mut rng = ChaCha8Rng::seed_from_u64(9);
    let mut b = SceneBuilder::new(flat_ground());
    let size = (1.53, 1.63, 3.88);
    assert!(b.try_add_object(&mut rng, SimClass::Car, (12.0, 0.0, 0.0), size, 0.1, 0.0));
    assert!(b.try_add_object(&mut rng, SimClass::Car, (19.0, 0.0, 0.0), size, 0.1, 0.0));
    // A third car overlapping the first is refused.
    assert!(!b.try_add_object(&mut rng, SimClass::Car, (13.0, 0.5, 0.3), size, 0.1, 0.0));
    let scene = b.finish();
    assert_eq!(scene.objects.len(), 2);
    let cfg = SynthConfig::default();
    let s = scan(&cfg.lidar(), &scene.world, &mut rng);
    let (front, back) = (s.objects[0], s.objects[1]);
    assert!(front.points > 300, "{front:?}");
    assert_eq!(occlusion_level(front.blocked_fraction()), 0, "{front:?}");
    assert_eq!(occlusion_level(back.blocked_fraction()), 2, "{back:?}");
    assert!(back.points * 5 < front.points, "{front:?} {back:?}");
    // The same car alone is seen in full.
    let mut b = SceneBuilder::new(flat_ground());
    assert!(b.try_add_object(&mut rng, SimClass::Car, (19.0, 0.0, 0.0), size, 0.1, 0.0));
    let alone = scan(&cfg.lidar(), &b.finish().world, &mut rng).objects[0];
    assert!(alone.points > 3 * back.points.max(1), "{alone:?} {back:?}");
    assert_eq!(occlusion_level(alone.blocked_fraction()), 0);
}

#[test]
fn written_files_parse_back() {
    let dir = tmp("parse");
    let cfg = SynthConfig {
        out: dir.path().to_path_buf(),
        frames: 5,
        seed: 21,
        threads: 2,
        val_fraction: 0.4,
        ..SynthConfig::default()
    };
    let report = generate(&cfg).expect("generate");
    assert_eq!((report.frames, report.train, report.val), (5, 3, 2));
    assert!(report.frames_per_second > 0.0);
    let typical = Calib::typical();
    let mut labelled = 0;
    for i in 0..cfg.frames {
        let id = frame_id(i);
        let bytes = std::fs::read(dir.path().join(format!("velodyne/{id}.bin"))).expect("bin");
        let frame = pointcloud::parse(&bytes, 1_000_000).expect("parse bin");
        let sim = simulate_frame(&cfg, i);
        assert_eq!(frame.points.as_ref(), sim.points.as_slice());
        let calib_text =
            std::fs::read_to_string(dir.path().join(format!("calib/{id}.txt"))).expect("calib");
        let calib = Calib::parse(&calib_text).expect("parse calib");
        let p = calib.velo_to_rect([10.0, 1.0, -1.0]);
        let q = typical.velo_to_rect([10.0, 1.0, -1.0]);
        assert!((0..3).all(|k| (p[k] - q[k]).abs() < 1e-6));
        let text =
            std::fs::read_to_string(dir.path().join(format!("label_2/{id}.txt"))).expect("labels");
        let labels = kitti::parse_labels(&text).expect("parse labels");
        for l in labels.iter().filter(|l| l.kind != "DontCare") {
            labelled += 1;
            assert!(kitti::class_map(&l.kind).is_some(), "{}", l.kind);
            assert!(l.occluded <= 2 && (0.0..0.95).contains(&l.truncated));
            let b = kitti::label_to_box(l, &calib);
            // The label matches a simulated object with enough points.
            let o = sim
                .objects
                .iter()
                .find(|o| (o.box3d.x - b.x).abs() < 0.02 && (o.box3d.y - b.y).abs() < 0.02)
                .expect("label matches an object");
            assert_eq!(o.class.name(), l.kind);
            assert!(o.points_on >= cfg.min_points);
            assert!((o.box3d.z - b.z).abs() < 0.03 && (o.box3d.l - b.l).abs() < 0.01);
            assert_eq!(o.occlusion, l.occluded);
        }
    }
    assert!(labelled > 10, "{labelled}");
    let sets =
        |n: &str| std::fs::read_to_string(dir.path().join(format!("ImageSets/{n}.txt"))).expect(n);
    let (train, val) = (sets("train"), sets("val"));
    assert_eq!(train.lines().count() + val.lines().count(), 5);
    assert!(val.lines().all(|v| !train.lines().any(|t| t == v)));
    let ds = kitti::Dataset::open(dir.path(), Some("val")).expect("dataset");
    assert_eq!(ds.ids.len(), 2);
    let json: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("synth.json")).expect("json"),
    )
    .expect("json");
    assert_eq!(json["config"]["seed"], 21);
    assert_eq!(json["lidar"]["beams"], 64);
}

#[test]
fn split_is_deterministic_and_complete() {
    let (t, v) = split(100, 4, 0.2);
    assert_eq!((t.len(), v.len()), (80, 20));
    assert_eq!(split(100, 4, 0.2), (t.clone(), v.clone()));
    let mut all: Vec<usize> = t.iter().chain(&v).copied().collect();
    all.sort_unstable();
    assert_eq!(all, (0..100).collect::<Vec<_>>());
    assert_ne!(split(100, 5, 0.2).1, v);
    assert_eq!(split(3, 1, 0.0).1.len(), 0);
}

#[test]
fn bad_settings_are_rejected() {
    let ok = SynthConfig::default();
    assert!(ok.validate().is_ok());
    for bad in [
        SynthConfig {
            frames: 0,
            ..ok.clone()
        },
        SynthConfig {
            val_fraction: 1.5,
            ..ok.clone()
        },
        SynthConfig {
            azimuth_step_deg: Some(0.0),
            ..ok.clone()
        },
        SynthConfig {
            azimuth_step_deg: Some(f32::NAN),
            ..ok.clone()
        },
        SynthConfig {
            dropout: 1.0,
            ..ok.clone()
        },
        SynthConfig {
            max_range: Some(-1.0),
            ..ok.clone()
        },
    ] {
        assert!(
            matches!(generate(&bad), Err(SynthError::Config(_))),
            "{bad:?}"
        );
    }
}
