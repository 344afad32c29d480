//! A live sensor's background model (`background=learn`): learned from every assembled
//! rotation on the sensor's receive thread, each point labelled, and kept across restarts
//! in a state file when `cyolo serve --background-state-dir DIR` is given.
//!
//! The file is `DIR/NAME.background` (NAME: the sensor's). At start a file that is there
//! is loaded ([`BackgroundModel::load`]); one of another sensor model, laser or bin count,
//! format version, or a damaged one is refused with a warning and learning starts fresh.
//! The model is saved (atomically: a temporary file renamed) every save interval and when
//! the sensor stops.
//!
//! The model's clock is the sensor's arrival time in seconds, continued from a loaded
//! state's last rotation, so `absorb_s` and `release_s` hold across a restart.

use crate::background::{BackgroundConfig, BackgroundError, BackgroundModel, Label};
use crate::velodyne::{SensorPoint, SensorType};
use std::path::{Path, PathBuf};
use std::time::{Duration, Instant};

/// How often a sensor's state is saved by default (`--background-save-interval-s`).
pub const DEFAULT_SAVE_INTERVAL: Duration = Duration::from_secs(60);

/// Where the state of sensor `name` is kept under `dir`.
pub fn state_path(dir: &Path, name: &str) -> PathBuf {
    dir.join(format!("{name}.background"))
}

/// Where a sensor's state file goes and how often it is written.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StateFile {
    /// The directory (`--background-state-dir`).
    pub dir: PathBuf,
    /// Time between two saves (`--background-save-interval-s`).
    pub every: Duration,
}

/// The model's figures for `/v1/sensors` and the metrics.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct ModelFigures {
    /// Fraction of the cells learned.
    pub learned_fraction: f64,
    /// Seconds between the first and the last rotation learned from.
    pub age_s: f64,
    /// Rotations learned from (a loaded state's included).
    pub rotations: u64,
}

/// One sensor's learning background model and its state file.
#[derive(Debug)]
pub struct Learner {
    name: String,
    model: BackgroundModel,
    file: Option<(PathBuf, Duration)>,
    last_save: Instant,
    /// Model time of `started` (a loaded state's last time, a little on).
    time_zero: f64,
    started: Instant,
}

impl Learner {
    /// The model of sensor `name`: loaded from its state file when `file` is given and one
    /// is there and fits, else empty. Fails only for settings the model refuses.
    pub fn start(
        name: &str,
        sensor: SensorType,
        config: BackgroundConfig,
        file: Option<&StateFile>,
    ) -> Result<Learner, BackgroundError> {
        let path = file.map(|f| state_path(&f.dir, name));
        let loaded = match &path {
            Some(p) if p.exists() => match BackgroundModel::load(p, sensor, config) {
                Ok(m) => {
                    tracing::info!(
                        sensor = name,
                        file = %p.display(),
                        rotations = m.rotations(),
                        learned = m.learned_fraction(),
                        "background state loaded"
                    );
                    Some(m)
                }
                Err(e) => {
                    tracing::warn!(sensor = name, error = %e, "background state refused; learning from scratch");
                    None
                }
            },
            _ => None,
        };
        let model = match loaded {
            Some(m) => m,
            None => BackgroundModel::new(sensor, config)?,
        };
        let time_zero = model.last_time_s().map_or(0.0, |t| t + 0.1);
        Ok(Learner {
            name: name.to_string(),
            model,
            file: path.zip(file.map(|f| f.every)),
            last_save: Instant::now(),
            time_zero,
            started: Instant::now(),
        })
    }

    /// Learns from one rotation that arrived at `now` and labels its points, in order.
    pub fn observe(&mut self, points: &[SensorPoint], now: Instant) -> Vec<Label> {
        let t = self.time_zero + now.saturating_duration_since(self.started).as_secs_f64();
        self.model.update(points, t);
        self.model.classify(points)
    }

    /// The model's figures now.
    pub fn figures(&self) -> ModelFigures {
        ModelFigures {
            learned_fraction: self.model.learned_fraction(),
            age_s: self.model.age_s(),
            rotations: self.model.rotations(),
        }
    }

    /// The model.
    pub fn model(&self) -> &BackgroundModel {
        &self.model
    }

    /// Saves the state when the save interval has passed since the last save.
    pub fn save_if_due(&mut self, now: Instant) {
        if let Some((_, every)) = &self.file
            && now.saturating_duration_since(self.last_save) >= *every
        {
            self.save();
        }
    }

    /// Saves the state now (when a state directory is configured); a failure is logged.
    pub fn save(&mut self) {
        let Some((path, _)) = &self.file else { return };
        self.last_save = Instant::now();
        if let Some(dir) = path.parent()
            && let Err(e) = std::fs::create_dir_all(dir)
        {
            tracing::warn!(sensor = self.name, dir = %dir.display(), error = %e, "cannot create the background state directory");
            return;
        }
        match self.model.save(path) {
            Ok(()) => {
                tracing::debug!(sensor = self.name, file = %path.display(), "background state saved")
            }
            Err(e) => tracing::warn!(sensor = self.name, error = %e, "background state not saved"),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A ring of returns of every laser at `range` m, one a bin.
    fn ring(sensor: SensorType, range: f32) -> Vec<SensorPoint> {
        let mut out = Vec::new();
        for laser in 0..sensor.num_lasers() as u8 {
            for k in 0..900 {
                let az = k as f32 * 0.4 + 0.2;
                let a = az.to_radians();
                out.push(SensorPoint {
                    x: range * a.cos(),
                    y: -range * a.sin(),
                    z: 0.0,
                    intensity: 0.5,
                    laser,
                    azimuth_deg: az,
                    time_us: 0.0,
                    return_kind: crate::velodyne::ReturnKind::Strongest,
                });
            }
        }
        out
    }

    #[test]
    fn a_saved_state_is_loaded_learned_and_another_sensors_is_refused() {
        let dir = tempfile::tempdir().unwrap();
        let file = StateFile {
            dir: dir.path().join("state"),
            every: Duration::from_secs(3600),
        };
        let cfg = BackgroundConfig::default();
        let mut l = Learner::start("p", SensorType::Vlp16, cfg, Some(&file)).unwrap();
        assert_eq!(l.figures().learned_fraction, 0.0);
        let wall = ring(SensorType::Vlp16, 10.0);
        let t0 = Instant::now();
        for k in 0..12 {
            let labels = l.observe(&wall, t0 + Duration::from_millis(100 * k));
            let known = labels.iter().filter(|x| **x != Label::Unknown).count();
            assert_eq!(known == 0, k < 9, "rotation {k}: {known} known");
        }
        assert!(l.figures().learned_fraction > 0.99);
        // Not due yet: nothing written; then on demand.
        l.save_if_due(Instant::now());
        let path = state_path(&file.dir, "p");
        assert!(!path.exists());
        l.save();
        assert!(path.is_file());
        let again = Learner::start("p", SensorType::Vlp16, cfg, Some(&file)).unwrap();
        assert_eq!(again.figures().rotations, 12);
        assert!(again.figures().learned_fraction > 0.99);
        assert!(again.time_zero > 1.0, "{}", again.time_zero);
        // The same file for an HDL-32E is refused and that sensor starts empty.
        std::fs::copy(&path, state_path(&file.dir, "q")).unwrap();
        let other = Learner::start("q", SensorType::Hdl32e, cfg, Some(&file)).unwrap();
        assert_eq!(other.figures().rotations, 0);
        assert_eq!(other.figures().learned_fraction, 0.0);
    }
}
