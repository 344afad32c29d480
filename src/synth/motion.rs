//! How the road users of a simulated sequence move (module `sequence`).
//!
//! An [`Actor`] follows a piecewise-linear path of [`Waypoint`]s in road coordinates
//! (u along the road, v across it, left positive, the sensor at u = v = 0), facing the
//! way it moves. [`plan`] samples the actors of one street:
//!
//! - traffic in every lane, driving its way at a speed per lane of 30–60 km/h (one lane
//!   in five slow at 15–30 km/h), each car within ±5 % of it; a few change to the next
//!   lane of their direction over 3 s;
//! - parked cars in the parking strips;
//! - pedestrians walking along both pavements at 0.9–1.8 m/s (some standing), and a few
//!   that wait at the kerb and then cross the road at 1.2–1.6 m/s;
//! - cyclists riding along the pavements at 12–25 km/h.
//!
//! Objects are spread along the road before and beyond the sensor's view, so they enter
//! and leave it during a sequence. An actor is kept only when its footprint (grown by a
//! margin) overlaps no other actor's in any frame of the sequence and never comes near the
//! sensor's pole; a rejected candidate is simply not there, so traffic thins a little
//! where it would otherwise collide.

use super::SimClass;
use super::scene::{self, Layout, SceneBuilder, sample_size};
use super::world::Ground;
use crate::geometry::{Box3d, RotRect, intersection_area, normalize_angle};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use serde::Serialize;
use std::f32::consts::{FRAC_PI_2, PI};

/// Where an actor is at one time.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Waypoint {
    /// Seconds from the sequence's first frame.
    pub t: f32,
    /// Along the road, metres (the sensor at 0).
    pub u: f32,
    /// Across the road, metres, left positive (the sensor at 0).
    pub v: f32,
}

/// A road user of a sequence and its path.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Actor {
    /// Its identity, the KITTI tracking `track_id` of its labels (from 0).
    pub id: u32,
    /// Its class.
    pub class: SimClass,
    /// Box size `[length, width, height]`, metres.
    pub size: [f32; 3],
    /// Waypoints by increasing time; linear between them, standing still before the
    /// first and after the last.
    pub path: Vec<Waypoint>,
    /// Heading relative to the road when it never moves, radians.
    pub rest_yaw: f32,
}

/// A road user at one frame, before the scan.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ActorState {
    /// Its identity ([`Actor::id`]).
    pub track_id: u32,
    /// Its class.
    pub class: SimClass,
    /// Its box, LiDAR frame.
    pub box3d: Box3d,
    /// Its velocity `[vx, vy]`, LiDAR frame, m/s.
    pub velocity: [f32; 2],
}

/// Displacement below which a path segment counts as standing still, metres.
const STILL: f32 = 1e-3;

impl Actor {
    /// An actor moving at constant `velocity` (road coordinates, m/s) from `start` for
    /// `duration` seconds.
    pub fn constant(
        id: u32,
        class: SimClass,
        size: [f32; 3],
        start: [f32; 2],
        velocity: [f32; 2],
        duration: f32,
    ) -> Actor {
        let [u, v] = start;
        let d = duration.max(0.0);
        Actor {
            id,
            class,
            size,
            path: vec![
                Waypoint { t: 0.0, u, v },
                Waypoint {
                    t: d,
                    u: u + velocity[0] * d,
                    v: v + velocity[1] * d,
                },
            ],
            rest_yaw: velocity[1].atan2(velocity[0]),
        }
    }

    /// An actor standing at `at` (road coordinates), heading `yaw` relative to the road.
    pub fn parked(id: u32, class: SimClass, size: [f32; 3], at: [f32; 2], yaw: f32) -> Actor {
        Actor {
            id,
            class,
            size,
            path: vec![Waypoint {
                t: 0.0,
                u: at[0],
                v: at[1],
            }],
            rest_yaw: yaw,
        }
    }

    /// The segment `[path[i], path[i + 1])` holding time `t`.
    fn segment(&self, t: f32) -> Option<usize> {
        self.path.windows(2).position(|w| w[0].t <= t && t < w[1].t)
    }

    /// Road coordinates `[u, v]` at time `t` (NaN for an empty path).
    pub fn position(&self, t: f32) -> [f32; 2] {
        let (Some(first), Some(last)) = (self.path.first(), self.path.last()) else {
            return [f32::NAN; 2];
        };
        if t < first.t {
            return [first.u, first.v];
        }
        match self.segment(t) {
            Some(i) => {
                let (a, b) = (self.path[i], self.path[i + 1]);
                let k = (t - a.t) / (b.t - a.t);
                [a.u + k * (b.u - a.u), a.v + k * (b.v - a.v)]
            }
            None => [last.u, last.v],
        }
    }

    /// Velocity `[du/dt, dv/dt]` at time `t`, m/s (zero while standing).
    pub fn velocity(&self, t: f32) -> [f32; 2] {
        match self.segment(t) {
            Some(i) => {
                let (a, b) = (self.path[i], self.path[i + 1]);
                let dt = b.t - a.t;
                [(b.u - a.u) / dt, (b.v - a.v) / dt]
            }
            None => [0.0, 0.0],
        }
    }

    /// Speed at time `t`, m/s.
    pub fn speed(&self, t: f32) -> f32 {
        let [a, b] = self.velocity(t);
        a.hypot(b)
    }

    /// Direction of segment `i` when it moves.
    fn heading_of(&self, i: usize) -> Option<f32> {
        let (a, b) = (self.path[i], self.path[i + 1]);
        let (du, dv) = (b.u - a.u, b.v - a.v);
        (du.hypot(dv) > STILL).then(|| dv.atan2(du))
    }

    /// Heading relative to the road at time `t`: the way it moves; while standing, the
    /// way it last moved, else the way it will move, else [`Actor::rest_yaw`].
    pub fn yaw(&self, t: f32) -> f32 {
        let n = self.path.len().saturating_sub(1);
        let now = match self.segment(t) {
            Some(i) => i,
            None if self.path.first().is_some_and(|p| t < p.t) => 0,
            None => n,
        };
        (0..n.min(now + 1))
            .rev()
            .chain(now..n)
            .find_map(|i| self.heading_of(i))
            .unwrap_or(self.rest_yaw)
    }

    /// Its footprint at time `t` in road coordinates.
    pub fn footprint(&self, t: f32) -> RotRect {
        let [u, v] = self.position(t);
        RotRect {
            x: u,
            y: v,
            l: self.size[0],
            w: self.size[1],
            yaw: self.yaw(t),
        }
    }

    /// Its box and velocity at time `t` in the LiDAR frame of the road `g`, standing
    /// `kerb` higher off the asphalt; `None` for an empty path or a size that is not
    /// positive and finite.
    pub(super) fn state(&self, g: &Ground, kerb: f32, t: f32) -> Option<ActorState> {
        let [l, w, h] = self.size;
        if !self.size.iter().all(|v| v.is_finite() && *v > 0.0) {
            return None;
        }
        let [u, v] = self.position(t);
        let (x, y) = scene::to_xy(g, u, v);
        if !(x.is_finite() && y.is_finite()) {
            return None;
        }
        let lift = if v < g.road.0 || v > g.road.1 {
            kerb
        } else {
            0.0
        };
        let [du, dv] = self.velocity(t);
        let (s, c) = g.heading.sin_cos();
        let yaw = normalize_angle(g.heading + self.yaw(t));
        Some(ActorState {
            track_id: self.id,
            class: self.class,
            box3d: Box3d {
                x,
                y,
                z: g.height(x, y) + lift + h / 2.0,
                l,
                w,
                h,
                yaw,
            },
            velocity: [c * du - s * dv, s * du + c * dv],
        })
    }

    /// Rectangles (road coordinates) covering everything its footprint sweeps: one per
    /// path segment, plus where it stands before and after.
    pub fn sweep(&self) -> Vec<RotRect> {
        let [l, w, _] = self.size;
        let mut out = Vec::with_capacity(self.path.len() + 1);
        for (i, p) in self.path.iter().enumerate() {
            out.push(RotRect {
                x: p.u,
                y: p.v,
                l,
                w,
                yaw: self.yaw(p.t),
            });
            if let Some(q) = self.path.get(i + 1)
                && let Some(yaw) = self.heading_of(i)
            {
                let len = (q.u - p.u).hypot(q.v - p.v);
                out.push(RotRect {
                    x: (p.u + q.u) / 2.0,
                    y: (p.v + q.v) / 2.0,
                    l: len + l,
                    w,
                    yaw,
                });
            }
        }
        out
    }
}

/// Whether `a` grown by `margin` on every side overlaps `b`.
fn overlaps(a: &RotRect, b: &RotRect, margin: f32) -> bool {
    let grown = RotRect {
        l: a.l + 2.0 * margin,
        w: a.w + 2.0 * margin,
        ..*a
    };
    intersection_area(&grown, b) > 0.0
}

/// Where objects are spread along the road (u), metres: behind the sensor and beyond
/// the detector's view.
pub const SPREAD: (f32, f32) = (-50.0, 110.0);

/// Half the side of the square around the sensor's pole that no actor enters, metres.
const POLE_CLEARANCE: f32 = 0.5;

/// Collects actors that stay clear of each other in every frame.
struct Planner<'a> {
    times: &'a [f32],
    actors: Vec<Actor>,
    /// Footprints of each accepted actor at every time.
    feet: Vec<Vec<RotRect>>,
    pole: RotRect,
}

impl Planner<'_> {
    /// Adds `actor` (renumbered) unless it comes within `margin` of an accepted actor
    /// or the pole at some time. Returns whether it was added.
    fn try_add(&mut self, mut actor: Actor, margin: f32) -> bool {
        let feet: Vec<RotRect> = self.times.iter().map(|&t| actor.footprint(t)).collect();
        if feet
            .iter()
            .any(|f| !f.x.is_finite() || overlaps(f, &self.pole, 0.0))
        {
            return false;
        }
        let clash = self
            .feet
            .iter()
            .any(|other| feet.iter().zip(other).any(|(a, b)| overlaps(a, b, margin)));
        if clash {
            return false;
        }
        actor.id = self.actors.len() as u32;
        self.actors.push(actor);
        self.feet.push(feet);
        true
    }
}

/// Car or (one in eleven) van.
fn vehicle(rng: &mut ChaCha8Rng) -> SimClass {
    if rng.random_bool(0.09) {
        SimClass::Van
    } else {
        SimClass::Car
    }
}

/// `[l, w, h]` of a sampled size.
fn size_of(rng: &mut ChaCha8Rng, class: SimClass) -> [f32; 3] {
    let (h, w, l) = sample_size(rng, class);
    [l, w, h]
}

/// The u range of starts from which an object moving at `speed` in direction `dir`
/// (±1) is inside [`SPREAD`] at some time in `[0, duration]`.
fn start_range(speed: f32, dir: f32, duration: f32) -> (f32, f32) {
    let reach = speed * duration;
    if dir > 0.0 {
        (SPREAD.0 - reach, SPREAD.1)
    } else {
        (SPREAD.0, SPREAD.1 + reach)
    }
}

/// Samples the actors of a street with layout `lay` (the sensor's pole at v = 0, on the
/// right pavement) over the frame times `times` (seconds from 0, increasing). Ids are
/// 0, 1, 2, … in the order accepted.
///
/// With `all_round` (a pole mount) the people are spread all around the pole
/// (pedestrians from 45 m behind it to 45 m ahead, crossings within 30 m either way)
/// instead of mostly ahead; the traffic passes both ways over [`SPREAD`] either way.
pub fn plan(rng: &mut ChaCha8Rng, lay: &Layout, times: &[f32], all_round: bool) -> Vec<Actor> {
    let duration = times.last().copied().unwrap_or(0.0);
    let mut p = Planner {
        times,
        actors: Vec::new(),
        feet: Vec::new(),
        pole: RotRect {
            x: 0.0,
            y: 0.0,
            l: 2.0 * POLE_CLEARANCE,
            w: 2.0 * POLE_CLEARANCE,
            yaw: 0.0,
        },
    };
    lane_traffic(&mut p, rng, lay, duration);
    parked_cars(&mut p, rng, lay);
    let (walk, cross) = if all_round {
        ((-45.0, 45.0), (-30.0, 30.0))
    } else {
        ((-20.0, 70.0), (6.0, 35.0))
    };
    pavement_users(&mut p, rng, lay, duration, walk);
    crossings(&mut p, rng, lay, duration, cross);
    p.actors
}

fn lane_traffic(p: &mut Planner, rng: &mut ChaCha8Rng, lay: &Layout, duration: f32) {
    for &(v, with_us) in &lay.lanes {
        let dir = if with_us { 1.0 } else { -1.0 };
        let kmh = if rng.random_bool(0.2) {
            rng.random_range(15.0..30.0)
        } else {
            rng.random_range(30.0..60.0)
        };
        let lane_speed = kmh / 3.6;
        // Lanes next to this one that drive the same way.
        let beside: Vec<f32> = lay
            .lanes
            .iter()
            .filter(|&&(o, w)| w == with_us && ((o - v).abs() - lay.lane_w).abs() < 0.1)
            .map(|&(o, _)| o)
            .collect();
        let (lo, hi) = start_range(lane_speed * 1.05, dir, duration);
        let mut u = lo + rng.random_range(0.0..15.0);
        while u < hi {
            let class = vehicle(rng);
            let size = size_of(rng, class);
            let speed = lane_speed * rng.random_range(0.95..1.05);
            let dv = rng.random_range(-0.15..0.15);
            let place = rng.random_bool(0.8);
            let change = (!beside.is_empty() && rng.random_bool(0.12))
                .then(|| {
                    let to = beside[rng.random_range(0..beside.len())];
                    (to, rng.random_range(0.15..0.6) * duration)
                })
                .filter(|_| duration > 4.0);
            if place {
                let mut a =
                    Actor::constant(0, class, size, [u, v + dv], [dir * speed, 0.0], duration);
                if let Some((to, tc)) = change {
                    let at = |t: f32| u + dir * speed * t;
                    a.path = vec![
                        Waypoint {
                            t: 0.0,
                            u,
                            v: v + dv,
                        },
                        Waypoint {
                            t: tc,
                            u: at(tc),
                            v: v + dv,
                        },
                        Waypoint {
                            t: tc + 3.0,
                            u: at(tc + 3.0),
                            v: to + dv,
                        },
                        Waypoint {
                            t: duration.max(tc + 3.0),
                            u: at(duration.max(tc + 3.0)),
                            v: to + dv,
                        },
                    ];
                }
                p.try_add(a, 0.5);
            }
            u += size[0] + rng.random_range(8.0..45.0);
        }
    }
}

fn parked_cars(p: &mut Planner, rng: &mut ChaCha8Rng, lay: &Layout) {
    for &v in &lay.parking {
        let density = rng.random_range(0.4..0.9);
        let mut u = SPREAD.0 + rng.random_range(0.0..8.0);
        while u < SPREAD.1 {
            let class = vehicle(rng);
            let size = size_of(rng, class);
            let yaw = if rng.random_bool(0.8) { 0.0 } else { PI } + rng.random_range(-0.06..0.06);
            if rng.random_bool(density) {
                let dv = rng.random_range(-0.12..0.12);
                p.try_add(Actor::parked(0, class, size, [u, v + dv], yaw), 0.2);
            }
            u += size[0] + rng.random_range(0.8..3.0);
        }
    }
}

/// The pavements as (road edge, outward sign, width, nearest distance from the kerb
/// a walker keeps): walkers on the sensor's side stay a metre clear of its pole.
fn pavements(lay: &Layout) -> [(f32, f32, f32, f32); 2] {
    let pole_side = lay.edges.0 + 1.0;
    [
        (lay.edges.0, -1.0, lay.pavement.0, pole_side.max(0.5)),
        (lay.edges.1, 1.0, lay.pavement.1, 0.5),
    ]
}

fn pavement_users(
    p: &mut Planner,
    rng: &mut ChaCha8Rng,
    lay: &Layout,
    duration: f32,
    walk: (f32, f32),
) {
    for (edge, side, width, near) in pavements(lay) {
        let far = width - 0.5;
        if far <= near {
            continue;
        }
        // Cyclists first: a walker is easier to fit around them than the other way.
        for _ in 0..rng.random_range(1..4) {
            let class = SimClass::Cyclist;
            let size = size_of(rng, class);
            let dir = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
            let speed = rng.random_range(12.0..25.0) / 3.6;
            let (lo, hi) = start_range(speed, dir, duration);
            for _ in 0..3 {
                let u = rng.random_range(lo..hi);
                let v = edge + side * rng.random_range(near..far);
                let a = Actor::constant(0, class, size, [u, v], [dir * speed, 0.0], duration);
                if p.try_add(a, 0.3) {
                    break;
                }
            }
        }
        for _ in 0..rng.random_range(1..7) {
            let class = SimClass::Pedestrian;
            let size = size_of(rng, class);
            let v = edge + side * rng.random_range(near..far);
            let u = rng.random_range(walk.0..walk.1);
            let a = if rng.random_bool(0.85) {
                let dir = if rng.random_bool(0.5) { 1.0 } else { -1.0 };
                let speed = rng.random_range(0.9..1.8);
                Actor::constant(0, class, size, [u, v], [dir * speed, 0.0], duration)
            } else {
                let yaw = rng.random_range(-PI..PI);
                Actor::parked(0, class, size, [u, v], yaw)
            };
            p.try_add(a, 0.15);
        }
    }
}

fn crossings(
    p: &mut Planner,
    rng: &mut ChaCha8Rng,
    lay: &Layout,
    duration: f32,
    cross: (f32, f32),
) {
    let (right, left) = lay.edges;
    for _ in 0..rng.random_range(0..3) {
        let class = SimClass::Pedestrian;
        let size = size_of(rng, class);
        let u = rng.random_range(cross.0..cross.1);
        let (from, to) = if rng.random_bool(0.5) {
            (right - 0.5, left + 0.5)
        } else {
            (left + 0.5, right - 0.5)
        };
        let speed = rng.random_range(1.2..1.6);
        let walk = (to - from).abs() / speed;
        // A few tries at different times; a crossing into traffic is dropped.
        for _ in 0..4 {
            let t0 = rng.random_range(0.0..0.7) * duration;
            let a = Actor {
                id: 0,
                class,
                size,
                path: vec![
                    Waypoint { t: 0.0, u, v: from },
                    Waypoint { t: t0, u, v: from },
                    Waypoint {
                        t: t0 + walk,
                        u,
                        v: to,
                    },
                ],
                rest_yaw: if to > from { FRAC_PI_2 } else { -FRAC_PI_2 },
            };
            if p.try_add(a, 0.3) {
                break;
            }
        }
    }
}

/// Keeps the background of `b` clear of every actor's path (standing `kerb` higher off
/// the asphalt), from just under the surface to above its head, as if a labelled box
/// stood on every rectangle of its [`Actor::sweep`].
pub(super) fn keep_clear(b: &mut SceneBuilder, actors: &[Actor], kerb: f32) {
    let g = b.ground().clone();
    for a in actors {
        for r in a.sweep() {
            let (x, y) = scene::to_xy(&g, r.x, r.y);
            let yaw = g.heading + r.yaw;
            let (s, c) = yaw.sin_cos();
            let (hl, hw) = (r.l / 2.0, r.w / 2.0);
            let z = [(0.0, 0.0), (hl, hw), (hl, -hw), (-hl, hw), (-hl, -hw)]
                .map(|(p, q)| g.height(x + c * p - s * q, y + s * p + c * q));
            let lo = z.iter().copied().fold(f32::INFINITY, f32::min);
            let hi = z.iter().copied().fold(f32::NEG_INFINITY, f32::max);
            b.reserve(
                RotRect { x, y, yaw, ..r },
                lo - 0.3,
                hi + kerb + a.size[2] + 0.3,
            );
        }
    }
}
