//! Scene sampling: a straight road with lanes, kerbs and pavements, background
//! (buildings, walls, hedges, trees, poles) and the labelled road users (cars, vans,
//! pedestrians, cyclists) with KITTI's size statistics, none overlapping.
//!
//! Everything is built from vertical prisms ([`Prim`]) for the ray caster. Objects stand
//! on the road surface; vehicles follow the lanes (yaw near the road heading or its
//! opposite, with jitter), some parked at the roadside; most objects are ahead of the
//! sensor, inside the front camera's view.

use super::SimClass;
use super::shapes::shape;
use super::world::{Footprint, Ground, Material, Owner, Prim, World};
use crate::geometry::{Box3d, RotRect, intersection_area};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::f32::consts::PI;

/// A labelled road user of a scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneObject {
    /// Its class.
    pub class: SimClass,
    /// Its label box (LiDAR frame, centre).
    pub box3d: Box3d,
}

/// A sampled scene: the world to scan and its labelled objects (object `i` owns the
/// prims with `Owner::Object(i)`).
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Ground and prims.
    pub world: World,
    /// The labelled objects.
    pub objects: Vec<SceneObject>,
}

/// Size statistics (mean, standard deviation) of a class: height, width, length.
fn size_stats(class: SimClass) -> [(f32, f32); 3] {
    match class {
        SimClass::Car => [(1.53, 0.14), (1.63, 0.10), (3.88, 0.43)],
        SimClass::Van => [(2.2, 0.15), (1.9, 0.10), (5.1, 0.4)],
        SimClass::Pedestrian => [(1.76, 0.11), (0.66, 0.14), (0.84, 0.23)],
        SimClass::Cyclist => [(1.74, 0.09), (0.6, 0.12), (1.76, 0.18)],
    }
}

/// A normal sample clamped to mean ± 2.5 σ (and at least `floor`).
fn gauss(rng: &mut ChaCha8Rng, mean: f32, sd: f32, floor: f32) -> f32 {
    let v = Normal::new(mean, sd).map_or(mean, |n| n.sample(rng));
    v.clamp(mean - 2.5 * sd, mean + 2.5 * sd).max(floor)
}

/// Samples (h, w, l) for a class.
pub fn sample_size(rng: &mut ChaCha8Rng, class: SimClass) -> (f32, f32, f32) {
    let [h, w, l] = size_stats(class);
    (
        gauss(rng, h.0, h.1, 0.5),
        gauss(rng, w.0, w.1, 0.3),
        gauss(rng, l.0, l.1, 0.3),
    )
}

/// Builder of one scene: the world so far plus the occupied BEV footprints.
pub struct SceneBuilder {
    world: World,
    objects: Vec<SceneObject>,
    occupied: Vec<RotRect>,
}

impl SceneBuilder {
    /// An empty scene over `ground`, with the recording car blocking its own rays.
    pub fn new(ground: Ground) -> Self {
        let z = ground.z0;
        let ego = |cx: f32, hl: f32, top: f32| Prim {
            foot: Footprint::Rect {
                cx,
                cy: 0.0,
                hl,
                hw: 0.85,
                yaw: 0.0,
            },
            zmin: z + 0.3,
            zmax: top,
            material: Material::Ego,
            owner: Owner::Static,
            porosity: 0.0,
        };
        SceneBuilder {
            world: World {
                ground,
                prims: vec![ego(-0.6, 1.3, -0.3), ego(-0.4, 2.3, -0.85)],
                objects: 0,
            },
            objects: Vec::new(),
            occupied: vec![RotRect {
                x: -0.4,
                y: 0.0,
                l: 6.0,
                w: 2.6,
                yaw: 0.0,
            }],
        }
    }

    /// The ground of the scene.
    pub fn ground(&self) -> &Ground {
        &self.world.ground
    }

    fn free(&self, r: &RotRect, margin: f32) -> bool {
        let grown = RotRect {
            l: r.l + 2.0 * margin,
            w: r.w + 2.0 * margin,
            ..*r
        };
        self.occupied
            .iter()
            .all(|o| intersection_area(&grown, o) <= 0.0)
    }

    /// Adds a background prism (not checked for overlaps with other background).
    pub fn add_static(&mut self, prim: Prim) {
        self.world.prims.push(prim);
    }

    /// Marks a footprint as taken (poles and trunks, so nobody stands inside them).
    fn occupy(&mut self, r: RotRect) {
        self.occupied.push(r);
    }

    /// Adds a labelled object at BEV position (x, y) with yaw, standing on the ground,
    /// unless its footprint (grown by `margin`) overlaps something already placed.
    /// Returns whether it was added.
    pub fn try_add_object(
        &mut self,
        rng: &mut ChaCha8Rng,
        class: SimClass,
        (x, y, yaw): (f32, f32, f32),
        (h, w, l): (f32, f32, f32),
        margin: f32,
        lift: f32,
    ) -> bool {
        let yaw = crate::geometry::normalize_angle(yaw);
        let rect = RotRect { x, y, l, w, yaw };
        if self.objects.len() >= u16::MAX as usize || !self.free(&rect, margin) {
            return false;
        }
        let bottom = self.world.ground.height(x, y) + lift;
        let box3d = Box3d {
            x,
            y,
            z: bottom + h / 2.0,
            l,
            w,
            h,
            yaw,
        };
        let owner = Owner::Object(self.objects.len() as u16);
        self.occupied.push(rect);
        self.objects.push(SceneObject { class, box3d });
        self.world.objects = self.objects.len();
        for p in shape(rng, class, &box3d, owner) {
            self.world.prims.push(p);
        }
        true
    }

    /// The finished scene.
    pub fn finish(self) -> Scene {
        Scene {
            world: self.world,
            objects: self.objects,
        }
    }
}

/// Road layout in road coordinates (along u, lateral v, left positive).
struct Layout {
    lane_w: f32,
    /// Lane centres with their driving direction (true = same as ego).
    lanes: Vec<(f32, bool)>,
    /// Parking strip centres (lateral), one per side that has one.
    parking: Vec<f32>,
    /// Road edges (right, left).
    edges: (f32, f32),
    /// Pavement width each side (right, left).
    pavement: (f32, f32),
    /// Kerb height (pavement surface above the road).
    kerb: f32,
}

fn sample_ground(rng: &mut ChaCha8Rng, sensor_height: f32) -> (Ground, Layout) {
    let lane_w = rng.random_range(3.1..3.8);
    let left = rng.random_range(0..3usize);
    let right = rng.random_range(0..2usize);
    let mut lanes = vec![(0.0, true)];
    for i in 1..=left {
        // Two-way roads: the far left lanes come towards us.
        lanes.push((
            i as f32 * lane_w,
            i * 2 <= left && left >= 2 || rng.random_bool(0.3),
        ));
    }
    for i in 1..=right {
        lanes.push((-(i as f32) * lane_w, true));
    }
    let mut edge_r = -lane_w / 2.0 - right as f32 * lane_w;
    let mut edge_l = lane_w / 2.0 + left as f32 * lane_w;
    let mut parking = Vec::new();
    if rng.random_bool(0.7) {
        parking.push(edge_r - 1.1);
        edge_r -= 2.2;
    }
    if rng.random_bool(0.5) {
        parking.push(edge_l + 1.1);
        edge_l += 2.2;
    }
    let mut lines = vec![(edge_r + 0.2, false), (edge_l - 0.2, false)];
    for &(v, _) in &lanes {
        for side in [-1.0, 1.0] {
            let b = v + side * lane_w / 2.0;
            if b > edge_r + 0.5
                && b < edge_l - 0.5
                && !lines.iter().any(|&(o, _)| (o - b).abs() < 0.1)
            {
                lines.push((b, true));
            }
        }
    }
    let ground = Ground {
        z0: -sensor_height + rng.random_range(-0.03..0.03),
        gx: rng.random_range(-0.012..0.012),
        gy: rng.random_range(-0.008..0.008),
        bump: rng.random_range(0.0..0.03),
        phase: [rng.random_range(0.0..6.3), rng.random_range(0.0..6.3)],
        heading: gauss(rng, 0.0, 0.03, -1.0),
        lines,
        road: (edge_r, edge_l),
        asphalt: rng.random_range(0.14..0.3),
        terrain: rng.random_range(0.18..0.32),
    };
    let pavement = (rng.random_range(1.8..4.0), rng.random_range(1.8..4.0));
    (
        ground,
        Layout {
            lane_w,
            lanes,
            parking,
            edges: (edge_r, edge_l),
            pavement,
            kerb: rng.random_range(0.1..0.16),
        },
    )
}

/// Road coordinates (u along, v lateral) → LiDAR (x, y).
fn to_xy(g: &Ground, u: f32, v: f32) -> (f32, f32) {
    let (s, c) = g.heading.sin_cos();
    (c * u - s * v, s * u + c * v)
}

/// A box prism aligned with the road, standing on the ground at its centre.
fn road_box(
    g: &Ground,
    (u, v): (f32, f32),
    (len, depth): (f32, f32),
    (z0, z1): (f32, f32),
    material: Material,
    porosity: f32,
) -> Prim {
    let (cx, cy) = to_xy(g, u, v);
    let base = g.plane_z(cx, cy);
    Prim {
        foot: Footprint::Rect {
            cx,
            cy,
            hl: len / 2.0,
            hw: depth / 2.0,
            yaw: g.heading,
        },
        zmin: base + z0,
        zmax: base + z1,
        material,
        owner: Owner::Static,
        porosity,
    }
}

fn cylinder(
    g: &Ground,
    (u, v): (f32, f32),
    r: f32,
    (z0, z1): (f32, f32),
    material: Material,
    porosity: f32,
) -> Prim {
    let (cx, cy) = to_xy(g, u, v);
    let base = g.plane_z(cx, cy);
    Prim {
        foot: Footprint::Circle { cx, cy, r },
        zmin: base + z0,
        zmax: base + z1,
        material,
        owner: Owner::Static,
        porosity,
    }
}

/// Pavements, then the background beyond them on one side (`side` −1 right, +1 left).
fn background(b: &mut SceneBuilder, rng: &mut ChaCha8Rng, lay: &Layout, side: f32) {
    let g = b.ground().clone();
    let (edge, pave) = if side < 0.0 {
        (lay.edges.0, lay.pavement.0)
    } else {
        (lay.edges.1, lay.pavement.1)
    };
    let kerb = lay.kerb;
    let concrete = rng.random_range(0.2..0.35);
    let mut u = -60.0;
    while u < 130.0 {
        let seg = 10.0;
        b.add_static(road_box(
            &g,
            (u + seg / 2.0, edge + side * pave / 2.0),
            (seg, pave),
            (-0.1, kerb),
            Material::Concrete(concrete),
            0.0,
        ));
        u += seg;
    }
    let outer = edge + side * pave;
    // Street furniture on the pavement: trees and poles.
    let tree_gap = rng.random_range(7.0..25.0);
    let has_trees = rng.random_bool(0.6);
    let mut u = -50.0 + rng.random_range(0.0..tree_gap);
    while u < 110.0 {
        let v = edge + side * (pave - 0.8).max(0.5);
        if has_trees && rng.random_bool(0.8) {
            let trunk_r = rng.random_range(0.12..0.3);
            let trunk_h = rng.random_range(2.0..3.5);
            b.add_static(cylinder(
                &g,
                (u, v),
                trunk_r,
                (-0.1, trunk_h),
                Material::Bark,
                0.0,
            ));
            let crown_r = rng.random_range(1.2..3.0);
            let top = trunk_h + rng.random_range(2.0..5.0);
            let leaf = rng.random_range(0.12..0.3);
            b.add_static(cylinder(
                &g,
                (u, v),
                crown_r,
                (trunk_h - 0.5, top),
                Material::Foliage(leaf),
                0.35,
            ));
            let (x, y) = to_xy(&g, u, v);
            b.occupy(RotRect {
                x,
                y,
                l: 2.0 * trunk_r,
                w: 2.0 * trunk_r,
                yaw: 0.0,
            });
        } else if rng.random_bool(0.5) {
            let r = rng.random_range(0.06..0.15);
            b.add_static(cylinder(
                &g,
                (u, v),
                r,
                (-0.1, rng.random_range(3.0..9.0)),
                Material::Metal(rng.random_range(0.3..0.6)),
                0.0,
            ));
            let (x, y) = to_xy(&g, u, v);
            b.occupy(RotRect {
                x,
                y,
                l: 2.0 * r,
                w: 2.0 * r,
                yaw: 0.0,
            });
        }
        u += tree_gap * rng.random_range(0.7..1.3);
    }
    // Beyond the pavement: buildings, walls, hedges or open land.
    let kind = rng.random_range(0..3u8);
    let mut u = -60.0;
    while u < 125.0 {
        let set_back = rng.random_range(0.0..3.0);
        match (kind, rng.random_range(0..10u8)) {
            // Buildings.
            (0, 0..=7) | (1, 0..=3) => {
                let len = rng.random_range(8.0..28.0);
                let depth = rng.random_range(8.0..16.0);
                let height = rng.random_range(4.0..18.0);
                let facade = rng.random_range(0.12..0.5);
                b.add_static(road_box(
                    &g,
                    (u + len / 2.0, outer + side * (set_back + depth / 2.0)),
                    (len, depth),
                    (-0.2, height),
                    Material::Facade(facade),
                    0.0,
                ));
                u += len + rng.random_range(0.0..8.0);
            }
            // Walls and fences.
            (_, 8) | (1, 4..=5) => {
                let len = rng.random_range(5.0..30.0);
                let height = rng.random_range(0.8..2.5);
                b.add_static(road_box(
                    &g,
                    (u + len / 2.0, outer + side * (set_back + 0.2)),
                    (len, 0.3),
                    (-0.1, height),
                    Material::Facade(rng.random_range(0.15..0.45)),
                    0.0,
                ));
                u += len + rng.random_range(0.0..4.0);
            }
            // Hedges and bushes.
            (_, 0..=8) => {
                let len = rng.random_range(3.0..20.0);
                let depth = rng.random_range(0.8..3.0);
                let height = rng.random_range(0.5..2.2);
                b.add_static(road_box(
                    &g,
                    (u + len / 2.0, outer + side * (set_back + depth / 2.0)),
                    (len, depth),
                    (-0.1, height),
                    Material::Foliage(rng.random_range(0.12..0.3)),
                    0.25,
                ));
                u += len + rng.random_range(0.0..6.0);
            }
            // Open land.
            _ => u += rng.random_range(5.0..20.0),
        }
    }
}

/// Places the road users.
fn road_users(b: &mut SceneBuilder, rng: &mut ChaCha8Rng, lay: &Layout) {
    let g = b.ground().clone();
    let heading = g.heading;
    let vehicle = |rng: &mut ChaCha8Rng| {
        if rng.random_bool(0.09) {
            SimClass::Van
        } else {
            SimClass::Car
        }
    };
    let (edge_r, edge_l) = lay.edges;
    let place =
        |b: &mut SceneBuilder, rng: &mut ChaCha8Rng, class, u: f32, v: f32, yaw: f32, margin| {
            let (x, y) = to_xy(&g, u, v);
            let size = sample_size(rng, class);
            // Off the asphalt, people stand on the pavement.
            let lift = if v < edge_r || v > edge_l {
                lay.kerb
            } else {
                0.0
            };
            b.try_add_object(rng, class, (x, y, yaw), size, margin, lift)
        };
    // Moving traffic in the lanes.
    for &(v, with_us) in &lay.lanes {
        let mut u = if v == 0.0 {
            rng.random_range(6.0..20.0)
        } else {
            rng.random_range(-35.0..5.0)
        };
        while u < 75.0 {
            let class = vehicle(rng);
            let yaw = if with_us { heading } else { heading + PI } + gauss(rng, 0.0, 0.04, -1.0);
            let dv = gauss(rng, 0.0, 0.25, -1.0).clamp(-0.4 * lay.lane_w, 0.4 * lay.lane_w);
            if rng.random_bool(0.75) {
                place(b, rng, class, u, v + dv, yaw, 0.8);
            }
            u += rng.random_range(9.0..40.0);
        }
    }
    // Parked cars along the kerb.
    for &v in &lay.parking {
        let mut u = rng.random_range(-30.0..0.0);
        let density = rng.random_range(0.4..0.9);
        while u < 70.0 {
            let class = vehicle(rng);
            let yaw = if rng.random_bool(0.8) {
                heading
            } else {
                heading + PI
            } + gauss(rng, 0.0, 0.06, -1.0);
            if rng.random_bool(density) {
                let dv = gauss(rng, 0.0, 0.12, -1.0);
                place(b, rng, class, u, v + dv, yaw, 0.25);
            }
            u += rng.random_range(4.8..8.0);
        }
    }
    // Pedestrians on the pavements (a few crossing), cyclists at the road edge.
    let sides = [
        (lay.edges.0, -1.0, lay.pavement.0),
        (lay.edges.1, 1.0, lay.pavement.1),
    ];
    for _ in 0..rng.random_range(0..10) {
        let (edge, side, pave) = sides[rng.random_range(0..2)];
        let (u, v) = if rng.random_bool(0.85) {
            (
                rng.random_range(-15.0..55.0),
                edge + side * rng.random_range(0.4..pave.max(0.5)),
            )
        } else {
            (
                rng.random_range(5.0..40.0),
                rng.random_range(lay.edges.0..lay.edges.1),
            )
        };
        let yaw = rng.random_range(-PI..PI);
        place(b, rng, SimClass::Pedestrian, u, v, yaw, 0.15);
    }
    for _ in 0..rng.random_range(0..6) {
        let (edge, side, _) = sides[rng.random_range(0..2)];
        let u = rng.random_range(-5.0..50.0);
        let with_us = rng.random_bool(0.6);
        let yaw = if with_us { heading } else { heading + PI } + gauss(rng, 0.0, 0.1, -1.0);
        let v = edge - side * rng.random_range(0.5..1.2);
        place(b, rng, SimClass::Cyclist, u, v, yaw, 0.3);
    }
}

/// Samples one scene.
pub fn sample(rng: &mut ChaCha8Rng, sensor_height: f32) -> Scene {
    let (ground, layout) = sample_ground(rng, sensor_height);
    let mut b = SceneBuilder::new(ground);
    background(&mut b, rng, &layout, -1.0);
    background(&mut b, rng, &layout, 1.0);
    road_users(&mut b, rng, &layout);
    b.finish()
}
