//! Training data: any KITTI-format directory (KITTI itself, `cyolo synth` output, a user's
//! own recordings) → BEV inputs from the server's own [`crate::bev::BevEncoder`] and dense
//! targets on every head grid, with seeded augmentation and a prefetching multi-threaded
//! loader.
//!
//! - [`FrameSource`] opens a split (`ImageSets/<split>.txt`) of a folder in the KITTI object
//!   or tracking layout ([`frames`]), maps label kinds to the model's classes
//!   ([`kitti::class_map`]; `DontCare` and unknown kinds are dropped) and turns labels into
//!   LiDAR-frame boxes with the frame's calibration.
//! - [`targets`] assigns each box to its best anchor over both heads and encodes it with
//!   [`crate::erpn::encode_box`], the decoder's own inverse.
//! - [`augment`] rotates, scales, mirrors and jitters points and boxes together.
//! - [`mix`] draws an epoch from several sources (real folders, simulator output) by
//!   weight; [`paste`] pastes database objects into frames (ground-truth sampling).
//! - [`Loader`] builds [`Batch`]es on worker threads into a bounded channel while the model
//!   trains, in a deterministic order for a given seed and epoch.
//! - Real frames are labelled only inside the camera's view and outside `DontCare`
//!   boxes: [`targets::mask_unlabelled`] leaves the rest out of the loss.

pub mod augment;
pub mod frames;
pub mod loader;
pub mod mix;
pub mod paste;
pub mod targets;

use std::path::{Path, PathBuf};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

pub use augment::{AugmentConfig, View};
pub use frames::Frames;
pub use loader::{Loader, LoaderConfig};
pub use mix::Mix;
pub use paste::{GtDatabase, PasteConfig};
pub use targets::{GtBox, HeadBatch};

use crate::bev::{BevEncoder, BevTensor};
use crate::geometry::RotRect;
use crate::kitti::{self, CameraFov};
use crate::model::ModelMeta;
use crate::pointcloud::{self, Point};
use crate::synth::Levelling;

/// Why a dataset or a frame could not be read.
#[derive(Debug, thiserror::Error)]
pub enum DataError {
    /// The directory is not a readable KITTI-format dataset.
    #[error("cannot open dataset {root} (split {split:?}): {msg}")]
    Open {
        /// Dataset root.
        root: PathBuf,
        /// Split asked for.
        split: Option<String>,
        /// What went wrong.
        msg: String,
    },
    /// The split has no frames.
    #[error("dataset {root} split {split:?} has no frames")]
    Empty {
        /// Dataset root.
        root: PathBuf,
        /// Split asked for.
        split: Option<String>,
    },
    /// One file of one frame could not be read or parsed.
    #[error("frame {id}: cannot read {path}: {msg}")]
    Frame {
        /// Frame id.
        id: String,
        /// The file.
        path: PathBuf,
        /// What went wrong.
        msg: String,
    },
    /// A loader worker went away (panicked) before delivering its batch.
    #[error("data loader worker stopped unexpectedly")]
    WorkerLost,
}

/// One frame: its points and ground-truth boxes (LiDAR frame, model class indices), and
/// where its labels say nothing.
#[derive(Debug, Clone)]
pub struct Sample {
    /// Frame id (file stem).
    pub id: String,
    /// The raw points.
    pub points: Vec<Point>,
    /// Boxes of the model's classes (before any region filtering).
    pub boxes: Vec<GtBox>,
    /// `DontCare` footprints (current frame): no target, no penalty inside.
    pub ignore: Vec<RotRect>,
    /// `DontCare` regions that exist only in the camera image (real KITTI: a 2D box,
    /// no 3D extent), `[left, top, right, bottom]` pixels: a place whose centre at
    /// [`kitti::BEV_PROBE_Z`] projects inside one is not labelled ([`Sample::labelled_at`]).
    pub dontcare_px: Vec<[f32; 4]>,
    /// Where the labels are valid, in the frame as recorded: `Some` for real KITTI frames
    /// (labels exist only inside the camera's view), `None` for simulator output
    /// (labelled everywhere).
    pub fov: Option<CameraFov>,
    /// The augmentation applied since loading (recorded frame → current frame).
    pub view: View,
}

impl Sample {
    /// Whether the place `(x, y)` of the current (augmented) frame is labelled: inside
    /// the camera's view where the frame has one, and not seen through one of its
    /// image-only `DontCare` boxes ([`Sample::dontcare_px`]).
    pub fn labelled_at(&self, x: f32, y: f32) -> bool {
        match &self.fov {
            None => true,
            Some(fov) => {
                let (x0, y0) = self.view.invert(x, y);
                if !fov.contains_bev(x0, y0) {
                    return false;
                }
                let probe = [f64::from(x0), f64::from(y0), kitti::BEV_PROBE_Z];
                !fov.project(probe).is_some_and(|[u, v]| {
                    let (u, v) = (u as f32, v as f32);
                    self.dontcare_px
                        .iter()
                        .any(|&[l, t, r, b]| (l..=r).contains(&u) && (t..=b).contains(&v))
                })
            }
        }
    }
}

/// Where a source's labels are valid.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum FovMode {
    /// Only inside the left camera's field of view: KITTI's labelling rule, which real
    /// frames and the simulator's output (`synth::writer`) both follow. Run states written
    /// before `auto` was dropped read `auto` as this.
    #[serde(alias = "auto")]
    Camera,
    /// Everywhere (simulator output, fully labelled recordings).
    All,
}

impl FovMode {
    /// Parses `camera` or `all`.
    pub fn parse(text: &str) -> Option<FovMode> {
        match text {
            "camera" => Some(FovMode::Camera),
            "all" => Some(FovMode::All),
            _ => None,
        }
    }
}

/// The model class index of a KITTI label kind: the kind itself if the model has a class of
/// that name, else its KITTI mapping ([`kitti::class_map`]); `None` for `DontCare` and kinds
/// the model does not know.
pub fn class_index(meta: &ModelMeta, kind: &str) -> Option<usize> {
    if kind == "DontCare" {
        return None;
    }
    let find = |name: &str| meta.classes.iter().position(|c| c.name == name);
    find(kind).or_else(|| kitti::class_map(kind).and_then(find))
}

/// A KITTI-format split (object or tracking layout, [`Frames`]), read frame by frame for
/// one model's BEV spec and classes.
#[derive(Debug)]
pub struct FrameSource {
    frames: Frames,
    meta: ModelMeta,
    split: Option<String>,
    fov: FovMode,
    level: Option<Levelling>,
}

impl FrameSource {
    /// Opens split `split` (`ImageSets/<split>.txt` or a path to an ids file; `None` =
    /// every velodyne frame) of the KITTI-format directory `root` (the one holding
    /// `training/`, or `training/` itself; object or tracking layout, [`Frames`]), with
    /// [`FovMode::Camera`].
    pub fn open(root: &Path, split: Option<&str>, meta: &ModelMeta) -> Result<Self, DataError> {
        Self::open_with(root, split, meta, FovMode::Camera)
    }

    /// As [`Self::open`], with the labels valid where `fov` says.
    pub fn open_with(
        root: &Path,
        split: Option<&str>,
        meta: &ModelMeta,
        fov: FovMode,
    ) -> Result<Self, DataError> {
        let open_err = |msg: String| DataError::Open {
            root: root.to_path_buf(),
            split: split.map(str::to_string),
            msg,
        };
        let frames = Frames::open(root, split).map_err(|e| open_err(e.to_string()))?;
        if frames.ids().is_empty() {
            return Err(DataError::Empty {
                root: root.to_path_buf(),
                split: split.map(str::to_string),
            });
        }
        Ok(Self {
            frames,
            meta: meta.clone(),
            split: split.map(str::to_string),
            fov,
            level: None,
        })
    }

    /// Levels every frame by its `synth.json` pose, as a served pole sensor is (see
    /// [`Levelling`]); refused for a folder that has no levelling poses.
    pub fn levelled(mut self) -> Result<Self, DataError> {
        let root = self.frames.root().to_path_buf();
        let open_err = |msg: String| DataError::Open {
            root: root.clone(),
            split: self.split.clone(),
            msg,
        };
        let level = Levelling::load(&root)
            .map_err(|e| open_err(e.to_string()))?
            .ok_or_else(|| open_err("level=synth, but synth.json has no level_poses".into()))?;
        self.level = Some(level);
        Ok(self)
    }

    /// The levelling applied to each frame, if any.
    pub fn levelling(&self) -> Option<&Levelling> {
        self.level.as_ref()
    }

    /// Where this source's labels are valid ([`FovMode::Camera`] or [`FovMode::All`]).
    pub fn fov(&self) -> FovMode {
        self.fov
    }

    /// Frames in the split.
    pub fn len(&self) -> usize {
        self.frames.ids().len()
    }

    /// Whether the split is empty (never, once opened).
    pub fn is_empty(&self) -> bool {
        self.frames.ids().is_empty()
    }

    /// The model metadata the targets are built for.
    pub fn meta(&self) -> &ModelMeta {
        &self.meta
    }

    /// The dataset root (the folder holding `velodyne/`).
    pub fn root(&self) -> &Path {
        self.frames.root()
    }

    /// The split name.
    pub fn split(&self) -> Option<&str> {
        self.split.as_deref()
    }

    /// The frames on disk (labels and calibration by frame index).
    pub fn frames(&self) -> &Frames {
        &self.frames
    }

    /// Frame ids in split order (`NNNNNN`, or `SSSS/FFFFFF` in the tracking layout).
    pub fn ids(&self) -> &[String] {
        self.frames.ids()
    }

    /// Reads frame `index`: points, labels and calibration → [`Sample`].
    pub fn load(&self, index: usize) -> Result<Sample, DataError> {
        let index = index % self.len();
        let id = self.ids()[index].clone();
        let frame_err = |path: PathBuf, msg: String| DataError::Frame {
            id: id.clone(),
            path,
            msg,
        };
        let velo = self.frames.velodyne_path(index);
        let mut points =
            pointcloud::read_bin(&velo).map_err(|e| frame_err(velo.clone(), e.to_string()))?;
        if let Some(level) = &self.level {
            level
                .apply(self.frames.level_key(index), &mut points)
                .map_err(|e| frame_err(velo.clone(), e.to_string()))?;
        }
        let labels = self
            .frames
            .labels(index)
            .map_err(|e| frame_err(self.frames.label_path(index), e.to_string()))?;
        let mut boxes = Vec::new();
        let mut ignore = Vec::new();
        let mut dontcare_px = Vec::new();
        let camera = self.fov == FovMode::Camera;
        let mut fov = None;
        if camera
            || labels
                .iter()
                .any(|l| l.kind == "DontCare" || class_index(&self.meta, &l.kind).is_some())
        {
            let calib = self
                .frames
                .calib(index)
                .map_err(|e| frame_err(self.frames.calib_path(index), e.to_string()))?;
            for label in &labels {
                let rect = kitti::label_to_box(label, &calib).bev();
                if !rect.is_valid() {
                    // KITTI's DontCare: an image box only (dimensions -1).
                    let [l, t, r, b] = label.bbox;
                    if label.kind == "DontCare" && r > l && b > t {
                        dontcare_px.push(label.bbox);
                    }
                    continue;
                }
                if label.kind == "DontCare" {
                    ignore.push(rect);
                } else if let Some(class) = class_index(&self.meta, &label.kind) {
                    boxes.push(GtBox { class, rect });
                }
            }
            if camera {
                let size = self
                    .frames
                    .image_size(index)
                    .unwrap_or(crate::eval::data::DEFAULT_IMAGE_SIZE);
                fov = Some(kitti::CameraFov::new(&calib, size));
            }
        }
        Ok(Sample {
            id,
            points,
            boxes,
            ignore,
            dontcare_px,
            fov,
            view: View::IDENTITY,
        })
    }
}

/// Whether a box centre lies inside the BEV region (the boxes a model can be asked to find).
pub fn in_region(meta: &ModelMeta, b: &GtBox) -> bool {
    let r = &meta.bev.region;
    b.rect.x >= r.x_min && b.rect.x < r.x_max && b.rect.y > r.y_min && b.rect.y <= r.y_max
}

/// One batch: BEV inputs, dense targets per head and the ground truth for evaluation.
#[derive(Debug, Clone)]
pub struct Batch {
    /// Frame ids, in batch order.
    pub ids: Vec<String>,
    /// `[B, 3, rows, cols]` row-major.
    pub input: Vec<f32>,
    /// Targets per head, in `meta.heads` order.
    pub heads: Vec<HeadBatch>,
    /// Ground-truth boxes inside the BEV region, per item (after augmentation).
    pub gt: Vec<Vec<GtBox>>,
    /// Points that fell inside the BEV region, summed over the batch.
    pub points_in_region: usize,
}

impl Batch {
    /// Items in the batch.
    pub fn len(&self) -> usize {
        self.ids.len()
    }

    /// Whether the batch has no items.
    pub fn is_empty(&self) -> bool {
        self.ids.is_empty()
    }
}

/// Per-worker state that turns samples into batches: the BEV encoder and its scratch frame.
pub struct BatchBuilder {
    meta: ModelMeta,
    encoder: BevEncoder,
    scratch: BevTensor,
    ignore_iou: Option<f32>,
}

impl BatchBuilder {
    /// A builder for `meta`'s BEV grid and heads; `ignore_iou` as in [`targets::write_targets`].
    pub fn new(meta: &ModelMeta, ignore_iou: Option<f32>) -> Self {
        Self {
            meta: meta.clone(),
            encoder: BevEncoder::new(&meta.bev),
            scratch: BevTensor::new(&meta.bev, 1),
            ignore_iou,
        }
    }

    /// Encodes `samples` (already augmented) into one batch.
    pub fn build(&mut self, samples: &[Sample]) -> Batch {
        let n = samples.len();
        let frame = self.meta.bev.frame_len();
        let mut input = vec![0.0f32; n * frame];
        let mut heads: Vec<HeadBatch> = (0..self.meta.heads.len())
            .map(|h| HeadBatch::for_head(&self.meta, h, n))
            .collect();
        let mut gt = Vec::with_capacity(n);
        let mut points_in_region = 0;
        for (item, s) in samples.iter().enumerate() {
            let stats = self.encoder.encode(&s.points, &mut self.scratch);
            points_in_region += stats.in_region;
            input[item * frame..(item + 1) * frame].copy_from_slice(self.scratch.as_slice());
            let boxes: Vec<GtBox> = s
                .boxes
                .iter()
                .copied()
                .filter(|b| in_region(&self.meta, b))
                .collect();
            targets::write_targets(&self.meta, &boxes, self.ignore_iou, &mut heads, item);
            targets::mask_unlabelled(&self.meta, s, &mut heads, item);
            gt.push(boxes);
        }
        Batch {
            ids: samples.iter().map(|s| s.id.clone()).collect(),
            input,
            heads,
            gt,
            points_in_region,
        }
    }
}

/// The RNG for sample `index` of epoch `epoch` under `seed`: augmentation does not depend
/// on which worker thread builds the sample.
pub fn sample_rng(seed: u64, epoch: u64, index: usize) -> ChaCha8Rng {
    let mix = seed
        .wrapping_mul(0x9E37_79B9_7F4A_7C15)
        .wrapping_add(epoch.wrapping_mul(0xD1B5_4A32_D192_ED03))
        .wrapping_add(index as u64);
    ChaCha8Rng::seed_from_u64(mix)
}

#[cfg(test)]
mod tests;
