//! Tests of the ray caster: a box's front face at the right distance, flat ground on the
//! road, a near car hiding the one behind, foliage letting some rays through.

use super::*;
use crate::synth::world::{Footprint, Ground, Prim};
use rand::SeedableRng;

fn flat() -> Ground {
    Ground {
        lines: vec![(1.75, true)],
        asphalt: 0.2,
        ..Ground::flat((-7.0, 7.0))
    }
}

fn quiet() -> LidarSpec {
    let mut s = LidarSpec::hdl64e(0.2, 120.0, 0.0, 0.0);
    s.min_range = 0.5;
    s
}

fn car(cx: f32, cy: f32, owner: u16) -> Prim {
    Prim {
        foot: Footprint::Rect {
            cx,
            cy,
            hl: 2.0,
            hw: 0.8,
            yaw: 0.0,
        },
        zmin: -1.73,
        zmax: -0.2,
        material: Material::Paint(0.5),
        owner: Owner::Object(owner),
        porosity: 0.0,
    }
}

#[test]
fn slab_hits_front_face_at_the_right_distance() {
    let foot = Footprint::Rect {
        cx: 10.0,
        cy: 0.0,
        hl: 2.0,
        hw: 1.0,
        yaw: 0.3,
    };
    let (s0, s1, face) = span_2d(&foot, 1.0, 0.0).unwrap();
    // Rotated rectangle: the +x ray enters through the rear face or a side.
    assert!(s0 > 7.5 && s0 < 9.0 && s1 > 11.0 && s1 < 12.5, "{s0} {s1}");
    assert!(matches!(face, Face::Side { .. }));
    let axis_aligned = Footprint::Rect {
        cx: 10.0,
        cy: 0.0,
        hl: 2.0,
        hw: 1.0,
        yaw: 0.0,
    };
    let (s0, s1, face) = span_2d(&axis_aligned, 1.0, 0.0).unwrap();
    assert!((s0 - 8.0).abs() < 1e-5 && (s1 - 12.0).abs() < 1e-5);
    assert_eq!(
        face,
        Face::Side {
            nx: -1.0,
            ny: 0.0,
            axis: 0
        }
    );
    assert!(span_2d(&axis_aligned, 0.0, 1.0).is_none());
    let circle = Footprint::Circle {
        cx: 0.0,
        cy: 5.0,
        r: 0.5,
    };
    let (s0, s1, _) = span_2d(&circle, 0.0, 1.0).unwrap();
    assert!((s0 - 4.5).abs() < 1e-5 && (s1 - 5.5).abs() < 1e-5);
}

#[test]
fn flat_ground_points_lie_on_the_road() {
    let world = World {
        ground: flat(),
        prims: vec![],
        objects: 0,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(1);
    let scan = scan(&quiet(), &world, &mut rng);
    assert!(!scan.points.is_empty());
    for p in &scan.points {
        assert!((p.z + 1.73).abs() < 1e-3, "{p:?}");
        assert!((0.0..=1.0).contains(&p.r));
        let r = (p.x * p.x + p.y * p.y + p.z * p.z).sqrt();
        assert!(r <= 120.0 + 1e-3);
    }
}

#[test]
fn a_car_in_front_hides_the_one_behind() {
    let world = World {
        ground: flat(),
        prims: vec![car(10.0, 0.0, 0), car(16.0, 0.0, 1)],
        objects: 2,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(2);
    let scan = scan(&quiet(), &world, &mut rng);
    let (front, back) = (scan.objects[0], scan.objects[1]);
    assert!(front.points > 50 && front.blocked == 0, "{front:?}");
    assert!(back.blocked_fraction() > 0.9, "{back:?}");
    assert!(back.points < front.points / 10, "{back:?}");
    // Every point of the front car is on its surface.
    let on_front = scan
        .points
        .iter()
        .filter(|p| p.x > 7.99 && p.x < 12.01 && p.y.abs() < 0.81 && p.z > -1.7305)
        .count();
    assert!(on_front as u32 == front.points, "{on_front} {front:?}");
}

#[test]
fn porous_foliage_lets_some_rays_through() {
    let mut hedge = car(10.0, 0.0, 0);
    hedge.material = Material::Foliage(0.2);
    hedge.porosity = 0.5;
    hedge.owner = Owner::Static;
    let world = World {
        ground: flat(),
        prims: vec![hedge, car(16.0, 0.0, 0)],
        objects: 1,
    };
    let mut rng = ChaCha8Rng::seed_from_u64(3);
    let o = scan(&quiet(), &world, &mut rng).objects[0];
    let f = o.blocked_fraction();
    assert!(f > 0.3 && f < 0.7, "{o:?}");
}
