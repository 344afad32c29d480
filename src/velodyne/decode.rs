//! Decoding of a parsed data packet into points.
//!
//! A [`Decoder`] groups the blocks into *firing columns*: one block in single-return
//! mode, a pair of blocks with the same azimuth in dual mode (first the last return, then the
//! strongest), and for the HDL-64E an upper+lower pair (four blocks in dual mode: upper and
//! lower strongest, then upper and lower last). The azimuth of each firing within a column
//! is interpolated with the packet's mean rotation rate (azimuth change from the first to
//! the last column over the time between them, from the manuals' timing tables); so the
//! VLP-16's second firing sequence in each block gets its own azimuth. Zero distances
//! (no return) are dropped; in dual mode a return seen as both strongest and last is kept
//! once, as [`ReturnKind::Both`].
//!
//! The configured model always wins over the packet's product byte; compare
//! [`Packet::product`] with [`Decoder::sensor`] to log a mismatch.

use super::calib::Calibration;
use super::packet::{
    BLOCKS_PER_PACKET, BlockFlag, CHANNELS_PER_BLOCK, Packet, PacketError, ReturnMode,
};
use super::sensor::SensorType;
use super::{ReturnKind, SensorPoint};

const FULL_CIRCLE: i32 = 36_000;

/// Errors decoding a packet into points.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DecodeError {
    /// The bytes are not a valid packet.
    #[error(transparent)]
    Packet(#[from] PacketError),
    /// A lower-bank block (flag `FF DD`) in a packet for a 16/32-laser model.
    #[error("block {block} is an HDL-64E lower block, but the sensor is configured as {sensor}")]
    LowerBlock {
        /// Block index.
        block: usize,
        /// The configured sensor.
        sensor: SensorType,
    },
    /// No usable calibration for the sensor (the HDL-64E needs one from a file).
    #[error("{sensor} needs a calibration with {expected} lasers{}", .got.map(|g| format!(", got {g}")).unwrap_or_default())]
    Calibration {
        /// The configured sensor.
        sensor: SensorType,
        /// Lasers it needs.
        expected: usize,
        /// Lasers the calibration has, if one was given.
        got: Option<usize>,
    },
}

/// Range filter of a [`Decoder`].
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct DecoderConfig {
    /// Returns closer than this (m, after calibration) are dropped. Default 0: keep all
    /// non-zero returns.
    pub min_range_m: f32,
    /// Returns farther than this (m) are dropped. Default: no limit.
    pub max_range_m: f32,
}

impl Default for DecoderConfig {
    fn default() -> Self {
        Self {
            min_range_m: 0.0,
            max_range_m: f32::INFINITY,
        }
    }
}

/// The points of one packet plus what the frame assembler needs.
#[derive(Debug, Clone, PartialEq)]
pub struct DecodedPacket {
    /// The packet's timestamp, µs past the hour.
    pub timestamp_us: u32,
    /// Azimuth of the first firing column (0.01°).
    pub first_azimuth: u16,
    /// Azimuth of the last firing column (0.01°).
    pub last_azimuth: u16,
    /// Mean azimuth advance from one firing column to the next within this packet (0.01°).
    pub column_step: f32,
    /// Number of firing columns in the packet (12, 6 or 3).
    pub columns: usize,
    /// The decoded points, in firing order.
    pub points: Vec<SensorPoint>,
}

/// Decodes packets of one configured sensor into [`SensorPoint`]s.
#[derive(Debug, Clone)]
pub struct Decoder {
    sensor: SensorType,
    calibration: Calibration,
    config: DecoderConfig,
}

impl Decoder {
    /// A decoder for a fixed-table model (not the HDL-64E, see [`Decoder::with_calibration`]).
    pub fn new(sensor: SensorType, config: DecoderConfig) -> Result<Self, DecodeError> {
        let calibration = Calibration::for_sensor(sensor).ok_or(DecodeError::Calibration {
            sensor,
            expected: sensor.num_lasers(),
            got: None,
        })?;
        Self::with_calibration(sensor, calibration, config)
    }

    /// A decoder with an explicit calibration, which must have the model's number of lasers.
    pub fn with_calibration(
        sensor: SensorType,
        calibration: Calibration,
        config: DecoderConfig,
    ) -> Result<Self, DecodeError> {
        if calibration.num_lasers() != sensor.num_lasers() {
            return Err(DecodeError::Calibration {
                sensor,
                expected: sensor.num_lasers(),
                got: Some(calibration.num_lasers()),
            });
        }
        Ok(Self {
            sensor,
            calibration,
            config,
        })
    }

    /// The configured model.
    pub fn sensor(&self) -> SensorType {
        self.sensor
    }

    /// Parses and decodes a UDP payload.
    pub fn decode_bytes(&self, bytes: &[u8]) -> Result<DecodedPacket, DecodeError> {
        self.decode(&Packet::parse(bytes)?)
    }

    /// Whether the packet is in dual-return mode (the HDL-64E has no mode byte: dual when
    /// blocks 0 and 2 have the same azimuth).
    fn is_dual(&self, packet: &Packet) -> bool {
        match self.sensor {
            SensorType::Hdl64e => packet.blocks[0].azimuth == packet.blocks[2].azimuth,
            _ => packet.return_mode() == ReturnMode::Dual,
        }
    }

    /// Decodes a parsed packet into points (appended in firing order).
    pub fn decode(&self, packet: &Packet) -> Result<DecodedPacket, DecodeError> {
        let sensor = self.sensor;
        if sensor != SensorType::Hdl64e
            && let Some(block) = packet
                .blocks
                .iter()
                .position(|b| b.flag == BlockFlag::Lower)
        {
            return Err(DecodeError::LowerBlock { block, sensor });
        }
        let dual = self.is_dual(packet);
        // Blocks per firing column and, within a column, how many hold each return.
        let banks = sensor.blocks_per_column();
        let per_column = if dual { 2 * banks } else { banks };
        let columns = BLOCKS_PER_PACKET / per_column;
        let column_azimuth = |c: usize| packet.blocks[c * per_column].azimuth;

        let first = column_azimuth(0);
        let last = column_azimuth(columns - 1);
        let span = (i32::from(last) - i32::from(first)).rem_euclid(FULL_CIRCLE);
        // A span of half a turn or more within one packet is not a rotation: do not extrapolate.
        let span = if span >= FULL_CIRCLE / 2 { 0 } else { span };
        let duration_us = sensor.firing_offset_us(columns - 1, 0) - sensor.firing_offset_us(0, 0);
        let rate = if duration_us > 0.0 {
            span as f32 / duration_us
        } else {
            0.0
        };
        let single_kind = match packet.return_mode() {
            ReturnMode::Last => ReturnKind::Last,
            _ => ReturnKind::Strongest,
        };

        let mut points = Vec::with_capacity(columns * per_column * CHANNELS_PER_BLOCK);
        for c in 0..columns {
            let t0 = sensor.firing_offset_us(c, 0);
            let az0 = f32::from(column_azimuth(c));
            for bank in 0..banks {
                // (block holding the first return, block holding the second return)
                let (primary, secondary) = match (sensor, dual) {
                    (SensorType::Hdl64e, true) => (c * 4 + bank, Some(c * 4 + 2 + bank)),
                    (_, true) => (c * 2, Some(c * 2 + 1)),
                    (_, false) => (c * per_column + bank, None),
                };
                let block = &packet.blocks[primary];
                let other = secondary.map(|s| &packet.blocks[s]);
                let laser_base = if block.flag == BlockFlag::Lower {
                    32
                } else {
                    0
                };
                for ch in 0..CHANNELS_PER_BLOCK {
                    let t = sensor.firing_offset_us(c, ch);
                    let azimuth = (az0 + rate * (t - t0)).rem_euclid(FULL_CIRCLE as f32);
                    let laser = match sensor {
                        SensorType::Vlp16 => ch % 16,
                        _ => laser_base + ch,
                    };
                    let time_us = f64::from(packet.timestamp_us) + f64::from(t);
                    let mut emit = |dist: u16, intensity: u8, kind: ReturnKind| {
                        self.push_point(&mut points, laser, azimuth, time_us, dist, intensity, kind)
                    };
                    let (d1, i1) = (block.distances[ch], block.intensities[ch]);
                    match other {
                        None => emit(d1, i1, single_kind),
                        Some(o) => {
                            let (d2, i2) = (o.distances[ch], o.intensities[ch]);
                            // 16/32-laser models: first block last, second strongest.
                            // HDL-64E: first group strongest, second group last.
                            let ((dl, il), (ds, is)) = if sensor == SensorType::Hdl64e {
                                ((d2, i2), (d1, i1))
                            } else {
                                ((d1, i1), (d2, i2))
                            };
                            if dl == ds {
                                emit(ds, is, ReturnKind::Both);
                            } else {
                                emit(dl, il, ReturnKind::Last);
                                emit(ds, is, ReturnKind::Strongest);
                            }
                        }
                    }
                }
            }
        }
        Ok(DecodedPacket {
            timestamp_us: packet.timestamp_us,
            first_azimuth: first,
            last_azimuth: last,
            column_step: if columns > 1 {
                span as f32 / (columns - 1) as f32
            } else {
                0.0
            },
            columns,
            points,
        })
    }

    #[allow(clippy::too_many_arguments)]
    fn push_point(
        &self,
        points: &mut Vec<SensorPoint>,
        laser: usize,
        azimuth_centideg: f32,
        time_us: f64,
        distance: u16,
        intensity: u8,
        return_kind: ReturnKind,
    ) {
        let Some(c) = self.calibration.correct(
            laser,
            f64::from(azimuth_centideg) / 100.0,
            distance,
            intensity,
            self.config.min_range_m,
            self.config.max_range_m,
        ) else {
            return;
        };
        points.push(SensorPoint {
            x: c.x,
            y: c.y,
            z: c.z,
            intensity: c.intensity,
            laser: laser as u8,
            azimuth_deg: c.azimuth_deg,
            time_us,
            return_kind,
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::velodyne::packet::test_util::*;

    #[test]
    fn vlp16_hand_built_packet() {
        let mut b = blank_packet(9000, 40, 0x37, 0x22);
        set(&mut b, 0, 1, 5000, 255); // laser 1 (+1 deg) at 10 m, azimuth 90 deg
        set(&mut b, 0, 17, 2500, 51); // second sequence, laser 1, 5 m
        let p = Packet::parse(&b).expect("packet");
        assert_eq!(p.product(), Some(SensorType::Vlp16));
        assert_eq!(p.return_mode(), ReturnMode::Strongest);
        let d = Decoder::new(SensorType::Vlp16, DecoderConfig::default()).expect("decoder");
        let out = d.decode(&p).expect("decoded");
        assert_eq!(out.points.len(), 2);
        assert_eq!(out.columns, 12);
        let a = out.points[0];
        let e = 1f32.to_radians();
        // Rotation rate: 440 centideg over 11 blocks of 110.592 us.
        let rate = 0.01 * 440.0 / (11.0 * 110.592);
        assert!(a.x.abs() < 2e-3, "{a:?}");
        assert!(
            (a.y + 10.0 * e.cos()).abs() < 1e-4,
            "right side is -y: {a:?}"
        );
        let vert_offset = SensorType::Vlp16.vertical_offsets_m()[1];
        assert!((a.z - 10.0 * e.sin() - vert_offset).abs() < 1e-4);
        assert_eq!(a.intensity, 1.0);
        assert_eq!(a.laser, 1);
        assert!(
            (a.azimuth_deg - (90.0 + rate * 2.304)).abs() < 1e-4,
            "{a:?}"
        );
        assert!((a.time_us - (123_456.0 + 2.304)).abs() < 1e-3);
        let b2 = out.points[1];
        assert_eq!(b2.laser, 1);
        // Second sequence: 55.296 us after the first one, plus one firing.
        let expected_az = 90.0 + rate * (55.296 + 2.304);
        assert!((b2.azimuth_deg - expected_az).abs() < 1e-3, "{b2:?}");
        assert!((b2.intensity - 0.2).abs() < 1e-6);
        assert_eq!(b2.return_kind, ReturnKind::Strongest);
    }

    #[test]
    fn dual_return_pairs() {
        // Dual mode: blocks in pairs with the same azimuth.
        let mut b = blank_packet(0, 0, 0x39, 0x21);
        for i in 0..BLOCKS_PER_PACKET {
            set_block(&mut b, i, 0xEE, ((i / 2) * 20) as u16);
        }
        set(&mut b, 0, 0, 1000, 10); // last
        set(&mut b, 1, 0, 1500, 20); // strongest, different
        set(&mut b, 0, 5, 2000, 30); // same echo twice
        set(&mut b, 1, 5, 2000, 30);
        set(&mut b, 1, 7, 800, 40); // only a strongest return
        let d = Decoder::new(SensorType::Hdl32e, DecoderConfig::default()).expect("decoder");
        let out = d.decode_bytes(&b).expect("decoded");
        assert_eq!(out.columns, 6);
        let kinds: Vec<_> = out
            .points
            .iter()
            .map(|p| (p.laser, p.return_kind))
            .collect();
        assert_eq!(
            kinds,
            vec![
                (0, ReturnKind::Last),
                (0, ReturnKind::Strongest),
                (5, ReturnKind::Both),
                (7, ReturnKind::Strongest)
            ]
        );
    }

    /// An HDL-64E decoder whose laser `id` points at `-0.01 * id` rad.
    fn hdl64e_decoder() -> Decoder {
        let mut lasers = String::from("num_lasers: 64\ndistance_resolution: 0.002\nlasers:\n");
        for id in 0..64 {
            lasers.push_str(&format!(
                "  - {{laser_id: {id}, rot_correction: 0.0, vert_correction: {}}}\n",
                -0.01 * f64::from(id)
            ));
        }
        let cal = Calibration::from_yaml_str(&lasers).expect("yaml");
        Decoder::with_calibration(SensorType::Hdl64e, cal, DecoderConfig::default())
            .expect("decoder")
    }

    #[test]
    fn hdl64e_dual_return() {
        let d = hdl64e_decoder();
        let mut b = blank_packet(0, 0, 0, 0);
        // Groups of four: upper/lower strongest, then upper/lower last, same azimuth.
        for i in 0..BLOCKS_PER_PACKET {
            let flag = if i % 2 == 0 { 0xEE } else { 0xDD };
            set_block(&mut b, i, flag, ((i / 4) * 17) as u16);
        }
        set(&mut b, 0, 2, 3000, 50); // upper strongest, laser 2
        set(&mut b, 2, 2, 4000, 10); // upper last, laser 2
        set(&mut b, 5, 0, 1000, 20); // lower strongest, laser 32, column 1
        set(&mut b, 7, 0, 1000, 20); // lower last: same echo
        let out = d.decode_bytes(&b).expect("decoded");
        assert_eq!(out.columns, 3);
        let got: Vec<_> = out
            .points
            .iter()
            .map(|p| (p.laser, p.return_kind))
            .collect();
        assert_eq!(
            got,
            vec![
                (2, ReturnKind::Last),
                (2, ReturnKind::Strongest),
                (32, ReturnKind::Both)
            ]
        );
        assert!((out.points[0].x - 8.0 * 0.02f32.cos()).abs() < 1e-3);
    }

    #[test]
    fn vlp32c_offsets_and_resolution() {
        let d = Decoder::new(SensorType::Vlp32c, DecoderConfig::default()).expect("decoder");
        let mut b = blank_packet(0, 20, 0x37, 0x28);
        set(&mut b, 0, 5, 2500, 100); // laser 5: 0 deg elevation, -1.4 deg azimuth offset
        let p = Packet::parse(&b).expect("packet");
        assert_eq!(p.product(), Some(SensorType::Vlp32c));
        let out = d.decode(&p).expect("decoded");
        assert_eq!(out.points.len(), 1);
        let q = out.points[0];
        // 2500 * 4 mm = 10 m; pair 2 fires 2 * 2.304 us after the block start.
        let rate = 0.01 * 220.0 / (11.0 * 55.296);
        let az = 360.0 - 1.4 + rate * 2.0 * 2.304;
        assert!((q.azimuth_deg - az).abs() < 1e-4, "{q:?}");
        let a = az.to_radians();
        assert!((q.x - 10.0 * a.cos()).abs() < 1e-4);
        assert!((q.y + 10.0 * a.sin()).abs() < 1e-4);
        assert!(q.y > 0.0, "a negative offset points left");
        assert!(q.z.abs() < 1e-6);
    }

    #[test]
    fn range_filter() {
        let config = DecoderConfig {
            min_range_m: 1.0,
            max_range_m: 50.0,
        };
        let d = Decoder::new(SensorType::Hdl32e, config).expect("decoder");
        let mut b = blank_packet(0, 20, 0x37, 0x21);
        set(&mut b, 0, 0, 100, 1); // 0.2 m: too close
        set(&mut b, 0, 1, 5000, 1); // 10 m
        set(&mut b, 0, 2, 30000, 1); // 60 m: too far
        let out = d.decode_bytes(&b).expect("decoded");
        assert_eq!(out.points.len(), 1);
        assert_eq!(out.points[0].laser, 1);
    }

    #[test]
    fn hdl64e_upper_lower() {
        let d = hdl64e_decoder();
        let mut b = blank_packet(0, 0, 0, 0);
        for i in 0..BLOCKS_PER_PACKET {
            let flag = if i % 2 == 0 { 0xEE } else { 0xDD };
            set_block(&mut b, i, flag, ((i / 2) * 17) as u16);
        }
        set(&mut b, 1, 3, 5000, 9); // lower block: laser 35
        let p = Packet::parse(&b).expect("packet");
        assert_eq!(p.product(), None);
        let out = d.decode(&p).expect("decoded");
        assert_eq!(out.columns, 6);
        assert_eq!(out.points.len(), 1);
        assert_eq!(out.points[0].laser, 35);
        assert!((out.points[0].z - 10.0 * (-0.35f32).sin()).abs() < 1e-4);
        let small = Calibration::for_sensor(SensorType::Hdl32e).expect("table");
        assert!(
            Decoder::with_calibration(SensorType::Hdl64e, small, DecoderConfig::default()).is_err()
        );
    }
}
