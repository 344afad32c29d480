//! Reading a pole-mounted data set the way the server sees a pole sensor.
//!
//! `cyolo synth --mount pole` writes the points as the tilted sensor reports them and
//! the labels in the levelled sensor frame, the road `height_m` below the sensor, with one
//! levelling pose a frame in `synth.json` (`level_poses`). A served pole sensor is given a
//! pose (`--sensor pose=`, or `cyolo ground`'s) that levels its points *and* lowers the
//! road to the model's convention, [`MODEL_SENSOR_HEIGHT_M`] below the origin. A
//! [`Levelling`] does the same to a data set's frames, so that training and evaluation
//! see pole data as serving does: each frame's points go through its levelling pose, then
//! up by `height_m − 1.73`; boxes found in that frame go back down by the same amount to
//! meet the labels.
//!
//! Roof data sets (no `level_poses`) need nothing: [`Levelling::load`] answers `None`.

use std::path::{Path, PathBuf};

use crate::mount::Pose;
use crate::pointcloud::Point;

/// The model's convention: the sensor this far above the road (KITTI's roof mount).
pub const MODEL_SENSOR_HEIGHT_M: f32 = 1.73;

/// Why a data set's levelling could not be read or applied.
#[derive(Debug, thiserror::Error)]
pub enum LevelError {
    /// `synth.json` could not be read.
    #[error("cannot read {}: {source}", path.display())]
    Io {
        /// The manifest.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// `synth.json` is not what `cyolo synth` writes.
    #[error("{}: {msg}", path.display())]
    Manifest {
        /// The manifest.
        path: PathBuf,
        /// What is wrong.
        msg: String,
    },
    /// A frame id that names no levelling pose.
    #[error("frame {id:?} has no levelling pose ({count} in synth.json; ids are frame numbers)")]
    Frame {
        /// The frame id.
        id: String,
        /// Poses in the manifest.
        count: usize,
    },
}

/// Per-frame levelling of a pole-mounted data set (see the [module docs](self)).
#[derive(Debug, Clone)]
pub struct Levelling {
    poses: Vec<Pose>,
    dz: f32,
    height_m: f32,
}

#[derive(serde::Deserialize)]
struct Manifest {
    height_m: Option<f32>,
    level_poses: Option<Vec<String>>,
}

impl Levelling {
    /// Reads `synth.json` in `root` or its parent (`root` may be the `training/` folder).
    /// `None` when there is no manifest or it has no `level_poses` (roof data, real data).
    pub fn load(root: &Path) -> Result<Option<Levelling>, LevelError> {
        let Some(path) = [root.join("synth.json"), root.join("../synth.json")]
            .into_iter()
            .find(|p| p.is_file())
        else {
            return Ok(None);
        };
        let text = std::fs::read_to_string(&path).map_err(|source| LevelError::Io {
            path: path.clone(),
            source,
        })?;
        let bad = |msg: String| LevelError::Manifest {
            path: path.clone(),
            msg,
        };
        let m: Manifest = serde_json::from_str(&text).map_err(|e| bad(e.to_string()))?;
        let Some(poses) = m.level_poses else {
            return Ok(None);
        };
        let height_m = m
            .height_m
            .filter(|h| h.is_finite() && *h > 0.0)
            .ok_or_else(|| bad("level_poses without a positive height_m".into()))?;
        let poses = poses
            .iter()
            .enumerate()
            .map(|(i, p)| {
                p.parse::<Pose>()
                    .map_err(|e| bad(format!("level_poses[{i}] {p:?}: {e}")))
            })
            .collect::<Result<Vec<_>, _>>()?;
        Ok(Some(Levelling {
            poses,
            dz: height_m - MODEL_SENSOR_HEIGHT_M,
            height_m,
        }))
    }

    /// The sensor's height above the road in the data set, metres.
    pub fn height_m(&self) -> f32 {
        self.height_m
    }

    /// How far the points are raised after levelling (`height_m − 1.73`).
    pub fn dz(&self) -> f32 {
        self.dz
    }

    /// The pose frame `id` (a frame number) is served with: level, then raise.
    pub fn pose(&self, id: &str) -> Result<Pose, LevelError> {
        let level = id
            .trim()
            .parse::<usize>()
            .ok()
            .and_then(|i| self.poses.get(i))
            .ok_or_else(|| LevelError::Frame {
                id: id.to_string(),
                count: self.poses.len(),
            })?;
        Ok(level.then(&Pose::from_xyz_rpy(
            [0.0, 0.0, f64::from(self.dz)],
            [0.0; 3],
        )))
    }

    /// Moves frame `id`'s points into the served frame.
    pub fn apply(&self, id: &str, points: &mut [Point]) -> Result<(), LevelError> {
        self.pose(id)?.transform_points(points);
        Ok(())
    }

    /// Moves a box's centre height found in the served frame back to the labels' frame.
    pub fn label_z(&self, z: f32) -> f32 {
        z - self.dz
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn write(dir: &Path, json: &str) {
        std::fs::write(dir.join("synth.json"), json).unwrap();
    }

    #[test]
    fn roof_and_real_data_sets_need_no_levelling() {
        let dir = tempfile::tempdir().unwrap();
        assert!(Levelling::load(dir.path()).unwrap().is_none());
        write(dir.path(), r#"{"generator":"complex-yolo synth"}"#);
        assert!(Levelling::load(dir.path()).unwrap().is_none());
    }

    #[test]
    fn a_tilted_pole_frame_comes_out_level_at_the_model_height() {
        let dir = tempfile::tempdir().unwrap();
        std::fs::create_dir(dir.path().join("training")).unwrap();
        // Pitch 2°: the levelling pose of a sensor tilted by −2° about y.
        write(
            dir.path(),
            r#"{"height_m":5.0,"level_poses":["0,0,0,0,0,0","0,0,0,0,2,0"]}"#,
        );
        let lv = Levelling::load(&dir.path().join("training"))
            .unwrap()
            .unwrap();
        assert!((lv.dz() - 3.27).abs() < 1e-6);
        // A road point 10 m ahead of a level sensor 5 m up lands 1.73 m below the origin.
        let mut p = [Point {
            x: 10.0,
            y: 0.0,
            z: -5.0,
            r: 0.5,
        }];
        lv.apply("000000", &mut p).unwrap();
        assert!((p[0].z + MODEL_SENSOR_HEIGHT_M).abs() < 1e-5, "{:?}", p[0]);
        // The tilted sensor reports the same road point rotated; levelling undoes it.
        let tilted = lv.poses[1].inverse().apply([10.0, 0.0, -5.0]);
        assert!(
            (tilted[2] + 5.0).abs() > 0.3,
            "the tilt moves it: {tilted:?}"
        );
        let q = lv.pose("000001").unwrap().apply(tilted);
        let want = [10.0, 0.0, -MODEL_SENSOR_HEIGHT_M];
        assert!(
            q.iter().zip(want).all(|(a, b)| (a - b).abs() < 1e-4),
            "{q:?}"
        );
        assert!((lv.label_z(-1.73 + 0.75) - (-5.0 + 0.75)).abs() < 1e-5);
    }

    #[test]
    fn bad_manifests_and_ids_are_refused_by_name() {
        let dir = tempfile::tempdir().unwrap();
        write(dir.path(), r#"{"level_poses":["0,0,0,0,0,0"]}"#);
        let e = Levelling::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("height_m"), "{e}");
        write(dir.path(), r#"{"height_m":5,"level_poses":["0,0,x"]}"#);
        let e = Levelling::load(dir.path()).unwrap_err().to_string();
        assert!(e.contains("level_poses[0]"), "{e}");
        write(
            dir.path(),
            r#"{"height_m":5,"level_poses":["0,0,0,0,0,0"]}"#,
        );
        let lv = Levelling::load(dir.path()).unwrap().unwrap();
        let e = lv.pose("000007").unwrap_err().to_string();
        assert!(e.contains("000007") && e.contains("1 in synth.json"), "{e}");
    }
}
