//! Background learning for a fixed sensor: a per-laser × azimuth-bin model of the static
//! scene, learned online from raw decoded returns, that tells foreground points (closer
//! than the scene behind them) from background ones.
//!
//! # Model
//!
//! The rotation is cut into [`BackgroundConfig::bins`] azimuth bins; a *cell* is one laser
//! in one bin. For every rotation a cell observes the nearest and the farthest return that
//! fell into it (or none). The last [`WINDOW`] observations of every cell are kept, and
//! from them the cell's *window estimate*:
//!
//! * `far`: the farthest **stable** range, the farthest observed maximum that at least
//!   [`BackgroundConfig::stable_fraction`] of the observations agree with (within the
//!   margin). A car that drives through the cell for a few rotations is nearer and less
//!   frequent than the wall behind it, so it does not count. A cell with returns but no
//!   stable range (flickering at long range, an edge) takes its farthest return; a cell
//!   that never had a return has an infinite background (any return there is foreground).
//! * `near`: the median of the nearest returns of the rotations that saw `far` (the cell
//!   spans [`BackgroundConfig::bins`]-th of a turn, and a surface seen at a grazing angle
//!   covers a span of ranges in it).
//!
//! A point is **foreground** when it is closer than the cell's `near` by more than the
//! margin, `max(margin_m, margin_fraction · range)` (a beam's range noise grows with range),
//! and closer than the `near` of the [`BackgroundConfig::neighbour_bins`] learned cells on
//! either side of it (same laser) as well: a laser does not fire at the same azimuths in
//! every rotation, and on a surface seen at a grazing angle (a long wall, the road far
//! out) the range changes fast with azimuth, so a return a fraction of a bin away from
//! the learned ones reads nearer than its cell's background without being anything new.
//!
//! # Learning and absorbing
//!
//! A cell is *learned* once it has been observed in [`BackgroundConfig::learn_rotations`]
//! rotations; until then its background follows the window estimate every rotation, and its
//! points are [`Label::Unknown`]. After that the background changes only when the window
//! estimate differs from it and keeps differing, consistently, for a while: for
//! [`BackgroundConfig::absorb_s`] when the new surface is nearer (roadworks, a car that
//! parks for good), for [`BackgroundConfig::release_s`] when it is only farther (a parked car
//! that left). A car waiting at a red light for less than `absorb_s` stays foreground.
//!
//! A bin that no laser returned anything in during a rotation is taken as not observed
//! (lost packets, the cut of a partial rotation), so its cells keep their state.
//!
//! The state can be saved to a file and loaded again ([`BackgroundModel::save`],
//! [`BackgroundModel::load`]; format in [`state`]).

mod state;
#[cfg(test)]
mod tests;

use crate::velodyne::{SensorPoint, SensorType};

pub use state::{FORMAT_VERSION, MAGIC};

/// Observations kept per cell (rotations).
pub const WINDOW: usize = 16;

/// Settings of a [`BackgroundModel`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(default)]
pub struct BackgroundConfig {
    /// Azimuth bins in one rotation (a cell spans `360 / bins` degrees).
    pub bins: usize,
    /// Rotations a cell must have been observed in before it is learned (at most
    /// [`WINDOW`]).
    pub learn_rotations: usize,
    /// Seconds a nearer surface must stay before it becomes background.
    pub absorb_s: f64,
    /// Seconds a farther background (something that was there has left) must stay before
    /// the cell's background moves out to it.
    pub release_s: f64,
    /// Smallest margin (m) by which a point must be closer than the background to be
    /// foreground.
    pub margin_m: f32,
    /// The margin as a fraction of the range, where that is larger than `margin_m`.
    pub margin_fraction: f32,
    /// Fraction of a cell's observations that must agree on a range for it to be stable.
    pub stable_fraction: f32,
    /// A foreground point must also be closer than the background of this many cells on
    /// either side of its own (same laser): tolerance to the firing azimuths' jitter.
    pub neighbour_bins: usize,
}

impl Default for BackgroundConfig {
    fn default() -> Self {
        Self {
            bins: 900,
            learn_rotations: 10,
            absorb_s: 180.0,
            release_s: 5.0,
            margin_m: 0.2,
            margin_fraction: 0.01,
            stable_fraction: 0.3,
            neighbour_bins: 1,
        }
    }
}

impl BackgroundConfig {
    /// Checks the settings.
    pub fn validate(&self) -> Result<(), BackgroundError> {
        let problem = if !(8..=36_000).contains(&self.bins) {
            Some("bins must be in 8..=36000")
        } else if !(1..=WINDOW).contains(&self.learn_rotations) {
            Some("learn_rotations must be in 1..=16")
        } else if !(self.absorb_s.is_finite() && self.absorb_s >= 0.0) {
            Some("absorb_s must be finite and not negative")
        } else if !(self.release_s.is_finite() && self.release_s >= 0.0) {
            Some("release_s must be finite and not negative")
        } else if !(self.margin_m.is_finite() && self.margin_m > 0.0) {
            Some("margin_m must be positive")
        } else if !(0.0..1.0).contains(&self.margin_fraction) {
            Some("margin_fraction must be in [0, 1)")
        } else if !(self.stable_fraction > 0.0 && self.stable_fraction <= 1.0) {
            Some("stable_fraction must be in (0, 1]")
        } else if self.neighbour_bins > 8 || 2 * self.neighbour_bins >= self.bins {
            Some("neighbour_bins must be at most 8 and less than half of bins")
        } else {
            None
        };
        problem.map_or(Ok(()), |p| Err(BackgroundError::Config(p)))
    }

    /// The margin at `range` (m).
    pub fn margin(&self, range: f32) -> f32 {
        self.margin_m.max(self.margin_fraction * range)
    }
}

/// What went wrong with a background model or its state file.
#[derive(Debug, thiserror::Error)]
pub enum BackgroundError {
    /// An invalid [`BackgroundConfig`].
    #[error("invalid background configuration: {0}")]
    Config(&'static str),
    /// The state file could not be read or written.
    #[error("background state file {path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// The file is not a background state file.
    #[error("{0} is not a background state file (bad magic bytes)")]
    NotAStateFile(String),
    /// The file was written by another version of the format.
    #[error(
        "background state file {path} has format version {found}, this build reads {FORMAT_VERSION}"
    )]
    Version {
        /// The file.
        path: String,
        /// Its version.
        found: u32,
    },
    /// The file is of another sensor or bin layout than the model it should restore.
    #[error("background state file {path} is for {found}, the sensor is configured as {expected}")]
    Mismatch {
        /// The file.
        path: String,
        /// What the file holds (sensor, lasers, bins).
        found: String,
        /// What the configuration asks for.
        expected: String,
    },
    /// The file is cut short, has a bad checksum or impossible values.
    #[error("background state file {path} is corrupt: {what}")]
    Corrupt {
        /// The file.
        path: String,
        /// What is wrong.
        what: String,
    },
}

/// The class of one point.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Label {
    /// At or behind the learned background.
    Background,
    /// Closer than the learned background by more than the margin.
    Foreground,
    /// Its cell is not learned yet (or the point's laser or values are out of range).
    Unknown,
}

/// One cell's state.
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) struct Cell {
    /// Background: farthest stable range (m); `INFINITY` for no return; 0 before any
    /// observation.
    pub far: f32,
    /// Background: nearest range of the background surface in the cell (m).
    pub near: f32,
    /// A different window estimate that has been holding since `cand_since` (0: none).
    pub cand_far: f32,
    /// Its `near`.
    pub cand_near: f32,
    /// When the candidate first appeared (model time, s).
    pub cand_since: f64,
    /// Rotations this cell has been observed in.
    pub seen: u32,
}

impl Cell {
    const EMPTY: Cell = Cell {
        far: 0.0,
        near: 0.0,
        cand_far: 0.0,
        cand_near: 0.0,
        cand_since: 0.0,
        seen: 0,
    };
}

/// A per-laser × azimuth-bin background model of one fixed sensor (see the module docs).
#[derive(Debug, Clone)]
pub struct BackgroundModel {
    pub(crate) sensor: SensorType,
    pub(crate) lasers: usize,
    pub(crate) config: BackgroundConfig,
    pub(crate) cells: Vec<Cell>,
    /// `WINDOW` (nearest, farthest) observations per cell, ring-ordered by `ring_pos`;
    /// 0 = no return, negative = not observed.
    pub(crate) window: Vec<[f32; 2]>,
    /// Per cell, the next ring slot.
    pub(crate) ring_pos: Vec<u8>,
    pub(crate) rotations: u64,
    pub(crate) first_time: f64,
    pub(crate) last_time: f64,
    /// Scratch: this rotation's (nearest, farthest) per cell, and per bin whether observed.
    scratch: Vec<[f32; 2]>,
    observed: Vec<bool>,
}

/// What one [`BackgroundModel::update`] did.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct UpdateStats {
    /// Points used.
    pub points: usize,
    /// Points ignored (laser out of range, non-finite or zero range).
    pub ignored: usize,
    /// Bins observed this rotation.
    pub bins_observed: usize,
    /// Cells whose background changed after they were learned (absorbed or released).
    pub changed: usize,
}

impl BackgroundModel {
    /// An empty model for `sensor` (its laser count sets the cells).
    pub fn new(sensor: SensorType, config: BackgroundConfig) -> Result<Self, BackgroundError> {
        config.validate()?;
        let lasers = sensor.num_lasers();
        let n = lasers * config.bins;
        Ok(Self {
            sensor,
            lasers,
            config,
            cells: vec![Cell::EMPTY; n],
            window: vec![[-1.0, -1.0]; n * WINDOW],
            ring_pos: vec![0; n],
            rotations: 0,
            first_time: f64::NAN,
            last_time: f64::NAN,
            scratch: vec![[f32::INFINITY, 0.0]; n],
            observed: vec![false; config.bins],
        })
    }

    /// The sensor model.
    pub fn sensor(&self) -> SensorType {
        self.sensor
    }

    /// The settings.
    pub fn config(&self) -> &BackgroundConfig {
        &self.config
    }

    /// Rotations learned from.
    pub fn rotations(&self) -> u64 {
        self.rotations
    }

    /// Seconds between the first and the last rotation learned from (0 before any).
    pub fn age_s(&self) -> f64 {
        let age = self.last_time - self.first_time;
        if age.is_finite() { age.max(0.0) } else { 0.0 }
    }

    /// The model time (s) of the last rotation learned from, `None` before any: a caller
    /// whose clock restarts (a new capture after [`Self::load`]) continues from it.
    pub fn last_time_s(&self) -> Option<f64> {
        self.last_time.is_finite().then_some(self.last_time)
    }

    /// Fraction of the cells that are learned, in `[0, 1]`.
    pub fn learned_fraction(&self) -> f64 {
        let learned = self.cells.iter().filter(|c| self.is_learned(c)).count();
        learned as f64 / self.cells.len() as f64
    }

    /// The learned background range (m) of `laser` at `azimuth_deg`: `None` when the cell is
    /// not learned (or out of range), `Some(INFINITY)` for a cell that sees no return.
    pub fn background_range(&self, laser: u8, azimuth_deg: f32) -> Option<f32> {
        let cell = &self.cells[self.cell_index(laser, azimuth_deg)?];
        self.is_learned(cell).then_some(cell.near)
    }

    fn is_learned(&self, c: &Cell) -> bool {
        c.seen as usize >= self.config.learn_rotations
    }

    fn bin_of(&self, azimuth_deg: f32) -> Option<usize> {
        if !azimuth_deg.is_finite() {
            return None;
        }
        let a = azimuth_deg.rem_euclid(360.0);
        Some(((a / 360.0 * self.config.bins as f32) as usize).min(self.config.bins - 1))
    }

    fn cell_index(&self, laser: u8, azimuth_deg: f32) -> Option<usize> {
        let laser = laser as usize;
        if laser >= self.lasers {
            return None;
        }
        Some(laser * self.config.bins + self.bin_of(azimuth_deg)?)
    }

    /// A point's cell and range, `None` for a point that cannot be used.
    fn locate(&self, p: &SensorPoint) -> Option<(usize, f32)> {
        let r = (p.x * p.x + p.y * p.y + p.z * p.z).sqrt();
        if !(r.is_finite() && r > 0.0) {
            return None;
        }
        Some((self.cell_index(p.laser, p.azimuth_deg)?, r))
    }

    /// Learns from one rotation's points, taken at `time_s` (seconds on any steady clock; a
    /// time before the previous one counts as the previous one).
    pub fn update(&mut self, points: &[SensorPoint], time_s: f64) -> UpdateStats {
        let mut stats = UpdateStats::default();
        let time_s = if !time_s.is_finite() {
            if self.last_time.is_finite() {
                self.last_time
            } else {
                0.0
            }
        } else if self.last_time.is_finite() {
            time_s.max(self.last_time)
        } else {
            time_s
        };
        if !self.first_time.is_finite() {
            self.first_time = time_s;
        }
        self.last_time = time_s;
        self.rotations += 1;

        self.scratch.fill([f32::INFINITY, 0.0]);
        self.observed.fill(false);
        for p in points {
            let Some((i, r)) = self.locate(p) else {
                stats.ignored += 1;
                continue;
            };
            stats.points += 1;
            let s = &mut self.scratch[i];
            s[0] = s[0].min(r);
            s[1] = s[1].max(r);
            self.observed[i % self.config.bins] = true;
        }
        stats.bins_observed = self.observed.iter().filter(|&&o| o).count();

        let bins = self.config.bins;
        for i in 0..self.cells.len() {
            if !self.observed[i % bins] {
                continue;
            }
            // No return in an observed bin: [0, 0].
            let s = self.scratch[i];
            let obs = if s[1] == 0.0 { [0.0, 0.0] } else { s };
            let pos = self.ring_pos[i] as usize;
            self.window[i * WINDOW + pos] = obs;
            self.ring_pos[i] = ((pos + 1) % WINDOW) as u8;
            if self.step_cell(i, time_s) {
                stats.changed += 1;
            }
        }
        stats
    }

    /// Updates cell `i` from its window; true when a learned background changed.
    fn step_cell(&mut self, i: usize, now: f64) -> bool {
        let (far, near) = estimate(&self.window[i * WINDOW..(i + 1) * WINDOW], &self.config);
        let learned = self.is_learned(&self.cells[i]);
        let cfg = self.config;
        let c = &mut self.cells[i];
        c.seen = c.seen.saturating_add(1);
        if !learned {
            c.far = far;
            c.near = near;
            c.cand_far = 0.0;
            return false;
        }
        let agrees = |a: f32, b: f32| a == b || (a - b).abs() <= cfg.margin(a.min(b));
        if agrees(far, c.far) && agrees(near, c.near) {
            c.cand_far = 0.0;
            return false;
        }
        if c.cand_far == 0.0 || !agrees(far, c.cand_far) || !agrees(near, c.cand_near) {
            c.cand_far = far;
            c.cand_near = near;
            c.cand_since = now;
            return false;
        }
        let nearer = near < c.near - cfg.margin(near) || far < c.far - cfg.margin(far);
        let hold = if nearer { cfg.absorb_s } else { cfg.release_s };
        if now - c.cand_since >= hold {
            c.far = c.cand_far;
            c.near = c.cand_near;
            c.cand_far = 0.0;
            true
        } else {
            false
        }
    }

    /// The label of one point.
    pub fn label(&self, p: &SensorPoint) -> Label {
        let Some((i, r)) = self.locate(p) else {
            return Label::Unknown;
        };
        let c = &self.cells[i];
        if !self.is_learned(c) {
            return Label::Unknown;
        }
        let closer = |near: f32| near == f32::INFINITY || r < near - self.config.margin(near);
        if !closer(c.near) {
            return Label::Background;
        }
        let bins = self.config.bins;
        let (row, bin) = (i - i % bins, i % bins);
        for k in 1..=self.config.neighbour_bins {
            for b in [(bin + k) % bins, (bin + bins - k) % bins] {
                let n = &self.cells[row + b];
                if self.is_learned(n) && !closer(n.near) {
                    return Label::Background;
                }
            }
        }
        Label::Foreground
    }

    /// The label of every point, in order.
    pub fn classify(&self, points: &[SensorPoint]) -> Vec<Label> {
        points.iter().map(|p| self.label(p)).collect()
    }

    /// `true` for every foreground point (unknown ones are not foreground).
    pub fn foreground_mask(&self, points: &[SensorPoint]) -> Vec<bool> {
        points
            .iter()
            .map(|p| self.label(p) == Label::Foreground)
            .collect()
    }
}

/// The window estimate `(far, near)` of one cell's observations (see the module docs).
fn estimate(window: &[[f32; 2]], cfg: &BackgroundConfig) -> (f32, f32) {
    let mut fars = [0.0f32; WINDOW];
    let (mut n, mut observed) = (0, 0);
    for o in window {
        if o[1] < 0.0 {
            continue;
        }
        observed += 1;
        if o[1] > 0.0 {
            fars[n] = o[1];
            n += 1;
        }
    }
    if n == 0 {
        return if observed == 0 {
            (0.0, 0.0)
        } else {
            (f32::INFINITY, f32::INFINITY)
        };
    }
    let fars = &mut fars[..n];
    fars.sort_unstable_by(|a, b| b.total_cmp(a));
    let need = ((cfg.stable_fraction * observed as f32).ceil() as usize).max(1);
    let far = fars
        .iter()
        .copied()
        .find(|&f| {
            let m = cfg.margin(f);
            fars.iter().filter(|&&v| (v - f).abs() <= m).count() >= need
        })
        .unwrap_or(fars[0]);
    let m = cfg.margin(far);
    let mut nears = [0.0f32; WINDOW];
    let mut k = 0;
    for o in window {
        if o[1] > 0.0 && (o[1] - far).abs() <= m {
            nears[k] = o[0].min(far);
            k += 1;
        }
    }
    if k == 0 {
        // The farthest return had no company: the nearest of all returns.
        let near = window
            .iter()
            .filter(|o| o[1] > 0.0)
            .map(|o| o[0])
            .fold(far, f32::min);
        return (far, near);
    }
    let nears = &mut nears[..k];
    nears.sort_unstable_by(f32::total_cmp);
    (far, nears[k / 2])
}
