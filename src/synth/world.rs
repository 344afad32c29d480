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
    /// Tree bark and wooden posts.
    Bark,
    /// Plastic and painted boxes: bins, kiosks, portable toilets.
    Plastic(f32),
    /// Retro-reflective sheeting (sign faces, plates, reflectors): bright at any
    /// incidence.
    Retro,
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

/// The road surface: a sloped plane `z = z0 + gx·x + gy·y`, a cambered cross-section
/// (falling away from the crown towards the road edges), a vertical curve along the road,
/// and gentle bumps; with painted lane lines.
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
    /// Cross-fall of the road from its crown towards each edge (m per m, about 0.02).
    pub camber: f32,
    /// Lateral offset of the crown (road coordinates).
    pub crown: f32,
    /// Vertical curvature along the road (1/m): `z += grade_curve · u² / 2`.
    pub grade_curve: f32,
}

impl Ground {
    /// Height of the smooth plane at (x, y).
    pub fn plane_z(&self, x: f32, y: f32) -> f32 {
        self.z0 + self.gx * x + self.gy * y
    }

    /// Height of the smooth surface at (x, y): the plane, the camber and the vertical
    /// curve (no bumps). Zero offset at the sensor's foot.
    pub fn base_z(&self, x: f32, y: f32) -> f32 {
        self.plane_z(x, y) + self.relief(x, y)
    }

    /// Height of the camber and the vertical curve above the plane at (x, y).
    pub fn relief(&self, x: f32, y: f32) -> f32 {
        self.relief_with(x, y, self.heading.sin_cos())
    }

    /// [`Self::relief`] given the heading's `(sin, cos)`.
    pub fn relief_with(&self, x: f32, y: f32, (s, c): (f32, f32)) -> f32 {
        let (u, v) = (c * x + s * y, -s * x + c * y);
        let v = v.clamp(self.road.0, self.road.1);
        -self.camber * ((v - self.crown).abs() - self.crown.abs()) + 0.5 * self.grade_curve * u * u
    }

    /// Height of the surface above the plane at (x, y) (relief and bumps), given the
    /// heading's `(sin, cos)` (the ray caster computes it once a scan).
    pub fn offset_with(&self, x: f32, y: f32, heading: (f32, f32)) -> f32 {
        let relief = self.relief_with(x, y, heading);
        if self.bump == 0.0 {
            relief
        } else {
            relief + self.bump_at(x, y)
        }
    }

    /// Height of the surface including bumps.
    pub fn height(&self, x: f32, y: f32) -> f32 {
        self.base_z(x, y) + self.bump_at(x, y)
    }

    /// A flat, level road 1.73 m below the sensor (for tests).
    #[cfg(test)]
    pub fn flat(road: (f32, f32)) -> Ground {
        Ground {
            z0: -1.73,
            gx: 0.0,
            gy: 0.0,
            bump: 0.0,
            phase: [0.0; 2],
            heading: 0.0,
            lines: vec![],
            road,
            asphalt: 0.3,
            terrain: 0.25,
            camber: 0.0,
            crown: 0.0,
            grade_curve: 0.0,
        }
    }

    /// Height of the bumps above the plane at (x, y).
    pub fn bump_at(&self, x: f32, y: f32) -> f32 {
        self.bump * fast_sin(0.21 * x + self.phase[0]) * fast_sin(0.17 * y + self.phase[1])
    }

    /// Base reflectance of the surface at (x, y): asphalt, painted lines or terrain,
    /// given the heading's `(sin, cos)` (the ray caster computes it once a scan).
    pub fn reflectance_with(&self, x: f32, y: f32, (s, c): (f32, f32)) -> f32 {
        let (u, v) = (c * x + s * y, -s * x + c * y);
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

/// A sine good to about 0.001 (parabolic approximation with one refinement), for the
/// road's bumps, which the ray caster evaluates for every ray that meets the road.
fn fast_sin(x: f32) -> f32 {
    use std::f32::consts::{PI, TAU};
    let k = x * (1.0 / TAU);
    // Round to the nearest turn by truncation (a plain conversion, no libm call).
    let x = x - TAU * ((k + 0.5f32.copysign(k)) as i32 as f32);
    let y = 4.0 / PI * x - 4.0 / (PI * PI) * x * x.abs();
    0.225 * (y * y.abs() - y) + y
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
