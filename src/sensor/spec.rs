//! What configures one live sensor: its name, the UDP address it sends to, its model, its
//! pose, where its rotations are cut and which views of them the detector runs (its
//! cover), and whether it learns its static background (`background=learn`, with the
//! `bg_*`, `static_fraction` and `cluster_min_points` keys; see [`super::roadside`]). Given
//! on the command line
//! (`NAME=udp://HOST:PORT,type=hdl-32e,pose=x,y,z,roll,pitch,yaw,cover=surround`) or in a
//! YAML file.
//!
//! * `line`: the command-line form, its keys parsed into a [`SensorSpec`];
//! * `roadside_keys`: the roadside keys of a spec as the [`super::roadside::RoadsideConfig`]
//!   its live path runs with ([`SensorSpec::roadside`]).

mod line;
mod roadside_keys;

use super::roadside::BackgroundMode;
use crate::model::Region;
use crate::mount::{Cover, Pose};
use crate::velodyne::{RotationConfig, SensorType};
use crate::zone::Coverage;
use serde::{Deserialize, Serialize};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};

/// Why a sensor's configuration was refused.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    /// The command-line form did not parse.
    #[error("sensor {spec:?}: {reason}")]
    Syntax {
        /// The text given.
        spec: String,
        /// What is wrong with it.
        reason: String,
    },
    /// The config file could not be read.
    #[error("sensor config {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// The config file is not valid YAML of the expected shape.
    #[error("sensor config {}: {reason}", path.display())]
    File {
        /// The file.
        path: PathBuf,
        /// What is wrong with it.
        reason: String,
    },
    /// Two sensors share a name or a UDP address.
    #[error("sensors {first:?} and {second:?} share the {what}")]
    Duplicate {
        /// The first sensor.
        first: String,
        /// The second sensor.
        second: String,
        /// `name` or `UDP address`.
        what: &'static str,
    },
}

/// One sensor's configuration.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    /// Name in metrics, logs and `/v1/sensors` (letters, digits, `-`, `_`, `.`).
    pub name: String,
    /// UDP address to listen on for the sensor's data packets (e.g. `0.0.0.0:2368`).
    #[serde(with = "udp_url")]
    pub url: SocketAddr,
    /// The sensor model; the packets' product byte is checked against it.
    #[serde(rename = "type")]
    pub sensor_type: SensorType,
    /// Sensor frame → detector frame (identity: mounted as KITTI's, 1.73 m above the road).
    #[serde(default)]
    pub pose: Pose,
    /// Azimuth, degrees clockwise from forward, where one rotation ends (180: behind).
    #[serde(default = "default_cut")]
    pub cut_azimuth: f32,
    /// Per-laser calibration YAML (the ROS velodyne driver's; required for hdl-64e).
    #[serde(default)]
    pub calibration: Option<PathBuf>,
    /// Which views of each rotation the detector runs: `front` (the model's region ahead,
    /// the default) or `surround` (ahead and behind, one batch; for a sensor on a pole).
    #[serde(default)]
    pub cover: Cover,
    /// `learn`: learn the static scene of a fixed sensor and add clusters of what is not
    /// background to the network's detections ([`super::roadside`]); `off` (the default).
    #[serde(default)]
    pub background: BackgroundMode,
    /// Azimuth bins of the background model (default 900, 0.4°).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bg_bins: Option<usize>,
    /// Rotations a cell must be seen in before it is learned (default 10, at most 16).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bg_learn_rotations: Option<usize>,
    /// Seconds a nearer surface must stay before it is background (default 180).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bg_absorb_s: Option<f64>,
    /// Seconds a farther background must stay before a cell moves out to it (default 5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bg_release_s: Option<f64>,
    /// Smallest margin (m) by which a foreground point is closer than the background
    /// (default 0.2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub bg_margin_m: Option<f32>,
    /// A detection whose known points are at least this fraction background is
    /// `static` (default 0.9).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub static_fraction: Option<f32>,
    /// Fewest foreground points of a cluster object (default 5).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cluster_min_points: Option<usize>,
    /// Range-adaptive linking of the clusters' cells: a gap of up to this many metres per
    /// metre of range is bridged, capped at 1.5 m (default 0.04; 0: touching cells only;
    /// [`crate::cluster::ClusterConfig::link_per_m`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cluster_link_per_m: Option<f32>,
    /// A tracked cluster faster than this (m/s) is no pedestrian (default 3;
    /// [`crate::cluster::speed`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cluster_walk_max_mps: Option<f32>,
    /// A tracked cluster faster than this (m/s) is a car (default 8).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cluster_cycle_max_mps: Option<f32>,
    /// An object taller than this (m) is never made a cyclist by its speed (default 2.3;
    /// 0: off).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cluster_cycle_max_h_m: Option<f32>,
    /// The instance (`--shard INDEX/COUNT`'s INDEX) that serves this sensor, overriding
    /// rendezvous hashing of its name (checked against COUNT at start; no effect without
    /// `--shard`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub shard: Option<u32>,
    /// A track that has stayed within `static_still_m` of where it was born for this
    /// long (s) is static (default 2).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub static_still_s: Option<f64>,
    /// The radius (m) of `static_still_s` (default 1).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub static_still_m: Option<f32>,
    /// `drop` (default) or `keep` the network's pedestrian and cyclist boxes that sit on
    /// background.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub static_vru: Option<String>,
    /// A foreground cluster's track is reported once it has moved this far (m, default
    /// 0.5; 0: at once).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cluster_move_m: Option<f32>,
    /// `on` (default) or `off`: find parked cars as car-sized clusters of background points.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub parked_cars: Option<String>,
    /// A static network car box with points this high (m) above the ground inside it is
    /// structure and dropped (default 0: off).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub car_structure_top_m: Option<f32>,
    /// A static network car box whose background points span less than this (m) across
    /// it is structure and dropped (default 0: off).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub car_structure_width_m: Option<f32>,
    /// Seconds after its latest match that a parked car's track (never moved, its box
    /// still holding points) is held while the network misses it (default 0: off).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub static_hold_s: Option<f64>,
    /// Seconds a track is kept unseen in the sensor's blind disc (default 5; 0: off).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub blind_coast_s: Option<f64>,
    /// `all` (default) or `cluster`: which tracks' classes their speed refines.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub speed_classes: Option<String>,
    /// `on` (default) or `off`: a weak network box over a foreground cluster it explains
    /// joins with the cluster's score.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cluster_confirms: Option<String>,
    /// `any` (default) or `class`: whether a cluster may continue a track of another class
    /// ([`crate::sensor::roadside::RoadsideConfig::cluster_any_class`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cluster_association: Option<String>,
    /// Matched frames before this sensor's tracks are reported (default the server's
    /// `--track-min-hits`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track_min_hits: Option<u32>,
    /// Frames without a match that end one of this sensor's tracks (default the server's
    /// `--track-max-misses`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track_max_misses: Option<u32>,
    /// Score from which a `Car` box may start one of this sensor's tracks (default the
    /// server's `--track-high-score`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track_high_score_car: Option<f32>,
    /// The same for `Pedestrian` boxes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track_high_score_pedestrian: Option<f32>,
    /// The same for `Cyclist` boxes.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub track_high_score_cyclist: Option<f32>,
}

fn default_cut() -> f32 {
    180.0
}

impl SensorSpec {
    /// `(key, class, score)` of each per-class birth score set (`track_high_score_car`, …).
    pub fn class_high_scores(&self) -> impl Iterator<Item = (&'static str, &'static str, f32)> {
        [
            ("track_high_score_car", "Car", self.track_high_score_car),
            (
                "track_high_score_pedestrian",
                "Pedestrian",
                self.track_high_score_pedestrian,
            ),
            (
                "track_high_score_cyclist",
                "Cyclist",
                self.track_high_score_cyclist,
            ),
        ]
        .into_iter()
        .filter_map(|(key, class, v)| v.map(|v| (key, class, v)))
    }

    /// The rotation assembler's settings for this sensor.
    pub fn rotation(&self) -> RotationConfig {
        RotationConfig {
            cut_azimuth_deg: self.cut_azimuth,
            ..RotationConfig::default()
        }
    }

    /// The regions this sensor's detector covers, in the zones' frame (the detector's,
    /// after the pose), for a model whose BEV region is `model`: one per view of its cover
    /// ([`Cover::regions`]; `front` is the model's region ahead of the sensor, `surround`
    /// adds the mirror one behind it). Zones are checked against this list.
    pub fn coverage(&self, model: &Region) -> Vec<Coverage> {
        self.cover
            .views()
            .iter()
            .map(|view| {
                let r = view.region(model);
                // `+ 0.0` writes a turned 0 as `0`, not `-0`.
                let m = |v: f32| v + 0.0;
                Coverage {
                    label: format!(
                        "the {} view's region x {}..{} m, y {}..{} m",
                        view.as_str(),
                        m(r.x_min),
                        m(r.x_max),
                        m(r.y_min),
                        m(r.y_max)
                    ),
                    polygon: vec![
                        [r.x_min, r.y_min],
                        [r.x_max, r.y_min],
                        [r.x_max, r.y_max],
                        [r.x_min, r.y_max],
                    ],
                }
            })
            .collect()
    }

    fn check(self, text: &str) -> Result<Self, SpecError> {
        let bad = |reason: String| SpecError::Syntax {
            spec: text.to_string(),
            reason,
        };
        let name_ok = !self.name.is_empty()
            && self.name.len() <= 64
            && self
                .name
                .chars()
                .all(|c| c.is_ascii_alphanumeric() || matches!(c, '-' | '_' | '.'));
        if !name_ok {
            return Err(bad(format!(
                "name {:?} must be 1-64 letters, digits, '-', '_' or '.'",
                self.name
            )));
        }
        if !self.cut_azimuth.is_finite() {
            return Err(bad("cut azimuth must be a finite number of degrees".into()));
        }
        if self.sensor_type == SensorType::Hdl64e && self.calibration.is_none() {
            return Err(bad(
                "hdl-64e needs calibration=PATH (the ROS velodyne driver's YAML)".into(),
            ));
        }
        for (key, v) in [
            ("track_min_hits", self.track_min_hits),
            ("track_max_misses", self.track_max_misses),
        ] {
            if v == Some(0) {
                return Err(bad(format!("{key} must be at least 1")));
            }
        }
        for (key, _, v) in self.class_high_scores() {
            if !(v > 0.0 && v <= 1.0) {
                return Err(bad(format!("{key} must be a score in (0, 1]")));
            }
        }
        self.roadside().map_err(bad)?;
        Ok(self)
    }
}

/// The YAML file of `--sensor-config`: `sensors:` followed by a list of sensors with the
/// fields of [`SensorSpec`] (`name`, `url`, `type`, `pose`, `cut_azimuth`, `calibration`,
/// `cover`, `background` and its keys, `shard`).
#[derive(Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct SensorFile {
    sensors: Vec<SensorSpec>,
}

/// Reads the sensors of a YAML config file.
pub fn read_config(path: &Path) -> Result<Vec<SensorSpec>, SpecError> {
    let text = std::fs::read_to_string(path).map_err(|source| SpecError::Io {
        path: path.to_path_buf(),
        source,
    })?;
    let file: SensorFile = serde_norway::from_str(&text).map_err(|e| SpecError::File {
        path: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    file.sensors
        .into_iter()
        .map(|s| {
            let label = format!("{} in {}", s.name, path.display());
            s.check(&label)
        })
        .collect()
}

/// Refuses two sensors with one name or one UDP address.
pub fn check_unique(specs: &[SensorSpec]) -> Result<(), SpecError> {
    for (i, a) in specs.iter().enumerate() {
        for b in &specs[i + 1..] {
            let what = if a.name == b.name {
                "name"
            } else if a.url == b.url {
                "UDP address"
            } else {
                continue;
            };
            return Err(SpecError::Duplicate {
                first: a.name.clone(),
                second: b.name.clone(),
                what,
            });
        }
    }
    Ok(())
}

/// `udp://HOST:PORT` (the scheme may be left out) as a socket address.
mod udp_url {
    use serde::{Deserialize, Deserializer, Serializer};
    use std::net::SocketAddr;

    pub fn parse(text: &str) -> Result<SocketAddr, String> {
        let t = text.trim();
        let addr = t.strip_prefix("udp://").unwrap_or(t);
        if addr.contains("://") {
            return Err(format!("{text:?}: only udp:// is supported"));
        }
        addr.parse()
            .map_err(|_| format!("{text:?} is not udp://IP:PORT (e.g. udp://0.0.0.0:2368)"))
    }

    pub fn serialize<S: Serializer>(a: &SocketAddr, s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&format!("udp://{a}"))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<SocketAddr, D::Error> {
        let text = String::deserialize(d)?;
        parse(&text).map_err(serde::de::Error::custom)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_sensor_covers_the_models_region() {
        let s: SensorSpec = "a=127.0.0.1:2368,type=vlp-16".parse().unwrap();
        let c = s.coverage(&Region::THESIS);
        assert_eq!(c.len(), 1);
        assert_eq!(c[0].label, "the ahead view's region x 0..40 m, y -40..40 m");
        let inside = |q| crate::zone::contains(&c[0].polygon, q);
        assert!(inside([20.0, 39.0]) && inside([1.0, -39.0]));
        assert!(!inside([-1.0, 0.0]) && !inside([41.0, 0.0]) && !inside([5.0, 41.0]));
        // All round, the region behind the sensor is covered too.
        let s: SensorSpec = "a=127.0.0.1:2368,type=vlp-16,cover=surround"
            .parse()
            .unwrap();
        let c = s.coverage(&Region::THESIS);
        assert_eq!(c.len(), 2);
        assert_eq!(
            c[1].label,
            "the behind view's region x -40..0 m, y -40..40 m"
        );
        let covered = |q| c.iter().any(|r| crate::zone::contains(&r.polygon, q));
        assert!(covered([-20.0, 10.0]) && covered([20.0, -10.0]));
        assert!(!covered([-41.0, 0.0]));
    }

    #[test]
    fn yaml_file_and_uniqueness() {
        let dir = std::env::temp_dir().join(format!("cyolo-spec-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("sensors.yaml");
        std::fs::write(
            &path,
            "sensors:\n  - name: north\n    url: udp://0.0.0.0:2368\n    type: hdl-32e\n    pose: \"0,0,5,0,10,0\"\n    cover: surround\n  - name: south\n    url: udp://0.0.0.0:2369\n    type: vlp-16\n",
        )
        .unwrap();
        let specs = read_config(&path).unwrap();
        assert_eq!(specs.len(), 2);
        assert_eq!(specs[1].sensor_type, SensorType::Vlp16);
        assert_eq!(specs[0].pose, "0,0,5,0,10,0".parse::<Pose>().unwrap());
        assert_eq!(
            (specs[0].cover, specs[1].cover),
            (Cover::Surround, Cover::Front)
        );
        check_unique(&specs).unwrap();
        let mut twice = specs.clone();
        twice[1].url = twice[0].url;
        assert!(
            check_unique(&twice)
                .unwrap_err()
                .to_string()
                .contains("UDP address")
        );
        std::fs::write(
            &path,
            "sensors:\n  - name: x\n    url: udp://0.0.0.0:1\n    type: vlp-16\n    colour: red\n",
        )
        .unwrap();
        assert!(
            read_config(&path)
                .unwrap_err()
                .to_string()
                .contains("colour")
        );
        std::fs::write(
            &path,
            "sensors:\n  - name: x\n    url: udp://0.0.0.0:1\n    type: vlp-16\n    cover: all\n",
        )
        .unwrap();
        let e = read_config(&path).unwrap_err().to_string();
        assert!(
            e.contains("\"all\"") && e.contains("front or surround"),
            "{e}"
        );
        std::fs::remove_dir_all(&dir).ok();
    }
}
