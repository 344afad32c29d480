//! Clusters of synthetic points: boxes seen from the sensor at the origin, on a level ground
//! 1.73 m below it.

use super::*;
use std::f32::consts::PI;

const GROUND: f32 = -1.73;

/// The points a sensor at the origin sees of a box (`x, y, l, w, h, yaw`) standing on the
/// ground: the sides that face it, every 5 cm along and 10 cm up; with `roof`, its filled top
/// as well (a sensor on a pole sees it).
fn box_points(x: f32, y: f32, l: f32, w: f32, h: f32, yaw: f32, roof: bool) -> Vec<[f32; 3]> {
    let (s, c) = yaw.sin_cos();
    let world = |u: f32, v: f32| [x + u * c - v * s, y + u * s + v * c];
    let mut out = Vec::new();
    // Sides: (centre along, centre across, half-extent, along-axis is u?).
    for (cu, cv, normal) in [
        (l / 2.0, 0.0, [c, s]),
        (-l / 2.0, 0.0, [-c, -s]),
        (0.0, w / 2.0, [-s, c]),
        (0.0, -w / 2.0, [s, -c]),
    ] {
        let centre = world(cu, cv);
        if normal[0] * -centre[0] + normal[1] * -centre[1] <= 0.0 {
            continue;
        }
        let half = if cu != 0.0 { w / 2.0 } else { l / 2.0 };
        let steps = (2.0 * half / 0.05) as i32;
        for k in 0..=steps {
            let t = -half + k as f32 * 0.05;
            let p = if cu != 0.0 {
                world(cu, t)
            } else {
                world(t, cv)
            };
            let mut z = GROUND + 0.05;
            while z <= GROUND + h + 1e-4 {
                out.push([p[0], p[1], z]);
                z += 0.1;
            }
        }
    }
    if roof {
        for i in 0..=(l / 0.1) as i32 {
            for j in 0..=(w / 0.1) as i32 {
                let p = world(-l / 2.0 + i as f32 * 0.1, -w / 2.0 + j as f32 * 0.1);
                out.push([p[0], p[1], GROUND + h]);
            }
        }
    }
    out
}

/// The front half of an upright cylinder of radius `r` (a pedestrian).
fn person(x: f32, y: f32, r: f32, h: f32) -> Vec<[f32; 3]> {
    let facing = (-y).atan2(-x);
    let mut out = Vec::new();
    for k in -6..=6 {
        let a = facing + k as f32 * PI / 12.0;
        let (px, py) = (x + r * a.cos(), y + r * a.sin());
        let mut z = GROUND + 0.05;
        while z <= GROUND + h + 1e-4 {
            out.push([px, py, z]);
            z += 0.1;
        }
    }
    out
}

/// Ground returns in a square around the origin, with ±2 cm of ripple.
fn ground(half: f32) -> Vec<[f32; 3]> {
    let mut out = Vec::new();
    let n = (half / 0.25) as i32;
    for i in -n..=n {
        for j in -n..=n {
            let ripple = 0.02 * ((i * 7 + j * 3) as f32).sin();
            out.push([i as f32 * 0.25, j as f32 * 0.25, GROUND + ripple]);
        }
    }
    out
}

/// Angle between two box headings, degrees, modulo a half turn.
fn yaw_error_deg(a: f32, b: f32) -> f32 {
    fit::half_turn(a - b).abs().to_degrees()
}

/// A car 11 m out whose corner faces the sensor (an "L"), a pedestrian, and the ground.
fn scene() -> Vec<[f32; 3]> {
    let mut pts = ground(20.0);
    pts.extend(box_points(
        10.0,
        5.0,
        4.2,
        1.8,
        1.5,
        70f32.to_radians(),
        false,
    ));
    pts.extend(person(-6.0, -8.0, 0.3, 1.75));
    pts
}

#[test]
fn two_separate_objects_give_two_clusters_with_their_boxes() {
    let out = extract(&scene(), &ClusterConfig::default()).unwrap();
    assert_eq!(out.len(), 2, "{out:#?}");
    let car = out.iter().find(|o| o.detection.box3d.x > 0.0).unwrap();
    let b = car.detection.box3d;
    assert_eq!(car.detection.class, "Car", "{b:?}");
    assert_eq!(car.source, Source::Cluster);
    assert!((b.x - 10.0).abs() < 0.1 && (b.y - 5.0).abs() < 0.1, "{b:?}");
    assert!((b.l - 4.2).abs() < 0.1 && (b.w - 1.8).abs() < 0.1, "{b:?}");
    assert!((b.h - 1.5).abs() < 0.1, "{b:?}");
    assert!((b.z - (GROUND + 0.75)).abs() < 0.1, "{b:?}");
    let err = yaw_error_deg(b.yaw, 70f32.to_radians());
    assert!(err < 5.0, "yaw {} off by {err}°", b.yaw.to_degrees());

    let ped = out.iter().find(|o| o.detection.box3d.x < 0.0).unwrap();
    assert_eq!(ped.detection.class, "Pedestrian", "{ped:?}");
    let p = ped.detection.box3d;
    assert!((p.x + 6.0).abs() < 0.4 && (p.y + 8.0).abs() < 0.4, "{p:?}");
    assert!(p.l <= 0.7 && (p.h - 1.75).abs() < 0.1, "{p:?}");
    // Largest first.
    assert!(out[0].points >= out[1].points);
}

#[test]
fn a_car_seen_from_a_pole_is_fitted_by_its_roof_and_sides() {
    for yaw_deg in [-50.0f32, 0.0, 12.0, 89.0] {
        let yaw = yaw_deg.to_radians();
        let mut pts = ground(5.0);
        pts.extend(box_points(-12.0, 3.0, 4.5, 1.9, 1.6, yaw, true));
        let out = extract(&pts, &ClusterConfig::default()).unwrap();
        assert_eq!(out.len(), 1, "{out:?}");
        let b = out[0].detection.box3d;
        assert!(yaw_error_deg(b.yaw, yaw) < 5.0, "{yaw_deg}°: got {b:?}");
        assert!(
            (b.l - 4.5).abs() < 0.15 && (b.w - 1.9).abs() < 0.15,
            "{b:?}"
        );
        assert_eq!(out[0].detection.class, "Car");
    }
}

#[test]
fn sizes_give_classes() {
    let rules = SizeRules::default();
    assert_eq!(rules.classify(0.6, 0.5, 1.7), "Pedestrian");
    assert_eq!(rules.classify(1.8, 0.6, 1.7), "Cyclist");
    assert_eq!(rules.classify(4.0, 1.7, 1.5), "Car");
    assert_eq!(rules.classify(4.0, 0.2, 1.5), "Car");
    assert_eq!(rules.classify(12.0, 2.5, 3.5), UNKNOWN);
    assert_eq!(rules.classify(0.5, 0.5, 0.4), UNKNOWN);
    // A cyclist-sized cluster in the point cloud.
    let mut pts = ground(3.0);
    pts.extend(box_points(6.0, -2.0, 1.8, 0.6, 1.7, 0.3, false));
    let out = extract(&pts, &ClusterConfig::default()).unwrap();
    assert_eq!(out.len(), 1);
    assert_eq!(out[0].detection.class, "Cyclist", "{:?}", out[0]);
}

#[test]
fn a_cluster_inside_a_detection_is_dropped() {
    let out = extract(&scene(), &ClusterConfig::default()).unwrap();
    let det = |x: f32, y: f32, yaw: f32| {
        Detection3d::from_box3d(
            "Car".into(),
            0.9,
            &Box3d {
                x,
                y,
                z: -1.0,
                l: 3.9,
                w: 1.6,
                h: 1.5,
                yaw,
            },
        )
    };
    // The network found the car, a little off.
    let kept = drop_explained(out.clone(), &[det(10.2, 5.1, 1.25)], 0.3);
    assert_eq!(kept.len(), 1);
    assert_eq!(kept[0].detection.class, "Pedestrian");
    // A detection elsewhere explains nothing.
    let kept = drop_explained(out.clone(), &[det(20.0, -5.0, 0.0)], 0.3);
    assert_eq!(kept, out);
    assert_eq!(drop_explained(out.clone(), &[], 0.3), out);
}

#[test]
fn nothing_in_nothing_out() {
    let cfg = ClusterConfig::default();
    assert!(extract(&[], &cfg).unwrap().is_empty());
    assert!(extract(&ground(10.0), &cfg).unwrap().is_empty());
    // Too few points, too high (a gantry) or not finite.
    let few = vec![[5.0, 5.0, 0.0], [5.05, 5.0, 0.0], [5.0, 5.05, 0.0]];
    assert!(extract(&few, &cfg).unwrap().is_empty());
    let high: Vec<[f32; 3]> = (0..50).map(|i| [i as f32 * 0.1, 0.0, 4.0]).collect();
    assert!(extract(&high, &cfg).unwrap().is_empty());
    let bad = vec![[f32::NAN, 0.0, 0.0]; 20];
    assert!(extract(&bad, &cfg).unwrap().is_empty());
    let huge = vec![[1e30, 1e30, 0.0]; 20];
    assert!(extract(&huge, &cfg).unwrap().is_empty());
    assert!(fit::fit_rect(&[]).is_none());
}

#[test]
fn a_fitted_ground_plane_works_like_the_level() {
    let plane = GroundPlane {
        normal: [0.0, 0.0, 1.0],
        d: 1.73,
        inliers: 0,
        points: 0,
    };
    let cfg = ClusterConfig {
        ground: Ground::Plane(plane),
        ..ClusterConfig::default()
    };
    let a = extract(&scene(), &cfg).unwrap();
    let b = extract(&scene(), &ClusterConfig::default()).unwrap();
    assert_eq!(a.len(), 2);
    for (a, b) in a.iter().zip(&b) {
        assert_eq!(a.detection.class, b.detection.class);
        assert!((a.detection.box3d.h - b.detection.box3d.h).abs() < 1e-4);
    }
}

#[test]
fn invalid_settings_are_refused() {
    for cfg in [
        ClusterConfig {
            cell_m: 0.0,
            ..Default::default()
        },
        ClusterConfig {
            min_points: 0,
            ..Default::default()
        },
        ClusterConfig {
            min_height_m: 5.0,
            ..Default::default()
        },
    ] {
        assert!(extract(&scene(), &cfg).is_err());
    }
}

#[test]
fn objects_serialise_with_their_source() {
    let out = extract(&scene(), &ClusterConfig::default()).unwrap();
    let json = serde_json::to_value(&out[0]).unwrap();
    assert_eq!(json["source"], "cluster");
    assert_eq!(json["class"], "Car");
    assert!(json["yaw"].is_number() && json["points"].as_u64().unwrap() > 100);
}

/// Two arcs of a far car (two rings across its roof, 1 m apart along the range) are two
/// fragments with touching cells only, and one car-sized cluster linked by range; near the
/// sensor the same gap is not bridged.
#[test]
fn range_adaptive_linking_joins_a_far_cars_arcs() {
    let arcs = |x: f32| -> Vec<[f32; 3]> {
        let mut out = Vec::new();
        for ring in [0.0f32, 1.0] {
            for k in 0..=36 {
                out.push([x + ring, -0.9 + k as f32 * 0.05, GROUND + 1.4]);
            }
        }
        out
    };
    let plain = ClusterConfig::default();
    let linked = ClusterConfig {
        link_per_m: 0.04,
        ..ClusterConfig::default()
    };
    // At 30 m the link reaches 1.2 m: the 0.7 m between the arcs' cells is bridged.
    assert_eq!(extract(&arcs(30.0), &plain).unwrap().len(), 2);
    let one = extract(&arcs(30.0), &linked).unwrap();
    assert_eq!(one.len(), 1, "{one:?}");
    assert_eq!(one[0].points, 74);
    // At 10 m it reaches 0.4 m: still two.
    assert_eq!(extract(&arcs(10.0), &linked).unwrap().len(), 2);
    // Never more than MAX_LINK_M, however far.
    let mut wide = arcs(150.0);
    for p in wide.iter_mut().skip(37) {
        p[0] += 2.0;
    }
    assert_eq!(extract(&wide, &linked).unwrap().len(), 2);
    let bad = ClusterConfig {
        link_per_m: 0.5,
        ..ClusterConfig::default()
    };
    assert!(extract(&arcs(30.0), &bad).is_err());
}
