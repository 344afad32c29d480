//! Ray casting for a simulated rotating 64-beam LiDAR (after the Velodyne HDL-64E that
//! recorded KITTI).
//!
//! The world is a road surface (a slightly sloped, slightly bumpy plane) plus vertical
//! prisms: oriented boxes and vertical cylinders with a bottom and a top height. Because
//! every prism is vertical, a ray's horizontal path is the same for all 64 beams of one
//! azimuth column: the 2D footprint intersection (slab test for a box, quadratic for a
//! circle) is computed once per column and each beam only clips that horizontal
//! interval against the height range (`z = s·tan(elevation)` along the horizontal
//! distance `s`). Prisms are bucketed into 1° azimuth sectors by their angular extent,
//! so a column only looks at the few prisms it can see. Nearest hit wins, so occlusion
//! falls out of the ray casting; porous prisms (foliage) let a fraction of rays through
//! to the next hit.

use super::world::{Footprint, Material, Owner, Prim, World};
use crate::pointcloud::Point;
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// The beam layout and noise model of the simulated sensor.
#[derive(Debug, Clone, PartialEq)]
pub struct LidarSpec {
    /// Beam elevations in degrees (positive up), one per laser.
    pub elevations_deg: Vec<f32>,
    /// Horizontal angle between two firings of one laser, degrees.
    pub azimuth_step_deg: f32,
    /// Farthest range that returns a point, metres.
    pub max_range: f32,
    /// Nearest range that returns a point, metres.
    pub min_range: f32,
    /// Standard deviation of the range noise along the ray, metres.
    pub range_noise: f32,
    /// Probability that a return is lost regardless of the target.
    pub dropout: f32,
}

impl LidarSpec {
    /// The HDL-64E layout: an upper block of 32 lasers from +2.0° to −8.33° and a lower
    /// block of 32 from −8.83° to −24.9° (denser above, as on the real sensor).
    pub fn hdl64e(azimuth_step_deg: f32, max_range: f32, range_noise: f32, dropout: f32) -> Self {
        let block = |a: f32, b: f32| (0..32).map(move |i| a + (b - a) * i as f32 / 31.0);
        LidarSpec {
            elevations_deg: block(2.0, -8.33).chain(block(-8.83, -24.9)).collect(),
            azimuth_step_deg,
            max_range,
            min_range: 1.0,
            range_noise,
            dropout,
        }
    }

    /// Number of firings per laser in one revolution.
    pub fn columns(&self) -> usize {
        (360.0 / self.azimuth_step_deg)
            .round()
            .clamp(1.0, 360_000.0) as usize
    }
}

/// Per-object ray statistics of one scan.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct ObjectRays {
    /// Rays that pass through the object within range (ignoring everything else).
    pub rays: u32,
    /// Of those, rays whose nearest hit is the object.
    pub visible: u32,
    /// Of those, rays stopped by something else nearer.
    pub blocked: u32,
    /// Points returned from the object (after dropouts).
    pub points: u32,
}

impl ObjectRays {
    /// Fraction of the object's rays blocked by something nearer (0 when unseen).
    pub fn blocked_fraction(&self) -> f32 {
        if self.rays == 0 {
            0.0
        } else {
            self.blocked as f32 / self.rays as f32
        }
    }
}

/// The result of one revolution.
#[derive(Debug, Clone, PartialEq)]
pub struct Scan {
    /// Returned points.
    pub points: Vec<Point>,
    /// Ray statistics per labelled object.
    pub objects: Vec<ObjectRays>,
}

const SECTOR_DEG: f32 = 1.0;
const GROUND: u32 = u32::MAX;

/// Face of a prism a ray entered through.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Face {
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
struct Span {
    prim: u32,
    s0: f32,
    s1: f32,
    face: Face,
}

#[derive(Debug, Clone, Copy)]
struct Hit {
    prim: u32,
    s: f32,
    face: Face,
    skipped: bool,
}

/// Horizontal ray from the origin with unit direction (c, s) against a footprint:
/// the entry and exit distances and the side the ray enters through.
fn span_2d(foot: &Footprint, c: f32, s: f32) -> Option<(f32, f32, Face)> {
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

/// Reflectance of a prism's surface at a hit: base value before range fall-off.
/// `local` is the hit in the prism's frame (along, across, height above its bottom).
fn surface_reflectance(prim: &Prim, face: Face, local: [f32; 3]) -> f32 {
    match prim.material {
        Material::Paint(base) => {
            if let (Footprint::Rect { hw, .. }, Face::Side { axis: 0, .. }) = (prim.foot, face) {
                let [_, across, up] = local;
                if across.abs() < 0.27 && (0.12..0.3).contains(&up) {
                    return 0.95; // number plate
                }
                if across.abs() > hw - 0.35 && (0.3..0.5).contains(&up) {
                    return 0.8; // lamps
                }
            }
            base
        }
        Material::Glass => 0.06,
        Material::Rubber => 0.04,
        Material::Cloth(b) | Material::Facade(b) | Material::Foliage(b) => b,
        Material::Metal(b) | Material::Concrete(b) => b,
        Material::Bike => {
            if local[2] > 0.3 && local[2] < 0.5 {
                0.7
            } else {
                0.4
            }
        }
        Material::Bark => 0.25,
        Material::Ego => 0.0,
    }
}

fn local_coords(prim: &Prim, x: f32, y: f32, z: f32) -> [f32; 3] {
    match prim.foot {
        Footprint::Rect { cx, cy, yaw, .. } => {
            let (s, c) = yaw.sin_cos();
            let (dx, dy) = (x - cx, y - cy);
            [c * dx + s * dy, -s * dx + c * dy, z - prim.zmin]
        }
        Footprint::Circle { cx, cy, .. } => [x - cx, y - cy, z - prim.zmin],
    }
}

fn sector_of(az_deg: f32, n: usize) -> usize {
    ((az_deg / SECTOR_DEG).floor() as i64).rem_euclid(n as i64) as usize
}

/// Buckets prism indices by 1° azimuth sector of their angular extent.
fn sectors(world: &World, max_range: f32) -> Vec<Vec<u32>> {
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

/// Casts one revolution of the sensor through `world`, drawing noise from `rng`.
pub fn scan(spec: &LidarSpec, world: &World, rng: &mut ChaCha8Rng) -> Scan {
    let beams: Vec<(f32, f32, f32)> = spec
        .elevations_deg
        .iter()
        .map(|e| {
            let (s, c) = e.to_radians().sin_cos();
            (s / c, c, s)
        })
        .collect();
    let cols = spec.columns();
    let step = 360.0 / cols as f32;
    let sect = sectors(world, spec.max_range);
    let n_sect = sect.len();
    let mut objects = vec![ObjectRays::default(); world.objects];
    let mut mark = vec![u32::MAX; world.objects];
    let mut points = Vec::with_capacity(cols * beams.len() / 2);
    let mut spans: Vec<Span> = Vec::with_capacity(64);
    let mut hits: Vec<Hit> = Vec::with_capacity(16);
    let g = &world.ground;
    let mut ray_id = 0u32;

    for j in 0..cols {
        // Azimuth 0 points backwards, as the real sensor's scans start.
        let az = -180.0 + (j as f32 + 0.5) * step;
        let (s, c) = az.to_radians().sin_cos();
        let sector = sector_of(az, n_sect);
        spans.clear();
        for &pi in &sect[sector] {
            let p = &world.prims[pi as usize];
            if let Some((s0, s1, face)) = span_2d(&p.foot, c, s)
                && s0 < spec.max_range
            {
                spans.push(Span {
                    prim: pi,
                    s0,
                    s1,
                    face,
                });
            }
        }
        // Denominator of the plane intersection without the elevation term.
        let plane_dir = g.gx * c + g.gy * s;
        for &(k, cos_el, sin_el) in &beams {
            ray_id = ray_id.wrapping_add(1);
            hits.clear();
            for sp in &spans {
                let p = &world.prims[sp.prim as usize];
                let (zs0, zs1) = if k > 1e-6 {
                    (p.zmin / k, p.zmax / k)
                } else if k < -1e-6 {
                    (p.zmax / k, p.zmin / k)
                } else if p.zmin <= 0.0 && p.zmax >= 0.0 {
                    (f32::NEG_INFINITY, f32::INFINITY)
                } else {
                    continue;
                };
                let e = sp.s0.max(zs0).max(0.0);
                let x = sp.s1.min(zs1);
                if e < x {
                    let face = if e == sp.s0 {
                        sp.face
                    } else if k < 0.0 {
                        Face::Top
                    } else {
                        Face::Bottom
                    };
                    hits.push(Hit {
                        prim: sp.prim,
                        s: e,
                        face,
                        skipped: false,
                    });
                }
            }
            let denom = k - plane_dir;
            if denom < -1e-6 {
                let sg = g.z0 / denom;
                if sg > 0.0 && sg <= spec.max_range * cos_el {
                    hits.push(Hit {
                        prim: GROUND,
                        s: sg,
                        face: Face::Top,
                        skipped: false,
                    });
                }
            }
            // Nearest hit, letting porous prisms pass some rays.
            let chosen = loop {
                let mut best: Option<usize> = None;
                for (i, h) in hits.iter().enumerate() {
                    if !h.skipped && best.is_none_or(|b| h.s < hits[b].s) {
                        best = Some(i);
                    }
                }
                match best {
                    Some(b) if hits[b].prim != GROUND => {
                        let por = world.prims[hits[b].prim as usize].porosity;
                        if por > 0.0 && rng.random::<f32>() < por {
                            hits[b].skipped = true;
                            continue;
                        }
                        break Some(b);
                    }
                    other => break other,
                }
            };
            let chosen_hit = chosen.map(|b| hits[b]);
            let chosen_owner = chosen_hit
                .and_then(|h| (h.prim != GROUND).then(|| world.prims[h.prim as usize].owner));
            // Occlusion bookkeeping for the objects this ray passes through.
            for h in &hits {
                if h.prim == GROUND || h.s / cos_el > spec.max_range {
                    continue;
                }
                if let Owner::Object(o) = world.prims[h.prim as usize].owner {
                    let o = o as usize;
                    if mark[o] == ray_id {
                        continue;
                    }
                    mark[o] = ray_id;
                    objects[o].rays += 1;
                    match (chosen_owner, chosen_hit) {
                        (Some(Owner::Object(w)), _) if w as usize == o => objects[o].visible += 1,
                        (Some(_), Some(ch)) if ch.s < h.s => objects[o].blocked += 1,
                        _ => {}
                    }
                }
            }
            let Some(hit) = chosen_hit else { continue };
            let range = hit.s / cos_el;
            if range > spec.max_range || range < spec.min_range {
                continue;
            }
            let (mut x, mut y, mut z) = (hit.s * c, hit.s * s, hit.s * k);
            let (base, cos_inc, owner) = if hit.prim == GROUND {
                let b = g.bump_at(x, y);
                z += b;
                // Normal of the plane is about (−gx, −gy, 1): the incidence is sin(−el).
                (
                    g.reflectance(x, y),
                    (-sin_el + plane_dir * cos_el).abs(),
                    None,
                )
            } else {
                let p = &world.prims[hit.prim as usize];
                if p.material == Material::Ego {
                    continue;
                }
                let cos_inc = match hit.face {
                    Face::Side { nx, ny, .. } => (cos_el * (nx * c + ny * s)).abs(),
                    Face::Top | Face::Bottom => sin_el.abs(),
                };
                let local = local_coords(p, x, y, z);
                (
                    surface_reflectance(p, hit.face, local),
                    cos_inc,
                    Some(p.owner),
                )
            };
            // Returns: a fixed dropout rate plus weak echoes lost at range / grazing angles.
            let signal = base * (0.3 + 0.7 * cos_inc) / (1.0 + (range / 40.0).powi(2));
            let u: f32 = rng.random();
            let threshold: f32 = rng.random::<f32>() * 0.012;
            if u < spec.dropout || signal < threshold {
                continue;
            }
            let noise: f32 = StandardNormal.sample(rng);
            let scale = (range + noise * spec.range_noise) / range;
            x *= scale;
            y *= scale;
            z *= scale;
            let rn: f32 = StandardNormal.sample(rng);
            let refl =
                base * (0.85 + 0.15 * cos_inc) * (1.0 - 0.2 * range / spec.max_range) + 0.025 * rn;
            points.push(Point::new(x, y, z, refl.clamp(0.0, 1.0)));
            if let Some(Owner::Object(o)) = owner {
                objects[o as usize].points += 1;
            }
        }
    }
    Scan { points, objects }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::synth::world::Ground;
    use rand::SeedableRng;

    fn flat() -> Ground {
        Ground {
            z0: -1.73,
            gx: 0.0,
            gy: 0.0,
            bump: 0.0,
            phase: [0.0, 0.0],
            heading: 0.0,
            lines: vec![(1.75, true)],
            road: (-7.0, 7.0),
            asphalt: 0.2,
            terrain: 0.25,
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
}
