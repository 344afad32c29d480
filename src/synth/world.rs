//! The world the simulated LiDAR scans: a road surface ([`Ground`]) and vertical
//! prisms ([`Prim`]: an oriented-rectangle or circle [`Footprint`] between two heights)
//! with a [`Material`] and an [`Owner`] (background or labelled object).

/// The horizontal footprint of a vertical prism.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Footprint {
    /// An oriented rectangle: centre, half length along the heading, half width, heading.
    Rect {
        /// Centre x.
        cx: f32,
        /// Centre y.
        cy: f32,
        /// Half length (along the heading).
        hl: f32,
        /// Half width.
        hw: f32,
        /// Heading, radians.
        yaw: f32,
    },
    /// A circle (vertical cylinder).
    Circle {
        /// Centre x.
        cx: f32,
        /// Centre y.
        cy: f32,
        /// Radius.
        r: f32,
    },
}

impl Footprint {
    /// Centre and circumscribed radius of the footprint.
    pub fn centre_radius(&self) -> (f32, f32, f32) {
        match *self {
            Footprint::Rect { cx, cy, hl, hw, .. } => (cx, cy, hl.hypot(hw)),
            Footprint::Circle { cx, cy, r } => (cx, cy, r),
        }
    }
}

/// What a surface is made of; decides its reflectance.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Material {
    /// Car or van paint with the given base reflectance; plates and lamps on the front
    /// and rear faces shine.
    Paint(f32),
    /// Windows: dark, and some rays pass through glass without a return.
    Glass,
    /// Tyres.
    Rubber,
    /// Clothing, skin, bags.
    Cloth(f32),
    /// A bicycle frame with reflectors.
    Bike,
    /// Walls and facades.
    Facade(f32),
    /// Leaves, hedges, grass.
    Foliage(f32),
    /// Metal poles and signs.
    Metal(f32),
    /// Tree bark.
    Bark,
    /// Concrete kerbs and pavements.
    Concrete(f32),
    /// The recording vehicle itself: blocks rays, never returns a point.
    Ego,
}

/// Who a prism belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Owner {
    /// Background (buildings, vegetation, poles, pavement).
    Static,
    /// Object `i` of the scene's labelled objects.
    Object(u16),
}

/// One vertical prism of the world.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Prim {
    /// Horizontal footprint.
    pub foot: Footprint,
    /// Bottom height (LiDAR frame).
    pub zmin: f32,
    /// Top height.
    pub zmax: f32,
    /// Surface material.
    pub material: Material,
    /// Labelled object or background.
    pub owner: Owner,
    /// Probability that a ray passes through without a return.
    pub porosity: f32,
}

/// The road surface: `z = z0 + gx·x + gy·y` plus gentle bumps, with painted lane lines.
#[derive(Debug, Clone, PartialEq)]
pub struct Ground {
    /// Height at the sensor's foot (about −1.73 m).
    pub z0: f32,
    /// Slope along x.
    pub gx: f32,
    /// Slope along y.
    pub gy: f32,
    /// Amplitude of the bumps, metres.
    pub bump: f32,
    /// Bump phases.
    pub phase: [f32; 2],
    /// Road heading, radians.
    pub heading: f32,
    /// Lateral offsets (left positive) of painted lines; `true` when dashed.
    pub lines: Vec<(f32, bool)>,
    /// Lateral extent of the asphalt: (right edge, left edge), right negative.
    pub road: (f32, f32),
    /// Asphalt base reflectance.
    pub asphalt: f32,
    /// Off-road terrain base reflectance.
    pub terrain: f32,
}

impl Ground {
    /// Height of the smooth plane at (x, y).
    pub fn plane_z(&self, x: f32, y: f32) -> f32 {
        self.z0 + self.gx * x + self.gy * y
    }

    /// Height of the surface including bumps.
    pub fn height(&self, x: f32, y: f32) -> f32 {
        self.plane_z(x, y) + self.bump_at(x, y)
    }

    /// Height of the bumps above the plane at (x, y).
    pub fn bump_at(&self, x: f32, y: f32) -> f32 {
        self.bump * (0.21 * x + self.phase[0]).sin() * (0.17 * y + self.phase[1]).sin()
    }

    /// Road-aligned coordinates (along, lateral) of a point.
    pub fn road_coords(&self, x: f32, y: f32) -> (f32, f32) {
        let (s, c) = self.heading.sin_cos();
        (c * x + s * y, -s * x + c * y)
    }

    /// Base reflectance of the surface at (x, y): asphalt, painted lines or terrain.
    pub fn reflectance(&self, x: f32, y: f32) -> f32 {
        let (u, v) = self.road_coords(x, y);
        if v < self.road.0 || v > self.road.1 {
            return self.terrain;
        }
        for &(off, dashed) in &self.lines {
            if (v - off).abs() < 0.075 && (!dashed || u.rem_euclid(9.0) < 3.0) {
                return 0.62;
            }
        }
        self.asphalt
    }
}

/// Everything a scan sees.
#[derive(Debug, Clone, PartialEq)]
pub struct World {
    /// The road surface.
    pub ground: Ground,
    /// Every prism (objects and background).
    pub prims: Vec<Prim>,
    /// Number of labelled objects (`Owner::Object(i)` has `i < objects`).
    pub objects: usize,
}
