//! Street furniture and clutter, built from vertical prisms: trees with ragged crowns
//! (many small porous foliage blobs), bushes, lamp posts, sign posts with
//! retro-reflective plates, bollards, parked bicycles and bike stands (no rider, no
//! label), bins, car-sized boxes that are not cars (skips, dumpsters, shipping
//! containers, kiosks, portable toilets), street cabinets, benches, planters and bus
//! shelters.
//!
//! Every builder takes a [`LocalFrame`] at the item's spot (its x axis along the item's
//! length) and returns its parts; the caller places them (see module `district`).

use super::scene::{Kind, LocalFrame, Part};
use super::world::Material;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::f32::consts::PI;

/// A tree: a bark trunk and a crown of `12–30` porous foliage blobs scattered through an
/// ellipsoid, so the crown's outline is ragged and its hits stochastic. The trunk is
/// `parts[0]`; the blobs may be pruned one by one where they would overlap a road user.
/// `scale` (about 0.5–1.3) sizes the tree.
pub fn tree(f: &LocalFrame, rng: &mut ChaCha8Rng, scale: f32) -> Vec<Part> {
    let trunk_r = rng.random_range(0.1..0.28) * scale;
    let trunk_h = rng.random_range(2.2..3.6) * scale.max(0.8);
    let crown_r = rng.random_range(1.2..3.2) * scale;
    let crown_h = rng.random_range(2.0..5.5) * scale;
    let leaf = rng.random_range(0.12..0.3);
    let mut parts = vec![f.round(
        Kind::Tree,
        (0.0, 0.0),
        trunk_r,
        (-0.1, trunk_h + 0.6),
        Material::Bark,
        0.0,
    )];
    let mid = trunk_h + crown_h / 2.0;
    let blobs = (10.0 + 6.0 * crown_r).round() as usize;
    for _ in 0..blobs {
        let (ang, rho) = (
            rng.random_range(-PI..PI),
            crown_r * rng.random::<f32>().sqrt(),
        );
        let half = crown_h / 2.0 * (1.0 - (rho / crown_r).powi(2)).max(0.0).sqrt();
        let z = mid + rng.random_range(-1.0..1.0) * half;
        let r = rng.random_range(0.3..0.8) * scale.max(0.7);
        let hh = rng.random_range(0.2..0.6);
        let m = Material::Foliage(leaf + rng.random_range(-0.04..0.04));
        let at = (rho * ang.cos(), rho * ang.sin());
        let por = rng.random_range(0.35..0.6);
        parts.push(f.round(Kind::Tree, at, r, (z - hh, z + hh), m, por));
    }
    parts
}

/// A bush: a few porous foliage blobs on the ground, up to `height` tall.
pub fn bush(f: &LocalFrame, rng: &mut ChaCha8Rng, height: f32) -> Vec<Part> {
    let leaf = rng.random_range(0.12..0.3);
    (0..rng.random_range(4..10))
        .map(|_| {
            let at = (rng.random_range(-0.6..0.6), rng.random_range(-0.6..0.6));
            let r = rng.random_range(0.3..0.7);
            let top = height * rng.random_range(0.6..1.0);
            let por = rng.random_range(0.2..0.4);
            f.round(
                Kind::Hedge,
                at,
                r,
                (-0.1, top),
                Material::Foliage(leaf),
                por,
            )
        })
        .collect()
}

/// A lamp post with an arm over the road along the frame's +y, and a lamp head.
pub fn lamp(f: &LocalFrame, rng: &mut ChaCha8Rng) -> Vec<Part> {
    let h = rng.random_range(5.0..9.0);
    let r = rng.random_range(0.06..0.11);
    let arm = rng.random_range(0.8..2.5);
    let m = Material::Metal(rng.random_range(0.25..0.55));
    vec![
        f.round(Kind::Pole, (0.0, 0.0), r + 0.06, (-0.1, 0.5), m, 0.0),
        f.round(Kind::Pole, (0.0, 0.0), r, (-0.1, h), m, 0.0),
        f.span(Kind::Pole, (-0.04, 0.04), (0.0, arm), (h - 0.1, h), m, 0.0),
        f.span(
            Kind::Pole,
            (-0.15, 0.15),
            (arm - 0.25, arm + 0.25),
            (h - 0.3, h - 0.05),
            m,
            0.0,
        ),
    ]
}

/// A sign post with one or two plates facing the frame's −x (retro-reflective face,
/// plain metal back), or a traffic light head.
pub fn sign(f: &LocalFrame, rng: &mut ChaCha8Rng) -> Vec<Part> {
    let top = rng.random_range(2.2..3.2);
    let metal = Material::Metal(rng.random_range(0.3..0.5));
    let mut parts = vec![f.round(
        Kind::Pole,
        (0.0, 0.0),
        rng.random_range(0.03..0.045),
        (-0.1, top),
        metal,
        0.0,
    )];
    if rng.random_bool(0.15) {
        let head = (top, top + 0.9);
        parts.push(f.span(
            Kind::Pole,
            (-0.15, 0.15),
            (-0.15, 0.15),
            head,
            Material::Plastic(0.05),
            0.0,
        ));
        return parts;
    }
    let mut z = top;
    for _ in 0..rng.random_range(1..=2) {
        let (w, h) = (rng.random_range(0.5..0.9), rng.random_range(0.4..0.9));
        parts.push(f.span(
            Kind::Sign,
            (-0.05, -0.03),
            (-w / 2.0, w / 2.0),
            (z - h, z),
            Material::Retro,
            0.0,
        ));
        parts.push(f.span(
            Kind::Sign,
            (-0.03, -0.01),
            (-w / 2.0, w / 2.0),
            (z - h, z),
            metal,
            0.0,
        ));
        z -= h + 0.1;
    }
    parts
}

/// A bollard.
pub fn bollard(f: &LocalFrame, rng: &mut ChaCha8Rng) -> Vec<Part> {
    let m = Material::Metal(rng.random_range(0.15..0.5));
    let h = rng.random_range(0.8..1.1);
    vec![f.round(
        Kind::Pole,
        (0.0, 0.0),
        rng.random_range(0.08..0.12),
        (-0.1, h),
        m,
        0.0,
    )]
}

/// A parked bicycle along the frame's x axis: a porous frame and wheels, saddle and
/// handlebar. No rider, so no label.
pub fn bicycle(f: &LocalFrame, rng: &mut ChaCha8Rng) -> Vec<Part> {
    let len = rng.random_range(1.65..1.8);
    let h = rng.random_range(0.95..1.1);
    let bar = Material::Metal(rng.random_range(0.2..0.5));
    vec![
        f.rect(
            Kind::Bicycle,
            (0.0, 0.0),
            (len, 0.06),
            (0.0, 0.72),
            Material::Bike,
            0.55,
        ),
        f.rect(
            Kind::Bicycle,
            (0.0, 0.0),
            (0.9, 0.06),
            (0.72, h - 0.1),
            Material::Bike,
            0.5,
        ),
        f.rect(
            Kind::Bicycle,
            (0.52, 0.0),
            (0.08, 0.58),
            (h - 0.1, h),
            bar,
            0.2,
        ),
        f.rect(
            Kind::Bicycle,
            (-0.3, 0.0),
            (0.26, 0.14),
            (h - 0.15, h - 0.06),
            Material::Plastic(0.08),
            0.0,
        ),
    ]
}

/// A bike stand along the frame's x axis (an inverted U of steel tube).
pub fn bike_stand(f: &LocalFrame) -> Vec<Part> {
    let m = Material::Metal(0.45);
    vec![
        f.round(Kind::Bicycle, (-0.35, 0.0), 0.025, (-0.1, 0.8), m, 0.0),
        f.round(Kind::Bicycle, (0.35, 0.0), 0.025, (-0.1, 0.8), m, 0.0),
        f.rect(
            Kind::Bicycle,
            (0.0, 0.0),
            (0.75, 0.05),
            (0.75, 0.82),
            m,
            0.0,
        ),
    ]
}

/// A bin: a 240 l wheelie bin, an 1100 l container or a litter bin.
pub fn bin(f: &LocalFrame, rng: &mut ChaCha8Rng) -> Vec<Part> {
    let plastic = Material::Plastic(rng.random_range(0.04..0.35));
    match rng.random_range(0..3u8) {
        0 => vec![f.rect(
            Kind::Bin,
            (0.0, 0.0),
            (0.73, 0.58),
            (0.0, 1.07),
            plastic,
            0.0,
        )],
        1 => vec![
            f.rect(
                Kind::Bin,
                (0.0, 0.0),
                (1.37, 1.07),
                (0.15, 1.2),
                plastic,
                0.0,
            ),
            f.rect(Kind::Bin, (0.0, 0.0), (1.3, 1.0), (1.2, 1.33), plastic, 0.0),
        ],
        _ => {
            let r = rng.random_range(0.22..0.3);
            let h = rng.random_range(0.8..1.1);
            vec![f.round(Kind::Bin, (0.0, 0.0), r, (-0.1, h), plastic, 0.0)]
        }
    }
}

/// What a car-sized box is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BoxKind {
    /// A builder's skip (tapered, open top), about 3.6 × 1.75 × 1.3 m.
    Skip,
    /// A large waste container with a lid, about 2 × 1.3 × 1.5 m.
    Dumpster,
    /// A 20 ft shipping container, 6.06 × 2.44 × 2.59 m.
    Shipping,
    /// A kiosk with a glazed front and a roof overhang.
    Kiosk,
    /// A portable toilet, 1.1 × 1.1 × 2.3 m.
    Toilet,
}

/// A car-sized box that is not a car, its length along the frame's x axis, its front
/// (for kiosks) towards −y.
pub fn container(f: &LocalFrame, rng: &mut ChaCha8Rng, kind: BoxKind) -> Vec<Part> {
    let paint = Material::Metal(rng.random_range(0.12..0.6));
    let k = Kind::Container;
    match kind {
        BoxKind::Skip => {
            let top = rng.random_range(1.2..1.5);
            vec![
                f.rect(k, (0.0, 0.0), (2.6, 1.6), (0.05, 0.45), paint, 0.0),
                f.rect(k, (0.0, 0.0), (3.1, 1.7), (0.45, 0.9), paint, 0.0),
                f.rect(k, (0.0, 0.0), (3.6, 1.75), (0.9, top), paint, 0.0),
            ]
        }
        BoxKind::Dumpster => {
            let (l, w, h) = (
                rng.random_range(1.8..2.2),
                rng.random_range(1.0..1.5),
                rng.random_range(1.2..1.6),
            );
            vec![
                f.rect(k, (0.0, 0.0), (l, w), (0.12, h), paint, 0.0),
                f.rect(
                    k,
                    (0.0, 0.0),
                    (l + 0.1, w + 0.1),
                    (h, h + 0.08),
                    Material::Plastic(0.1),
                    0.0,
                ),
            ]
        }
        BoxKind::Shipping => vec![f.rect(k, (0.0, 0.0), (6.06, 2.44), (0.0, 2.59), paint, 0.0)],
        BoxKind::Kiosk => {
            let (l, w, h) = (
                rng.random_range(2.5..4.0),
                rng.random_range(1.8..2.8),
                rng.random_range(2.4..3.0),
            );
            let body = Material::Plastic(rng.random_range(0.2..0.6));
            vec![
                f.rect(k, (0.0, 0.0), (l, w), (0.0, h - 0.15), body, 0.0),
                f.rect(
                    k,
                    (0.0, -w / 2.0 - 0.03),
                    (l - 0.4, 0.04),
                    (1.0, 2.2),
                    Material::Glass,
                    0.3,
                ),
                f.rect(k, (0.0, -0.2), (l + 0.4, w + 0.6), (h - 0.15, h), body, 0.0),
            ]
        }
        BoxKind::Toilet => {
            let body = Material::Plastic(rng.random_range(0.2..0.6));
            vec![f.rect(k, (0.0, 0.0), (1.1, 1.1), (0.0, 2.3), body, 0.0)]
        }
    }
}

/// A small fixture: a street cabinet, a bench or a planter with a bush in it.
pub fn fixture(f: &LocalFrame, rng: &mut ChaCha8Rng) -> Vec<Part> {
    let k = Kind::Container;
    match rng.random_range(0..3u8) {
        0 => {
            let (l, w, h) = (
                rng.random_range(0.8..1.6),
                rng.random_range(0.35..0.5),
                rng.random_range(1.1..1.6),
            );
            let m = Material::Metal(rng.random_range(0.3..0.6));
            vec![f.rect(k, (0.0, 0.0), (l, w), (0.0, h), m, 0.0)]
        }
        1 => {
            let l = rng.random_range(1.6..2.0);
            let m = Material::Bark;
            vec![
                f.rect(k, (0.0, 0.0), (l, 0.5), (0.42, 0.47), m, 0.0),
                f.rect(k, (0.0, 0.22), (l, 0.06), (0.47, 0.85), m, 0.0),
                f.rect(
                    k,
                    (-l / 2.0 + 0.15, 0.0),
                    (0.08, 0.45),
                    (0.0, 0.42),
                    Material::Metal(0.3),
                    0.0,
                ),
                f.rect(
                    k,
                    (l / 2.0 - 0.15, 0.0),
                    (0.08, 0.45),
                    (0.0, 0.42),
                    Material::Metal(0.3),
                    0.0,
                ),
            ]
        }
        _ => {
            let (l, w, h) = (
                rng.random_range(1.0..2.5),
                rng.random_range(0.6..1.2),
                rng.random_range(0.4..0.8),
            );
            let m = Material::Concrete(rng.random_range(0.25..0.45));
            let leaf = Material::Foliage(rng.random_range(0.12..0.3));
            vec![
                f.rect(k, (0.0, 0.0), (l, w), (0.0, h), m, 0.0),
                f.rect(
                    Kind::Hedge,
                    (0.0, 0.0),
                    (l - 0.2, w - 0.2),
                    (h, h + rng.random_range(0.3..0.9)),
                    leaf,
                    0.3,
                ),
            ]
        }
    }
}

/// A bus shelter along the frame's x axis, open towards −y: glass back and side
/// panels (one side an advertising panel), four posts, a roof, a bench.
pub fn shelter(f: &LocalFrame, rng: &mut ChaCha8Rng) -> Vec<Part> {
    let (l, d) = (rng.random_range(3.0..5.0), rng.random_range(1.3..1.6));
    let k = Kind::Shelter;
    let m = Material::Metal(rng.random_range(0.3..0.5));
    let mut parts = vec![
        f.rect(
            k,
            (0.0, d / 2.0),
            (l, 0.03),
            (0.1, 2.2),
            Material::Glass,
            0.3,
        ),
        f.rect(
            k,
            (-l / 2.0, 0.0),
            (0.04, d),
            (0.1, 2.2),
            Material::Glass,
            0.3,
        ),
        f.rect(
            k,
            (l / 2.0, 0.0),
            (0.06, d),
            (0.1, 1.9),
            Material::Plastic(rng.random_range(0.6..0.9)),
            0.0,
        ),
        f.rect(k, (0.0, 0.0), (l + 0.2, d + 0.3), (2.3, 2.45), m, 0.0),
        f.rect(
            k,
            (0.0, d / 2.0 - 0.3),
            (l * 0.6, 0.35),
            (0.42, 0.48),
            m,
            0.0,
        ),
    ];
    for (a, c) in [(-1.0, -1.0), (-1.0, 1.0), (1.0, -1.0), (1.0, 1.0)] {
        parts.push(f.round(k, (a * l / 2.0, c * d / 2.0), 0.04, (-0.1, 2.3), m, 0.0));
    }
    parts
}
