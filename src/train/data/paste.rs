//! Ground-truth database sampling (after SECOND and OpenPCDet's `gt_sampling`): the
//! labelled objects of the training frames (real and simulated), each with the points
//! inside its box, pasted into other frames so the network sees many objects on real
//! backgrounds.
//!
//! A pasted object keeps its range from the sensor: it turns about the sensor's z axis
//! by a random angle (so the side the sensor sees, its point density and its beam
//! pattern stay physical) and drops onto the local ground (estimated from the target
//! frame's points around the new place). A place is taken only when it lies inside the
//! model's BEV region and the frame's labelled area (the camera's view on real frames),
//! overlaps no labelled, `DontCare` or already pasted box, and holds no structure
//! (points above the ground inside the footprint: a wall, a hedge, a parked car).
//! Occlusion stays physical in both directions: binned by azimuth and elevation like a
//! spinning LiDAR's range image, points of the frame behind the pasted object are
//! removed, and points of the object behind something of the frame are dropped.

use std::collections::HashMap;
use std::sync::Arc;

use burn::config::Config;
use rand::Rng;

use super::targets::GtBox;
use super::{DataError, FrameSource, Sample, class_index};
use crate::geometry::{Box3d, RotRect, intersection_area, normalize_angle};
use crate::kitti;
use crate::pointcloud::{self, Point};

/// How objects are pasted.
#[derive(Config, Debug, PartialEq)]
pub struct PasteConfig {
    /// Master switch (training split only).
    #[config(default = false)]
    pub enabled: bool,
    /// Per model class (logit order): at most this many objects pasted into a frame (a
    /// uniform draw in `0..=max` each frame).
    #[config(default = "vec![8, 5, 5]")]
    pub max_per_class: Vec<usize>,
    /// Per model class: fewest points an object needs to enter the database, and half of
    /// it must stay visible after occlusion for a paste to count.
    #[config(default = "vec![30, 10, 10]")]
    pub min_points: Vec<usize>,
    /// Probability that a paste takes a real object when the class has both real and
    /// simulated ones.
    #[config(default = 0.5)]
    pub real_fraction: f32,
    /// At most this many frames per source are read into the database (spread evenly over
    /// the split).
    #[config(default = 400)]
    pub db_frames_per_source: usize,
    /// Places tried per object before giving up.
    #[config(default = 6)]
    pub tries: usize,
}

/// One database object: its box (LiDAR frame of its own frame) and its points.
#[derive(Debug, Clone)]
pub struct DbObject {
    /// Model class index.
    pub class: usize,
    /// Whether it comes from a real (camera-labelled) source.
    pub real: bool,
    /// Its 3D box.
    pub box3d: Box3d,
    /// The points inside the box.
    pub points: Vec<Point>,
}

/// Objects by class.
#[derive(Debug, Clone, Default)]
pub struct GtDatabase {
    /// `by_class[c]`: every object of model class `c`.
    pub by_class: Vec<Vec<DbObject>>,
}

/// Whether `p` lies inside `b` grown by `margin` horizontally; vertically from `floor`
/// above the bottom to `margin` above the top.
fn in_box(b: &Box3d, p: &Point, margin: f32, floor: f32) -> bool {
    let bottom = b.z - b.h / 2.0;
    p.z >= bottom + floor && p.z <= bottom + b.h + margin && b.bev().contains(p.x, p.y, margin)
}

impl GtDatabase {
    /// Reads the objects of the training splits of `sources` (at most
    /// `cfg.db_frames_per_source` frames each) that have at least the class's
    /// `cfg.min_points` points inside their box (ground points below 5 cm left out).
    pub fn build(sources: &[Arc<FrameSource>], cfg: &PasteConfig) -> Result<Self, DataError> {
        let classes = sources.first().map_or(0, |s| s.meta().classes.len());
        let mut db = GtDatabase {
            by_class: vec![Vec::new(); classes],
        };
        for src in sources {
            let real = src.fov() == super::FovMode::Camera;
            let n = src.len();
            let take = cfg.db_frames_per_source.min(n).max(1);
            for k in 0..take {
                db.add_frame(src, k * n / take, real, cfg)?;
            }
        }
        Ok(db)
    }

    fn add_frame(
        &mut self,
        src: &FrameSource,
        index: usize,
        real: bool,
        cfg: &PasteConfig,
    ) -> Result<(), DataError> {
        let frames = src.frames();
        let err = |path: std::path::PathBuf, msg: String| DataError::Frame {
            id: src.ids()[index].clone(),
            path,
            msg,
        };
        let labels = frames
            .labels(index)
            .map_err(|e| err(frames.label_path(index), e.to_string()))?;
        let wanted: Vec<(usize, &kitti::Label)> = labels
            .iter()
            .filter_map(|l| class_index(src.meta(), &l.kind).map(|c| (c, l)))
            .collect();
        if wanted.is_empty() {
            return Ok(());
        }
        let calib = frames
            .calib(index)
            .map_err(|e| err(frames.calib_path(index), e.to_string()))?;
        let velo = frames.velodyne_path(index);
        let points = pointcloud::read_bin(&velo).map_err(|e| err(velo.clone(), e.to_string()))?;
        let region = &src.meta().bev.region;
        for (class, label) in wanted {
            let b = kitti::label_to_box(label, &calib);
            if !b.bev().is_valid() || !region.contains_xy(b.x, b.y) {
                continue;
            }
            let inside: Vec<Point> = points
                .iter()
                .copied()
                .filter(|p| in_box(&b, p, 0.05, 0.05))
                .collect();
            if inside.len() >= cfg.min_points.get(class).copied().unwrap_or(10) {
                self.by_class[class].push(DbObject {
                    class,
                    real,
                    box3d: b,
                    points: inside,
                });
            }
        }
        Ok(())
    }

    /// Objects in the database.
    pub fn len(&self) -> usize {
        self.by_class.iter().map(Vec::len).sum()
    }

    /// Whether the database is empty.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// `(real, simulated)` object counts of class `class`.
    pub fn counts(&self, class: usize) -> (usize, usize) {
        let all = self.by_class.get(class).map_or(&[][..], Vec::as_slice);
        let real = all.iter().filter(|o| o.real).count();
        (real, all.len() - real)
    }

    fn pick(&self, class: usize, real_fraction: f32, rng: &mut impl Rng) -> Option<&DbObject> {
        let all = self.by_class.get(class)?;
        if all.is_empty() {
            return None;
        }
        let (real, sim) = self.counts(class);
        let want_real = match (real, sim) {
            (0, _) => false,
            (_, 0) => true,
            _ => rng.random::<f32>() < real_fraction,
        };
        let k = rng.random_range(0..if want_real { real } else { sim });
        all.iter().filter(|o| o.real == want_real).nth(k)
    }

    /// Pastes objects into `sample` (before augmentation) as `cfg` says. Returns how many
    /// were pasted; their boxes are appended to `sample.boxes`.
    pub fn paste(
        &self,
        sample: &mut Sample,
        meta: &crate::model::ModelMeta,
        cfg: &PasteConfig,
        rng: &mut impl Rng,
    ) -> usize {
        let mut taken: Vec<RotRect> = sample
            .boxes
            .iter()
            .map(|b| b.rect)
            .chain(sample.ignore.iter().copied())
            .collect();
        let mut pasted = 0;
        for class in 0..self.by_class.len() {
            let max = cfg.max_per_class.get(class).copied().unwrap_or(0);
            if max == 0 {
                continue;
            }
            let n = rng.random_range(0..=max);
            for _ in 0..n {
                let Some(obj) = self.pick(class, cfg.real_fraction, rng) else {
                    break;
                };
                let min_visible = cfg.min_points.get(class).copied().unwrap_or(10).div_ceil(2);
                for _ in 0..cfg.tries.max(1) {
                    let phi = rng.random_range(-std::f32::consts::PI..std::f32::consts::PI);
                    if let Some(rect) = try_place(sample, meta, obj, phi, &taken, min_visible) {
                        taken.push(rect);
                        sample.boxes.push(GtBox { class, rect });
                        pasted += 1;
                        break;
                    }
                }
            }
        }
        pasted
    }
}

/// The frame's ground height under `rect`: a low percentile of the points around it
/// (within 2 m), `None` with too few points there.
fn ground_under(points: &[Point], rect: &RotRect) -> Option<f32> {
    let mut z: Vec<f32> = points
        .iter()
        .filter(|p| rect.contains(p.x, p.y, 2.0))
        .map(|p| p.z)
        .collect();
    if z.len() < 4 {
        return None;
    }
    let k = z.len() / 10;
    let (_, v, _) = z.select_nth_unstable_by(k, f32::total_cmp);
    Some(*v)
}

/// Angular bin of a spinning LiDAR's range image (0.3° azimuth × 0.5° elevation) and the
/// range of a point.
fn beam(p: &Point) -> ((i32, i32), f32) {
    const AZ: f32 = 0.3 * std::f32::consts::PI / 180.0;
    const EL: f32 = 0.5 * std::f32::consts::PI / 180.0;
    let flat = (p.x * p.x + p.y * p.y).sqrt();
    let az = p.y.atan2(p.x);
    let el = p.z.atan2(flat);
    (
        ((az / AZ).floor() as i32, (el / EL).floor() as i32),
        (flat * flat + p.z * p.z).sqrt(),
    )
}

/// Range slack of the occlusion test, metres.
const OCCLUSION_SLACK: f32 = 0.2;

/// Pastes `obj` turned by `phi` about the sensor into `sample` if the place is free
/// (see the module docs). Returns the new footprint, or `None` (sample unchanged).
fn try_place(
    sample: &mut Sample,
    meta: &crate::model::ModelMeta,
    obj: &DbObject,
    phi: f32,
    taken: &[RotRect],
    min_visible: usize,
) -> Option<RotRect> {
    let (s, c) = phi.sin_cos();
    let b = obj.box3d;
    let (x, y) = (c * b.x - s * b.y, s * b.x + c * b.y);
    let rect = RotRect {
        x,
        y,
        l: b.l,
        w: b.w,
        yaw: normalize_angle(b.yaw + phi),
    };
    if !meta.bev.region.contains_xy(x, y) || !sample.labelled_at(x, y) {
        return None;
    }
    let grown = RotRect {
        l: rect.l + 0.6,
        w: rect.w + 0.6,
        ..rect
    };
    if taken.iter().any(|t| intersection_area(&grown, t) > 0.0) {
        return None;
    }
    let bottom = b.z - b.h / 2.0;
    let ground = ground_under(&sample.points, &rect).unwrap_or(bottom);
    let dz = ground - bottom;
    if dz.abs() > 0.6 {
        return None;
    }
    let placed = Box3d {
        x,
        y,
        z: b.z + dz,
        yaw: rect.yaw,
        ..b
    };
    let structure = sample
        .points
        .iter()
        .filter(|p| in_box(&placed, p, 0.1, 0.3))
        .count();
    if structure > 3 {
        return None;
    }
    let moved: Vec<Point> = obj
        .points
        .iter()
        .map(|p| Point {
            x: c * p.x - s * p.y,
            y: s * p.x + c * p.y,
            z: p.z + dz,
            r: p.r,
        })
        .collect();
    // Nearest return of the frame in each of the object's beams.
    let mut frame_min: HashMap<(i32, i32), f32> =
        moved.iter().map(|p| (beam(p).0, f32::INFINITY)).collect();
    for p in &sample.points {
        let (k, r) = beam(p);
        if let Some(m) = frame_min.get_mut(&k) {
            *m = m.min(r);
        }
    }
    let visible: Vec<Point> = moved
        .into_iter()
        .filter(|p| {
            let (k, r) = beam(p);
            r <= frame_min.get(&k).copied().unwrap_or(f32::INFINITY) + OCCLUSION_SLACK
        })
        .collect();
    if visible.len() < min_visible {
        return None;
    }
    let mut obj_min: HashMap<(i32, i32), f32> = HashMap::with_capacity(visible.len());
    for p in &visible {
        let (k, r) = beam(p);
        let m = obj_min.entry(k).or_insert(f32::INFINITY);
        *m = m.min(r);
    }
    sample.points.retain(|p| {
        let (k, r) = beam(p);
        obj_min.get(&k).is_none_or(|&m| r <= m + OCCLUSION_SLACK)
    });
    sample.points.extend(visible);
    Some(rect)
}

#[cfg(test)]
mod tests;
