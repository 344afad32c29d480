//! A sensor spec: any spinning LiDAR described in a YAML file (`cyolo synth
//! --sensor-spec FILE.yaml`, format in `docs/sensor-spec.md`, examples in
//! `configs/sensors/`).
//!
//! A spec gives the lasers' elevations (and optional azimuth offsets), how far apart a
//! laser's firings are (an azimuth step, or a firing rate at the rotation rate), the
//! range window, the range noise and dropouts, and the intensity model of module
//! `optics` ([`Intensity`]). [`SensorSpec::builtin`] is the spec of a built-in Velodyne
//! model: the files in `configs/sensors/` hold the same numbers, and give the same
//! frames, byte for byte, as `--sensor NAME`.
//!
//! Unknown fields are refused; every number is checked ([`SensorSpec::validate`]) and
//! a bad one named in the error ([`SpecError::Field`]).

use super::SynthConfig;
use super::lidar::LidarSpec;
use super::optics::Intensity;
use crate::velodyne::SensorType;
use serde::ser::SerializeStruct;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// Most lasers a spec may have.
pub const MAX_LASERS: usize = 512;

/// A spinning LiDAR as the simulator models it (see the module docs).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SensorSpec {
    /// A short name for the sensor (written to `synth.json` and the summary line).
    pub name: String,
    /// Free text: where the numbers come from.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub description: Option<String>,
    /// Each laser's elevation, degrees, positive up, in laser id order.
    pub elevations_deg: Vec<f32>,
    /// Each laser's azimuth offset, degrees, added to the firing's azimuth (empty: none).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub azimuth_offsets_deg: Vec<f32>,
    /// Revolutions per second.
    pub rotation_hz: f32,
    /// Horizontal angle between two firings of one laser, degrees (or `firing_rate_hz`).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub azimuth_step_deg: Option<f32>,
    /// Firings of one laser per second (or `azimuth_step_deg`): the step is
    /// `360° · rotation_hz / firing_rate_hz`.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub firing_rate_hz: Option<f32>,
    /// Nearest range that returns a point, metres.
    pub min_range_m: f32,
    /// Farthest range that returns a point, metres.
    pub max_range_m: f32,
    /// Standard deviation of the range noise along the ray, metres.
    #[serde(default = "default_range_noise")]
    pub range_noise_m: f32,
    /// Growth of that standard deviation with range, metres per metre (σ = range_noise_m
    /// + range_noise_per_m · r).
    #[serde(default)]
    pub range_noise_per_m: f32,
    /// Probability that a return is lost at random.
    #[serde(default = "default_dropout")]
    pub dropout: f32,
    /// The reported value and the detection of weak echoes.
    #[serde(default)]
    pub intensity: Intensity,
}

fn default_range_noise() -> f32 {
    SynthConfig::default().range_noise
}

fn default_dropout() -> f32 {
    SynthConfig::default().dropout
}

/// Why a sensor spec was refused.
#[derive(Debug, thiserror::Error)]
pub enum SpecError {
    /// The file could not be read.
    #[error("cannot read sensor spec {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The underlying error.
        #[source]
        source: std::io::Error,
    },
    /// Not YAML of the spec's shape (an unknown or missing field, a wrong type).
    #[error("sensor spec {origin}: {source}")]
    Yaml {
        /// The file (or `<text>`).
        origin: String,
        /// The parser's error, with the line and column.
        #[source]
        source: serde_norway::Error,
    },
    /// A field holds a bad value.
    #[error("sensor spec field `{field}`: {reason}")]
    Field {
        /// The field (`elevations_deg[3]`, `intensity.gain`, ...).
        field: String,
        /// What is wrong with it.
        reason: String,
    },
}

/// `Err` naming `field` unless `v` is finite and in `[lo, hi]`.
fn check(field: &str, v: f32, lo: f32, hi: f32) -> Result<(), SpecError> {
    if v.is_finite() && (lo..=hi).contains(&v) {
        Ok(())
    } else {
        Err(SpecError::Field {
            field: field.to_string(),
            reason: format!("must be a number in [{lo}, {hi}], got {v}"),
        })
    }
}

fn bad(field: &str, reason: impl Into<String>) -> SpecError {
    SpecError::Field {
        field: field.to_string(),
        reason: reason.into(),
    }
}

impl SensorSpec {
    /// Parses and checks a spec from YAML text; `origin` names it in errors.
    ///
    /// # Errors
    ///
    /// [`SpecError::Yaml`] for text not of the spec's shape (unknown fields included),
    /// [`SpecError::Field`] for a bad value.
    pub fn from_yaml(text: &str, origin: &str) -> Result<SensorSpec, SpecError> {
        let spec: SensorSpec = serde_norway::from_str(text).map_err(|source| SpecError::Yaml {
            origin: origin.to_string(),
            source,
        })?;
        spec.validate()?;
        Ok(spec)
    }

    /// Reads, parses and checks the spec file at `path`.
    ///
    /// # Errors
    ///
    /// [`SpecError::Io`] when it cannot be read, else as [`SensorSpec::from_yaml`].
    pub fn load(path: &Path) -> Result<SensorSpec, SpecError> {
        let text = std::fs::read_to_string(path).map_err(|source| SpecError::Io {
            path: path.to_path_buf(),
            source,
        })?;
        Self::from_yaml(&text, &path.display().to_string())
    }

    /// The spec of a built-in model, with the simulator's default range noise and
    /// dropout: the numbers of `configs/sensors/NAME.yaml`. The azimuth offsets are left
    /// out: single frames of the built-in models cast every laser of a column at one
    /// azimuth (the capture of `cyolo synth --pcap` fires them as the real unit does).
    pub fn builtin(sensor: SensorType) -> SensorSpec {
        let cfg = SynthConfig {
            sensor,
            ..SynthConfig::default()
        };
        let l = cfg.lidar();
        SensorSpec {
            name: sensor.name().to_string(),
            description: Some(format!("the simulator's built-in {}", sensor.model())),
            elevations_deg: l.elevations_deg,
            azimuth_offsets_deg: Vec::new(),
            rotation_hz: 10.0,
            azimuth_step_deg: Some(l.azimuth_step_deg),
            firing_rate_hz: None,
            min_range_m: l.min_range,
            max_range_m: l.max_range,
            range_noise_m: l.range_noise,
            range_noise_per_m: l.range_noise_per_m,
            dropout: l.dropout,
            intensity: l.intensity,
        }
    }

    /// Checks every field.
    ///
    /// # Errors
    ///
    /// [`SpecError::Field`] naming the first bad field.
    pub fn validate(&self) -> Result<(), SpecError> {
        let name = self.name.trim();
        if name.is_empty() || name.len() > 64 || name.chars().any(char::is_control) {
            return Err(bad("name", "must be 1 to 64 printable characters"));
        }
        let n = self.elevations_deg.len();
        if n == 0 {
            return Err(bad("elevations_deg", "must list at least one laser"));
        }
        if n > MAX_LASERS {
            return Err(bad(
                "elevations_deg",
                format!("at most {MAX_LASERS} lasers, got {n}"),
            ));
        }
        for (i, e) in self.elevations_deg.iter().enumerate() {
            if !(e.is_finite() && e.abs() < 90.0) {
                return Err(bad(
                    &format!("elevations_deg[{i}]"),
                    format!("must be a number of degrees in (-90, 90), got {e}"),
                ));
            }
        }
        let m = self.azimuth_offsets_deg.len();
        if m != 0 && m != n {
            return Err(bad(
                "azimuth_offsets_deg",
                format!("must have one entry per laser ({n}), got {m}"),
            ));
        }
        for (i, o) in self.azimuth_offsets_deg.iter().enumerate() {
            check(&format!("azimuth_offsets_deg[{i}]"), *o, -180.0, 180.0)?;
        }
        check("rotation_hz", self.rotation_hz, 1.0, 100.0)?;
        match (self.azimuth_step_deg, self.firing_rate_hz) {
            (Some(_), Some(_)) | (None, None) => {
                return Err(bad(
                    "azimuth_step_deg",
                    "give exactly one of azimuth_step_deg and firing_rate_hz",
                ));
            }
            (Some(step), None) => check("azimuth_step_deg", step, 0.01, 10.0)?,
            (None, Some(rate)) => {
                check("firing_rate_hz", rate, 1.0, 1e7)?;
                let step = self.azimuth_step();
                if !(0.01..=10.0).contains(&step) {
                    return Err(bad(
                        "firing_rate_hz",
                        format!(
                            "gives an azimuth step of {step}° at {} Hz; it must lie in [0.01, 10]",
                            self.rotation_hz
                        ),
                    ));
                }
            }
        }
        check("min_range_m", self.min_range_m, 0.0, 100.0)?;
        check("max_range_m", self.max_range_m, 5.0, 1000.0)?;
        if self.min_range_m >= self.max_range_m {
            return Err(bad("min_range_m", "must be below max_range_m"));
        }
        check("range_noise_m", self.range_noise_m, 0.0, 0.999)?;
        check("range_noise_per_m", self.range_noise_per_m, 0.0, 0.05)?;
        check("dropout", self.dropout, 0.0, 0.999)?;
        let i = &self.intensity;
        check("intensity.gain", i.gain, 0.001, 100.0)?;
        check("intensity.gamma", i.gamma, 0.1, 10.0)?;
        check("intensity.noise", i.noise, 0.0, 1.0)?;
        check("intensity.fade_at_40m", i.fade_at_40m, 0.0, 10.0)?;
        check("intensity.zero_below", i.zero_below, 0.0, 1.0)?;
        check(
            "intensity.echo_half_range_m",
            i.echo_half_range_m,
            1.0,
            10_000.0,
        )?;
        check(
            "intensity.detection_threshold",
            i.detection_threshold,
            0.0,
            1.0,
        )?;
        Ok(())
    }

    /// Number of lasers.
    pub fn lasers(&self) -> usize {
        self.elevations_deg.len()
    }

    /// The azimuth step, degrees: the given one, or `360° · rotation_hz / firing_rate_hz`.
    pub fn azimuth_step(&self) -> f32 {
        match (self.azimuth_step_deg, self.firing_rate_hz) {
            (Some(step), _) => step,
            (None, Some(rate)) => (360.0 * f64::from(self.rotation_hz) / f64::from(rate)) as f32,
            (None, None) => f32::NAN,
        }
    }

    /// The simulator's sensor: the lasers sorted top to bottom (ties in laser id
    /// order), each with its azimuth offset.
    pub fn lidar(&self) -> LidarSpec {
        let offsets = |i: usize| self.azimuth_offsets_deg.get(i).copied().unwrap_or(0.0);
        let mut lasers: Vec<(f32, f32)> = (0..self.lasers())
            .map(|i| (self.elevations_deg[i], offsets(i)))
            .collect();
        lasers.sort_by(|a, b| b.0.total_cmp(&a.0));
        let any_offset = lasers.iter().any(|l| l.1 != 0.0);
        LidarSpec {
            elevations_deg: lasers.iter().map(|l| l.0).collect(),
            azimuth_offsets_deg: if any_offset {
                lasers.iter().map(|l| l.1).collect()
            } else {
                Vec::new()
            },
            azimuth_step_deg: self.azimuth_step(),
            max_range: self.max_range_m,
            min_range: self.min_range_m,
            range_noise: self.range_noise_m,
            range_noise_per_m: self.range_noise_per_m,
            dropout: self.dropout,
            intensity: self.intensity,
        }
    }
}

/// `synth.json`'s `config`: the fields in their order, `sensor` and the settings a spec
/// replaces (`azimuth_step_deg`, `max_range`, `range_noise`, `dropout`) swapped for
/// `sensor_spec` (the whole spec) when there is one, so a data set says what made it;
/// without a spec the bytes are as before.
impl Serialize for SynthConfig {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut s = serializer.serialize_struct("SynthConfig", 12)?;
        s.serialize_field("frames", &self.frames)?;
        s.serialize_field("seed", &self.seed)?;
        s.serialize_field("val_fraction", &self.val_fraction)?;
        match &self.sensor_spec {
            None => {
                s.serialize_field("sensor", &self.sensor)?;
                s.serialize_field("azimuth_step_deg", &self.azimuth_step_deg)?;
                s.serialize_field("max_range", &self.max_range)?;
            }
            Some(spec) => s.serialize_field("sensor_spec", spec)?,
        }
        s.serialize_field("sensor_height", &self.sensor_height)?;
        if self.sensor_spec.is_none() {
            s.serialize_field("range_noise", &self.range_noise)?;
            s.serialize_field("dropout", &self.dropout)?;
        }
        s.serialize_field("min_points", &self.min_points)?;
        if !self.traffic.is_street() {
            s.serialize_field("traffic", &self.traffic)?;
        }
        if !self.mount.is_roof() {
            s.serialize_field("mount", &self.mount)?;
        }
        s.end()
    }
}

#[cfg(test)]
#[path = "spec_tests.rs"]
mod tests;
