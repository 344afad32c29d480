//! The prisms of a road user, inside its label box: a car is four wheels, a painted
//! body, a glass cabin with seats seen through it and a roof panel; a van a tall body with a windscreen; a
//! pedestrian two legs, a torso and a head; a cyclist a (porous) bicycle and a rider.

use super::SimClass;
use super::world::{Footprint, Material, Owner, Prim};
use crate::geometry::Box3d;
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// A rectangle prism in the box's frame: offset (along, across) from the box centre,
/// size (length, width), heights above the box bottom.
struct Part {
    along: f32,
    across: f32,
    l: f32,
    w: f32,
    z0: f32,
    z1: f32,
    material: Material,
    porosity: f32,
    round: bool,
}

fn part(along: f32, across: f32, l: f32, w: f32, z0: f32, z1: f32, material: Material) -> Part {
    Part {
        along,
        across,
        l,
        w,
        z0,
        z1,
        material,
        porosity: 0.0,
        round: false,
    }
}

/// Car paint's diffuse reflectance: glossy paint sends most of the pulse away, so even
/// white cars read darker than walls, and dark ones read 0 (half the palette).
fn paint(rng: &mut ChaCha8Rng) -> f32 {
    let palette: [f32; 8] = [0.0, 0.01, 0.03, 0.06, 0.2, 0.28, 0.35, 0.42];
    (palette[rng.random_range(0..palette.len())] + rng.random_range(-0.02..0.02)).max(0.0)
}

/// The prisms of one object, all inside its label box.
pub fn shape(rng: &mut ChaCha8Rng, class: SimClass, b: &Box3d, owner: Owner) -> Vec<Prim> {
    let (l, w, h) = (b.l, b.w, b.h);
    let (hl, hw) = (l / 2.0, w / 2.0);
    let mut parts = Vec::with_capacity(8);
    match class {
        SimClass::Car | SimClass::Van => {
            let wheel = 0.62f32.min(h * 0.4);
            let ax = hl - 0.25 - wheel / 2.0;
            for (a, c) in [(ax, 1.0), (ax, -1.0), (-ax, 1.0), (-ax, -1.0)] {
                parts.push(part(
                    a,
                    c * (hw - 0.12),
                    wheel,
                    0.22,
                    0.0,
                    wheel,
                    Material::Rubber,
                ));
            }
            let body = paint(rng);
            if class == SimClass::Car {
                let belt = 0.58 * h;
                parts.push(part(0.0, 0.0, l, w, 0.25, belt, Material::Paint(body)));
                let mut cabin = part(-0.06 * l, 0.0, 0.5 * l, w - 0.14, belt, h, Material::Glass);
                cabin.porosity = 0.4;
                parts.push(cabin);
                // Seat backs and headrests, seen through the windows.
                let seats = Material::Cloth(rng.random_range(0.08..0.3));
                let top = belt + 0.55 * (h - belt);
                parts.push(part(-0.08 * l, 0.0, 0.36 * l, w - 0.5, belt, top, seats));
                // The roof panel: paint over the middle of the cabin.
                parts.push(part(
                    -0.08 * l,
                    0.0,
                    0.34 * l,
                    w - 0.2,
                    h - 0.04,
                    h,
                    Material::Paint(body),
                ));
            } else {
                parts.push(part(0.0, 0.0, l, w, 0.3, h, Material::Paint(body)));
                let mut screen = part(
                    hl - 0.15,
                    0.0,
                    0.3,
                    w - 0.1,
                    0.6 * h,
                    0.92 * h,
                    Material::Glass,
                );
                screen.porosity = 0.2;
                parts.push(screen);
            }
        }
        SimClass::Pedestrian => {
            let cloth = rng.random_range(0.15..0.5);
            let gait = rng.random_range(0.0..0.3) * l;
            for (a, c) in [(gait, 0.1), (-gait, -0.1)] {
                let mut leg = part(
                    a.clamp(-hl + 0.1, hl - 0.1),
                    c,
                    0.16,
                    0.16,
                    0.0,
                    0.5 * h,
                    Material::Cloth(cloth),
                );
                leg.round = true;
                parts.push(leg);
            }
            parts.push(part(
                0.0,
                0.0,
                (0.5 * l).min(0.4),
                (0.8 * w).min(0.5),
                0.48 * h,
                0.86 * h,
                Material::Cloth(cloth * 1.1),
            ));
            let mut head = part(0.0, 0.0, 0.2, 0.2, 0.86 * h, h, Material::Cloth(0.3));
            head.round = true;
            parts.push(head);
        }
        SimClass::Cyclist => {
            let cloth = rng.random_range(0.15..0.5);
            let mut bike = part(0.0, 0.0, l, 0.1, 0.0, 0.42 * h, Material::Bike);
            bike.porosity = 0.4;
            parts.push(bike);
            parts.push(part(
                -0.05 * l,
                0.0,
                0.35,
                0.3,
                0.3 * h,
                0.52 * h,
                Material::Cloth(cloth),
            ));
            parts.push(part(
                -0.02 * l,
                0.0,
                0.45,
                (0.8 * w).min(0.45),
                0.52 * h,
                0.87 * h,
                Material::Cloth(cloth * 1.1),
            ));
            let mut head = part(0.05 * l, 0.0, 0.22, 0.22, 0.87 * h, h, Material::Cloth(0.3));
            head.round = true;
            parts.push(head);
        }
    }
    let (s, c) = b.yaw.sin_cos();
    let bottom = b.z - h / 2.0;
    parts
        .into_iter()
        .map(|p| {
            let cx = b.x + c * p.along - s * p.across;
            let cy = b.y + s * p.along + c * p.across;
            let foot = if p.round {
                Footprint::Circle {
                    cx,
                    cy,
                    r: p.l.min(p.w) / 2.0,
                }
            } else {
                Footprint::Rect {
                    cx,
                    cy,
                    hl: p.l / 2.0,
                    hw: p.w / 2.0,
                    yaw: b.yaw,
                }
            };
            Prim {
                foot,
                zmin: bottom + p.z0,
                zmax: bottom + p.z1,
                material: p.material,
                owner,
                porosity: p.porosity,
            }
        })
        .collect()
}
