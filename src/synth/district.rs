//! The street around the road users: per scene a district (city block, residential,
//! industrial, open country) and a clutter level, then on each side a pavement with
//! kerbs and dropped kerbs, the frontage beyond it (buildings, walls, fences, hedges,
//! gardens, yards) and the street furniture on it (trees, lamps, signs, bollards,
//! parked bicycles, bins, benches, cabinets, shelters, kiosks), and clutter in the
//! parking strips (skips, dumpsters, containers). Nothing is placed where it would
//! overlap a labelled road user (see [`SceneBuilder::add_structure`]), so a cluttered
//! frame has the same label statistics as an open one.

use super::furniture::{self, BoxKind};
use super::scene::{Layout, LocalFrame, Part, SceneBuilder, to_xy};
use super::street::{self, Lot, Style};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::f32::consts::{FRAC_PI_2, PI};

/// What kind of street a scene is.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum District {
    /// Terraced blocks with shops, dense furniture.
    City,
    /// Houses behind front gardens, hedges, walls, wheelie bins.
    Residential,
    /// Warehouses behind fences, containers, skips.
    Industrial,
    /// Hedges, fields, scattered trees, the odd house.
    Open,
}

/// Where the scene's frontage runs along the road (u), metres.
const SPAN: (f32, f32) = (-60.0, 125.0);

/// Samples a district and builds the street on both sides of the road.
pub fn street(b: &mut SceneBuilder, rng: &mut ChaCha8Rng, lay: &Layout) {
    let district = match rng.random_range(0..100u8) {
        0..35 => District::City,
        35..65 => District::Residential,
        65..80 => District::Industrial,
        _ => District::Open,
    };
    let clutter: f32 = match district {
        District::City => rng.random_range(0.4..1.0),
        District::Residential => rng.random_range(0.2..0.8),
        District::Industrial => rng.random_range(0.2..0.7),
        District::Open => rng.random_range(0.0..0.35),
    };
    for side in [-1.0f32, 1.0] {
        let c = (clutter + rng.random_range(-0.15..0.15)).clamp(0.0, 1.0);
        let (edge, pave) = if side < 0.0 {
            (lay.edges.0, lay.pavement.0)
        } else {
            (lay.edges.1, lay.pavement.1)
        };
        let s = Side {
            edge,
            pave,
            side,
            district,
            clutter: c,
        };
        pavement(b, rng, lay, &s);
        frontage(b, rng, &s);
        furniture_on_pavement(b, rng, &s);
    }
    parking_clutter(b, rng, lay, district, clutter);
}

/// One side of the street.
struct Side {
    edge: f32,
    pave: f32,
    side: f32,
    district: District,
    clutter: f32,
}

impl Side {
    /// Lateral position `d` metres beyond the road edge.
    fn at(&self, d: f32) -> f32 {
        self.edge + self.side * d
    }

    /// Yaw of a local frame whose +y points back towards the road.
    fn facing_road(&self) -> f32 {
        if self.side < 0.0 { 0.0 } else { PI }
    }
}

fn pavement(b: &mut SceneBuilder, rng: &mut ChaCha8Rng, lay: &Layout, s: &Side) {
    let odds = match s.district {
        District::City => 0.06,
        District::Residential => 0.25,
        District::Industrial => 0.15,
        District::Open => 0.03,
    };
    let g = b.ground().clone();
    let mut u = SPAN.0;
    while u < SPAN.1 + 5.0 {
        let len = rng.random_range(4.0..8.0);
        let lot = Lot {
            u0: u,
            len,
            v: s.edge,
            side: s.side,
        };
        let driveway = rng.random_bool(odds);
        let parts = street::pavement(&g, rng, &lot, s.pave, lay.kerb, driveway);
        if !driveway || !b.add_structure(parts) {
            let plain = street::pavement(&g, rng, &lot, s.pave, lay.kerb, false);
            b.add_surface(plain);
        }
        u += len;
    }
}

/// Adds a building, moving it back from the pavement when it would touch a road user;
/// its steps and docks only where they are clear.
fn place_building(b: &mut SceneBuilder, rng: &mut ChaCha8Rng, lot: Lot, style: Style) -> bool {
    let g = b.ground().clone();
    let saved = rng.clone();
    for back in [0.0, 0.6, 1.5] {
        *rng = saved.clone();
        let lot = Lot {
            v: lot.v + lot.side * back,
            ..lot
        };
        let mut lists = street::building(&g, rng, &lot, style).into_iter();
        if lists.next().is_some_and(|main| b.add_structure(main)) {
            for extra in lists {
                b.add_structure(extra);
            }
            return true;
        }
    }
    false
}

/// A boundary (wall, fence or hedge) along a lot, with a gap for a path at `gap`.
fn boundary(b: &mut SceneBuilder, rng: &mut ChaCha8Rng, lot: Lot, kind: u8, gap: Option<f32>) {
    let g = b.ground().clone();
    let runs = match gap {
        Some(a) if a > lot.u0 + 1.0 && a + 1.5 < lot.u0 + lot.len - 1.0 => vec![
            Lot {
                len: a - lot.u0,
                ..lot
            },
            Lot {
                u0: a + 1.5,
                len: lot.u0 + lot.len - a - 1.5,
                ..lot
            },
        ],
        _ => vec![lot],
    };
    for run in runs {
        let parts = match kind {
            0 => street::wall(&g, rng, &run),
            1 => street::fence(&g, rng, &run),
            _ => street::hedge(&g, rng, &run),
        };
        b.add_structure(parts);
    }
}

/// Adds an item at road coordinates (u, v) turned by `yaw`, occupying radius `r`.
fn item(
    b: &mut SceneBuilder,
    (u, v, yaw): (f32, f32, f32),
    r: f32,
    build: impl FnOnce(&LocalFrame) -> Vec<Part>,
) -> bool {
    let g = b.ground();
    let f = LocalFrame::new(g, (u, v), yaw);
    let (x, y) = to_xy(g, u, v);
    let parts = build(&f);
    b.add_furniture((x, y, r), parts)
}

/// A tree: the trunk must be clear; crown blobs over a road user are pruned.
fn tree(b: &mut SceneBuilder, rng: &mut ChaCha8Rng, (u, v): (f32, f32), scale: f32) {
    let g = b.ground();
    let f = LocalFrame::new(g, (u, v), 0.0);
    let (x, y) = to_xy(g, u, v);
    let mut parts = furniture::tree(&f, rng, scale);
    let crown = parts.split_off(1);
    if b.add_furniture((x, y, 0.5), parts) {
        for blob in crown {
            b.add_structure(vec![blob]);
        }
    }
}

fn frontage(b: &mut SceneBuilder, rng: &mut ChaCha8Rng, s: &Side) {
    let outer = s.at(s.pave);
    let mut u = SPAN.0 + rng.random_range(-5.0..0.0);
    while u < SPAN.1 {
        let roll = rng.random_range(0..100u8);
        let lot = |u0: f32, len: f32, back: f32| Lot {
            u0,
            len,
            v: outer + s.side * back,
            side: s.side,
        };
        match s.district {
            District::City => {
                let len = rng.random_range(8.0..28.0);
                if roll < 85 {
                    let back = rng.random_range(0.1..0.5);
                    place_building(b, rng, lot(u, len, back), Style::City);
                    u += len
                        + if rng.random_bool(0.15) {
                            rng.random_range(2.0..6.0)
                        } else {
                            0.0
                        };
                } else {
                    let kind = rng.random_range(0..2);
                    boundary(b, rng, lot(u, len, 0.1), kind, None);
                    u += len + rng.random_range(0.0..4.0);
                }
            }
            District::Residential => {
                let len = rng.random_range(8.0..16.0);
                let garden = rng.random_range(2.0..8.0);
                if roll < 80 {
                    place_building(b, rng, lot(u + 1.0, len - 2.0, garden), Style::House);
                }
                if roll < 90 {
                    let gate = u + rng.random_range(1.0..len - 1.0);
                    let kind = rng.random_range(0..3);
                    boundary(b, rng, lot(u, len, 0.15), kind, Some(gate));
                }
                for _ in 0..rng.random_range(0..3) {
                    let (gu, gd) = (
                        u + rng.random_range(1.0..len - 1.0),
                        rng.random_range(0.8..garden.max(1.0)),
                    );
                    if rng.random_bool(0.5) {
                        let scale = rng.random_range(0.5..1.1);
                        tree(b, rng, (gu, s.at(s.pave + gd)), scale);
                    } else {
                        let h = rng.random_range(0.6..1.8);
                        item(b, (gu, s.at(s.pave + gd), 0.0), 1.0, |f| {
                            furniture::bush(f, rng, h)
                        });
                    }
                }
                u += len + rng.random_range(0.0..4.0);
            }
            District::Industrial => {
                let len = rng.random_range(12.0..40.0);
                let yard = rng.random_range(3.0..15.0);
                if roll < 70 {
                    place_building(b, rng, lot(u, len, yard), Style::Warehouse);
                }
                if roll < 85 {
                    let kind = rng.random_range(0..2);
                    boundary(b, rng, lot(u, len, 0.15), kind, Some(u + len / 2.0));
                }
                if yard > 8.0 && rng.random_bool(0.5) {
                    let kind = if rng.random_bool(0.5) {
                        BoxKind::Shipping
                    } else {
                        BoxKind::Skip
                    };
                    let at = (
                        u + rng.random_range(3.0..len - 3.0),
                        s.at(s.pave + rng.random_range(2.0..yard - 3.0)),
                        0.0,
                    );
                    item(b, at, 3.3, |f| furniture::container(f, rng, kind));
                }
                u += len + rng.random_range(0.0..6.0);
            }
            District::Open => {
                let len = rng.random_range(5.0..25.0);
                match roll {
                    0..30 => {
                        let back = rng.random_range(0.1..2.0);
                        boundary(b, rng, lot(u, len, back), 2, None);
                    }
                    30..50 => boundary(b, rng, lot(u, len, 0.2), 1, None),
                    50..55 => {
                        let back = rng.random_range(3.0..10.0);
                        place_building(b, rng, lot(u, len.min(14.0), back), Style::House);
                    }
                    _ => {}
                }
                for _ in 0..rng.random_range(0..4) {
                    let at = (
                        u + rng.random_range(0.0..len),
                        s.at(s.pave + rng.random_range(1.0..12.0)),
                    );
                    if rng.random_bool(0.3) {
                        let scale = rng.random_range(0.6..1.3);
                        tree(b, rng, at, scale);
                    } else {
                        let h = rng.random_range(0.2..1.4);
                        item(b, (at.0, at.1, 0.0), 1.0, |f| furniture::bush(f, rng, h));
                    }
                }
                u += len + rng.random_range(0.0..10.0);
            }
        }
    }
}

fn furniture_on_pavement(b: &mut SceneBuilder, rng: &mut ChaCha8Rng, s: &Side) {
    let c = s.clutter;
    let (u0, u1) = (-40.0f32, 110.0f32);
    let kerb_side = |rng: &mut ChaCha8Rng| s.at(rng.random_range(0.4..0.9f32.min(s.pave - 0.4)));
    let yaw = s.facing_road();
    // Street trees.
    if rng.random_bool(0.3 + 0.4 * c as f64) {
        let gap = rng.random_range(6.0..20.0) * (1.4 - 0.6 * c);
        let mut u = u0 + rng.random_range(0.0..gap);
        while u < u1 {
            if rng.random_bool(0.85) {
                let v = s.at(rng.random_range(0.6..1.2f32.min(s.pave - 0.5)));
                let scale = rng.random_range(0.7..1.2);
                tree(b, rng, (u, v), scale);
            }
            u += gap * rng.random_range(0.8..1.2);
        }
    }
    // Lamp posts.
    if s.district != District::Open || rng.random_bool(0.3) {
        let gap = rng.random_range(20.0..40.0);
        let mut u = u0 + rng.random_range(0.0..gap);
        while u < u1 {
            item(b, (u, s.at(0.35), yaw), 0.3, |f| furniture::lamp(f, rng));
            u += gap;
        }
    }
    // Signs and traffic lights, facing the traffic on this side.
    for _ in 0..rng.random_range(0..=(1 + (4.0 * c) as u32)) {
        let u = rng.random_range(-10.0..80.0);
        item(b, (u, s.at(0.3), yaw), 0.5, |f| furniture::sign(f, rng));
    }
    let n = |rng: &mut ChaCha8Rng, most: f32| rng.random_range(0..=(most * c).round() as u32);
    // Bollard rows.
    for _ in 0..n(
        rng,
        if s.district == District::City {
            3.0
        } else {
            1.0
        },
    ) {
        let (u, d) = (rng.random_range(-20.0..80.0), rng.random_range(0.3..0.6));
        for k in 0..rng.random_range(3..8) {
            item(b, (u + 1.5 * k as f32, s.at(d), 0.0), 0.2, |f| {
                furniture::bollard(f, rng)
            });
        }
    }
    // Bike stands with parked bicycles across the pavement, and bicycles leaning on the
    // frontage.
    for _ in 0..n(
        rng,
        if s.district == District::Industrial {
            1.0
        } else {
            3.0
        },
    ) {
        let u = rng.random_range(-10.0..70.0);
        let v = kerb_side(rng);
        for k in 0..rng.random_range(1..5) {
            let at = (u + 1.1 * k as f32, v, FRAC_PI_2);
            if item(b, at, 0.45, furniture::bike_stand) {
                for off in [-0.3f32, 0.3] {
                    if rng.random_bool(0.6) {
                        let f = LocalFrame::new(b.ground(), (at.0 + off, at.1), FRAC_PI_2);
                        let bike = furniture::bicycle(&f, rng);
                        b.add_structure(bike);
                    }
                }
            }
        }
    }
    for _ in 0..n(rng, 2.0) {
        let at = (rng.random_range(-10.0..70.0), s.at(s.pave - 0.35), 0.0);
        item(b, at, 0.95, |f| furniture::bicycle(f, rng));
    }
    // Bins, in groups at the kerb.
    for _ in 0..n(
        rng,
        if s.district == District::Residential {
            5.0
        } else {
            3.0
        },
    ) {
        let (u, v) = (rng.random_range(-20.0..80.0), kerb_side(rng));
        for k in 0..rng.random_range(1..4) {
            item(b, (u + 0.8 * k as f32, v, 0.0), 0.45, |f| {
                furniture::bin(f, rng)
            });
        }
    }
    // Cabinets, benches, planters.
    for _ in 0..n(rng, 4.0) {
        let at = (rng.random_range(-20.0..80.0), kerb_side(rng), 0.0);
        item(b, at, 1.2, |f| furniture::fixture(f, rng));
    }
    // A bus shelter or a kiosk on a wide pavement.
    if s.pave > 2.6 && rng.random_bool(0.15 + 0.3 * c as f64) {
        let at = (rng.random_range(0.0..60.0), s.at(s.pave / 2.0 + 0.1), yaw);
        if rng.random_bool(0.6) || s.district != District::City {
            item(b, at, 2.6, |f| furniture::shelter(f, rng));
        } else {
            item(b, at, 2.2, |f| furniture::container(f, rng, BoxKind::Kiosk));
        }
    }
}

/// Skips, dumpsters, containers and portable toilets in the parking strips, between the
/// parked cars.
fn parking_clutter(b: &mut SceneBuilder, rng: &mut ChaCha8Rng, lay: &Layout, d: District, c: f32) {
    let odds = match d {
        District::City => 0.25,
        District::Residential => 0.25,
        District::Industrial => 0.6,
        District::Open => 0.05,
    };
    for &v in &lay.parking {
        if !rng.random_bool(odds) {
            continue;
        }
        for _ in 0..1 + (3.0 * c) as u32 {
            let kind = match rng.random_range(0..10u8) {
                0..4 => BoxKind::Skip,
                4..7 => BoxKind::Dumpster,
                7..9 if d == District::Industrial => BoxKind::Shipping,
                _ => BoxKind::Toilet,
            };
            let at = (
                rng.random_range(-20.0..70.0),
                v + rng.random_range(-0.1..0.1),
                0.0,
            );
            let r = if kind == BoxKind::Shipping { 3.3 } else { 2.0 };
            item(b, at, r, |f| furniture::container(f, rng, kind));
        }
    }
}
