//! The rotating Velodyne sensors the simulator can mimic: their laser elevation tables,
//! horizontal resolution at a 10 Hz spin and maximum range, from the public user
//! manuals and data sheets.
//!
//! | sensor | lasers | elevations | spacing | azimuth step at 10 Hz | range |
//! |--------|--------|------------|---------|-----------------------|-------|
//! | HDL-64E (KITTI) | 64 | +2.0° … −24.9° | upper block 1/3°, lower ≈ 0.52° | ≈ 0.17° | 120 m |
//! | HDL-32E | 32 | +10.67° … −30.67° | 4/3° | ≈ 0.16° | 100 m |
//! | VLP-32C | 32 | +15° … −25° | non-uniform, densest around −1° | 0.2° | 200 m |
//! | VLP-16 | 16 | +15° … −15° | 2° | 0.2° | 100 m |
//!
//! The HDL-64E has two blocks of 32 lasers: the upper block from +2.0° to −8.33° at
//! 1/3° spacing, the lower block from −8.83° down to −24.9° (the 26.9° vertical field of
//! view of the KITTI sensor; the manual's nominal 1/2° lower spacing is stretched to
//! ≈ 0.518° to reach it). The VLP-32C's table is the manual's per-laser table, sorted.

use serde::Serialize;
use std::str::FromStr;

/// A simulated sensor model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Default, Serialize)]
pub enum Sensor {
    /// Velodyne HDL-64E, the sensor that recorded KITTI (the default).
    #[default]
    #[serde(rename = "hdl-64e")]
    Hdl64e,
    /// Velodyne HDL-32E.
    #[serde(rename = "hdl-32e")]
    Hdl32e,
    /// Velodyne VLP-32C (Ultra Puck).
    #[serde(rename = "vlp-32c")]
    Vlp32c,
    /// Velodyne VLP-16 (Puck).
    #[serde(rename = "vlp-16")]
    Vlp16,
}

/// The VLP-32C's 32 laser elevations (degrees, top to bottom), as in its user manual.
const VLP32C_DEG: [f32; 32] = [
    15.0, 10.333, 7.0, 4.667, 3.333, 2.333, 1.667, 1.333, 1.0, 0.667, 0.333, 0.0, -0.333, -0.667,
    -1.0, -1.333, -1.667, -2.0, -2.333, -2.667, -3.0, -3.333, -3.667, -4.0, -4.667, -5.333, -6.148,
    -7.254, -8.843, -11.31, -15.639, -25.0,
];

/// `n` elevations from `top` down to `bottom`, evenly spaced (computed in f64, so the
/// table holds the nearest f32 to each nominal angle).
fn block(top: f64, bottom: f64, n: usize) -> impl Iterator<Item = f32> {
    let step = (top - bottom) / (n - 1) as f64;
    (0..n).map(move |i| (top - step * i as f64) as f32)
}

/// Why a sensor name was not understood.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown sensor {0:?} (expected hdl-64e, hdl-32e, vlp-32c or vlp-16)")]
pub struct UnknownSensor(pub String);

impl Sensor {
    /// Every sensor.
    pub const ALL: [Sensor; 4] = [
        Sensor::Hdl64e,
        Sensor::Hdl32e,
        Sensor::Vlp32c,
        Sensor::Vlp16,
    ];

    /// The command-line name (`hdl-64e`, `hdl-32e`, `vlp-32c`, `vlp-16`).
    pub fn name(self) -> &'static str {
        match self {
            Sensor::Hdl64e => "hdl-64e",
            Sensor::Hdl32e => "hdl-32e",
            Sensor::Vlp32c => "vlp-32c",
            Sensor::Vlp16 => "vlp-16",
        }
    }

    /// The product name (`Velodyne HDL-64E`, …).
    pub fn model(self) -> &'static str {
        match self {
            Sensor::Hdl64e => "Velodyne HDL-64E",
            Sensor::Hdl32e => "Velodyne HDL-32E",
            Sensor::Vlp32c => "Velodyne VLP-32C",
            Sensor::Vlp16 => "Velodyne VLP-16",
        }
    }

    /// How the reported reflectance fades with range ([`super::optics::Fade`]). KITTI's
    /// HDL-64E reports raw intensity: weak echoes read 0 beyond about 30 m (half the
    /// ground returns at 30-40 m on the real training frames). The HDL-32E and VLP
    /// sensors report calibrated reflectivity, which does not fade: on the shared
    /// HDL-32E and VLP-16 captures no range band reads 0 more than 2 % of the time.
    pub fn fade(self) -> super::optics::Fade {
        match self {
            Sensor::Hdl64e => super::optics::Fade::KITTI_HDL64E,
            Sensor::Hdl32e | Sensor::Vlp32c | Sensor::Vlp16 => super::optics::Fade::NONE,
        }
    }

    /// Laser elevations in degrees, top to bottom (positive up).
    pub fn elevations_deg(self) -> Vec<f32> {
        match self {
            Sensor::Hdl64e => block(2.0, 2.0 - 31.0 / 3.0, 32)
                .chain(block(-8.83, -24.9, 32))
                .collect(),
            Sensor::Hdl32e => block(32.0 / 3.0, 32.0 / 3.0 - 31.0 * 4.0 / 3.0, 32).collect(),
            Sensor::Vlp32c => VLP32C_DEG.to_vec(),
            Sensor::Vlp16 => block(15.0, -15.0, 16).collect(),
        }
    }

    /// Horizontal angle between two firings of one laser at a 10 Hz spin, degrees.
    pub fn azimuth_step_deg(self) -> f32 {
        match self {
            Sensor::Hdl64e => super::DEFAULT_AZIMUTH_STEP_DEG,
            Sensor::Hdl32e => 0.16,
            Sensor::Vlp32c | Sensor::Vlp16 => 0.2,
        }
    }

    /// The data sheet's maximum range, metres.
    pub fn max_range(self) -> f32 {
        match self {
            Sensor::Hdl64e => 120.0,
            Sensor::Hdl32e | Sensor::Vlp16 => 100.0,
            Sensor::Vlp32c => 200.0,
        }
    }
}

impl std::fmt::Display for Sensor {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for Sensor {
    type Err = UnknownSensor;

    /// Parses a sensor name, case-insensitively, with or without the dash
    /// (`hdl-64e`, `HDL64E`, `vlp-16`, …).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let key: String = s
            .trim()
            .chars()
            .filter(|c| *c != '-' && *c != '_')
            .map(|c| c.to_ascii_lowercase())
            .collect();
        Sensor::ALL
            .into_iter()
            .find(|x| x.name().replace('-', "") == key)
            .ok_or_else(|| UnknownSensor(s.to_string()))
    }
}
