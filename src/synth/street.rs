//! The street's frontage, built from vertical prisms: pavement slabs with kerb stones
//! and dropped kerbs, building façades (window recesses with glass, doors in recesses,
//! entrance steps, arcades on pillars, balconies, shop fronts with awnings, loading
//! docks), boundary walls, fences (posts, rails, partly transparent mesh) and ragged
//! hedges.
//!
//! A [`Lot`] is a stretch of the street in road coordinates (u along the road, v
//! lateral): its face towards the road lies at lateral `v`, and it extends away from the
//! road (`side` −1 on the right, +1 on the left). Depths are measured from the face,
//! positive away from the road.

use super::scene::{Kind, LocalFrame, Part};
use super::world::{Ground, Material};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

/// A stretch of frontage: from `u0` for `len` metres along the road, its face at
/// lateral `v`, extending to `side` (−1 right, +1 left).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lot {
    /// Start along the road.
    pub u0: f32,
    /// Length along the road.
    pub len: f32,
    /// Lateral position of the face towards the road.
    pub v: f32,
    /// −1 when the lot lies right of the road, +1 left.
    pub side: f32,
}

/// A lot's drawing frame: parts by road u range, depth range and heights.
struct Lay {
    f: LocalFrame,
    mid: f32,
    side: f32,
}

impl Lay {
    fn new(g: &Ground, lot: &Lot) -> Lay {
        let mid = lot.u0 + lot.len / 2.0;
        Lay {
            f: LocalFrame::new(g, (mid, lot.v), 0.0),
            mid,
            side: lot.side,
        }
    }

    /// A box over road u ∈ `u`, depth ∈ `d` behind the face, heights `z`.
    fn part(&self, kind: Kind, u: (f32, f32), d: (f32, f32), z: (f32, f32), m: Material) -> Part {
        self.porous(kind, u, d, z, m, 0.0)
    }

    fn porous(
        &self,
        kind: Kind,
        (u0, u1): (f32, f32),
        (d0, d1): (f32, f32),
        z: (f32, f32),
        m: Material,
        porosity: f32,
    ) -> Part {
        let (a, c) = (
            (u0 - self.mid, u1 - self.mid),
            (self.side * d0, self.side * d1),
        );
        self.f.span(kind, a, c, z, m, porosity)
    }

    /// A vertical cylinder at road u, depth d.
    fn post(&self, kind: Kind, (u, d): (f32, f32), r: f32, z: (f32, f32), m: Material) -> Part {
        self.f
            .round(kind, (u - self.mid, self.side * d), r, z, m, 0.0)
    }
}

/// One pavement segment along `lot` (its face is the road edge, its depth the pavement
/// width `width`): a kerb stone and the slab, both `kerb` above the road. A driveway
/// lowers the kerb over the middle of the segment, with stepped ramps either side.
pub fn pavement(
    g: &Ground,
    rng: &mut ChaCha8Rng,
    lot: &Lot,
    width: f32,
    kerb: f32,
    driveway: bool,
) -> Vec<Part> {
    let l = Lay::new(g, lot);
    let (u0, u1) = (lot.u0, lot.u0 + lot.len);
    let slab = Material::Concrete(rng.random_range(0.2..0.35));
    let stone = Material::Concrete(rng.random_range(0.3..0.45));
    let kerb_top = kerb + rng.random_range(0.0..0.02);
    let mut parts = Vec::with_capacity(12);
    if !driveway {
        parts.push(l.part(Kind::Kerb, (u0, u1), (0.0, 0.15), (-0.1, kerb_top), stone));
        parts.push(l.part(Kind::Pavement, (u0, u1), (0.15, width), (-0.1, kerb), slab));
        return parts;
    }
    // Dropped kerb: low over [a, b], three steps up on either side, full height behind.
    let (a, b) = (u0 + 1.0, u1 - 1.0);
    let low = 0.03;
    let back = width.min(1.2);
    for (s0, s1) in [(u0, a), (b, u1)] {
        for k in 0..3 {
            let h = low + (kerb - low) * (k as f32 + 1.0) / 4.0;
            let t = k as f32 / 3.0;
            let (p, q) = if s0 < a {
                (s1 - (t + 1.0 / 3.0) * (s1 - s0), s1 - t * (s1 - s0))
            } else {
                (s0 + t * (s1 - s0), s0 + (t + 1.0 / 3.0) * (s1 - s0))
            };
            parts.push(l.part(Kind::Ramp, (p, q), (0.0, back), (-0.1, h), stone));
        }
    }
    parts.push(l.part(Kind::Ramp, (a, b), (0.0, back), (-0.1, low), stone));
    if width > back {
        parts.push(l.part(Kind::Pavement, (u0, u1), (back, width), (-0.1, kerb), slab));
    }
    parts
}

/// The kind of building on a lot.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Style {
    /// Terraced city block: 2–6 storeys, shop fronts, arcades, balconies.
    City,
    /// A house: 1–3 storeys, a front door with steps.
    House,
    /// A warehouse or workshop: metal cladding, wide doors, high strip windows.
    Warehouse,
}

/// An opening in a storey: u range, sill and head heights, what fills it.
#[derive(Debug, Clone, Copy)]
struct Opening {
    u: (f32, f32),
    z: (f32, f32),
    fill: Fill,
}

#[derive(Debug, Clone, Copy)]
enum Fill {
    /// Glass set back `recess` into the wall, with blinds this far down (0: none).
    Glass { recess: f32, blind: f32 },
    /// A door panel at depth `recess` (deeper than the wall: a doorway recess).
    Door { recess: f32, panel: Material },
}

/// The wall of one storey band `z` between depths 0 and `skin` (from `d0`): piers
/// between the openings, solid pieces above and below each, and the fills.
fn storey(
    l: &Lay,
    (u0, u1): (f32, f32),
    d0: f32,
    skin: f32,
    z: (f32, f32),
    openings: &[Opening],
    wall: Material,
) -> Vec<Part> {
    let mut parts = Vec::with_capacity(openings.len() * 4 + 1);
    let d = (d0, d0 + skin);
    let mut at = u0;
    for o in openings {
        if o.u.0 > at {
            parts.push(l.part(Kind::Facade, (at, o.u.0), d, z, wall));
        }
        at = o.u.1;
        if o.z.0 > z.0 {
            parts.push(l.part(Kind::Facade, o.u, d, (z.0, o.z.0), wall));
        }
        if z.1 > o.z.1 {
            parts.push(l.part(Kind::Facade, o.u, d, (o.z.1, z.1), wall));
        }
        match o.fill {
            Fill::Glass { recess, blind } => {
                let g = (d0 + recess, d0 + recess + 0.04);
                parts.push(l.porous(Kind::Window, o.u, g, o.z, Material::Glass, 0.3));
                if blind > 0.0 {
                    let b = (g.1 + 0.06, g.1 + 0.1);
                    let cloth = Material::Cloth(0.3 + 0.4 * blind);
                    parts.push(l.part(
                        Kind::Window,
                        o.u,
                        b,
                        (o.z.1 - blind * (o.z.1 - o.z.0), o.z.1),
                        cloth,
                    ));
                }
            }
            Fill::Door { recess, panel } => {
                let deep = d0 + recess.max(skin);
                if recess > skin {
                    // The doorway's reveals and soffit.
                    let r = (d0 + skin, deep);
                    parts.push(l.part(Kind::Door, (o.u.0, o.u.0 + 0.06), r, o.z, wall));
                    parts.push(l.part(Kind::Door, (o.u.1 - 0.06, o.u.1), r, o.z, wall));
                    parts.push(l.part(Kind::Door, o.u, r, (o.z.1, o.z.1 + 0.3), wall));
                }
                let por = if panel == Material::Glass { 0.3 } else { 0.0 };
                parts.push(l.porous(Kind::Door, o.u, (deep, deep + 0.06), o.z, panel, por));
            }
        }
    }
    if u1 > at {
        parts.push(l.part(Kind::Facade, (at, u1), d, z, wall));
    }
    parts
}

/// A building on `lot`. The first list is the building itself; the others (entrance
/// steps, loading docks) stand in front of it and may be left out where they would
/// overlap a road user.
pub fn building(g: &Ground, rng: &mut ChaCha8Rng, lot: &Lot, style: Style) -> Vec<Vec<Part>> {
    let l = Lay::new(g, lot);
    let (u0, u1) = (lot.u0, lot.u0 + lot.len);
    let metal = style == Style::Warehouse;
    let wall = if metal {
        Material::Metal(rng.random_range(0.25..0.6))
    } else {
        Material::Facade(rng.random_range(0.12..0.5))
    };
    let dark = Material::Facade(rng.random_range(0.04..0.15));
    let (floors, fh, gh) = match style {
        Style::City => (
            rng.random_range(2..=6),
            rng.random_range(2.9..3.5),
            rng.random_range(3.4..4.6),
        ),
        Style::House => (
            rng.random_range(1..=3),
            rng.random_range(2.6..3.1),
            rng.random_range(2.6..3.1),
        ),
        Style::Warehouse => (1, 0.0, rng.random_range(4.5..8.0)),
    };
    let height = gh + (floors - 1) as f32 * fh;
    let skin = rng.random_range(0.3..0.45);
    let arcade = if style == Style::City && rng.random_bool(0.15) {
        rng.random_range(2.5..4.0)
    } else {
        0.0
    };
    let room = arcade + rng.random_range(3.0..6.0);
    let depth = room + rng.random_range(4.0..10.0);
    let inner = (u0 + skin, u1 - skin);
    let mut main = vec![
        // The mass behind the rooms (its face is the rooms' back wall), end walls, floors.
        l.part(Kind::Facade, (u0, u1), (room, depth), (-0.3, height), dark),
        l.part(
            Kind::Facade,
            (u0, u0 + skin),
            (0.0, room),
            (-0.3, height),
            wall,
        ),
        l.part(
            Kind::Facade,
            (u1 - skin, u1),
            (0.0, room),
            (-0.3, height),
            wall,
        ),
        l.part(
            Kind::Facade,
            inner,
            (arcade + skin, room),
            (-0.3, 0.05),
            dark,
        ),
    ];
    for f in 1..floors {
        let z = gh + (f - 1) as f32 * fh;
        main.push(l.part(Kind::Facade, inner, (skin, room), (z - 0.25, z), dark));
    }
    // Bays.
    let pitch = match style {
        Style::Warehouse => rng.random_range(4.0..8.0),
        _ => rng.random_range(1.8..3.5),
    };
    let bays = (((lot.len - 2.0 * skin) / pitch).floor() as usize).max(1);
    let pitch = (lot.len - 2.0 * skin) / bays as f32;
    let centre = |i: usize| u0 + skin + (i as f32 + 0.5) * pitch;
    let ww = (pitch * rng.random_range(0.35..0.7))
        .max(0.6)
        .min(pitch - 0.3);
    let (sill, wh) = (
        rng.random_range(0.8..1.0),
        rng.random_range(1.2..1.7f32).min(fh - 1.2),
    );
    let recess = rng.random_range(0.08..0.25f32).min(skin - 0.06);
    let blinds = rng.random_range(0.0..0.5);
    let glass = |rng: &mut ChaCha8Rng, u: (f32, f32), z: (f32, f32)| Opening {
        u,
        z,
        fill: Fill::Glass {
            recess,
            blind: if rng.random_bool(blinds) {
                rng.random_range(0.2..0.9)
            } else {
                0.0
            },
        },
    };
    // Ground storey: doors, shop windows or plain windows.
    let shop = style == Style::City && rng.random_bool(0.6);
    let door_every = rng.random_range(3..8usize);
    let first_door = rng.random_range(0..bays.min(door_every));
    let steps = if style == Style::House {
        rng.random_range(0..4u8)
    } else {
        0
    };
    let step_h = 0.16;
    let mut ground = Vec::with_capacity(bays);
    let mut extras = Vec::new();
    for i in 0..bays {
        let c = centre(i);
        let is_door = match style {
            Style::House => i == first_door,
            _ => i % door_every == first_door,
        };
        if is_door {
            let (dw, dh, panel, rec) = match style {
                Style::Warehouse => (
                    (pitch - 0.8).min(rng.random_range(3.0..5.0)),
                    rng.random_range(3.2..4.5f32).min(gh - 0.5),
                    Material::Metal(rng.random_range(0.2..0.6)),
                    0.12,
                ),
                _ => (
                    rng.random_range(1.0..1.8f32).min(pitch - 0.3),
                    rng.random_range(2.1..2.6f32)
                        .min(gh - 0.3 - f32::from(steps) * step_h),
                    match rng.random_range(0..3u8) {
                        0 => Material::Glass,
                        1 => Material::Metal(rng.random_range(0.2..0.5)),
                        _ => Material::Facade(rng.random_range(0.08..0.4)),
                    },
                    rng.random_range(0.15..1.4f32).min(room - arcade - 1.0),
                ),
            };
            let z0 = f32::from(steps) * step_h;
            ground.push(Opening {
                u: (c - dw / 2.0, c + dw / 2.0),
                z: (z0, z0 + dh),
                fill: Fill::Door { recess: rec, panel },
            });
            if steps > 0 && arcade == 0.0 {
                let stairs = (0..steps)
                    .map(|k| {
                        let out = 0.3 * f32::from(steps - k);
                        let w = dw / 2.0 + 0.3;
                        let z = (-0.1, step_h * f32::from(k + 1));
                        l.part(
                            Kind::Ramp,
                            (c - w, c + w),
                            (-out, 0.0),
                            z,
                            Material::Concrete(0.3),
                        )
                    })
                    .collect();
                extras.push(stairs);
            }
            if metal && rng.random_bool(0.3) {
                let out = rng.random_range(2.0..4.0);
                let dock = l.part(
                    Kind::Ramp,
                    (c - dw / 2.0 - 0.5, c + dw / 2.0 + 0.5),
                    (-out, 0.0),
                    (-0.2, rng.random_range(0.9..1.2)),
                    Material::Concrete(0.3),
                );
                extras.push(vec![dock]);
            }
        } else if shop {
            let z = (rng.random_range(0.3..0.6), gh - rng.random_range(0.6..1.0));
            ground.push(glass(
                rng,
                (c - pitch / 2.0 + 0.25, c + pitch / 2.0 - 0.25),
                z,
            ));
        } else if metal {
            let z = (gh - 1.5, gh - 0.6);
            ground.push(glass(rng, (c - ww / 2.0, c + ww / 2.0), z));
        } else {
            ground.push(glass(
                rng,
                (c - ww / 2.0, c + ww / 2.0),
                (sill, sill + wh.min(gh - sill - 0.3)),
            ));
        }
    }
    main.extend(storey(
        &l,
        (u0 + skin, u1 - skin),
        arcade,
        skin,
        (-0.3, gh),
        &ground,
        wall,
    ));
    if arcade > 0.0 {
        // Pillars at the front line, the arcade's ceiling above them.
        let (pr, square) = (rng.random_range(0.2..0.35), rng.random_bool(0.5));
        for i in 0..=bays {
            let u = u0 + skin + i as f32 * pitch;
            main.push(if square {
                l.part(
                    Kind::Pillar,
                    (u - pr, u + pr),
                    (0.05, 0.05 + 2.0 * pr),
                    (-0.3, gh),
                    wall,
                )
            } else {
                l.post(Kind::Pillar, (u, 0.05 + pr), pr, (-0.3, gh), wall)
            });
        }
        main.push(l.part(Kind::Pillar, inner, (0.0, arcade), (gh - 0.35, gh), wall));
    }
    if shop && rng.random_bool(0.4) && gh > 3.2 {
        let out = rng.random_range(1.0..2.0);
        let cloth = Material::Cloth(rng.random_range(0.2..0.6));
        main.push(l.part(Kind::Awning, inner, (-out, 0.0), (2.55, 2.8), cloth));
    }
    // Upper storeys: identical windows, some with balconies.
    let balcony_odds = match style {
        Style::City => rng.random_range(0.0..0.6),
        Style::House => rng.random_range(0.0..0.3),
        Style::Warehouse => 0.0,
    };
    let rail = if rng.random_bool(0.5) {
        (Material::Metal(rng.random_range(0.2..0.5)), 0.5)
    } else {
        (wall, 0.0)
    };
    for f in 1..floors {
        let z = gh + (f - 1) as f32 * fh;
        let openings: Vec<Opening> = (0..bays)
            .map(|i| {
                glass(
                    rng,
                    (centre(i) - ww / 2.0, centre(i) + ww / 2.0),
                    (sill, sill + wh),
                )
            })
            .collect();
        let band = storey(
            &l,
            (u0 + skin, u1 - skin),
            0.0,
            skin,
            (0.0, fh),
            &openings,
            wall,
        );
        main.extend(band.into_iter().map(|(k, mut p)| {
            p.zmin += z;
            p.zmax += z;
            (k, p)
        }));
        for i in 0..bays {
            if rng.random_bool(balcony_odds) {
                let (c, hw) = (centre(i), ww / 2.0 + 0.3);
                let out = rng.random_range(0.9..1.5);
                let (m, por) = rail;
                let top = (z + 0.05, z + 1.05);
                main.push(l.part(
                    Kind::Balcony,
                    (c - hw, c + hw),
                    (-out, 0.0),
                    (z - 0.15, z + 0.05),
                    wall,
                ));
                main.push(l.porous(
                    Kind::Balcony,
                    (c - hw, c + hw),
                    (-out, -out + 0.06),
                    top,
                    m,
                    por,
                ));
                main.push(l.porous(
                    Kind::Balcony,
                    (c - hw, c - hw + 0.05),
                    (-out, 0.0),
                    top,
                    m,
                    por,
                ));
                main.push(l.porous(
                    Kind::Balcony,
                    (c + hw - 0.05, c + hw),
                    (-out, 0.0),
                    top,
                    m,
                    por,
                ));
            }
        }
    }
    // Drainpipes at the ends.
    for u in [u0 + 0.2, u1 - 0.2] {
        main.push(l.post(
            Kind::Facade,
            (u, -0.07),
            0.05,
            (-0.1, height),
            Material::Metal(0.3),
        ));
    }
    let mut out = vec![main];
    out.extend(extras);
    out
}

/// A boundary wall on `lot`: optional piers and coping, maybe a gateway with a gate.
pub fn wall(g: &Ground, rng: &mut ChaCha8Rng, lot: &Lot) -> Vec<Part> {
    let l = Lay::new(g, lot);
    let (u0, u1) = (lot.u0, lot.u0 + lot.len);
    let t = rng.random_range(0.2..0.45);
    let h = rng.random_range(0.6..2.4);
    let m = if rng.random_bool(0.5) {
        Material::Facade(rng.random_range(0.15..0.5))
    } else {
        Material::Concrete(rng.random_range(0.2..0.45))
    };
    let gate = (lot.len > 6.0 && rng.random_bool(0.4)).then(|| {
        let w = rng.random_range(1.0..3.5);
        let a = rng.random_range(u0 + 1.0..u1 - 1.0 - w);
        (a, a + w)
    });
    let mut parts = Vec::new();
    let runs = match gate {
        Some((a, b)) => vec![(u0, a), (b, u1)],
        None => vec![(u0, u1)],
    };
    for (a, b) in runs {
        parts.push(l.part(Kind::Wall, (a, b), (0.0, t), (-0.1, h), m));
        if h < 1.5 {
            parts.push(l.part(Kind::Wall, (a, b), (-0.04, t + 0.04), (h, h + 0.06), m));
        }
    }
    if rng.random_bool(0.5) {
        let gap = rng.random_range(2.5..5.0);
        let mut u = u0;
        while u <= u1 {
            if gate.is_none_or(|(a, b)| u < a - 0.3 || u > b + 0.3) {
                let p = (u.max(u0 + 0.25) - 0.25, u.max(u0 + 0.25) + 0.25);
                parts.push(l.part(Kind::Wall, p, (-0.05, t + 0.05), (-0.1, h + 0.15), m));
            }
            u += gap;
        }
    }
    if let Some((a, b)) = gate.filter(|_| rng.random_bool(0.5)) {
        let gm = Material::Metal(rng.random_range(0.2..0.5));
        parts.push(l.porous(Kind::Fence, (a, b), (0.0, 0.05), (0.0, h.max(1.0)), gm, 0.6));
    }
    parts
}

/// A fence on `lot`: chain-link mesh, railings, post and rail, boards, construction
/// hoarding or post and wire; posts every 2–3 m.
pub fn fence(g: &Ground, rng: &mut ChaCha8Rng, lot: &Lot) -> Vec<Part> {
    let l = Lay::new(g, lot);
    let (u0, u1) = (lot.u0, lot.u0 + lot.len);
    let kind = rng.random_range(0..6u8);
    let h = match kind {
        0 => rng.random_range(1.2..2.4),
        1 => rng.random_range(0.9..1.8),
        2 | 5 => rng.random_range(0.9..1.4),
        3 => rng.random_range(1.2..2.0),
        _ => rng.random_range(1.8..2.4),
    };
    let metal = Material::Metal(rng.random_range(0.25..0.55));
    let wood = Material::Bark;
    let gap = rng.random_range(2.0..3.0);
    let n = ((lot.len / gap).ceil() as usize).max(1);
    let gap = lot.len / n as f32;
    let mut parts = Vec::with_capacity(4 * n + 1);
    for i in 0..=n {
        let u = u0 + i as f32 * gap;
        parts.push(match kind {
            0 | 1 => l.post(
                Kind::Fence,
                (u, 0.03),
                rng.random_range(0.025..0.045),
                (-0.1, h + 0.05),
                metal,
            ),
            4 => l.part(
                Kind::Fence,
                (u - 0.3, u + 0.3),
                (-0.1, 0.1),
                (-0.1, 0.15),
                Material::Concrete(0.35),
            ),
            _ => l.part(
                Kind::Fence,
                (u - 0.06, u + 0.06),
                (-0.03, 0.09),
                (-0.1, h + 0.05),
                wood,
            ),
        });
    }
    let panel = (0.0, 0.02);
    match kind {
        0 => {
            let por = rng.random_range(0.65..0.85);
            parts.push(l.porous(Kind::Fence, (u0, u1), panel, (0.0, h), metal, por));
            parts.push(l.part(Kind::Fence, (u0, u1), (-0.02, 0.04), (h - 0.04, h), metal));
        }
        1 => {
            let por = rng.random_range(0.5..0.7);
            parts.push(l.porous(Kind::Fence, (u0, u1), panel, (0.1, h - 0.05), metal, por));
            for z in [(0.05, 0.1), (h - 0.05, h)] {
                parts.push(l.part(Kind::Fence, (u0, u1), (-0.02, 0.04), z, metal));
            }
        }
        2 => {
            for k in 0..rng.random_range(2..4) {
                let z = h * (0.35 + 0.3 * k as f32);
                parts.push(l.part(Kind::Fence, (u0, u1), (0.0, 0.05), (z - 0.08, z), wood));
            }
        }
        3 => parts.push(l.part(
            Kind::Fence,
            (u0, u1),
            (0.0, 0.03),
            (0.0, h),
            Material::Facade(rng.random_range(0.15..0.4)),
        )),
        4 => parts.push(l.part(
            Kind::Fence,
            (u0, u1),
            (0.0, 0.03),
            (0.1, h),
            Material::Facade(rng.random_range(0.4..0.8)),
        )),
        _ => {}
    }
    parts
}

/// A ragged hedge on `lot`: short segments of varying height and depth, with tufts on
/// top; porous, so some rays reach into it.
pub fn hedge(g: &Ground, rng: &mut ChaCha8Rng, lot: &Lot) -> Vec<Part> {
    let l = Lay::new(g, lot);
    let h = rng.random_range(0.5..2.2);
    let d = rng.random_range(0.6..2.5);
    let leaf = rng.random_range(0.12..0.3);
    let por = rng.random_range(0.15..0.35);
    let mut parts = Vec::new();
    let mut u = lot.u0;
    let end = lot.u0 + lot.len;
    while u < end - 0.3 {
        let seg = rng.random_range(0.8..1.6f32).min(end - u);
        let top = h + rng.random_range(-0.2..0.2);
        let (d0, d1) = (
            rng.random_range(-0.1..0.1),
            d + rng.random_range(-0.15..0.15),
        );
        let m = Material::Foliage(leaf + rng.random_range(-0.03..0.03));
        parts.push(l.porous(Kind::Hedge, (u, u + seg), (d0, d1), (-0.1, top), m, por));
        if rng.random_bool(0.5) {
            let r = rng.random_range(0.2..0.4);
            let at = (u + seg / 2.0, rng.random_range(r..(d1 - r).max(r + 0.01)));
            let tuft = l.f.round(
                Kind::Hedge,
                (at.0 - l.mid, l.side * at.1),
                r,
                (top - 0.1, top + 0.25),
                m,
                0.4,
            );
            parts.push(tuft);
        }
        u += seg;
    }
    parts
}
