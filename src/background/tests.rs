//! Background model on synthetic VLP-16 rotations: a square yard of walls 20 m out, a level
//! ground 2 m below the sensor, open sky above the walls on one side, and boxes as objects.

use super::*;

/// An axis-aligned box: x, y, z ranges (m).
#[derive(Clone, Copy)]
struct Aabb([f32; 2], [f32; 2], [f32; 2]);

/// Distance along the unit ray `d` from the origin to the box, if it is hit in front.
fn hit_box(b: &Aabb, d: [f32; 3]) -> Option<f32> {
    let (mut t0, mut t1) = (0.0f32, f32::INFINITY);
    for (k, s) in [b.0, b.1, b.2].iter().enumerate() {
        if d[k].abs() < 1e-9 {
            if 0.0 < s[0] || 0.0 > s[1] {
                return None;
            }
            continue;
        }
        let (a, c) = (s[0] / d[k], s[1] / d[k]);
        t0 = t0.max(a.min(c));
        t1 = t1.min(a.max(c));
    }
    (t0 <= t1 && t0 > 0.0).then_some(t0)
}

/// Deterministic noise in ±`amp`.
fn noise(seed: &mut u64, amp: f32) -> f32 {
    *seed = seed
        .wrapping_mul(6364136223846793005)
        .wrapping_add(1442695040888963407);
    ((*seed >> 40) as f32 / (1u64 << 24) as f32 * 2.0 - 1.0) * amp
}

/// One rotation: 1800 firings of the 16 lasers; each point tagged with whether it hit an
/// object.
fn rotation(objects: &[Aabb], seed: u64) -> (Vec<SensorPoint>, Vec<bool>) {
    rotation_at(objects, seed, 0.05, 0.2)
}

/// [`rotation`] with the first firing at azimuth `phase` and firings every `step` (degrees).
fn rotation_at(
    objects: &[Aabb],
    seed: u64,
    phase: f32,
    step_deg: f32,
) -> (Vec<SensorPoint>, Vec<bool>) {
    let elev = SensorType::Vlp16.elevations_deg();
    let mut seed = seed.wrapping_add(1);
    let (mut pts, mut on_object) = (Vec::new(), Vec::new());
    for step in 0..(360.0 / step_deg).round() as usize {
        let az = step as f32 * step_deg + phase;
        for (laser, &e) in elev.iter().enumerate() {
            let (w, a) = (e.to_radians(), az.to_radians());
            let d = [w.cos() * a.cos(), -w.cos() * a.sin(), w.sin()];
            // Walls 20 m out (x = ±20, y = ±20), as high as the sky side allows.
            let mut r = f32::INFINITY;
            for (k, s) in [(0, 20.0f32), (0, -20.0), (1, 20.0), (1, -20.0)] {
                if d[k] * s > 0.0 {
                    r = r.min(s / d[k]);
                }
            }
            // Open sky over the walls between azimuth 90° and 180°.
            if e > 4.0 && (90.0..180.0).contains(&az) {
                r = f32::INFINITY;
            }
            if d[2] < 0.0 {
                r = r.min(-2.0 / d[2]);
            }
            let mut hit = false;
            for o in objects {
                if let Some(t) = hit_box(o, d)
                    && t < r
                {
                    r = t;
                    hit = true;
                }
            }
            if !r.is_finite() {
                continue;
            }
            let r = r + noise(&mut seed, 0.03);
            pts.push(SensorPoint {
                x: r * d[0],
                y: r * d[1],
                z: r * d[2],
                intensity: 0.5,
                laser: laser as u8,
                azimuth_deg: az,
                time_us: 0.0,
                return_kind: crate::velodyne::ReturnKind::Strongest,
            });
            on_object.push(hit);
        }
    }
    (pts, on_object)
}

/// A car-sized box 8 m ahead.
const CAR: Aabb = Aabb([7.0, 11.0], [-1.0, 1.0], [-2.0, -0.5]);

fn model(config: BackgroundConfig) -> BackgroundModel {
    BackgroundModel::new(SensorType::Vlp16, config).unwrap()
}

/// Learns `n` rotations of `objects` starting at rotation `start` (10 Hz).
fn learn(m: &mut BackgroundModel, objects: &[Aabb], start: u64, n: u64) {
    for k in start..start + n {
        m.update(&rotation(objects, k).0, k as f64 * 0.1);
    }
}

/// Fractions of (object points labelled foreground, other points labelled background).
fn scores(m: &BackgroundModel, objects: &[Aabb], seed: u64) -> (f64, f64) {
    let (pts, on) = rotation(objects, seed);
    let labels = m.classify(&pts);
    let (mut obj, mut obj_fg, mut rest, mut rest_bg) = (0, 0, 0, 0);
    for (l, &o) in labels.iter().zip(&on) {
        if o {
            obj += 1;
            obj_fg += (*l == Label::Foreground) as usize;
        } else {
            rest += 1;
            rest_bg += (*l == Label::Background) as usize;
        }
    }
    let frac = |a: usize, b: usize| {
        if b == 0 {
            f64::NAN
        } else {
            a as f64 / b as f64
        }
    };
    (frac(obj_fg, obj), frac(rest_bg, rest))
}

#[test]
fn static_scene_is_learned_within_the_learn_rotations() {
    let mut m = model(BackgroundConfig::default());
    learn(&mut m, &[], 0, 9);
    assert_eq!(m.learned_fraction(), 0.0, "learned before 10 rotations");
    let (pts, _) = rotation(&[], 99);
    assert!(m.classify(&pts).iter().all(|l| *l == Label::Unknown));
    learn(&mut m, &[], 9, 1);
    assert_eq!(m.learned_fraction(), 1.0);
    let (_, bg) = scores(&m, &[], 1234);
    assert!(bg > 0.999, "background fraction {bg}");
    assert_eq!(m.rotations(), 10);
    assert!((m.age_s() - 0.9).abs() < 1e-9, "age {}", m.age_s());
    // A wall cell straight ahead (laser 1 at +1°): 20 m / cos 1°.
    let r = m.background_range(1, 0.05).unwrap();
    assert!(
        (r - 20.0 / 1f32.to_radians().cos()).abs() < 0.05,
        "range {r}"
    );
}

#[test]
fn firings_at_other_azimuths_on_grazing_walls_stay_background() {
    let background_at = |neighbour_bins: usize| {
        let mut m = model(BackgroundConfig {
            neighbour_bins,
            ..BackgroundConfig::default()
        });
        // A VLP-16 at 20 Hz fires every 0.4°, once a bin, not at the same azimuths in every
        // rotation; a corridor wall 2 m to the left is seen at grazing angles ahead.
        let corridor = [Aabb([-20.0, 20.0], [2.0, 2.2], [-2.0, 3.0])];
        for k in 0..12 {
            m.update(&rotation_at(&corridor, k, 0.32, 0.4).0, k as f64 * 0.05);
        }
        let (pts, _) = rotation_at(&corridor, 5, 0.02, 0.4);
        let labels = m.classify(&pts);
        labels.iter().filter(|l| **l == Label::Background).count() as f64 / labels.len() as f64
    };
    let (own, with_neighbours) = (background_at(0), background_at(1));
    assert!(own < 0.999, "own cell only: {own}");
    assert!(
        with_neighbours > 0.999,
        "with neighbours: {with_neighbours}"
    );
}

#[test]
fn an_object_in_front_is_foreground() {
    let mut m = model(BackgroundConfig::default());
    learn(&mut m, &[], 0, 12);
    let (fg, bg) = scores(&m, &[CAR], 500);
    assert!(fg > 0.99, "object points foreground: {fg}");
    assert!(bg > 0.999, "other points background: {bg}");
    let mask = m.foreground_mask(&rotation(&[CAR], 501).0);
    assert!(mask.iter().filter(|&&f| f).count() > 50);
}

#[test]
fn traffic_during_learning_does_not_become_background() {
    let mut m = model(BackgroundConfig::default());
    learn(&mut m, &[], 0, 3);
    learn(&mut m, &[CAR], 3, 3);
    learn(&mut m, &[], 6, 6);
    assert_eq!(m.learned_fraction(), 1.0);
    let (fg, bg) = scores(&m, &[CAR], 77);
    assert!(
        fg > 0.99,
        "car points foreground after a car drove by: {fg}"
    );
    assert!(bg > 0.999, "{bg}");
}

#[test]
fn an_object_that_stays_past_the_absorb_time_becomes_background() {
    let config = BackgroundConfig {
        absorb_s: 3.0,
        ..BackgroundConfig::default()
    };
    let mut m = model(config);
    learn(&mut m, &[], 0, 12);
    // Roadworks appear at t = 1.2 s.
    learn(&mut m, &[CAR], 12, 20);
    let (fg, _) = scores(&m, &[CAR], 900);
    assert!(fg > 0.99, "still foreground 2 s after it appeared: {fg}");
    learn(&mut m, &[CAR], 32, 40);
    let (fg, bg) = scores(&m, &[CAR], 901);
    assert!(fg < 0.01, "absorbed after 6 s: {fg} still foreground");
    assert!(bg > 0.999, "{bg}");
    // Absorbed cells hold the nearer range: the wall behind is background as well.
    let (_, bg) = scores(&m, &[], 902);
    assert!(bg > 0.999, "{bg}");
}

#[test]
fn a_parked_car_that_leaves_is_released_to_the_longer_range() {
    let config = BackgroundConfig {
        release_s: 1.0,
        ..BackgroundConfig::default()
    };
    let mut m = model(config);
    // Laser 10 (−5°) straight ahead hits the car's side at 7 m.
    learn(&mut m, &[CAR], 0, 12);
    let r = m.background_range(10, 0.05).unwrap();
    assert!((r - 7.03).abs() < 0.1, "car learned at {r}");
    // A pedestrian between where the car was and the wall is hidden while the car is there.
    let ped = Aabb([13.8, 14.4], [-0.3, 0.3], [-2.0, -0.25]);
    learn(&mut m, &[], 12, 30);
    let r = m.background_range(10, 0.05).unwrap();
    assert!((r - 20.08).abs() < 0.1, "released to the wall: {r}");
    let (fg, bg) = scores(&m, &[ped], 4242);
    assert!(fg > 0.99, "pedestrian where the car was: {fg}");
    assert!(bg > 0.999, "{bg}");
}

#[test]
fn a_car_waiting_less_than_the_absorb_time_stays_foreground() {
    let mut m = model(BackgroundConfig::default());
    learn(&mut m, &[], 0, 12);
    learn(&mut m, &[CAR], 12, 150); // 15 s at a red light
    let (fg, _) = scores(&m, &[CAR], 3);
    assert!(fg > 0.99, "{fg}");
}

#[test]
fn no_return_cells_make_any_return_foreground() {
    let mut m = model(BackgroundConfig::default());
    learn(&mut m, &[], 0, 12);
    // Laser 15 (+15°) at azimuth 135° looks at the sky.
    assert_eq!(m.background_range(15, 135.0), Some(f32::INFINITY));
    // A tall truck body there (above its wheels: returns within the margin of the ground
    // are background by design).
    let truck = Aabb([-8.0, -5.0], [-8.0, -5.0], [-1.5, 3.0]);
    let (fg, bg) = scores(&m, &[truck], 8);
    assert!(fg > 0.99, "{fg}");
    assert!(bg > 0.999, "{bg}");
}

#[test]
fn bad_points_are_unknown_and_counted() {
    let mut m = model(BackgroundConfig::default());
    let (mut pts, _) = rotation(&[], 1);
    let good = pts.len();
    let mut bad = pts[0];
    bad.laser = 200;
    pts.push(bad);
    bad = pts[1];
    bad.x = f32::NAN;
    pts.push(bad);
    bad = pts[2];
    (bad.x, bad.y, bad.z) = (0.0, 0.0, 0.0);
    pts.push(bad);
    bad = pts[3];
    bad.azimuth_deg = f32::INFINITY;
    pts.push(bad);
    let stats = m.update(&pts, f64::NAN);
    assert_eq!((stats.points, stats.ignored), (good, 4));
    assert_eq!(stats.bins_observed, 900);
    learn(&mut m, &[], 1, 12);
    let labels = m.classify(&pts);
    assert!(labels[good..].iter().all(|l| *l == Label::Unknown));
    // Time going backwards does not make the model younger.
    let age = m.age_s();
    m.update(&pts, -100.0);
    assert_eq!(m.age_s(), age);
}

#[test]
fn invalid_settings_are_refused() {
    for bad in [
        BackgroundConfig {
            bins: 0,
            ..Default::default()
        },
        BackgroundConfig {
            learn_rotations: 17,
            ..Default::default()
        },
        BackgroundConfig {
            margin_m: 0.0,
            ..Default::default()
        },
        BackgroundConfig {
            absorb_s: f64::NAN,
            ..Default::default()
        },
        BackgroundConfig {
            stable_fraction: 0.0,
            ..Default::default()
        },
        BackgroundConfig {
            neighbour_bins: 9,
            ..Default::default()
        },
    ] {
        let e = BackgroundModel::new(SensorType::Vlp16, bad).unwrap_err();
        assert!(matches!(e, BackgroundError::Config(_)), "{e}");
    }
}

fn learned_with_car() -> BackgroundModel {
    let mut m = model(BackgroundConfig::default());
    learn(&mut m, &[], 0, 12);
    learn(&mut m, &[CAR], 12, 5);
    m
}

#[test]
fn save_and_load_give_the_same_classification() {
    let m = learned_with_car();
    let dir = std::env::temp_dir().join(format!("cyolo-bg-{}", std::process::id()));
    std::fs::create_dir_all(&dir).unwrap();
    let path = dir.join("state.bin");
    m.save(&path).unwrap();
    let back = BackgroundModel::load(&path, SensorType::Vlp16, *m.config()).unwrap();
    let (pts, _) = rotation(&[CAR], 31);
    assert_eq!(m.classify(&pts), back.classify(&pts));
    assert_eq!(m.to_bytes(), back.to_bytes());
    assert_eq!(back.rotations(), 17);
    assert_eq!(back.learned_fraction(), m.learned_fraction());
    // And it goes on learning exactly as the original would.
    let (mut a, mut b) = (m.clone(), back);
    for k in 17..20 {
        let pts = rotation(&[CAR], k).0;
        a.update(&pts, k as f64 * 0.1);
        b.update(&pts, k as f64 * 0.1);
    }
    assert_eq!(a.to_bytes(), b.to_bytes());
    std::fs::remove_dir_all(&dir).unwrap();
}

#[test]
fn corrupt_or_mismatched_state_is_refused() {
    let m = learned_with_car();
    let bytes = m.to_bytes();
    let cfg = *m.config();
    let load = |b: &[u8], s: SensorType, c: BackgroundConfig| {
        BackgroundModel::from_bytes(b, s, c, "state.bin").unwrap_err()
    };
    let e = load(&bytes, SensorType::Hdl32e, cfg);
    assert!(matches!(e, BackgroundError::Mismatch { .. }), "{e}");
    assert!(e.to_string().contains("vlp-16 with 16 lasers"), "{e}");
    let other_bins = BackgroundConfig { bins: 1800, ..cfg };
    let e = load(&bytes, SensorType::Vlp16, other_bins);
    assert!(e.to_string().contains("1800 bins"), "{e}");

    let mut flipped = bytes.clone();
    let mid = flipped.len() / 2;
    flipped[mid] ^= 0x40;
    let e = load(&flipped, SensorType::Vlp16, cfg);
    assert!(e.to_string().contains("checksum"), "{e}");

    let e = load(&bytes[..bytes.len() - 100], SensorType::Vlp16, cfg);
    assert!(matches!(e, BackgroundError::Corrupt { .. }), "{e}");
    let e = load(&bytes[..10], SensorType::Vlp16, cfg);
    assert!(matches!(e, BackgroundError::Corrupt { .. }), "{e}");

    let e = load(b"{\"json\": true}", SensorType::Vlp16, cfg);
    assert!(matches!(e, BackgroundError::NotAStateFile(_)), "{e}");
    let e = load(&[], SensorType::Vlp16, cfg);
    assert!(matches!(e, BackgroundError::NotAStateFile(_)), "{e}");

    let mut v2 = bytes.clone();
    v2[8..12].copy_from_slice(&2u32.to_le_bytes());
    let e = load(&v2, SensorType::Vlp16, cfg);
    assert!(
        matches!(e, BackgroundError::Version { found: 2, .. }),
        "{e}"
    );

    // A NaN range with a checksum made to match is still refused.
    let mut nan = bytes[..bytes.len() - 8].to_vec();
    let first_cell = 8 + 4 + 1 + 6 + 12 + 24;
    nan[first_cell..first_cell + 4].copy_from_slice(&f32::NAN.to_le_bytes());
    let sum = super::state::fnv1a(&nan);
    nan.extend_from_slice(&sum.to_le_bytes());
    let e = load(&nan, SensorType::Vlp16, cfg);
    assert!(e.to_string().contains("impossible"), "{e}");

    let e = BackgroundModel::load(
        std::path::Path::new("/nonexistent/bg.state"),
        SensorType::Vlp16,
        cfg,
    )
    .unwrap_err();
    assert!(e.to_string().contains("/nonexistent/bg.state"), "{e}");
}
