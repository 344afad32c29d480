//! What configures one live sensor: its name, the UDP address it sends to, its model, its
//! pose, where its rotations are cut and which views of them the detector runs (its
//! cover), and whether it learns its static background (`background=learn`, with the
//! `bg_*`, `static_fraction` and `cluster_min_points` keys; see [`super::roadside`]). Given
//! on the command line
//! (`NAME=udp://HOST:PORT,type=hdl-32e,pose=x,y,z,roll,pitch,yaw,cover=surround`) or in a
//! YAML file.

use super::roadside::{BackgroundMode, RoadsideConfig};
use crate::model::Region;
use crate::mount::{Cover, Pose};
use crate::velodyne::{RotationConfig, SensorType};
use crate::zone::Coverage;
use serde::{Deserialize, Serialize};
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::str::FromStr;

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
    /// A tracked cluster faster than this (m/s) is no pedestrian (default 3;
    /// [`crate::cluster::speed`]).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cluster_walk_max_mps: Option<f32>,
    /// A tracked cluster faster than this (m/s) is a car (default 8).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub cluster_cycle_max_mps: Option<f32>,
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
}

fn default_cut() -> f32 {
    180.0
}

impl SensorSpec {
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
        self.roadside().map_err(bad)?;
        Ok(self)
    }

    /// The background learning and cluster settings of a sensor with `background=learn`
    /// (`None` with `off`); an error that says which key is wrong.
    pub fn roadside(&self) -> Result<Option<RoadsideConfig>, String> {
        let given = [
            ("bg_bins", self.bg_bins.is_some()),
            ("bg_learn_rotations", self.bg_learn_rotations.is_some()),
            ("bg_absorb_s", self.bg_absorb_s.is_some()),
            ("bg_release_s", self.bg_release_s.is_some()),
            ("bg_margin_m", self.bg_margin_m.is_some()),
            ("static_fraction", self.static_fraction.is_some()),
            ("cluster_min_points", self.cluster_min_points.is_some()),
            ("cluster_walk_max_mps", self.cluster_walk_max_mps.is_some()),
            (
                "cluster_cycle_max_mps",
                self.cluster_cycle_max_mps.is_some(),
            ),
            ("static_still_s", self.static_still_s.is_some()),
            ("static_still_m", self.static_still_m.is_some()),
            ("static_vru", self.static_vru.is_some()),
            ("cluster_move_m", self.cluster_move_m.is_some()),
            ("parked_cars", self.parked_cars.is_some()),
            ("blind_coast_s", self.blind_coast_s.is_some()),
            ("speed_classes", self.speed_classes.is_some()),
            ("cluster_confirms", self.cluster_confirms.is_some()),
        ];
        if self.background == BackgroundMode::Off {
            return match given.iter().find(|(_, set)| *set) {
                Some((key, _)) => Err(format!("{key} needs background=learn")),
                None => Ok(None),
            };
        }
        let mut c = RoadsideConfig::default();
        let b = &mut c.background;
        b.bins = self.bg_bins.unwrap_or(b.bins);
        b.learn_rotations = self.bg_learn_rotations.unwrap_or(b.learn_rotations);
        b.absorb_s = self.bg_absorb_s.unwrap_or(b.absorb_s);
        b.release_s = self.bg_release_s.unwrap_or(b.release_s);
        b.margin_m = self.bg_margin_m.unwrap_or(b.margin_m);
        c.static_fraction = self.static_fraction.unwrap_or(c.static_fraction);
        c.clusters.min_points = self.cluster_min_points.unwrap_or(c.clusters.min_points);
        let v = &mut c.clusters.speeds;
        v.walk_max_mps = self.cluster_walk_max_mps.unwrap_or(v.walk_max_mps);
        v.cycle_max_mps = self.cluster_cycle_max_mps.unwrap_or(v.cycle_max_mps);
        c.still_s = self.static_still_s.unwrap_or(c.still_s);
        c.still_radius_m = self.static_still_m.unwrap_or(c.still_radius_m);
        c.cluster_move_m = self.cluster_move_m.unwrap_or(c.cluster_move_m);
        c.blind_coast_s = self.blind_coast_s.unwrap_or(c.blind_coast_s);
        if let Some(v) = &self.speed_classes {
            c.speed_network = match v.trim().to_ascii_lowercase().as_str() {
                "all" => true,
                "cluster" => false,
                _ => return Err(format!("speed_classes {v:?}: expected all or cluster")),
            };
        }
        if let Some(v) = &self.cluster_confirms {
            c.cluster_confirms = match v.trim().to_ascii_lowercase().as_str() {
                "on" => true,
                "off" => false,
                _ => return Err(format!("cluster_confirms {v:?}: expected on or off")),
            };
        }
        if let Some(v) = &self.static_vru {
            c.drop_static_vru = match v.trim().to_ascii_lowercase().as_str() {
                "drop" => true,
                "keep" => false,
                _ => return Err(format!("static_vru {v:?}: expected drop or keep")),
            };
        }
        if let Some(v) = &self.parked_cars {
            c.parked_cars = match v.trim().to_ascii_lowercase().as_str() {
                "on" => true,
                "off" => false,
                _ => return Err(format!("parked_cars {v:?}: expected on or off")),
            };
        }
        c.validate()?;
        Ok(Some(c))
    }
}

impl FromStr for SensorSpec {
    type Err = SpecError;

    /// `NAME=udp://HOST:PORT,type=T[,pose=x,y,z,roll,pitch,yaw][,cut=DEG][,calibration=PATH]`
    /// `[,cover=front|surround][,background=learn|off][,bg_bins=N][,bg_learn_rotations=N]`
    /// `[,bg_absorb_s=S][,bg_release_s=S][,bg_margin_m=M][,static_fraction=F]`
    /// `[,cluster_min_points=N][,cluster_walk_max_mps=V][,cluster_cycle_max_mps=V]`
    /// `[,static_still_s=S][,static_still_m=M][,static_vru=drop|keep][,cluster_move_m=M]`
    /// `[,parked_cars=on|off][,blind_coast_s=S][,speed_classes=all|cluster]`
    /// `[,cluster_confirms=on|off][,shard=INDEX]`.
    /// A pose's own commas are allowed: a piece without `=` continues the previous value.
    fn from_str(text: &str) -> Result<Self, Self::Err> {
        let bad = |reason: String| SpecError::Syntax {
            spec: text.to_string(),
            reason,
        };
        let (name, rest) = text
            .split_once('=')
            .ok_or_else(|| bad("expected NAME=udp://HOST:PORT,type=...".into()))?;
        let mut pieces = rest.split(',');
        let url = pieces.next().unwrap_or_default();
        let url = udp_url::parse(url).map_err(bad)?;
        let mut keys: Vec<(String, String)> = Vec::new();
        for piece in pieces {
            match piece.split_once('=') {
                Some((k, v)) => keys.push((k.trim().to_ascii_lowercase(), v.trim().to_string())),
                None => match keys.last_mut() {
                    Some((_, v)) => {
                        v.push(',');
                        v.push_str(piece.trim());
                    }
                    None => return Err(bad(format!("{piece:?} is not key=value"))),
                },
            }
        }
        let (mut sensor_type, mut pose, mut cut, mut calibration, mut cover) =
            (None, Pose::identity(), default_cut(), None, Cover::Front);
        let mut background = BackgroundMode::Off;
        let (mut bg_bins, mut bg_learn_rotations, mut cluster_min_points) = (None, None, None);
        let (mut bg_absorb_s, mut bg_release_s) = (None, None);
        let (mut bg_margin_m, mut static_fraction) = (None, None);
        let (mut cluster_walk_max_mps, mut cluster_cycle_max_mps) = (None, None);
        let mut shard = None;
        let (mut static_still_s, mut static_still_m) = (None, None);
        let (mut static_vru, mut cluster_move_m, mut parked_cars) = (None, None, None);
        let (mut blind_coast_s, mut speed_classes, mut cluster_confirms) = (None, None, None);
        fn num<T: FromStr>(key: &str, v: &str, what: &str) -> Result<Option<T>, String> {
            v.parse::<T>()
                .map(Some)
                .map_err(|_| format!("{key} {v:?} is not {what}"))
        }
        for (k, v) in keys {
            match k.as_str() {
                "type" => {
                    sensor_type = Some(v.parse::<SensorType>().map_err(|e| bad(e.to_string()))?)
                }
                "pose" => pose = v.parse::<Pose>().map_err(|e| bad(format!("pose: {e}")))?,
                "cut" | "cut_azimuth" => {
                    cut = v
                        .parse::<f32>()
                        .map_err(|_| bad(format!("cut {v:?} is not a number of degrees")))?
                }
                "calibration" => calibration = Some(PathBuf::from(v)),
                "cover" => cover = v.parse::<Cover>().map_err(|e| bad(e.to_string()))?,
                "background" => {
                    background = v
                        .parse::<BackgroundMode>()
                        .map_err(|e| bad(e.to_string()))?
                }
                "bg_bins" => bg_bins = num(&k, &v, "a whole number of bins").map_err(bad)?,
                "bg_learn_rotations" => {
                    bg_learn_rotations = num(&k, &v, "a whole number of rotations").map_err(bad)?
                }
                "bg_absorb_s" => bg_absorb_s = num(&k, &v, "a number of seconds").map_err(bad)?,
                "bg_release_s" => bg_release_s = num(&k, &v, "a number of seconds").map_err(bad)?,
                "bg_margin_m" => bg_margin_m = num(&k, &v, "a number of metres").map_err(bad)?,
                "static_fraction" => {
                    static_fraction = num(&k, &v, "a fraction in (0, 1]").map_err(bad)?
                }
                "cluster_min_points" => {
                    cluster_min_points = num(&k, &v, "a whole number of points").map_err(bad)?
                }
                "cluster_walk_max_mps" => {
                    cluster_walk_max_mps = num(&k, &v, "a speed in m/s").map_err(bad)?
                }
                "cluster_cycle_max_mps" => {
                    cluster_cycle_max_mps = num(&k, &v, "a speed in m/s").map_err(bad)?
                }
                "shard" => shard = num(&k, &v, "an instance index (0, 1, ...)").map_err(bad)?,
                "static_still_s" => {
                    static_still_s = num(&k, &v, "a number of seconds").map_err(bad)?
                }
                "static_still_m" => {
                    static_still_m = num(&k, &v, "a number of metres").map_err(bad)?
                }
                "static_vru" => static_vru = Some(v),
                "cluster_move_m" => {
                    cluster_move_m = num(&k, &v, "a number of metres").map_err(bad)?
                }
                "parked_cars" => parked_cars = Some(v),
                "speed_classes" => speed_classes = Some(v),
                "cluster_confirms" => cluster_confirms = Some(v),
                "blind_coast_s" => {
                    blind_coast_s = num(&k, &v, "a number of seconds").map_err(bad)?
                }
                other => {
                    return Err(bad(format!(
                        "unknown key {other:?} (expected type, pose, cut, calibration, cover, \
                         background, bg_bins, bg_learn_rotations, bg_absorb_s, bg_release_s, \
                         bg_margin_m, static_fraction, cluster_min_points, \
                         cluster_walk_max_mps, cluster_cycle_max_mps, static_still_s, \
                         static_still_m, static_vru, cluster_move_m, parked_cars, blind_coast_s, speed_classes, cluster_confirms, shard)"
                    )));
                }
            }
        }
        let sensor_type = sensor_type
            .ok_or_else(|| bad("type=hdl-32e|vlp-16|vlp-32c|hdl-64e is required".into()))?;
        SensorSpec {
            name: name.trim().to_string(),
            url,
            sensor_type,
            pose,
            cut_azimuth: cut,
            calibration,
            cover,
            background,
            bg_bins,
            bg_learn_rotations,
            bg_absorb_s,
            bg_release_s,
            bg_margin_m,
            static_fraction,
            cluster_min_points,
            cluster_walk_max_mps,
            cluster_cycle_max_mps,
            shard,
            static_still_s,
            static_still_m,
            static_vru,
            cluster_move_m,
            parked_cars,
            blind_coast_s,
            speed_classes,
            cluster_confirms,
        }
        .check(text)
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
    fn command_line_form_with_a_pose() {
        let s: SensorSpec = "pole-1=udp://0.0.0.0:2368,type=hdl-32e,pose=0,0,5,0,10,0,cut=90"
            .parse()
            .unwrap();
        assert_eq!(s.name, "pole-1");
        assert_eq!(s.url, "0.0.0.0:2368".parse().unwrap());
        assert_eq!(s.sensor_type, SensorType::Hdl32e);
        assert_eq!(s.cut_azimuth, 90.0);
        assert_eq!(s.pose, "0,0,5,0,10,0".parse::<Pose>().unwrap());
        let plain: SensorSpec = "a=127.0.0.1:2368,type=vlp-16".parse().unwrap();
        assert!(plain.pose.is_identity());
        assert_eq!(plain.cut_azimuth, 180.0);
        assert_eq!(plain.cover, Cover::Front);
        assert_eq!(plain.shard, None);
        let pinned: SensorSpec = "p=127.0.0.1:2368,type=vlp-16,shard=2".parse().unwrap();
        assert_eq!(pinned.shard, Some(2));
        let pole: SensorSpec = "p=127.0.0.1:2368,type=vlp-16,pose=0,0,5,0,0,0,cover=surround"
            .parse()
            .unwrap();
        assert_eq!(pole.cover, Cover::Surround);
        assert_eq!(pole.pose, "0,0,5,0,0,0".parse::<Pose>().unwrap());
    }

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
    fn bad_forms_say_what_is_wrong() {
        let err = |t: &str| t.parse::<SensorSpec>().unwrap_err().to_string();
        assert!(err("udp://0.0.0.0:2368").contains("NAME=udp"));
        assert!(err("a=udp://0.0.0.0:2368").contains("type="));
        assert!(err("a=tcp://0.0.0.0:2368,type=vlp-16").contains("only udp"));
        assert!(err("a=udp://nowhere,type=vlp-16").contains("udp://IP:PORT"));
        assert!(err("a=udp://0.0.0.0:1,type=vlp-99").contains("unknown Velodyne"));
        assert!(err("a=udp://0.0.0.0:1,type=vlp-16,speed=3").contains("unknown key"));
        assert!(err("a b=udp://0.0.0.0:1,type=vlp-16").contains("letters, digits"));
        assert!(err("a=udp://0.0.0.0:1,type=hdl-64e").contains("calibration"));
        assert!(err("a=udp://0.0.0.0:1,type=vlp-16,pose=1,2").contains("pose"));
        let e = err("a=udp://0.0.0.0:1,type=vlp-16,shard=-1");
        assert!(e.contains("shard \"-1\" is not an instance index"), "{e}");
        let e = err("a=udp://0.0.0.0:1,type=vlp-16,cover=back");
        assert!(
            e.contains("\"back\"") && e.contains("front or surround"),
            "{e}"
        );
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

    #[test]
    fn background_keys_on_the_command_line_and_in_yaml() {
        let off: SensorSpec = "a=udp://0.0.0.0:1,type=vlp-16".parse().unwrap();
        assert_eq!(off.background, BackgroundMode::Off);
        assert_eq!(off.roadside(), Ok(None));
        let s: SensorSpec = "a=udp://0.0.0.0:1,type=vlp-16,background=learn,bg_bins=720,\
                             bg_absorb_s=30,static_fraction=0.8,cluster_min_points=8"
            .parse()
            .unwrap();
        let r = s.roadside().unwrap().expect("learn");
        assert_eq!(r.background.bins, 720);
        assert_eq!(r.background.absorb_s, 30.0);
        assert_eq!(r.background.learn_rotations, 10, "the rest at defaults");
        assert_eq!(r.static_fraction, 0.8);
        assert_eq!(r.clusters.min_points, 8);
        assert_eq!(r.clusters.speeds.walk_max_mps, 3.0, "default");
        let s: SensorSpec = "a=udp://0.0.0.0:1,type=vlp-16,background=learn,\
                             cluster_walk_max_mps=2.5,cluster_cycle_max_mps=9"
            .parse()
            .unwrap();
        let v = s.roadside().unwrap().expect("learn").clusters.speeds;
        assert_eq!((v.walk_max_mps, v.cycle_max_mps), (2.5, 9.0));
        let s: SensorSpec = "a=udp://0.0.0.0:1,type=vlp-16,background=learn,static_still_s=4,\
                             static_still_m=0.5,static_vru=keep,cluster_move_m=0,parked_cars=off,\
                             blind_coast_s=0,speed_classes=cluster,cluster_confirms=off"
            .parse()
            .unwrap();
        let r = s.roadside().unwrap().expect("learn");
        assert_eq!(r.blind_coast_s, 0.0);
        assert!(!r.speed_network && !r.cluster_confirms);
        assert_eq!(
            (r.still_s, r.still_radius_m, r.cluster_move_m),
            (4.0, 0.5, 0.0)
        );
        assert!(!r.drop_static_vru && !r.parked_cars);
        let d = RoadsideConfig::default();
        assert_eq!(
            (d.still_s, d.still_radius_m, d.cluster_move_m),
            (2.0, 1.0, 0.5)
        );
        assert!(d.drop_static_vru && d.parked_cars && d.blind_coast_s == 5.0 && d.speed_network);
        assert!(d.cluster_confirms);

        let err = |t: &str| t.parse::<SensorSpec>().unwrap_err().to_string();
        let e = err("a=udp://0.0.0.0:1,type=vlp-16,bg_bins=720");
        assert!(e.contains("bg_bins needs background=learn"), "{e}");
        let e = err("a=udp://0.0.0.0:1,type=vlp-16,background=on");
        assert!(e.contains("\"on\"") && e.contains("learn or off"), "{e}");
        let e = err("a=udp://0.0.0.0:1,type=vlp-16,background=learn,bg_bins=many");
        assert!(e.contains("bg_bins \"many\""), "{e}");
        let e = err("a=udp://0.0.0.0:1,type=vlp-16,background=learn,static_fraction=1.5");
        assert!(e.contains("static_fraction"), "{e}");
        let e = err("a=udp://0.0.0.0:1,type=vlp-16,background=learn,bg_learn_rotations=99");
        assert!(e.contains("bg_learn_rotations"), "{e}");
        let e = err("a=udp://0.0.0.0:1,type=vlp-16,background=learn,cluster_min_points=0");
        assert!(e.contains("cluster_min_points"), "{e}");
        let e = err("a=udp://0.0.0.0:1,type=vlp-16,background=learn,cluster_cycle_max_mps=2");
        assert!(e.contains("cluster_cycle_max_mps"), "{e}");
        for (bad, key) in [
            ("static_still_s=0", "static_still_s"),
            ("static_still_m=-1", "static_still_m"),
            ("static_vru=maybe", "static_vru"),
            ("cluster_move_m=x", "cluster_move_m"),
            ("parked_cars=yes", "parked_cars"),
            ("blind_coast_s=-1", "blind_coast_s"),
            ("speed_classes=some", "speed_classes"),
            ("cluster_confirms=1", "cluster_confirms"),
        ] {
            let e = err(&format!(
                "a=udp://0.0.0.0:1,type=vlp-16,background=learn,{bad}"
            ));
            assert!(e.contains(key), "{e}");
        }
        let e = err("a=udp://0.0.0.0:1,type=vlp-16,cluster_walk_max_mps=2");
        assert!(
            e.contains("cluster_walk_max_mps needs background=learn"),
            "{e}"
        );

        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("sensors.yaml");
        std::fs::write(
            &path,
            "sensors:\n  - name: pole\n    url: udp://0.0.0.0:2368\n    type: hdl-32e\n    background: learn\n    bg_release_s: 2.5\n",
        )
        .unwrap();
        let specs = read_config(&path).unwrap();
        let r = specs[0].roadside().unwrap().expect("learn");
        assert_eq!(r.background.release_s, 2.5);
        std::fs::write(
            &path,
            "sensors:\n  - name: pole\n    url: udp://0.0.0.0:2368\n    type: hdl-32e\n    bg_margin_m: 0.3\n",
        )
        .unwrap();
        let e = read_config(&path).unwrap_err().to_string();
        assert!(e.contains("bg_margin_m needs background=learn"), "{e}");
    }
}
