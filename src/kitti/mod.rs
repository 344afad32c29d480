//! KITTI formats: the object benchmark's calibration files, label files and dataset
//! folder layout, the tracking benchmark's ([`tracking`]), and the conversion between camera-frame labels and LiDAR-frame
//! [`Box3d`](crate::geometry::Box3d)es.
//!
//! Frames: the Velodyne frame is x forward, y left, z up; the rectified camera frame
//! is x right, y down, z forward. A label's `location` is the bottom centre of the box
//! in the rectified camera frame and `rotation_y` its yaw about the camera y axis;
//! [`label_to_box`] gives the LiDAR-frame box with its centre half a height above
//! that point and yaw = −rotation_y − π/2.

mod calib;
mod dataset;
mod fov;
mod label;
pub mod tracking;

pub use calib::{Calib, Mat33, Mat34};
pub use dataset::{Dataset, split_lines};
pub use fov::{BEV_PROBE_Z, CameraFov};
pub use label::{
    Label, OCCLUSION_UNSET, box_to_label, class_map, label_to_box, load_labels, parse_labels,
};
pub use tracking::{
    TrackingDataset, TrackingLabel, load_tracking_calib, load_tracking_labels,
    parse_tracking_calib, parse_tracking_labels, sequence_id, tracking_calib_text,
};

use std::path::{Path, PathBuf};

/// What went wrong reading KITTI files.
#[derive(Debug, thiserror::Error)]
pub enum KittiError {
    /// A file could not be read.
    #[error("{}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The OS error.
        #[source]
        source: std::io::Error,
    },
    /// A label line is malformed.
    #[error("label line {line}: field `{field}`: {reason}")]
    Label {
        /// 1-based line number.
        line: usize,
        /// The field's name (`type`, `truncated`, …, `score`).
        field: &'static str,
        /// What is wrong with it.
        reason: String,
    },
    /// A calib line is malformed.
    #[error("calib line {line}: {reason}")]
    Calib {
        /// 1-based line number.
        line: usize,
        /// What is wrong with it.
        reason: String,
    },
    /// A calib file lacks a required matrix.
    #[error("calib has no `{0}` line")]
    CalibMissing(&'static str),
    /// A parse error, with the file it came from.
    #[error("{}: {source}", path.display())]
    InFile {
        /// The file.
        path: PathBuf,
        /// The error inside it.
        #[source]
        source: Box<KittiError>,
    },
    /// A dataset folder is missing.
    #[error("KITTI folder {} does not exist or is not a directory", .0.display())]
    MissingDir(PathBuf),
    /// A split file is missing.
    #[error("split `{split}`: no {}", path.display())]
    MissingSplit {
        /// The split name.
        split: String,
        /// Where it was looked for.
        path: PathBuf,
    },
    /// A split line names no sequence or frame of the data.
    #[error("split `{split}`: entry {entry:?}: {reason}")]
    SplitEntry {
        /// The split name.
        split: String,
        /// The line.
        entry: String,
        /// What is wrong with it.
        reason: &'static str,
    },
    /// A folder holds no KITTI tracking layout.
    #[error(
        "{} holds no velodyne/ and label_02/ (nor training/ with them)",
        .0.display()
    )]
    NoTrackingLayout(PathBuf),
    /// An image is not a PNG.
    #[error("{}: not a PNG file", .0.display())]
    NotPng(PathBuf),
}

impl KittiError {
    fn in_file(self, path: &Path) -> KittiError {
        KittiError::InFile {
            path: path.to_path_buf(),
            source: Box::new(self),
        }
    }
}

fn read_text(path: &Path) -> Result<String, KittiError> {
    std::fs::read_to_string(path).map_err(|source| KittiError::Io {
        path: path.to_path_buf(),
        source,
    })
}

/// `(width, height)` of a PNG image, from its header (the file is not decoded).
pub fn png_size(path: &Path) -> Result<(u32, u32), KittiError> {
    use std::io::Read;
    let io = |source| KittiError::Io {
        path: path.to_path_buf(),
        source,
    };
    let mut head = [0u8; 24];
    std::fs::File::open(path)
        .and_then(|mut f| f.read_exact(&mut head))
        .map_err(io)?;
    if &head[..8] != b"\x89PNG\r\n\x1a\n" || &head[12..16] != b"IHDR" {
        return Err(KittiError::NotPng(path.to_path_buf()));
    }
    let be = |b: &[u8]| u32::from_be_bytes([b[0], b[1], b[2], b[3]]);
    Ok((be(&head[16..20]), be(&head[20..24])))
}

#[cfg(test)]
pub(crate) mod tests {
    /// The real KITTI frames shipped with the repository.
    pub(crate) const KITTI: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/kitti");
    /// Their training split.
    pub(crate) const TRAINING: &str =
        concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/kitti/training");

    /// The training frame ids: every `velodyne/*.bin` there, sorted.
    pub(crate) fn frame_ids() -> Vec<String> {
        let dir = format!("{TRAINING}/velodyne");
        let mut ids: Vec<String> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{dir}: {e}"))
            .filter_map(|e| {
                let path = e.ok()?.path();
                (path.extension()? == "bin").then_some(())?;
                Some(path.file_stem()?.to_str()?.to_string())
            })
            .collect();
        ids.sort();
        assert!(ids.len() >= 6, "{dir} holds {} frames", ids.len());
        ids
    }

    #[test]
    fn png_header() {
        let size = super::png_size(std::path::Path::new(&format!(
            "{TRAINING}/image_2/000000.png"
        )));
        assert_eq!(size.unwrap(), (1224, 370));
        let err = super::png_size(std::path::Path::new(&format!(
            "{TRAINING}/calib/000000.txt"
        )));
        assert!(matches!(err, Err(super::KittiError::NotPng(_))));
    }
}
