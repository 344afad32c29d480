//! Tests of the street around the road users and of the sensor models: every structure
//! returns points where it stands and nowhere else, glass drops most returns, the
//! elevation tables, the cambered road, no background overlapping a labelled box, no
//! label on parked bicycles, bins and containers, and density varying between scenes.

use super::furniture::{self, BoxKind};
use super::lidar::scan;
use super::scene::{Kind, LocalFrame, Part, foot_rect};
use super::street::{self, Lot, Style};
use super::world::{Footprint, Ground, Material, Owner, Prim, World};
use super::*;
use crate::geometry::intersection_area;
use std::collections::HashSet;

/// A noiseless sensor that keeps every return it can.
fn quiet(sensor: SensorType) -> LidarSpec {
    LidarSpec {
        min_range: 0.5,
        ..LidarSpec::new(sensor, 0.2, 120.0, 0.0, 0.0)
    }
}

fn world_of(ground: Ground, parts: &[Part]) -> World {
    World {
        ground,
        prims: parts.iter().map(|(_, p)| *p).collect(),
        objects: 0,
    }
}

/// True when (x, y, z) lies inside `p` grown by `eps`.
fn inside(p: &Prim, (x, y, z): (f32, f32, f32), eps: f32) -> bool {
    if z < p.zmin - eps || z > p.zmax + eps {
        return false;
    }
    match p.foot {
        Footprint::Rect {
            cx,
            cy,
            hl,
            hw,
            yaw,
        } => {
            let (s, c) = yaw.sin_cos();
            let (dx, dy) = (x - cx, y - cy);
            (c * dx + s * dy).abs() <= hl + eps && (-s * dx + c * dy).abs() <= hw + eps
        }
        Footprint::Circle { cx, cy, r } => (x - cx).hypot(y - cy) <= r + eps,
    }
}

/// Every builder once, in front of the sensor on the right of a flat road.
fn specimens(g: &Ground, rng: &mut ChaCha8Rng) -> Vec<(&'static str, Vec<Part>)> {
    let lot = Lot {
        u0: 6.0,
        len: 14.0,
        v: -6.0,
        side: -1.0,
    };
    let kerb = Lot { v: -3.0, ..lot };
    let at = |u: f32, v: f32, yaw: f32| LocalFrame::new(g, (u, v), yaw);
    let spot = at(10.0, -4.0, 0.0);
    let mut out = vec![
        (
            "pavement",
            street::pavement(g, rng, &kerb, 3.0, 0.13, false),
        ),
        (
            "dropped kerb",
            street::pavement(g, rng, &kerb, 3.0, 0.13, true),
        ),
        ("wall", street::wall(g, rng, &lot)),
        ("hedge", street::hedge(g, rng, &lot)),
        ("tree", furniture::tree(&spot, rng, 1.0)),
        ("bush", furniture::bush(&spot, rng, 1.2)),
        ("lamp", furniture::lamp(&spot, rng)),
        ("sign", furniture::sign(&at(10.0, -4.0, 0.0), rng)),
        ("bollard", furniture::bollard(&spot, rng)),
        ("bicycle", furniture::bicycle(&spot, rng)),
        ("bike stand", furniture::bike_stand(&spot)),
        ("bin", furniture::bin(&spot, rng)),
        ("fixture", furniture::fixture(&spot, rng)),
        ("shelter", furniture::shelter(&at(10.0, -4.5, 0.0), rng)),
    ];
    for k in 0..6 {
        out.push((
            "fence",
            street::fence(
                g,
                rng,
                &Lot {
                    u0: 6.0 + k as f32,
                    ..lot
                },
            ),
        ));
    }
    for style in [Style::City, Style::House, Style::Warehouse] {
        for k in 0..3 {
            let lot = Lot {
                u0: 4.0 + 3.0 * k as f32,
                ..lot
            };
            let parts = street::building(g, rng, &lot, style).concat();
            out.push(("building", parts));
        }
    }
    for kind in [
        BoxKind::Skip,
        BoxKind::Dumpster,
        BoxKind::Shipping,
        BoxKind::Kiosk,
        BoxKind::Toilet,
    ] {
        out.push((
            "container",
            furniture::container(&at(14.0, -5.0, 0.0), rng, kind),
        ));
    }
    out
}

#[test]
fn every_structure_returns_points_where_it_stands_and_nowhere_else() {
    let g = Ground::flat((-3.0, 3.0));
    let mut rng = ChaCha8Rng::seed_from_u64(40);
    for (name, parts) in specimens(&g, &mut rng) {
        let world = world_of(g.clone(), &parts);
        let s = scan(&quiet(SensorType::Hdl64e), &world, &mut rng);
        let mut on = 0;
        for p in &s.points {
            if p.z < -1.73 + 0.01 {
                continue; // the road
            }
            let hit = world.prims.iter().any(|q| inside(q, (p.x, p.y, p.z), 0.01));
            assert!(hit, "{name}: stray point {p:?}");
            on += 1;
        }
        assert!(on >= 15, "{name}: only {on} points on it");
    }
}

#[test]
fn glass_drops_most_returns() {
    let g = Ground::flat((-3.0, 3.0));
    let pane = |material, porosity| Prim {
        foot: Footprint::Rect {
            cx: 10.0,
            cy: 2.0,
            hl: 0.02,
            hw: 2.0,
            yaw: 0.0,
        },
        zmin: -1.0,
        zmax: 1.0,
        material,
        owner: Owner::Static,
        porosity,
    };
    let count = |p: Prim, seed: u64| {
        let world = World {
            ground: g.clone(),
            prims: vec![p],
            objects: 0,
        };
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let s = scan(&quiet(SensorType::Hdl64e), &world, &mut rng);
        s.points
            .iter()
            .filter(|q| inside(&p, (q.x, q.y, q.z), 0.01))
            .count()
    };
    let solid = count(pane(Material::Facade(0.4), 0.0), 1);
    let glass = count(pane(Material::Glass, 0.3), 1);
    assert!(solid > 500, "{solid}");
    assert!(glass * 4 < solid, "glass {glass} of {solid}");
    // Those that come back are weak.
    let world = World {
        ground: g.clone(),
        prims: vec![pane(Material::Glass, 0.3)],
        objects: 0,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let s = scan(&quiet(SensorType::Hdl64e), &world, &mut rng);
    let on: Vec<_> = s
        .points
        .iter()
        .filter(|q| q.x > 9.9 && q.x < 10.1)
        .collect();
    assert!(!on.is_empty());
    let mean = on.iter().map(|q| q.r).sum::<f32>() / on.len() as f32;
    assert!(mean < 0.15, "mean glass reflectance {mean}");
}

#[test]
fn windows_in_a_facade_swallow_returns() {
    // Points on window glass are few against the solid wall around them.
    let g = Ground::flat((-3.0, 3.0));
    let mut rng = ChaCha8Rng::seed_from_u64(8);
    let lot = Lot {
        u0: 5.0,
        len: 20.0,
        v: -5.0,
        side: -1.0,
    };
    let parts = street::building(&g, &mut rng, &lot, Style::City).concat();
    let world = world_of(g, &parts);
    let s = scan(&quiet(SensorType::Hdl64e), &world, &mut rng);
    let on = |kind: Kind| {
        s.points
            .iter()
            .filter(|p| {
                parts.iter().any(|(k, q)| {
                    *k == kind && q.material == Material::Glass && inside(q, (p.x, p.y, p.z), 0.005)
                })
            })
            .count()
    };
    let glass_area: f32 = parts
        .iter()
        .filter(|(k, q)| *k == Kind::Window && q.material == Material::Glass)
        .map(|(_, q)| foot_rect(&q.foot).l.max(foot_rect(&q.foot).w) * (q.zmax - q.zmin))
        .sum();
    assert!(glass_area > 5.0, "{glass_area} m² of glass");
    let facade = s
        .points
        .iter()
        .filter(|p| p.y < -4.9 && p.y > -5.5 && p.z > -1.6)
        .count();
    assert!(
        on(Kind::Window) * 5 < facade,
        "{} on glass, {facade} on the face",
        on(Kind::Window)
    );
}

#[test]
fn each_sensor_gives_the_simulator_its_beam_table() {
    // The tables themselves are the decoder's (velodyne::sensor's tests).
    for sensor in SensorType::ALL {
        let spec = LidarSpec::new(sensor, sensor.azimuth_step_deg(), 100.0, 0.0, 0.0);
        assert_eq!(
            spec.elevations_deg,
            sensor.beam_elevations_deg(),
            "{sensor}"
        );
        assert_eq!(spec.elevations_deg.len(), sensor.num_lasers(), "{sensor}");
    }
    assert_eq!(DEFAULT_AZIMUTH_STEP_DEG, 0.17);
}

#[test]
fn each_sensor_scans_its_own_rings_and_stays_deterministic() {
    let world = World {
        ground: Ground::flat((-5.0, 5.0)),
        prims: vec![],
        objects: 0,
    };
    for sensor in SensorType::ALL {
        let mut rng = ChaCha8Rng::seed_from_u64(4);
        let s = scan(&quiet(sensor), &world, &mut rng);
        // Every point's elevation is one of the sensor's.
        let table = sensor.beam_elevations_deg();
        let mut seen = HashSet::new();
        for p in &s.points {
            let el = p.z.atan2(p.x.hypot(p.y)).to_degrees();
            let k = (0..table.len())
                .min_by(|&a, &b| (table[a] - el).abs().total_cmp(&(table[b] - el).abs()))
                .unwrap_or(0);
            assert!((table[k] - el).abs() < 0.01, "{sensor}: {el}");
            seen.insert(k);
        }
        // The downward lasers whose rings fall inside 120 m all return.
        let down = table.iter().filter(|e| **e < -0.9).count();
        assert!(
            seen.len() >= down,
            "{sensor}: {} rings of {down}",
            seen.len()
        );
        let cfg = SynthConfig {
            sensor,
            seed: 5,
            ..SynthConfig::default()
        };
        let (a, b) = (simulate_frame(&cfg, 2), simulate_frame(&cfg, 2));
        assert_eq!(a, b, "{sensor}");
    }
    let cfg = |sensor| SynthConfig {
        sensor,
        ..SynthConfig::default()
    };
    let sparse = simulate_frame(&cfg(SensorType::Vlp16), 0).points.len();
    let dense = simulate_frame(&cfg(SensorType::Hdl64e), 0).points.len();
    assert!(sparse * 3 < dense, "VLP-16 {sparse}, HDL-64E {dense}");
}

#[test]
fn cambered_road_points_lie_on_the_surface() {
    let g = Ground {
        camber: 0.025,
        crown: 1.5,
        grade_curve: 1.5e-4,
        gx: 0.01,
        ..Ground::flat((-6.0, 9.0))
    };
    assert!(g.relief(0.0, 0.0).abs() < 1e-6);
    assert!(g.height(0.0, -6.0) < g.height(0.0, 1.5));
    let world = World {
        ground: g.clone(),
        prims: vec![],
        objects: 0,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(6);
    let s = scan(&quiet(SensorType::Hdl64e), &world, &mut rng);
    for p in s.points.iter().filter(|p| p.x.hypot(p.y) < 15.0) {
        assert!(
            (p.z - g.height(p.x, p.y)).abs() < 0.02,
            "{p:?} vs {}",
            g.height(p.x, p.y)
        );
    }
}

/// True when a background prism overlaps a labelled box (BEV area and height).
fn overlaps(p: &Prim, b: &crate::geometry::Box3d) -> bool {
    let bottom = b.z - b.h / 2.0;
    let z_apart = p.zmax <= bottom + 0.02 || p.zmin >= bottom + b.h - 0.02;
    !z_apart && intersection_area(&foot_rect(&p.foot), &b.bev()) > 1e-4
}

#[test]
fn no_background_overlaps_a_labelled_box_and_clutter_carries_no_label() {
    let mut kinds = HashSet::new();
    let mut sizes = Vec::new();
    let mut unlabelled = 0;
    for seed in 0..30 {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let sc = sample_with(&mut rng, 1.73, Traffic::STREET);
        assert_eq!(sc.kinds.len(), sc.world.prims.len());
        sizes.push(sc.world.prims.len());
        for (k, p) in sc.kinds.iter().zip(&sc.world.prims) {
            kinds.insert(*k);
            // Only road users own prims, and every road user's prim is its own.
            assert_eq!(
                *k == Kind::Object,
                matches!(p.owner, Owner::Object(_)),
                "{k:?}"
            );
            if k.is_surface() {
                continue;
            }
            for o in &sc.objects {
                assert!(
                    !overlaps(p, &o.box3d),
                    "seed {seed}: {k:?} {p:?} overlaps {o:?}"
                );
            }
            if matches!(k, Kind::Bicycle | Kind::Bin | Kind::Container) {
                unlabelled += 1;
            }
        }
    }
    assert!(
        unlabelled > 100,
        "{unlabelled} prims of parked bicycles, bins, containers"
    );
    for k in [
        Kind::Pavement,
        Kind::Kerb,
        Kind::Ramp,
        Kind::Facade,
        Kind::Window,
        Kind::Door,
        Kind::Pillar,
        Kind::Balcony,
        Kind::Awning,
        Kind::Fence,
        Kind::Wall,
        Kind::Hedge,
        Kind::Tree,
        Kind::Pole,
        Kind::Sign,
        Kind::Bicycle,
        Kind::Bin,
        Kind::Container,
        Kind::Shelter,
    ] {
        assert!(kinds.contains(&k), "no {k:?} in 30 scenes");
    }
    // Some streets are open, some crowded.
    let (lo, hi) = (sizes.iter().min().copied(), sizes.iter().max().copied());
    let (lo, hi) = (lo.unwrap_or(0), hi.unwrap_or(0));
    assert!(hi > 4 * lo.max(1), "prims per scene from {lo} to {hi}");
}

#[test]
fn parked_bicycles_and_bins_are_not_labelled() {
    // A scene's labels are its road users only: the written label lines match objects,
    // and no labelled box sits on a parked bicycle, bin or container.
    let cfg = SynthConfig {
        seed: 12,
        ..SynthConfig::default()
    };
    for i in 0..4 {
        let mut rng = frame_rng(cfg.seed, i);
        let sc = sample_with(&mut rng, cfg.sensor_height, Traffic::STREET);
        let frame = simulate_frame(&cfg, i);
        assert_eq!(frame.objects.len(), sc.objects.len());
        for (k, p) in sc.kinds.iter().zip(&sc.world.prims) {
            if matches!(k, Kind::Bicycle | Kind::Bin | Kind::Container) {
                let (x, y, _) = p.foot.centre_radius();
                for o in &frame.objects {
                    let r = o.box3d.bev();
                    let probe = crate::geometry::RotRect {
                        x,
                        y,
                        l: 0.05,
                        w: 0.05,
                        yaw: 0.0,
                    };
                    assert!(intersection_area(&probe, &r) <= 0.0, "{k:?} under {o:?}");
                }
            }
        }
        let calib = crate::kitti::Calib::typical();
        let (labels, _) = writer::frame_labels(&frame, &calib, cfg.min_points, false);
        for class in SimClass::ALL {
            let labelled = labels.iter().filter(|l| l.kind == class.name()).count();
            let there = frame.objects.iter().filter(|o| o.class == class).count();
            assert!(
                labelled <= there,
                "{class}: {labelled} labels, {there} objects"
            );
        }
    }
}
