//! Objects from foreground points: what a fixed sensor sees move or appear where the
//! network has no box.
//!
//! [`extract`] takes foreground points (from [`crate::background`]) in a levelled frame and:
//!
//! 1. drops the ground: points less than [`ClusterConfig::min_height_m`] above the
//!    [`Ground`] (a level `z` or a fitted [`GroundPlane`] from [`crate::mount::ground`]),
//!    and those more than [`ClusterConfig::max_height_m`] above it (canopies, gantries);
//! 2. bins the rest into a BEV grid of [`ClusterConfig::cell_m`] cells and joins occupied
//!    cells that touch (8-neighbourhood) into clusters (a union-find over cells: O(n));
//! 3. keeps clusters of at least [`ClusterConfig::min_points`] points and fits each an
//!    oriented rectangle ([`fit::fit_rect`], an L-shape fit), a height from the ground
//!    under its centre to its highest point, and a class by size ([`SizeRules`]).
//!
//! Once a cluster is tracked, its speed refines that class ([`speed`], [`SpeedRules`]):
//! a pedestrian-sized object at cycling speed is a cyclist, a small one at car speed a car.
//!
//! The result is a [`ClusterObject`]: the same [`Detection3d`] the network gives (class
//! name `Car`, `Pedestrian`, `Cyclist` as the model's, or `Unknown`) with
//! [`Source::Cluster`] beside it. [`drop_explained`] removes the clusters that a network
//! detection already covers.

pub mod fit;
pub mod speed;
#[cfg(test)]
mod tests;

pub use speed::SpeedRules;

use crate::erpn::Detection3d;
use crate::geometry::{Box3d, intersection_area};
use crate::mount::ground::GroundPlane;
use std::collections::HashMap;

/// Where the ground is, in the frame of the points.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Ground {
    /// A level ground at this `z` (m): the levelled frame of a known pose.
    Level {
        /// Height of the ground (m; KITTI's frame: −1.73).
        z_m: f32,
    },
    /// A fitted plane ([`crate::mount::ground::estimate`]).
    Plane(GroundPlane),
}

impl Ground {
    /// Height of `p` above the ground (m).
    pub fn height_of(&self, p: [f32; 3]) -> f32 {
        match self {
            Ground::Level { z_m } => p[2] - z_m,
            Ground::Plane(g) => g.height_of([p[0] as f64, p[1] as f64, p[2] as f64]) as f32,
        }
    }

    /// The ground's `z` under `(x, y)` (a near-vertical plane gives the level of the origin).
    pub fn z_at(&self, x: f32, y: f32) -> f32 {
        match self {
            Ground::Level { z_m } => *z_m,
            Ground::Plane(g) => {
                let [nx, ny, nz] = g.normal;
                if nz.abs() < 1e-3 {
                    return -(g.d as f32);
                }
                (-(nx * x as f64 + ny * y as f64 + g.d) / nz) as f32
            }
        }
    }
}

/// Size limits `[min, max]` (m) of one class: length (the longer side), width, height.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Limits {
    /// Longer side of the BEV box.
    pub l: [f32; 2],
    /// Shorter side.
    pub w: [f32; 2],
    /// Height above the ground.
    pub h: [f32; 2],
}

impl Limits {
    /// True when a box of length `l`, width `w` and height `h` is within the limits.
    pub fn contains(&self, l: f32, w: f32, h: f32) -> bool {
        let within = |v: f32, r: [f32; 2]| v >= r[0] && v <= r[1];
        within(l, self.l) && within(w, self.w) && within(h, self.h)
    }
}

/// Class by size, tried in the order pedestrian, cyclist, car; `Unknown` when none fits.
/// The car's width starts at 0: a car seen side-on shows one side only.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SizeRules {
    /// `Pedestrian`.
    pub pedestrian: Limits,
    /// `Cyclist`.
    pub cyclist: Limits,
    /// `Car`.
    pub car: Limits,
}

impl Default for SizeRules {
    fn default() -> Self {
        Self {
            pedestrian: Limits {
                l: [0.0, 1.1],
                w: [0.0, 1.1],
                h: [1.0, 2.2],
            },
            cyclist: Limits {
                l: [1.1, 2.3],
                w: [0.0, 1.1],
                h: [1.0, 2.2],
            },
            car: Limits {
                l: [2.3, 6.0],
                w: [0.0, 2.6],
                h: [0.9, 2.4],
            },
        }
    }
}

impl SizeRules {
    /// The class name of a box of length `l`, width `w` (`l ≥ w`) and height `h`.
    pub fn classify(&self, l: f32, w: f32, h: f32) -> &'static str {
        if self.pedestrian.contains(l, w, h) {
            "Pedestrian"
        } else if self.cyclist.contains(l, w, h) {
            "Cyclist"
        } else if self.car.contains(l, w, h) {
            "Car"
        } else {
            UNKNOWN
        }
    }
}

/// The widest gap that range-adaptive linking ([`ClusterConfig::link_per_m`]) bridges (m).
pub const MAX_LINK_M: f32 = 1.5;

/// The largest [`ClusterConfig::link_per_m`] accepted (m of gap per m of range).
pub const MAX_LINK_PER_M: f32 = 0.2;

/// The class name of a cluster that fits no size rule.
pub const UNKNOWN: &str = "Unknown";

/// Settings of [`extract`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct ClusterConfig {
    /// The ground.
    pub ground: Ground,
    /// Points lower than this above the ground are ground (m).
    pub min_height_m: f32,
    /// Points higher than this above the ground are ignored (m).
    pub max_height_m: f32,
    /// BEV grid cell (m); cells that touch join a cluster, so gaps up to one cell are bridged.
    pub cell_m: f32,
    /// Range-adaptive linking (`cluster_link_per_m`): two occupied cells also join when
    /// the gap between them is at most this many metres per metre of the cell's distance
    /// from the sensor (the origin), capped at [`MAX_LINK_M`]; 0: touching cells only. A
    /// sparse lidar's rings cross a far car as separate arcs, further apart the further it
    /// is; linked, they are one car-sized cluster rather than pedestrian-sized fragments.
    pub link_per_m: f32,
    /// Fewest points of a cluster.
    pub min_points: usize,
    /// The score given to a cluster object.
    pub score: f32,
    /// Class by size.
    pub sizes: SizeRules,
    /// The class of a tracked cluster refined by its speed.
    pub speeds: SpeedRules,
}

impl Default for ClusterConfig {
    fn default() -> Self {
        Self {
            ground: Ground::Level {
                z_m: -crate::model::SENSOR_HEIGHT,
            },
            min_height_m: 0.2,
            max_height_m: 4.5,
            cell_m: 0.3,
            link_per_m: 0.0,
            min_points: 5,
            score: 0.5,
            sizes: SizeRules::default(),
            speeds: SpeedRules::default(),
        }
    }
}

/// An invalid [`ClusterConfig`].
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid cluster configuration: {0}")]
pub struct ClusterError(pub &'static str);

impl ClusterConfig {
    /// Checks the settings.
    pub fn validate(&self) -> Result<(), ClusterError> {
        if !(self.cell_m.is_finite() && self.cell_m >= 0.01) {
            Err(ClusterError("cell_m must be at least 0.01"))
        } else if !(self.min_height_m.is_finite()
            && self.max_height_m.is_finite()
            && self.min_height_m < self.max_height_m)
        {
            Err(ClusterError("min_height_m must be below max_height_m"))
        } else if !(self.link_per_m.is_finite()
            && (0.0..=MAX_LINK_PER_M).contains(&self.link_per_m))
        {
            Err(ClusterError("link_per_m must be in [0, 0.2]"))
        } else if self.min_points == 0 {
            Err(ClusterError("min_points must be at least 1"))
        } else if !(0.0..=1.0).contains(&self.score) {
            Err(ClusterError("score must be in [0, 1]"))
        } else if let Err(e) = self.speeds.validate() {
            Err(ClusterError(e.0))
        } else {
            Ok(())
        }
    }
}

/// Where an object came from.
#[derive(
    Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize, utoipa::ToSchema,
)]
#[serde(rename_all = "lowercase")]
pub enum Source {
    /// A box of the network.
    Network,
    /// A cluster of foreground points that no network box explains.
    Cluster,
}

/// An object found by clustering.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ClusterObject {
    /// Class (by size), score and box, as the network's.
    #[serde(flatten)]
    pub detection: Detection3d,
    /// [`Source::Cluster`].
    pub source: Source,
    /// Points in the cluster.
    pub points: usize,
}

/// Union-find root with path halving.
fn root(parent: &mut [u32], mut i: u32) -> u32 {
    while parent[i as usize] != i {
        let p = parent[parent[i as usize] as usize];
        parent[i as usize] = p;
        i = p;
    }
    i
}

/// The clusters of `points` (x, y, z in a levelled frame, m), largest first (see the module
/// docs). Non-finite points are ignored.
pub fn extract(
    points: &[[f32; 3]],
    cfg: &ClusterConfig,
) -> Result<Vec<ClusterObject>, ClusterError> {
    cfg.validate()?;
    // Points above the ground, and their cells.
    let mut kept: Vec<[f32; 3]> = Vec::new();
    let mut cell_of: Vec<u32> = Vec::new();
    let mut cells: HashMap<(i32, i32), u32> = HashMap::new();
    let limit = (i32::MAX / 2) as f32;
    for &p in points {
        if !p.iter().all(|v| v.is_finite()) {
            continue;
        }
        let h = cfg.ground.height_of(p);
        if !(h >= cfg.min_height_m && h <= cfg.max_height_m) {
            continue;
        }
        let (cx, cy) = ((p[0] / cfg.cell_m).floor(), (p[1] / cfg.cell_m).floor());
        if cx.abs() > limit || cy.abs() > limit {
            continue;
        }
        let next = cells.len() as u32;
        let id = *cells.entry((cx as i32, cy as i32)).or_insert(next);
        kept.push(p);
        cell_of.push(id);
    }
    let mut parent: Vec<u32> = (0..cells.len() as u32).collect();
    let join = |parent: &mut Vec<u32>, id: u32, other: u32| {
        let (a, b) = (root(parent, id), root(parent, other));
        if a != b {
            parent[a.max(b) as usize] = a.min(b);
        }
    };
    for (&(cx, cy), &id) in &cells {
        let centre = [
            (cx as f32 + 0.5) * cfg.cell_m,
            (cy as f32 + 0.5) * cfg.cell_m,
        ];
        let link = (cfg.link_per_m * centre[0].hypot(centre[1])).min(MAX_LINK_M);
        // Cells whose edges are at most `link` apart; touching ones (gap 0) always.
        let reach = (link / cfg.cell_m).floor() as i32 + 1;
        let gap2 = (link / cfg.cell_m).powi(2);
        for dx in 0..=reach {
            for dy in -reach..=reach {
                if dx == 0 && dy <= 0 {
                    continue;
                }
                let (gx, gy) = ((dx - 1).max(0), (dy.abs() - 1).max(0));
                if (gx * gx + gy * gy) as f32 > gap2 {
                    continue;
                }
                if let Some(&other) = cells.get(&(cx + dx, cy + dy)) {
                    join(&mut parent, id, other);
                }
            }
        }
    }
    let mut groups: HashMap<u32, Vec<[f32; 3]>> = HashMap::new();
    for (p, &c) in kept.iter().zip(&cell_of) {
        let r = root(&mut parent, c);
        groups.entry(r).or_default().push(*p);
    }
    let mut out: Vec<ClusterObject> = groups
        .into_values()
        .filter(|g| g.len() >= cfg.min_points)
        .filter_map(|g| object(&g, cfg))
        .collect();
    out.sort_by(|a, b| {
        b.points
            .cmp(&a.points)
            .then(a.detection.box3d.x.total_cmp(&b.detection.box3d.x))
            .then(a.detection.box3d.y.total_cmp(&b.detection.box3d.y))
    });
    Ok(out)
}

/// The object of one cluster's points.
fn object(pts: &[[f32; 3]], cfg: &ClusterConfig) -> Option<ClusterObject> {
    let xy: Vec<[f32; 2]> = pts.iter().map(|p| [p[0], p[1]]).collect();
    let rect = fit::fit_rect(&xy)?;
    let top = pts.iter().map(|p| p[2]).fold(f32::NEG_INFINITY, f32::max);
    let bottom = cfg.ground.z_at(rect.x, rect.y).min(top - fit::MIN_SIDE);
    let h = top - bottom;
    let class = cfg.sizes.classify(rect.l, rect.w, h);
    let b = Box3d {
        x: rect.x,
        y: rect.y,
        z: (top + bottom) / 2.0,
        l: rect.l,
        w: rect.w,
        h,
        yaw: rect.yaw,
    };
    Some(ClusterObject {
        detection: Detection3d::from_box3d(class.into(), cfg.score, &b),
        source: Source::Cluster,
        points: pts.len(),
    })
}

/// True when detection `d` explains cluster `c`: `c`'s BEV centre lies inside `d`'s box,
/// or at least `min_overlap` of its BEV area does.
pub fn explains(d: &Detection3d, c: &ClusterObject, min_overlap: f32) -> bool {
    let cb = c.detection.box3d.bev();
    let area = cb.area();
    let db = d.box3d.bev();
    db.contains(cb.x, cb.y, 0.0)
        || (area > 0.0 && intersection_area(&cb, &db) / area >= min_overlap)
}

/// The clusters that no detection explains ([`explains`]).
pub fn drop_explained(
    clusters: Vec<ClusterObject>,
    detections: &[Detection3d],
    min_overlap: f32,
) -> Vec<ClusterObject> {
    clusters
        .into_iter()
        .filter(|c| !detections.iter().any(|d| explains(d, c, min_overlap)))
        .collect()
}
