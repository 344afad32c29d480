//! The KITTI object dataset layout on disk.

use super::KittiError;
use std::path::{Path, PathBuf};

/// A KITTI-layout folder (`velodyne/`, `label_2/`, `calib/`, `image_2/`,
/// `ImageSets/{train,val}.txt`) and the frame ids to use from it.
#[derive(Debug, Clone, PartialEq)]
pub struct Dataset {
    /// The folder holding `velodyne/` etc.
    pub root: PathBuf,
    /// Frame ids (`000123`), sorted.
    pub ids: Vec<String>,
}

impl Dataset {
    /// Opens a dataset folder. With a split, the ids come from the file the split
    /// names when it is a path to one (e.g. `splits/kitti-real/val.txt`, for a
    /// read-only dataset folder), else from `ImageSets/<split>.txt` (looked up in
    /// `root`, then in `root/..` as in the official layout where ImageSets sits beside
    /// `training/`); without one, from
    /// every `velodyne/*.bin`. A root that holds only `training/velodyne` opens
    /// `root/training`.
    pub fn open(root: impl AsRef<Path>, split: Option<&str>) -> Result<Dataset, KittiError> {
        let mut root = root.as_ref().to_path_buf();
        if !root.is_dir() {
            return Err(KittiError::MissingDir(root));
        }
        if !root.join("velodyne").is_dir() && root.join("training/velodyne").is_dir() {
            root = root.join("training");
        }
        let velodyne = root.join("velodyne");
        if !velodyne.is_dir() {
            return Err(KittiError::MissingDir(velodyne));
        }
        let mut ids = match split {
            Some(split) => split_lines(&root, split)?,
            None => {
                let entries = std::fs::read_dir(&velodyne).map_err(|source| KittiError::Io {
                    path: velodyne.clone(),
                    source,
                })?;
                let mut ids = Vec::new();
                for entry in entries {
                    let entry = entry.map_err(|source| KittiError::Io {
                        path: velodyne.clone(),
                        source,
                    })?;
                    let path = entry.path();
                    if path.extension().is_some_and(|e| e == "bin")
                        && let Some(stem) = path.file_stem().and_then(|s| s.to_str())
                    {
                        ids.push(stem.to_string());
                    }
                }
                ids
            }
        };
        ids.sort();
        ids.dedup();
        Ok(Dataset { root, ids })
    }

    /// `velodyne/<id>.bin`.
    pub fn velodyne_path(&self, id: &str) -> PathBuf {
        self.root.join("velodyne").join(format!("{id}.bin"))
    }

    /// `label_2/<id>.txt`.
    pub fn label_path(&self, id: &str) -> PathBuf {
        self.root.join("label_2").join(format!("{id}.txt"))
    }

    /// `calib/<id>.txt`.
    pub fn calib_path(&self, id: &str) -> PathBuf {
        self.root.join("calib").join(format!("{id}.txt"))
    }

    /// `image_2/<id>.png`.
    pub fn image_path(&self, id: &str) -> PathBuf {
        self.root.join("image_2").join(format!("{id}.png"))
    }

    /// True when the dataset has a `label_2/` folder (the test split has none).
    pub fn has_labels(&self) -> bool {
        self.root.join("label_2").is_dir()
    }

    /// The frame's labels.
    pub fn labels(&self, id: &str) -> Result<Vec<super::Label>, KittiError> {
        super::load_labels(&self.label_path(id))
    }

    /// The frame's calibration.
    pub fn calib(&self, id: &str) -> Result<super::Calib, KittiError> {
        super::Calib::load(&self.calib_path(id))
    }

    /// The frame's image size `(width, height)` from its PNG header.
    pub fn image_size(&self, id: &str) -> Result<(u32, u32), KittiError> {
        super::png_size(&self.image_path(id))
    }
}

/// The non-empty lines of the split file `split`: the file it names when it is a path to
/// one, else `ImageSets/<split>.txt` in `root`, then in `root/..` (see [`Dataset::open`]).
pub fn split_lines(root: &Path, split: &str) -> Result<Vec<String>, KittiError> {
    let name = format!("{split}.txt");
    let candidates = [
        PathBuf::from(split),
        root.join("ImageSets").join(&name),
        root.join("../ImageSets").join(&name),
    ];
    let Some(file) = candidates.iter().find(|p| p.is_file()) else {
        return Err(KittiError::MissingSplit {
            split: split.to_string(),
            path: candidates[1].clone(),
        });
    };
    Ok(super::read_text(file)?
        .lines()
        .map(str::trim)
        .filter(|l| !l.is_empty())
        .map(String::from)
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kitti::tests::{KITTI, TRAINING};

    #[test]
    fn opens_the_real_training_folder() {
        let d = Dataset::open(TRAINING, None).unwrap();
        assert_eq!(d.ids, crate::kitti::tests::frame_ids());
        assert!(
            d.ids
                .starts_with(&["000000".to_string(), "000001".to_string()])
        );
        assert!(d.velodyne_path("000003").is_file());
        assert!(d.label_path("000003").is_file());
        assert!(d.calib_path("000003").is_file());
        assert!(d.image_path("000003").is_file());
        assert!(d.has_labels());
        assert_eq!(d.image_size("000000").unwrap(), (1224, 370));
        assert_eq!(d.image_size("000001").unwrap(), (1242, 375));
        assert_eq!(d.labels("000001").unwrap().len(), 7);
        assert!(d.calib("000001").is_ok());
        // The parent folder opens its training/ subfolder.
        let parent = Dataset::open(KITTI, None).unwrap();
        assert_eq!(parent.ids, d.ids);
        assert!(parent.root.ends_with("training"));
        let test = Dataset::open(format!("{KITTI}/testing"), None).unwrap();
        let bins = std::fs::read_dir(format!("{KITTI}/testing/velodyne"))
            .unwrap()
            .filter(|e| {
                e.as_ref()
                    .unwrap()
                    .path()
                    .extension()
                    .is_some_and(|x| x == "bin")
            })
            .count();
        assert_eq!(test.ids.len(), bins);
        // A split may be a path to an ids file.
        let dir = tempfile::tempdir().unwrap();
        let file = dir.path().join("two.txt");
        std::fs::write(&file, "000003\n000001\n\n").unwrap();
        let two = Dataset::open(TRAINING, file.to_str()).unwrap();
        assert_eq!(two.ids, ["000001", "000003"]);
        assert!(matches!(
            Dataset::open(TRAINING, Some("no-such-split")),
            Err(KittiError::MissingSplit { .. })
        ));
        assert!(!test.has_labels());
    }

    #[test]
    fn missing_folders_are_named() {
        let err = Dataset::open("/nonexistent/kitti", None)
            .unwrap_err()
            .to_string();
        assert!(err.contains("/nonexistent/kitti"), "{err}");
        let dir = tempfile::tempdir().unwrap();
        let err = Dataset::open(dir.path(), None).unwrap_err().to_string();
        assert!(err.contains("velodyne"), "{err}");
        std::fs::create_dir(dir.path().join("velodyne")).unwrap();
        let err = Dataset::open(dir.path(), Some("train"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("train") && err.contains("ImageSets"), "{err}");
    }

    #[test]
    fn reads_split_files_sorted() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("velodyne")).unwrap();
        for id in ["000002", "000000", "000001"] {
            std::fs::write(dir.path().join(format!("velodyne/{id}.bin")), [0u8; 16]).unwrap();
        }
        std::fs::write(dir.path().join("velodyne/notes.txt"), "x").unwrap();
        std::fs::create_dir(dir.path().join("ImageSets")).unwrap();
        std::fs::write(dir.path().join("ImageSets/train.txt"), "000002\n000000\n\n").unwrap();
        std::fs::write(dir.path().join("ImageSets/val.txt"), "000001\n").unwrap();
        let all = Dataset::open(dir.path(), None).unwrap();
        assert_eq!(all.ids, ["000000", "000001", "000002"]);
        assert_eq!(
            Dataset::open(dir.path(), Some("train")).unwrap().ids,
            ["000000", "000002"]
        );
        assert_eq!(
            Dataset::open(dir.path(), Some("val")).unwrap().ids,
            ["000001"]
        );
    }
}
