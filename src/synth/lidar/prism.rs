//! The geometry of one azimuth column against the world's vertical prisms: where a
//! horizontal ray enters and leaves a footprint (slab test for a box, quadratic for a
//! circle) and through which side, the 1° azimuth sectors prisms are bucketed into, where
//! a beam of one elevation enters the prism's height range, and a hit in the prism's own
//! frame. The ray caster (`super`) runs these once per column and per beam.

use crate::synth::world::{Footprint, Prim, World};

/// Width of one azimuth sector, degrees.
const SECTOR_DEG: f32 = 1.0;

/// Face of a prism a ray entered through.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(super) enum Face {
    /// A side; horizontal unit normal and (for rectangles) the local axis it faces
    /// (0 along the heading, 1 across).
    Side {
        nx: f32,
        ny: f32,
        axis: u8,
    },
    Top,
    Bottom,
}

/// A column's horizontal interval through one prism.
#[derive(Debug, Clone, Copy)]
pub(super) struct Span {
    /// The prism, an index into the world's prisms.
    pub(super) prim: u32,
    /// Horizontal distance where the column enters its footprint.
    pub(super) s0: f32,
    /// Horizontal distance where it leaves.
    pub(super) s1: f32,
    /// The side it enters through.
    pub(super) face: Face,
}

/// Horizontal ray from the origin with unit direction (c, s) against a footprint:
/// the entry and exit distances and the side the ray enters through.
pub(super) fn span_2d(foot: &Footprint, c: f32, s: f32) -> Option<(f32, f32, Face)> {
    match *foot {
        Footprint::Rect {
            cx,
            cy,
            hl,
            hw,
            yaw,
        } => {
            let (sy, cyaw) = yaw.sin_cos();
            // Origin and direction in the box's frame.
            let ox = -(cyaw * cx + sy * cy);
            let oy = -(-sy * cx + cyaw * cy);
            let dx = cyaw * c + sy * s;
            let dy = -sy * c + cyaw * s;
            let slab = |o: f32, d: f32, h: f32| -> Option<(f32, f32)> {
                if d.abs() < 1e-9 {
                    (o.abs() <= h).then_some((f32::NEG_INFINITY, f32::INFINITY))
                } else {
                    let (t0, t1) = ((-h - o) / d, (h - o) / d);
                    Some((t0.min(t1), t0.max(t1)))
                }
            };
            let (ax0, ax1) = slab(ox, dx, hl)?;
            let (ay0, ay1) = slab(oy, dy, hw)?;
            let (t0, t1) = (ax0.max(ay0), ax1.min(ay1));
            if t1 <= t0.max(0.0) {
                return None;
            }
            // The entry face is the slab entered last; its outward normal opposes the ray.
            let face = if ax0 >= ay0 {
                let n = -dx.signum();
                Face::Side {
                    nx: cyaw * n,
                    ny: sy * n,
                    axis: 0,
                }
            } else {
                let n = -dy.signum();
                Face::Side {
                    nx: -sy * n,
                    ny: cyaw * n,
                    axis: 1,
                }
            };
            Some((t0, t1, face))
        }
        Footprint::Circle { cx, cy, r } => {
            let b = c * cx + s * cy;
            let disc = b * b - (cx * cx + cy * cy - r * r);
            if disc <= 0.0 {
                return None;
            }
            let q = disc.sqrt();
            let (t0, t1) = (b - q, b + q);
            if t1 <= t0.max(0.0) {
                return None;
            }
            let (px, py) = (t0 * c - cx, t0 * s - cy);
            let inv = 1.0 / r;
            Some((
                t0,
                t1,
                Face::Side {
                    nx: px * inv,
                    ny: py * inv,
                    axis: 0,
                },
            ))
        }
    }
}

/// A point of `prim` in the prism's own frame (along its heading, across it, up from
/// its bottom).
pub(super) fn local_coords(prim: &Prim, x: f32, y: f32, z: f32) -> [f32; 3] {
    match prim.foot {
        Footprint::Rect { cx, cy, yaw, .. } => {
            let (s, c) = yaw.sin_cos();
            let (dx, dy) = (x - cx, y - cy);
            [c * dx + s * dy, -s * dx + c * dy, z - prim.zmin]
        }
        Footprint::Circle { cx, cy, .. } => [x - cx, y - cy, z - prim.zmin],
    }
}

/// The 1° azimuth sector of `az_deg` among `n`.
pub(super) fn sector_of(az_deg: f32, n: usize) -> usize {
    ((az_deg / SECTOR_DEG).floor() as i64).rem_euclid(n as i64) as usize
}

/// Buckets prism indices by 1° azimuth sector of their angular extent.
pub(super) fn sectors(world: &World, max_range: f32) -> Vec<Vec<u32>> {
    let n = (360.0 / SECTOR_DEG).round() as usize;
    let mut out = vec![Vec::new(); n];
    for (i, p) in world.prims.iter().enumerate() {
        let (cx, cy, r) = p.foot.centre_radius();
        let d = cx.hypot(cy);
        if d - r > max_range {
            continue;
        }
        if d <= r + 1e-3 {
            out.iter_mut().for_each(|v| v.push(i as u32));
            continue;
        }
        let centre = cy.atan2(cx).to_degrees();
        let half = (r / d).asin().to_degrees() + 0.01;
        let lo = ((centre - half) / SECTOR_DEG).floor() as i64;
        let hi = ((centre + half) / SECTOR_DEG).floor() as i64;
        for k in lo..=hi {
            out[k.rem_euclid(n as i64) as usize].push(i as u32);
        }
    }
    out
}

/// Where a beam with slope `k` (`tan` of its elevation) enters the prism of `sp`, and
/// through which face; `None` when it passes above or below. `inv_k` is `1 / k` (the caller
/// computes it once a beam).
pub(super) fn clip(sp: &Span, p: &Prim, k: f32, inv_k: f32) -> Option<(f32, Face)> {
    let (zs0, zs1) = if k > 1e-6 {
        (p.zmin * inv_k, p.zmax * inv_k)
    } else if k < -1e-6 {
        (p.zmax * inv_k, p.zmin * inv_k)
    } else if p.zmin <= 0.0 && p.zmax >= 0.0 {
        (f32::NEG_INFINITY, f32::INFINITY)
    } else {
        return None;
    };
    let e = sp.s0.max(zs0).max(0.0);
    let x = sp.s1.min(zs1);
    (e < x).then(|| {
        let face = if e == sp.s0 {
            sp.face
        } else if k < 0.0 {
            Face::Top
        } else {
            Face::Bottom
        };
        (e, face)
    })
}

/// One beam: `tan`, `cos` and `sin` of its elevation.
pub(super) type Beam = (f32, f32, f32);

/// A beam at `elevation_deg`.
pub(super) fn beam(elevation_deg: f32) -> Beam {
    let (s, c) = elevation_deg.to_radians().sin_cos();
    (s / c, c, s)
}
