//! Ray casting for a simulated rotating multi-beam LiDAR (by default the Velodyne
//! HDL-64E that recorded KITTI; the beam layouts are in module `sensors`, the
//! reflectance and return model in module `optics`).
//!
//! The world is a road surface (a sloped, cambered, slightly bumpy plane) plus vertical
//! prisms: oriented boxes and vertical cylinders with a bottom and a top height. Because
//! every prism is vertical, a ray's horizontal path is the same for all 64 beams of one
//! azimuth column: the 2D footprint intersection (slab test for a box, quadratic for a
//! circle) is computed once per column and each beam only clips that horizontal
//! interval against the height range (`z = s·tan(elevation)` along the horizontal
//! distance `s`). Prisms are bucketed into 1° azimuth sectors by their angular extent,
//! so a column only looks at the few prisms it can see. Nearest hit wins, so occlusion
//! falls out of the ray casting; porous prisms (foliage, mesh fences, glass) let a
//! fraction of rays through to the next hit.
//!
//! The column geometry (footprint spans, sectors, height clipping) is in `prism.rs`; this
//! file is the caster over it, with the sensor's spec and the scan it returns.

mod prism;

use super::optics;
use super::world::{Material, Owner, World};
use crate::pointcloud::Point;
use crate::velodyne::SensorType;
use prism::{Beam, Face, Span, beam, clip, local_coords, sector_of, sectors, span_2d};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};

/// The beam layout and noise model of the simulated sensor: a built-in Velodyne's
/// ([`LidarSpec::new`]) or a sensor spec's (`SensorSpec::lidar`).
#[derive(Debug, Clone, PartialEq)]
pub struct LidarSpec {
    /// Beam elevations in degrees (positive up), one per laser, top to bottom.
    pub elevations_deg: Vec<f32>,
    /// Per laser (as `elevations_deg`), the azimuth offset in degrees added to the
    /// column's azimuth; empty: every laser of a column fires at its azimuth.
    pub azimuth_offsets_deg: Vec<f32>,
    /// Horizontal angle between two firings of one laser, degrees.
    pub azimuth_step_deg: f32,
    /// Farthest range that returns a point, metres.
    pub max_range: f32,
    /// Nearest range that returns a point, metres.
    pub min_range: f32,
    /// Standard deviation of the range noise along the ray, metres.
    pub range_noise: f32,
    /// Growth of that standard deviation with range, metres per metre.
    pub range_noise_per_m: f32,
    /// Probability that a return is lost regardless of the target.
    pub dropout: f32,
    /// How reflectance becomes the reported value, and which weak echoes are lost.
    pub intensity: optics::Intensity,
}

impl LidarSpec {
    /// The beam layout of `sensor` (see [`SensorType::beam_elevations_deg`]) with the given
    /// azimuth step (degrees), maximum range (metres), range noise (metres, σ) and
    /// random dropout probability.
    pub fn new(
        sensor: SensorType,
        azimuth_step_deg: f32,
        max_range: f32,
        range_noise: f32,
        dropout: f32,
    ) -> Self {
        LidarSpec {
            elevations_deg: sensor.beam_elevations_deg(),
            azimuth_offsets_deg: Vec::new(),
            azimuth_step_deg,
            max_range,
            min_range: 1.0,
            range_noise,
            range_noise_per_m: 0.0,
            dropout,
            intensity: optics::Intensity::of(sensor),
        }
    }

    /// The HDL-64E layout (KITTI's sensor; see [`SensorType::Hdl64e`]).
    pub fn hdl64e(azimuth_step_deg: f32, max_range: f32, range_noise: f32, dropout: f32) -> Self {
        Self::new(
            SensorType::Hdl64e,
            azimuth_step_deg,
            max_range,
            range_noise,
            dropout,
        )
    }

    /// The lasers grouped by azimuth offset (ascending), each group's beams in the order of
    /// `elevations_deg`: one group at offset 0 when there are no offsets.
    fn beam_groups(&self) -> Vec<(f32, Vec<Beam>)> {
        let offsets = &self.azimuth_offsets_deg;
        if offsets.iter().all(|o| *o == 0.0) {
            return vec![(0.0, self.elevations_deg.iter().map(|e| beam(*e)).collect())];
        }
        let mut distinct = offsets.clone();
        distinct.sort_by(f32::total_cmp);
        distinct.dedup();
        distinct
            .into_iter()
            .map(|o| {
                let beams = self
                    .elevations_deg
                    .iter()
                    .zip(offsets)
                    .filter(|(_, off)| **off == o)
                    .map(|(e, _)| beam(*e))
                    .collect();
                (o, beams)
            })
            .collect()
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

/// The `prim` of a hit on the road surface.
const GROUND: u32 = u32::MAX;

/// Where one beam of a column enters a prism (or meets the ground): the horizontal
/// distance `s` and the face; `skipped` once a porous prism has let the ray through.
#[derive(Debug, Clone, Copy)]
struct Hit {
    prim: u32,
    s: f32,
    face: Face,
    skipped: bool,
}

/// One simulated ray's return: the point (LiDAR frame, reflectance in [0, 1]) and its
/// range along the ray, noise included.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RayHit {
    /// The point.
    pub point: Point,
    /// Its distance from the sensor, metres.
    pub range: f32,
}

/// A ray caster over one world: the per-column prism lists and the per-object counts.
struct Caster<'a> {
    spec: &'a LidarSpec,
    world: &'a World,
    sect: Vec<Vec<u32>>,
    objects: Vec<ObjectRays>,
    mark: Vec<u32>,
    statics: Vec<Span>,
    objs: Vec<Span>,
    hits: Vec<Hit>,
    heading: (f32, f32),
    ray_id: u32,
    /// The current column's direction and `gx·c + gy·s`.
    c: f32,
    s: f32,
    plane_dir: f32,
}

impl<'a> Caster<'a> {
    fn new(spec: &'a LidarSpec, world: &'a World) -> Self {
        Caster {
            spec,
            world,
            sect: sectors(world, spec.max_range),
            objects: vec![ObjectRays::default(); world.objects],
            mark: vec![u32::MAX; world.objects],
            statics: Vec::with_capacity(128),
            objs: Vec::with_capacity(16),
            hits: Vec::with_capacity(16),
            heading: world.ground.heading.sin_cos(),
            ray_id: 0,
            c: 1.0,
            s: 0.0,
            plane_dir: 0.0,
        }
    }

    /// Aims at azimuth `az` (degrees, counter-clockwise from +x): the prisms a vertical
    /// plane there crosses, background sorted by entry distance.
    fn column(&mut self, az: f32) {
        let (s, c) = az.to_radians().sin_cos();
        let sector = sector_of(az, self.sect.len());
        self.statics.clear();
        self.objs.clear();
        for &pi in &self.sect[sector] {
            let p = &self.world.prims[pi as usize];
            if let Some((s0, s1, face)) = span_2d(&p.foot, c, s)
                && s0 < self.spec.max_range
            {
                let span = Span {
                    prim: pi,
                    s0,
                    s1,
                    face,
                };
                match p.owner {
                    Owner::Object(_) => self.objs.push(span),
                    Owner::Static => self.statics.push(span),
                }
            }
        }
        self.statics.sort_unstable_by(|a, b| a.s0.total_cmp(&b.s0));
        let g = &self.world.ground;
        // Denominator of the plane intersection without the elevation term.
        (self.c, self.s, self.plane_dir) = (c, s, g.gx * c + g.gy * s);
    }

    /// Casts one beam of the current column.
    fn ray(&mut self, (k, cos_el, sin_el): Beam, rng: &mut ChaCha8Rng) -> Option<RayHit> {
        let (spec, world) = (self.spec, self.world);
        let g = &world.ground;
        let (c, s, plane_dir, heading) = (self.c, self.s, self.plane_dir, self.heading);
        self.ray_id = self.ray_id.wrapping_add(1);
        let ray_id = self.ray_id;
        let hits = &mut self.hits;
        hits.clear();
        // The road first: the plane, then two fixed-point steps for camber and bumps.
        let mut best = f32::INFINITY;
        let mut best_hit = None;
        let denom = k - plane_dir;
        let inv_k = 1.0 / k;
        if denom < -1e-6 {
            let inv = 1.0 / denom;
            let mut sg = g.z0 * inv;
            if sg > 0.0 && sg < 1.5 * spec.max_range {
                sg = (g.z0 + g.relief_with(sg * c, sg * s, heading)) * inv;
                sg = (g.z0 + g.offset_with(sg * c, sg * s, heading)) * inv;
                if sg > 0.0 && sg <= spec.max_range * cos_el {
                    best = sg;
                    best_hit = Some(Hit {
                        prim: GROUND,
                        s: sg,
                        face: Face::Top,
                        skipped: false,
                    });
                }
            }
        }
        for sp in &self.statics {
            if sp.s0 >= best {
                break;
            }
            let p = &world.prims[sp.prim as usize];
            let Some((e, face)) = clip(sp, p, k, inv_k) else {
                continue;
            };
            if e >= best {
                continue;
            }
            let hit = Hit {
                prim: sp.prim,
                s: e,
                face,
                skipped: false,
            };
            if p.porosity > 0.0 {
                hits.push(hit);
            } else {
                best = e;
                best_hit = Some(hit);
            }
        }
        hits.extend(best_hit);
        for sp in &self.objs {
            if let Some((e, face)) = clip(sp, &world.prims[sp.prim as usize], k, inv_k) {
                hits.push(Hit {
                    prim: sp.prim,
                    s: e,
                    face,
                    skipped: false,
                });
            }
        }
        // Nearest hit, letting porous prisms (foliage, mesh, glass) pass some rays.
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
        let chosen_owner =
            chosen_hit.and_then(|h| (h.prim != GROUND).then(|| world.prims[h.prim as usize].owner));
        // Occlusion bookkeeping for the objects this ray passes through.
        for h in hits.iter() {
            if h.prim == GROUND || h.s / cos_el > spec.max_range {
                continue;
            }
            if let Owner::Object(o) = world.prims[h.prim as usize].owner {
                let o = o as usize;
                if self.mark[o] == ray_id {
                    continue;
                }
                self.mark[o] = ray_id;
                self.objects[o].rays += 1;
                match (chosen_owner, chosen_hit) {
                    (Some(Owner::Object(w)), _) if w as usize == o => self.objects[o].visible += 1,
                    (Some(_), Some(ch)) if ch.s < h.s => self.objects[o].blocked += 1,
                    _ => {}
                }
            }
        }
        let hit = chosen_hit?;
        let range = hit.s / cos_el;
        if range > spec.max_range || range < spec.min_range {
            return None;
        }
        let (mut x, mut y, mut z) = (hit.s * c, hit.s * s, hit.s * k);
        let (surface, cos_inc, owner) = if hit.prim == GROUND {
            // Normal of the plane is about (−gx, −gy, 1): the incidence is sin(−el).
            (
                optics::Surface::Matte(g.reflectance_with(x, y, heading)),
                (-sin_el + plane_dir * cos_el).abs(),
                None,
            )
        } else {
            let p = &world.prims[hit.prim as usize];
            if p.material == Material::Ego {
                return None;
            }
            let (cos_inc, axis0) = match hit.face {
                Face::Side { nx, ny, axis } => ((cos_el * (nx * c + ny * s)).abs(), axis == 0),
                Face::Top | Face::Bottom => (sin_el.abs(), false),
            };
            let local = local_coords(p, x, y, z);
            (optics::surface(p, axis0, local), cos_inc, Some(p.owner))
        };
        let bright = optics::reflect(surface, cos_inc, rng)?;
        let refl = optics::echo(bright, range, &spec.intensity, spec.dropout, rng)?;
        let noise: f32 = StandardNormal.sample(rng);
        let sigma = spec.range_noise + spec.range_noise_per_m * range;
        let scale = (range + noise * sigma) / range;
        x *= scale;
        y *= scale;
        z *= scale;
        if let Some(Owner::Object(o)) = owner {
            self.objects[o as usize].points += 1;
        }
        Some(RayHit {
            point: Point::new(x, y, z, refl),
            range: range * scale,
        })
    }
}

/// Casts one revolution of the sensor through `world`, drawing noise from `rng`.
///
/// Per azimuth column the background prisms it crosses are sorted by entry distance, so
/// a beam stops looking once the nearest solid hit so far (or the road) is closer than
/// the next prism; labelled objects are always tested, for their occlusion statistics.
pub fn scan(spec: &LidarSpec, world: &World, rng: &mut ChaCha8Rng) -> Scan {
    let groups = spec.beam_groups();
    let cols = spec.columns();
    let step = 360.0 / cols as f32;
    let mut caster = Caster::new(spec, world);
    let mut points = Vec::with_capacity(cols * spec.elevations_deg.len() * 3 / 4);
    for j in 0..cols {
        // Azimuth 0 points backwards, as the real sensor's scans start.
        let az = -180.0 + (j as f32 + 0.5) * step;
        for (offset, beams) in &groups {
            // A laser's azimuth offset shifts its column (module docs: a column's
            // geometry is shared by the beams that fire along it).
            caster.column(if *offset == 0.0 { az } else { az + offset });
            for &b in beams {
                points.extend(caster.ray(b, rng).map(|h| h.point));
            }
        }
    }
    Scan {
        points,
        objects: caster.objects,
    }
}

/// Casts the given rays through `world`, each `(azimuth, elevation)` in degrees (azimuth
/// counter-clockwise from +x, elevation positive up), in order, drawing noise from `rng`:
/// a real sensor's firings, each laser at its own time and azimuth (see
/// [`crate::velodyne::PacketEncoder::firings`]). `spec`'s beam layout and azimuth step
/// are not used. One result a ray (`None`: no return) and the per-object counts.
pub fn cast(
    spec: &LidarSpec,
    world: &World,
    rays: &[(f32, f32)],
    rng: &mut ChaCha8Rng,
) -> (Vec<Option<RayHit>>, Vec<ObjectRays>) {
    let mut caster = Caster::new(spec, world);
    let mut aimed = f32::NAN;
    let out = rays
        .iter()
        .map(|&(az, el)| {
            if az != aimed {
                caster.column(az);
                aimed = az;
            }
            caster.ray(beam(el), rng)
        })
        .collect();
    (out, caster.objects)
}

#[cfg(test)]
mod tests;
