//! Supported Velodyne models and their fixed geometry and timing: the one list of the
//! four models, used by the decoder and by the simulator (`crate::synth`).
//!
//! The numbers are those of Velodyne's user manuals and data sheets (HDL-32E, VLP-16,
//! VLP-32C, HDL-64E S3): laser elevation tables, the VLP-32C per-laser azimuth offsets, the
//! firing timing tables, the distance resolution, the horizontal resolution at a 10 Hz spin
//! and the maximum range. The HDL-64E differs per unit: the decoder takes its geometry from
//! a calibration file (see [`crate::velodyne::calib`]); only its timing is fixed here, and a
//! nominal beam layout of KITTI's unit for simulation ([`SensorType::beam_elevations_deg`]).
//!
//! | sensor | lasers | elevations | spacing | azimuth step at 10 Hz | range |
//! |--------|--------|------------|---------|-----------------------|-------|
//! | HDL-64E (KITTI) | 64 | +2.0° … −24.9° | upper block 1/3°, lower ≈ 0.52° | ≈ 0.17° | 120 m |
//! | HDL-32E | 32 | +10.67° … −30.67° | 4/3° | ≈ 0.16° | 100 m |
//! | VLP-32C | 32 | +15° … −25° | non-uniform, densest around −1° | 0.2° | 200 m |
//! | VLP-16 | 16 | +15° … −15° | 2° | 0.2° | 100 m |
//!
//! The HDL-64E has two blocks of 32 lasers: the upper block from +2.0° to −8.33° at 1/3°
//! spacing, the lower block from −8.83° down to −24.9° (the 26.9° vertical field of view of
//! the KITTI sensor; the manual's nominal 1/2° lower spacing is stretched to ≈ 0.518° to
//! reach it).

use std::fmt;
use std::str::FromStr;

/// A supported Velodyne sensor model.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
pub enum SensorType {
    /// HDL-32E: 32 lasers, one firing of all 32 per block.
    #[serde(rename = "hdl-32e")]
    Hdl32e,
    /// VLP-16 (Puck): 16 lasers, two firing sequences per block.
    #[serde(rename = "vlp-16")]
    Vlp16,
    /// VLP-32C (Ultra Puck): 32 lasers fired in 16 pairs per block.
    #[serde(rename = "vlp-32c")]
    Vlp32c,
    /// HDL-64E (S2/S3): 64 lasers in an upper and a lower block of 32; needs a calibration.
    #[serde(rename = "hdl-64e")]
    Hdl64e,
}

/// Error of [`SensorType::from_str`]: the name is not one of the supported models.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
#[error("unknown Velodyne sensor type {0:?} (expected one of hdl-32e, vlp-16, vlp-32c, hdl-64e)")]
pub struct UnknownSensorType(pub String);

/// HDL-32E elevation angles (degrees) by laser id.
const HDL32E_ELEVATION_DEG: [f32; 32] = [
    -30.67, -9.33, -29.33, -8.00, -28.00, -6.67, -26.67, -5.33, -25.33, -4.00, -24.00, -2.67,
    -22.67, -1.33, -21.33, 0.00, -20.00, 1.33, -18.67, 2.67, -17.33, 4.00, -16.00, 5.33, -14.67,
    6.67, -13.33, 8.00, -12.00, 9.33, -10.67, 10.67,
];

/// VLP-16 elevation angles (degrees) by laser id.
const VLP16_ELEVATION_DEG: [f32; 16] = [
    -15.0, 1.0, -13.0, 3.0, -11.0, 5.0, -9.0, 7.0, -7.0, 9.0, -5.0, 11.0, -3.0, 13.0, -1.0, 15.0,
];

/// VLP-32C elevation angles (degrees) by laser id.
const VLP32C_ELEVATION_DEG: [f32; 32] = [
    -25.0, -1.0, -1.667, -15.639, -11.31, 0.0, -0.667, -8.843, -7.254, 0.333, -0.333, -6.148,
    -5.333, 1.333, 0.667, -4.0, -4.667, 1.667, 1.0, -3.667, -3.333, 3.333, 2.333, -2.667, -3.0,
    7.0, 4.667, -2.333, -2.0, 15.0, 10.333, -1.333,
];

/// VLP-32C azimuth offsets (degrees) by laser id, added to the firing's azimuth.
const VLP32C_AZIMUTH_OFFSET_DEG: [f32; 32] = [
    1.4, -4.2, 1.4, -1.4, 1.4, -1.4, 4.2, -1.4, 1.4, -4.2, 1.4, -1.4, 4.2, -1.4, 4.2, -1.4, 1.4,
    -4.2, 1.4, -4.2, 4.2, -1.4, 1.4, -1.4, 1.4, -1.4, 1.4, -4.2, 4.2, -1.4, 1.4, -1.4,
];

/// No azimuth offsets (HDL-32E, VLP-16).
const ZERO_OFFSETS_DEG: [f32; 32] = [0.0; 32];

/// `n` elevations from `top` down to `bottom`, evenly spaced (computed in f64, so the
/// table holds the nearest f32 to each nominal angle).
fn block(top: f64, bottom: f64, n: usize) -> impl Iterator<Item = f32> {
    let step = (top - bottom) / (n - 1) as f64;
    (0..n).map(move |i| (top - step * i as f64) as f32)
}

/// HDL-64E S3 firing pattern within a group of four lasers (µs).
const HDL64E_GROUP_PATTERN_US: [f32; 4] = [0.0, 1.3, 2.5, 3.7];

impl SensorType {
    /// Every supported model.
    pub const ALL: [SensorType; 4] = [Self::Hdl32e, Self::Vlp16, Self::Vlp32c, Self::Hdl64e];

    /// The lower-case name used in configuration files (`hdl-32e`, `vlp-16`, ...).
    pub fn name(self) -> &'static str {
        match self {
            Self::Hdl32e => "hdl-32e",
            Self::Vlp16 => "vlp-16",
            Self::Vlp32c => "vlp-32c",
            Self::Hdl64e => "hdl-64e",
        }
    }

    /// The product id (last byte of a data packet) this model reports.
    ///
    /// `None` for the HDL-64E: it has no such field (its last two bytes are status bytes
    /// on the S2/S3), so a packet cannot tell it apart.
    pub fn product_id(self) -> Option<u8> {
        match self {
            Self::Hdl32e => Some(0x21),
            Self::Vlp16 => Some(0x22),
            Self::Vlp32c => Some(0x28),
            Self::Hdl64e => None,
        }
    }

    /// The model whose product id is `byte`, if it is one of the supported ones.
    pub fn from_product_id(byte: u8) -> Option<Self> {
        Self::ALL.into_iter().find(|s| s.product_id() == Some(byte))
    }

    /// Number of lasers.
    pub fn num_lasers(self) -> usize {
        match self {
            Self::Vlp16 => 16,
            Self::Hdl32e | Self::Vlp32c => 32,
            Self::Hdl64e => 64,
        }
    }

    /// Elevation angle (degrees) of each laser, by laser id; empty for the HDL-64E, whose
    /// angles come from its calibration.
    pub fn elevations_deg(self) -> &'static [f32] {
        match self {
            Self::Hdl32e => &HDL32E_ELEVATION_DEG,
            Self::Vlp16 => &VLP16_ELEVATION_DEG,
            Self::Vlp32c => &VLP32C_ELEVATION_DEG,
            Self::Hdl64e => &[],
        }
    }

    /// Every laser's elevation in degrees, top to bottom (positive up): the table of
    /// [`Self::elevations_deg`] sorted; for the HDL-64E, whose angles differ per unit, the
    /// nominal layout of KITTI's (see the module docs).
    pub fn beam_elevations_deg(self) -> Vec<f32> {
        match self {
            Self::Hdl64e => block(2.0, 2.0 - 31.0 / 3.0, 32)
                .chain(block(-8.83, -24.9, 32))
                .collect(),
            _ => {
                let mut e = self.elevations_deg().to_vec();
                e.sort_by(|a, b| b.total_cmp(a));
                e
            }
        }
    }

    /// The product name (`Velodyne HDL-64E`, …).
    pub fn model(self) -> &'static str {
        match self {
            Self::Hdl64e => "Velodyne HDL-64E",
            Self::Hdl32e => "Velodyne HDL-32E",
            Self::Vlp32c => "Velodyne VLP-32C",
            Self::Vlp16 => "Velodyne VLP-16",
        }
    }

    /// Horizontal angle between two firings of one laser at a 10 Hz spin, degrees (the
    /// data sheets' horizontal resolution; the HDL-64E's 0.17°, as in KITTI's frames).
    pub const fn azimuth_step_deg(self) -> f32 {
        match self {
            Self::Hdl64e => 0.17,
            Self::Hdl32e => 0.16,
            Self::Vlp32c | Self::Vlp16 => 0.2,
        }
    }

    /// The data sheet's maximum range, metres.
    pub fn max_range(self) -> f32 {
        match self {
            Self::Hdl64e => 120.0,
            Self::Hdl32e | Self::Vlp16 => 100.0,
            Self::Vlp32c => 200.0,
        }
    }

    /// Azimuth offset (degrees, added to the firing azimuth) of each laser, by laser id; zero
    /// for all but the VLP-32C; empty for the HDL-64E (see its calibration).
    pub fn azimuth_offsets_deg(self) -> &'static [f32] {
        match self {
            Self::Hdl32e => &ZERO_OFFSETS_DEG,
            Self::Vlp16 => &ZERO_OFFSETS_DEG[..16],
            Self::Vlp32c => &VLP32C_AZIMUTH_OFFSET_DEG,
            Self::Hdl64e => &[],
        }
    }

    /// Distance resolution (metres per raw unit): 2 mm, except 4 mm for the VLP-32C (its
    /// manual's "distance granularity"). For the HDL-64E this is the usual value; its
    /// calibration file's `distance_resolution` takes precedence.
    pub fn distance_resolution_m(self) -> f32 {
        match self {
            Self::Vlp32c => 0.004,
            Self::Hdl32e | Self::Vlp16 | Self::Hdl64e => 0.002,
        }
    }

    /// Horizontal distance (m) between the rotation axis and the point where the beams
    /// leave the optics (the manuals' "focal distance"): 28.83 mm HDL-32E, 41.91 mm VLP-16,
    /// 42.4 mm VLP-32C; 0 for the HDL-64E (its calibration has per-laser offsets).
    pub fn focal_distance_m(self) -> f32 {
        match self {
            Self::Hdl32e => 0.028_83,
            Self::Vlp16 => 0.041_91,
            Self::Vlp32c => 0.042_4,
            Self::Hdl64e => 0.0,
        }
    }

    /// Vertical offset (m) of each laser's beam origin from the optical centre, by laser id:
    /// `focal_distance · tan(−elevation)` (it reproduces the VLP-16 manual's vertical
    /// correction table, 11.2 mm for laser 0, to 0.1 mm). Empty for the HDL-64E.
    pub fn vertical_offsets_m(self) -> Vec<f32> {
        let f = f64::from(self.focal_distance_m());
        self.elevations_deg()
            .iter()
            .map(|e| (f * (-f64::from(*e)).to_radians().tan()) as f32)
            .collect()
    }

    /// Number of data blocks that make up one firing column in single-return mode: 2 for the
    /// HDL-64E (upper and lower block fire together), 1 otherwise.
    pub fn blocks_per_column(self) -> usize {
        match self {
            Self::Hdl64e => 2,
            _ => 1,
        }
    }

    /// Time (µs) of the firing that filled `channel` (0..32) of the `column`-th firing column
    /// of a packet, relative to the packet's first firing, from the manuals' timing tables.
    ///
    /// A firing column is one block in single-return mode, one pair of blocks in dual mode
    /// (and, for the HDL-64E, an upper+lower pair, resp. four blocks in dual mode).
    ///
    /// * HDL-32E: 32 firings of 1.152 µs per 46.080 µs cycle, one cycle per block;
    /// * VLP-16: 16 firings of 2.304 µs per 55.296 µs sequence, two sequences per block
    ///   (channels 16..32 are the second sequence);
    /// * VLP-32C: 16 firings of two lasers, 2.304 µs apart, per 55.296 µs sequence;
    /// * HDL-64E S3: groups of four lasers every 7.2 µs (0, 1.3, 2.5, 3.7 µs within a group),
    ///   57.6 µs per upper+lower column.
    pub fn firing_offset_us(self, column: usize, channel: usize) -> f32 {
        let column = column as f32;
        match self {
            Self::Hdl32e => 46.080 * column + 1.152 * channel as f32,
            Self::Vlp16 => {
                let sequence = 2.0 * column + (channel / 16) as f32;
                55.296 * sequence + 2.304 * (channel % 16) as f32
            }
            Self::Vlp32c => 55.296 * column + 2.304 * (channel / 2) as f32,
            Self::Hdl64e => {
                57.6 * column + 7.2 * (channel / 4) as f32 + HDL64E_GROUP_PATTERN_US[channel % 4]
            }
        }
    }
}

impl fmt::Display for SensorType {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl FromStr for SensorType {
    type Err = UnknownSensorType;

    /// Parses `hdl-32e`, `vlp-16`, `vlp-32c` or `hdl-64e` (case-insensitive; `_` or no
    /// separator are accepted in place of `-`).
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let norm: String = s
            .trim()
            .chars()
            .filter(|c| *c != '-' && *c != '_')
            .map(|c| c.to_ascii_lowercase())
            .collect();
        match norm.as_str() {
            "hdl32e" => Ok(Self::Hdl32e),
            "vlp16" => Ok(Self::Vlp16),
            "vlp32c" => Ok(Self::Vlp32c),
            "hdl64e" => Ok(Self::Hdl64e),
            _ => Err(UnknownSensorType(s.to_string())),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_round_trip() {
        for s in SensorType::ALL {
            assert_eq!(s.to_string().parse::<SensorType>(), Ok(s));
        }
        assert_eq!("VLP_16".parse::<SensorType>(), Ok(SensorType::Vlp16));
        assert_eq!("HDL64E".parse::<SensorType>(), Ok(SensorType::Hdl64e));
        assert!("hdl-128".parse::<SensorType>().is_err());
    }

    #[test]
    fn product_ids() {
        assert_eq!(SensorType::from_product_id(0x21), Some(SensorType::Hdl32e));
        assert_eq!(SensorType::from_product_id(0x22), Some(SensorType::Vlp16));
        assert_eq!(SensorType::from_product_id(0x28), Some(SensorType::Vlp32c));
        assert_eq!(SensorType::from_product_id(0x00), None);
    }

    #[test]
    fn tables_have_one_entry_per_laser() {
        for s in [SensorType::Hdl32e, SensorType::Vlp16, SensorType::Vlp32c] {
            assert_eq!(s.elevations_deg().len(), s.num_lasers());
            assert_eq!(s.azimuth_offsets_deg().len(), s.num_lasers());
            assert_eq!(s.vertical_offsets_m().len(), s.num_lasers());
        }
    }

    #[test]
    fn beam_layouts_run_top_to_bottom() {
        for (sensor, n, top, bottom) in [
            (SensorType::Hdl64e, 64, 2.0, -24.9),
            (SensorType::Hdl32e, 32, 10.67, -30.67),
            (SensorType::Vlp32c, 32, 15.0, -25.0),
            (SensorType::Vlp16, 16, 15.0, -15.0),
        ] {
            let e = sensor.beam_elevations_deg();
            assert_eq!(e.len(), n, "{sensor}");
            assert!(
                (e[0] - top).abs() < 1e-4 && (e[n - 1] - bottom).abs() < 1e-4,
                "{sensor}: {e:?}"
            );
            assert!(e.windows(2).all(|w| w[0] > w[1]), "{sensor}");
        }
        let gaps = |s: SensorType| -> Vec<f32> {
            let e = s.beam_elevations_deg();
            e.windows(2).map(|w| w[0] - w[1]).collect()
        };
        // HDL-64E: the upper block at 1/3°, the lower block wider, a 0.5° step between.
        let hdl = gaps(SensorType::Hdl64e);
        assert!(
            hdl[..31].iter().all(|d| (d - 1.0 / 3.0).abs() < 0.01),
            "{hdl:?}"
        );
        assert!((hdl[31] - 0.497).abs() < 0.01, "{}", hdl[31]);
        assert!(
            hdl[32..].iter().all(|d| (d - 0.518).abs() < 0.01),
            "{hdl:?}"
        );
        // VLP-32C: dense near the horizon, sparse at the bottom.
        let vlp = gaps(SensorType::Vlp32c);
        let (lo, hi) = vlp
            .iter()
            .fold((f32::MAX, 0.0f32), |(a, b), &d| (a.min(d), b.max(d)));
        assert!(lo < 0.34 && hi > 9.0, "{vlp:?}");
        assert!(
            gaps(SensorType::Vlp16)
                .iter()
                .all(|d| (d - 2.0).abs() < 1e-4)
        );
        let hdl32 = gaps(SensorType::Hdl32e);
        assert!(
            hdl32.iter().all(|d| (d - 4.0 / 3.0).abs() < 0.01),
            "{hdl32:?}"
        );
        assert_eq!(
            SensorType::ALL.map(|s| s.azimuth_step_deg()),
            [0.16, 0.2, 0.2, 0.17]
        );
        // The same numbers as the decoder's tables, in another order.
        let mut by_id = SensorType::Vlp32c.elevations_deg().to_vec();
        by_id.sort_by(f32::total_cmp);
        by_id.reverse();
        assert_eq!(SensorType::Vlp32c.beam_elevations_deg(), by_id);
    }

    #[test]
    fn vlp16_vertical_offsets_match_the_manual() {
        let manual_mm = [
            11.2, -0.7, 9.7, -2.2, 8.1, -3.7, 6.6, -5.1, 5.1, -6.6, 3.7, -8.1, 2.2, -9.7, 0.7,
            -11.2,
        ];
        for (o, m) in SensorType::Vlp16.vertical_offsets_m().iter().zip(manual_mm) {
            assert!((o * 1000.0 - m).abs() < 0.1, "{o} vs {m} mm");
        }
    }

    #[test]
    fn timing() {
        let t = SensorType::Vlp16.firing_offset_us(1, 16);
        assert!((t - 3.0 * 55.296).abs() < 1e-3);
        let t = SensorType::Hdl32e.firing_offset_us(11, 31);
        assert!((t - (11.0 * 46.08 + 31.0 * 1.152)).abs() < 1e-3);
        assert_eq!(
            SensorType::Vlp32c.firing_offset_us(0, 2),
            SensorType::Vlp32c.firing_offset_us(0, 3)
        );
    }
}
