//! Scene sampling: a straight road with lanes, camber and a vertical curve, the labelled
//! road users (cars, vans, pedestrians, cyclists) with KITTI's size statistics, none
//! overlapping, and then the street around them (module `district`: pavements, kerbs,
//! façades, fences, walls, hedges, trees, poles, signs, parked bicycles, bins and
//! containers), none of it overlapping a labelled box.
//!
//! Everything is built from vertical prisms ([`Prim`]) for the ray caster. Objects stand
//! on the road surface; vehicles follow the lanes (yaw near the road heading or its
//! opposite, with jitter), some parked at the roadside; most objects are ahead of the
//! sensor, inside the front camera's view. The road users are placed first, so the
//! label statistics do not depend on how cluttered the street around them is.

use super::SimClass;
use super::shapes::shape;
use super::world::{Footprint, Ground, Material, Owner, Prim, World};
use crate::geometry::{Box3d, RotRect, intersection_area};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

/// A labelled road user of a scene.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SceneObject {
    /// Its class.
    pub class: SimClass,
    /// Its label box (LiDAR frame, centre).
    pub box3d: Box3d,
}

/// What a prism of a scene is part of.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Kind {
    /// The recording car.
    Ego,
    /// A labelled road user.
    Object,
    /// Pavement slabs (the surface people stand on).
    Pavement,
    /// Kerb stones along the road edge.
    Kerb,
    /// Dropped kerbs, entrance steps and ramps.
    Ramp,
    /// Solid façade wall, building mass, floors and end walls.
    Facade,
    /// Window glass (and blinds behind it).
    Window,
    /// Door recesses and door panels.
    Door,
    /// Arcade pillars.
    Pillar,
    /// Balcony slabs and railings.
    Balcony,
    /// Shop awnings.
    Awning,
    /// Fence posts, rails and mesh.
    Fence,
    /// Garden and boundary walls.
    Wall,
    /// Hedges and bushes.
    Hedge,
    /// Tree trunks and foliage blobs.
    Tree,
    /// Lamp posts, sign posts and bollards.
    Pole,
    /// Sign plates.
    Sign,
    /// Parked bicycles and bike stands (no rider: not labelled).
    Bicycle,
    /// Wheelie and litter bins.
    Bin,
    /// Car-sized boxes that are not cars: skips, dumpsters, shipping containers,
    /// kiosks, portable toilets, street cabinets.
    Container,
    /// Bus shelters.
    Shelter,
}

impl Kind {
    /// True for the surfaces road users stand on (exempt from the overlap check).
    pub fn is_surface(self) -> bool {
        matches!(self, Kind::Ego | Kind::Object | Kind::Pavement | Kind::Kerb)
    }
}

/// A background prism with what it is part of.
pub type Part = (Kind, Prim);

/// A sampled scene: the world to scan and its labelled objects (object `i` owns the
/// prims with `Owner::Object(i)`).
#[derive(Debug, Clone, PartialEq)]
pub struct Scene {
    /// Ground and prims.
    pub world: World,
    /// The labelled objects.
    pub objects: Vec<SceneObject>,
    /// What each prism of `world.prims` is part of (same length and order).
    pub kinds: Vec<Kind>,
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
pub fn gauss(rng: &mut ChaCha8Rng, mean: f32, sd: f32, floor: f32) -> f32 {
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
    kinds: Vec<Kind>,
    /// Footprints of the ego car and the labelled objects (objects may not overlap).
    occupied: Vec<RotRect>,
    /// The same with their height ranges, for the background's overlap check.
    solids: Vec<(RotRect, f32, f32)>,
    /// Circles (x, y, r) of placed street furniture, kept apart from each other.
    furniture: Vec<(f32, f32, f32)>,
}

/// Clearance kept between background structure and a labelled box, metres.
const CLEARANCE: f32 = 0.1;

/// The footprint of a prism as a rotated rectangle (a circle's bounding square).
pub fn foot_rect(foot: &Footprint) -> RotRect {
    match *foot {
        Footprint::Rect {
            cx,
            cy,
            hl,
            hw,
            yaw,
        } => RotRect {
            x: cx,
            y: cy,
            l: 2.0 * hl,
            w: 2.0 * hw,
            yaw,
        },
        Footprint::Circle { cx, cy, r } => RotRect {
            x: cx,
            y: cy,
            l: 2.0 * r,
            w: 2.0 * r,
            yaw: 0.0,
        },
    }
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
        let ego_rect = RotRect {
            x: -0.4,
            y: 0.0,
            l: 6.0,
            w: 2.6,
            yaw: 0.0,
        };
        SceneBuilder {
            world: World {
                ground,
                prims: vec![ego(-0.6, 1.3, -0.3), ego(-0.4, 2.3, -0.85)],
                objects: 0,
            },
            objects: Vec::new(),
            kinds: vec![Kind::Ego; 2],
            occupied: vec![ego_rect],
            solids: vec![(ego_rect, z - 0.5, 0.0)],
            furniture: Vec::new(),
        }
    }

    /// An empty scene over `ground` with nothing at all in it (no recording car): for a
    /// sensor on a pole, whose surroundings the caller keeps clear with [`Self::reserve`].
    pub fn bare(ground: Ground) -> Self {
        SceneBuilder {
            world: World {
                ground,
                prims: Vec::new(),
                objects: 0,
            },
            objects: Vec::new(),
            kinds: Vec::new(),
            occupied: Vec::new(),
            solids: Vec::new(),
            furniture: Vec::new(),
        }
    }

    /// Keeps the footprint `rect` between heights `zmin` and `zmax` free of background
    /// structure and labelled objects, as if a labelled box stood there (for the paths
    /// of moving road users and the space around a sensor).
    pub fn reserve(&mut self, rect: RotRect, zmin: f32, zmax: f32) {
        self.occupied.push(rect);
        self.solids.push((rect, zmin, zmax));
    }

    /// Keeps everything within 1.2 m of a pole at the origin (a roadside sensor's mount).
    pub fn reserve_pole(&mut self) {
        let pole = RotRect {
            x: 0.0,
            y: 0.0,
            l: 2.4,
            w: 2.4,
            yaw: 0.0,
        };
        self.reserve(pole, -100.0, 100.0);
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

    /// True when no part (surfaces aside) comes within [`CLEARANCE`] of the ego car
    /// or a labelled object's box.
    pub fn clear_of_objects(&self, parts: &[Part]) -> bool {
        parts.iter().filter(|(k, _)| !k.is_surface()).all(|(_, p)| {
            let r = foot_rect(&p.foot);
            let grown = RotRect {
                l: r.l + 2.0 * CLEARANCE,
                w: r.w + 2.0 * CLEARANCE,
                ..r
            };
            self.solids.iter().all(|(o, z0, z1)| {
                p.zmax <= *z0 || p.zmin >= *z1 || intersection_area(&grown, o) <= 0.0
            })
        })
    }

    /// Adds background parts unchecked (pavements and kerbs).
    pub fn add_surface(&mut self, parts: Vec<Part>) {
        for (k, p) in parts {
            self.kinds.push(k);
            self.world.prims.push(p);
        }
    }

    /// Adds a background structure unless a part overlaps a labelled object (see
    /// [`Self::clear_of_objects`]). Returns whether it was added.
    pub fn add_structure(&mut self, parts: Vec<Part>) -> bool {
        if !self.clear_of_objects(&parts) {
            return false;
        }
        self.add_surface(parts);
        true
    }

    /// Adds a piece of street furniture occupying the circle (x, y, r) unless it comes
    /// near other furniture or overlaps a labelled object. Returns whether it was added.
    pub fn add_furniture(&mut self, (x, y, r): (f32, f32, f32), parts: Vec<Part>) -> bool {
        let apart = self
            .furniture
            .iter()
            .all(|&(fx, fy, fr)| (fx - x).hypot(fy - y) > fr + r);
        if !apart || !self.add_structure(parts) {
            return false;
        }
        self.furniture.push((x, y, r));
        true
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
        self.solids.push((rect, bottom, bottom + h));
        self.objects.push(SceneObject { class, box3d });
        self.world.objects = self.objects.len();
        for p in shape(rng, class, &box3d, owner) {
            self.kinds.push(Kind::Object);
            self.world.prims.push(p);
        }
        true
    }

    /// The finished scene.
    pub fn finish(self) -> Scene {
        Scene {
            world: self.world,
            objects: self.objects,
            kinds: self.kinds,
        }
    }
}

/// Road layout in road coordinates (along u, lateral v, left positive).
pub struct Layout {
    /// Lane width.
    pub lane_w: f32,
    /// Lane centres with their driving direction (true = same as ego).
    pub lanes: Vec<(f32, bool)>,
    /// Parking strip centres (lateral), one per side that has one.
    pub parking: Vec<f32>,
    /// Road edges (right, left).
    pub edges: (f32, f32),
    /// Pavement width each side (right, left).
    pub pavement: (f32, f32),
    /// Kerb height (pavement surface above the road).
    pub kerb: f32,
}

/// Samples the road surface and its layout.
pub fn sample_ground(rng: &mut ChaCha8Rng, sensor_height: f32) -> (Ground, Layout) {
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
        asphalt: rng.random_range(0.35..0.65),
        terrain: rng.random_range(0.3..0.5),
        camber: rng.random_range(0.0..0.025),
        crown: (edge_r + edge_l) / 2.0,
        grade_curve: rng.random_range(-2e-4..2e-4),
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
pub fn to_xy(g: &Ground, u: f32, v: f32) -> (f32, f32) {
    let (s, c) = g.heading.sin_cos();
    (c * u - s * v, s * u + c * v)
}

/// A local frame standing on the ground, for building background structure: its origin
/// at road coordinates (u, v), its x axis at `yaw` from the road's direction, heights
/// above the smooth surface at the origin (so every part of a structure shares one
/// base, and a façade's windows line up).
#[derive(Debug, Clone, Copy)]
pub struct LocalFrame {
    u: f32,
    v: f32,
    /// Road heading's (sin, cos).
    road: (f32, f32),
    /// The frame's yaw relative to the road, (sin, cos).
    rot: (f32, f32),
    /// Absolute yaw of the frame's x axis (LiDAR frame).
    yaw: f32,
    /// Surface height at the origin.
    base: f32,
}

impl LocalFrame {
    /// A frame at road coordinates (u, v), turned by `yaw` from the road's direction.
    pub fn new(g: &Ground, (u, v): (f32, f32), yaw: f32) -> LocalFrame {
        let road = g.heading.sin_cos();
        let (x, y) = to_xy(g, u, v);
        LocalFrame {
            u,
            v,
            road,
            rot: yaw.sin_cos(),
            yaw: g.heading + yaw,
            base: g.base_z(x, y),
        }
    }

    /// LiDAR (x, y) of the frame point (a, c).
    pub fn xy(&self, (a, c): (f32, f32)) -> (f32, f32) {
        let (sr, cr) = self.rot;
        let (u, v) = (self.u + cr * a - sr * c, self.v + sr * a + cr * c);
        let (s, co) = self.road;
        (co * u - s * v, s * u + co * v)
    }

    /// A box part centred at frame point (a, c), size (l along x, w across), heights
    /// (z0, z1) above the base.
    pub fn rect(
        &self,
        kind: Kind,
        at: (f32, f32),
        (l, w): (f32, f32),
        (z0, z1): (f32, f32),
        material: Material,
        porosity: f32,
    ) -> Part {
        let (cx, cy) = self.xy(at);
        let foot = Footprint::Rect {
            cx,
            cy,
            hl: l.abs() / 2.0,
            hw: w.abs() / 2.0,
            yaw: self.yaw,
        };
        (kind, self.prim(foot, (z0, z1), material, porosity))
    }

    /// A box part spanning x ∈ [a0, a1], y ∈ [c0, c1] of the frame.
    pub fn span(
        &self,
        kind: Kind,
        (a0, a1): (f32, f32),
        (c0, c1): (f32, f32),
        z: (f32, f32),
        material: Material,
        porosity: f32,
    ) -> Part {
        let at = ((a0 + a1) / 2.0, (c0 + c1) / 2.0);
        self.rect(kind, at, (a1 - a0, c1 - c0), z, material, porosity)
    }

    /// A vertical cylinder part of radius `r` at frame point (a, c).
    pub fn round(
        &self,
        kind: Kind,
        at: (f32, f32),
        r: f32,
        (z0, z1): (f32, f32),
        material: Material,
        porosity: f32,
    ) -> Part {
        let (cx, cy) = self.xy(at);
        let foot = Footprint::Circle { cx, cy, r };
        (kind, self.prim(foot, (z0, z1), material, porosity))
    }

    fn prim(
        &self,
        foot: Footprint,
        (z0, z1): (f32, f32),
        material: Material,
        porosity: f32,
    ) -> Prim {
        Prim {
            foot,
            zmin: self.base + z0.min(z1),
            zmax: self.base + z0.max(z1),
            material,
            owner: Owner::Static,
            porosity,
        }
    }
}

/// Moves every lateral coordinate of the road and its layout by `dv`.
pub(super) fn shift(g: &mut Ground, lay: &mut Layout, dv: f32) {
    for line in &mut g.lines {
        line.0 += dv;
    }
    g.road = (g.road.0 + dv, g.road.1 + dv);
    g.crown += dv;
    for lane in &mut lay.lanes {
        lane.0 += dv;
    }
    for p in &mut lay.parking {
        *p += dv;
    }
    lay.edges = (lay.edges.0 + dv, lay.edges.1 + dv);
}
