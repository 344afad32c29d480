//! KITTI output: `velodyne/%06d.bin`, `label_2/%06d.txt`, `calib/%06d.txt`,
//! `ImageSets/{train,val}.txt` and `synth.json`.
//!
//! Labels are in the rectified camera frame of [`Calib::typical`] with KITTI's image
//! size (1242 × 375): an object gets a label line when it lies inside the camera image
//! and has at least `min_points` LiDAR points; one inside the image with fewer points is
//! written as `DontCare` (its 2D box only), one outside the image is left out. With a
//! pole mount (module `pole`) every road user within 40 m is labelled all round instead.

use super::{IMAGE_SIZE, SimFrame, SynthConfig, SynthError, in_image};
use crate::kitti::{self, Calib, Label};
use crate::pointcloud;
use rand::SeedableRng;
use rand::seq::SliceRandom;
use rand_chacha::ChaCha8Rng;
use std::path::{Path, PathBuf};

/// Sub-folders of the layout.
pub const FOLDERS: [&str; 4] = ["velodyne", "label_2", "calib", "ImageSets"];

/// What one written frame holds.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq)]
pub struct FrameCounts {
    /// Points in the `.bin`.
    pub points: usize,
    /// Labelled objects per class, in [`super::SimClass::ALL`] order.
    pub labels: [usize; 4],
    /// `DontCare` lines.
    pub dont_care: usize,
}

fn io(path: &Path) -> impl FnOnce(std::io::Error) -> SynthError + '_ {
    move |source| SynthError::Io {
        path: path.to_path_buf(),
        source,
    }
}

/// Writes `bytes` to `path`.
pub fn write(path: &Path, bytes: &[u8]) -> Result<(), SynthError> {
    std::fs::write(path, bytes).map_err(io(path))
}

/// Creates the layout's folders under `out`.
pub fn create_layout(out: &Path) -> Result<(), SynthError> {
    for f in FOLDERS {
        let p = out.join(f);
        std::fs::create_dir_all(&p).map_err(io(&p))?;
    }
    Ok(())
}

/// KITTI's file stem of frame `index` (`000042`).
pub fn frame_id(index: usize) -> String {
    format!("{index:06}")
}

/// Position of `class` in [`super::SimClass::ALL`].
fn class_index(class: super::SimClass) -> usize {
    super::SimClass::ALL
        .iter()
        .position(|c| *c == class)
        .unwrap_or(0)
}

/// The label lines of a frame (see the module docs for which objects get one; with
/// `all_round`, every road user within 40 m, [`super::pole::all_round_label`]).
pub fn frame_labels(
    frame: &SimFrame,
    calib: &Calib,
    min_points: usize,
    all_round: bool,
) -> (Vec<Label>, FrameCounts) {
    let mut counts = FrameCounts {
        points: frame.points.len(),
        ..FrameCounts::default()
    };
    let mut labels = Vec::new();
    let mut dont_care = Vec::new();
    for o in &frame.objects {
        if all_round {
            if let Some((label, seen)) = super::pole::all_round_label(o, calib, min_points) {
                if seen {
                    counts.labels[class_index(o.class)] += 1;
                    labels.push(label);
                } else {
                    dont_care.push(label);
                }
            }
            continue;
        }
        // Only boxes ahead of the camera can be seen in the image.
        let cam = calib.velo_to_rect([o.box3d.x as f64, o.box3d.y as f64, o.box3d.z as f64]);
        if cam[2] < 1.0 {
            continue;
        }
        let mut label = kitti::box_to_label(&o.box3d, o.class.name(), None, calib, IMAGE_SIZE);
        if !in_image(&label.bbox) || label.truncated >= 0.95 {
            continue;
        }
        if o.points_on >= min_points {
            label.occluded = o.occlusion;
            counts.labels[class_index(o.class)] += 1;
            labels.push(label);
        } else {
            dont_care.push(Label {
                kind: "DontCare".to_string(),
                truncated: -1.0,
                occluded: 3,
                alpha: -10.0,
                bbox: label.bbox,
                h: -1.0,
                w: -1.0,
                l: -1.0,
                location: [-1000.0, -1000.0, -1000.0],
                rotation_y: -10.0,
                score: None,
            });
        }
    }
    counts.dont_care = dont_care.len();
    labels.extend(dont_care);
    (labels, counts)
}

/// Writes one frame's `.bin`, label and calib files.
pub fn write_frame(
    out: &Path,
    frame: &SimFrame,
    calib: &Calib,
    calib_text: &str,
    min_points: usize,
    all_round: bool,
) -> Result<FrameCounts, SynthError> {
    let id = frame_id(frame.index);
    write(
        &out.join("velodyne").join(format!("{id}.bin")),
        &pointcloud::to_bytes(&frame.points),
    )?;
    let (labels, counts) = frame_labels(frame, calib, min_points, all_round);
    let mut text = String::new();
    for l in &labels {
        text.push_str(&l.to_line());
        text.push('\n');
    }
    write(
        &out.join("label_2").join(format!("{id}.txt")),
        text.as_bytes(),
    )?;
    write(
        &out.join("calib").join(format!("{id}.txt")),
        calib_text.as_bytes(),
    )?;
    Ok(counts)
}

/// The deterministic train / val split: a seeded shuffle, the first
/// `round(frames · val_fraction)` frames go to val; both lists sorted.
pub fn split(frames: usize, seed: u64, val_fraction: f32) -> (Vec<usize>, Vec<usize>) {
    let mut ids: Vec<usize> = (0..frames).collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(u64::MAX);
    ids.shuffle(&mut rng);
    let n_val = ((frames as f64 * val_fraction as f64).round() as usize).min(frames);
    let mut val = ids[..n_val].to_vec();
    let mut train = ids[n_val..].to_vec();
    val.sort_unstable();
    train.sort_unstable();
    (train, val)
}

/// Writes `ImageSets/train.txt` and `val.txt`.
pub fn write_split(out: &Path, train: &[usize], val: &[usize]) -> Result<(), SynthError> {
    for (name, ids) in [("train", train), ("val", val)] {
        let text: String = ids.iter().map(|&i| frame_id(i) + "\n").collect();
        write(
            &out.join("ImageSets").join(format!("{name}.txt")),
            text.as_bytes(),
        )?;
    }
    Ok(())
}

/// The sensor part of `synth.json`.
#[derive(serde::Serialize)]
struct LidarManifest<'a> {
    model: &'a str,
    sensor: &'a str,
    beams: usize,
    elevations_deg: &'a [f32],
    azimuth_step_deg: f32,
    columns: usize,
    max_range: f32,
    min_range: f32,
}

/// `synth.json` (serialised from typed fields so `f32`s print as written).
#[derive(serde::Serialize)]
struct Manifest<'a> {
    generator: &'a str,
    version: &'a str,
    config: &'a SynthConfig,
    lidar: LidarManifest<'a>,
    image_size: [u32; 2],
    calib: &'a str,
    split: SplitSizes,
    /// `all-round` for pole mounts (no camera-view filter); absent on a roof.
    #[serde(skip_serializing_if = "Option::is_none")]
    labels: Option<&'static str>,
    /// Pole mounts only, so roof data sets' files are unchanged.
    #[serde(skip_serializing_if = "Option::is_none", flatten)]
    roadside: Option<Roadside>,
}

/// What `synth.json` says of a pole-mounted sensor's data set.
#[derive(serde::Serialize)]
pub(super) struct Roadside {
    /// Labels' reach, BEV metres from the sensor.
    pub label_range_m: f32,
    /// Sensor height above the road, metres.
    pub height_m: f32,
    /// The frames the points and labels are in.
    pub frames: &'static str,
    /// Per frame (or sequence), the pose `x,y,z,roll,pitch,yaw` that levels its points.
    pub level_poses: Vec<String>,
}

/// How `synth.json` describes the frames of a pole-mounted sensor's data.
pub(super) const ROADSIDE_FRAMES: &str = "points: the tilted sensor's own frame, as a real \
    sensor reports them; labels and boxes: the levelled sensor frame (origin at the \
    sensor, z up, the road height_m below), reached from the points by level_poses (the \
    cyolo --sensor pose= convention: roll, then pitch, no translation); 3D boxes in the \
    rectified camera frame of the typical calibration as KITTI's, also behind the \
    camera, 2D box 0 0 0 0 outside the image";

impl Roadside {
    /// The block for a pole at `height` whose frames are tilted by `tilts`.
    pub(super) fn new(height: f32, tilts: &[super::pole::Tilt]) -> Roadside {
        Roadside {
            label_range_m: super::pole::ALL_ROUND_RANGE,
            height_m: height,
            frames: ROADSIDE_FRAMES,
            level_poses: tilts.iter().map(|t| t.pose().to_string()).collect(),
        }
    }
}

#[derive(serde::Serialize)]
struct SplitSizes {
    train: usize,
    val: usize,
}

/// Writes `synth.json`: the generator, the config, the sensor and the split sizes.
pub fn write_manifest(
    out: &Path,
    cfg: &SynthConfig,
    train: usize,
    val: usize,
) -> Result<PathBuf, SynthError> {
    let lidar = cfg.lidar();
    let manifest = Manifest {
        generator: "complex-yolo synth",
        version: env!("CARGO_PKG_VERSION"),
        config: cfg,
        lidar: LidarManifest {
            model: &cfg.sensor_model(),
            sensor: cfg.sensor_name(),
            beams: lidar.elevations_deg.len(),
            elevations_deg: &lidar.elevations_deg,
            azimuth_step_deg: lidar.azimuth_step_deg,
            columns: lidar.columns(),
            max_range: lidar.max_range,
            min_range: lidar.min_range,
        },
        image_size: [IMAGE_SIZE.0, IMAGE_SIZE.1],
        calib: "typical KITTI values (Calib::typical)",
        split: SplitSizes { train, val },
        labels: cfg.mount.pole_height().map(|_| "all-round"),
        roadside: cfg.mount.pole_height().map(|h| {
            let tilts: Vec<_> = (0..cfg.frames)
                .map(|i| super::frame_tilt(cfg, i).unwrap_or_default())
                .collect();
            Roadside::new(h, &tilts)
        }),
    };
    let path = out.join("synth.json");
    write(&path, serde_json::to_string_pretty(&manifest)?.as_bytes())?;
    Ok(path)
}
