//! Writing Velodyne data packets: the inverse of [`crate::velodyne::decode`], for simulated
//! sensors (`cyolo synth --pcap`) and tests.
//!
//! A [`PacketEncoder`] knows a model's packet layout and firing timing and a spin rate. For
//! packet `k` of a stream it lists the packet's [`Firing`]s (block, channel, laser, the time
//! the laser fires and the azimuth its beam points at), so that a simulator can cast exactly
//! those rays; [`PacketEncoder::encode`] then writes the echoes it found into the 1206-byte
//! payload the sensor would send:
//!
//! * 12 blocks, each `FF EE`, the azimuth of the block's first firing (0.01°, rounded) and
//!   32 × (distance in the model's unit, 2 mm or 4 mm for the VLP-32C, rounded; intensity);
//! * the HDL-32E fires its 32 lasers once per block (1.152 µs apart, 46.08 µs a block), the
//!   VLP-16 its 16 lasers twice (channels 16–31 are the second sequence, 55.296 µs later),
//!   the VLP-32C 16 pairs of lasers (2.304 µs apart), each laser at its azimuth offset;
//! * the timestamp: µs past the hour of the packet's first firing; the factory bytes:
//!   `0x37` (strongest return) and the model's product id.
//!
//! Packets follow each other at the model's fixed packet rate (12 firing columns a packet,
//! whatever the spin rate: 552.96 µs HDL-32E, 1327.104 µs VLP-16, 663.552 µs VLP-32C); the
//! azimuth advances continuously at the spin rate from the stream's start azimuth. Only
//! single-return (strongest) packets are written; the HDL-64E, whose geometry comes from a
//! per-unit calibration and whose packets carry no product id, is not supported.
//!
//! Quantisation: a decoded return's range is within half a distance unit (1 mm, 2 mm for
//! the VLP-32C) of the echo's, its azimuth within 0.01° of the firing's (the block azimuth
//! is rounded to 0.01°; the decoder interpolates within the packet from the rounded block
//! azimuths), its time within 1 µs (the timestamp is whole µs).

use super::packet::{BLOCKS_PER_PACKET, CHANNELS_PER_BLOCK, PACKET_SIZE};
use super::sensor::SensorType;

/// Bytes of one data block: flag, azimuth, 32 × (distance, intensity).
const BLOCK_SIZE: usize = 4 + 3 * CHANNELS_PER_BLOCK;
/// The return-mode byte of single "strongest" returns.
const STRONGEST: u8 = 0x37;
const HOUR_US: u64 = 3_600_000_000;

/// Firings (channels of all blocks) in one packet.
pub const FIRINGS_PER_PACKET: usize = BLOCKS_PER_PACKET * CHANNELS_PER_BLOCK;

/// Why a [`PacketEncoder`] cannot be built or a packet not written.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EncodeError {
    /// The HDL-64E (per-unit calibration, no product id) cannot be written.
    #[error(
        "cannot write {0} packets: only the fixed-table models (hdl-32e, vlp-16, vlp-32c) are supported"
    )]
    Unsupported(SensorType),
    /// The spin rate is outside the models' 5–20 Hz.
    #[error("spin rate must lie in [5, 20] Hz (300-1200 RPM), got {0}")]
    SpinRate(f64),
    /// [`PacketEncoder::encode`] got another number of echoes than the packet has firings.
    #[error("a packet has {FIRINGS_PER_PACKET} firings, got {0} echoes")]
    EchoCount(usize),
}

/// One laser firing of a packet: what a simulator casts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Firing {
    /// Block index (0..12).
    pub block: usize,
    /// Channel within the block (0..32).
    pub channel: usize,
    /// The laser (0-based id as in the packets).
    pub laser: u8,
    /// Where the beam points: the azimuth at the firing time plus the laser's azimuth offset
    /// (degrees, clockwise seen from above, 0 = forward, `[0, 360)`), as the decoder's
    /// [`crate::velodyne::SensorPoint::azimuth_deg`].
    pub azimuth_deg: f64,
    /// The laser's elevation (degrees, positive up).
    pub elevation_deg: f32,
    /// Firing time, µs since the stream's start.
    pub time_us: f64,
}

/// What a firing saw: its echo's range and reflectivity byte.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Echo {
    /// Range along the beam, metres (written rounded to the model's distance unit; 0, a
    /// negative or a too long range writes "no return").
    pub range_m: f32,
    /// The raw intensity (reflectivity) byte; the decoder reads it back as `byte / 255`.
    pub intensity: u8,
}

/// Writes one model's data packets at a given spin rate.
#[derive(Debug, Clone)]
pub struct PacketEncoder {
    sensor: SensorType,
    deg_per_us: f64,
    start_azimuth_deg: f64,
    start_unix_ns: u64,
    period_ns: u64,
}

impl PacketEncoder {
    /// An encoder for `sensor` spinning at `spin_hz` (5–20), whose stream starts at
    /// `start_unix_ns` (sensor time, ns since the Unix epoch) with the azimuth at
    /// `start_azimuth_deg` (clockwise from forward).
    pub fn new(
        sensor: SensorType,
        spin_hz: f64,
        start_azimuth_deg: f64,
        start_unix_ns: u64,
    ) -> Result<Self, EncodeError> {
        if sensor.elevations_deg().is_empty() || sensor.product_id().is_none() {
            return Err(EncodeError::Unsupported(sensor));
        }
        if !(5.0..=20.0).contains(&spin_hz) {
            return Err(EncodeError::SpinRate(spin_hz));
        }
        // 12 single-return firing columns a packet; the offsets are exact in ns.
        let period_us = f64::from(sensor.firing_offset_us(BLOCKS_PER_PACKET, 0));
        Ok(Self {
            sensor,
            deg_per_us: spin_hz * 360.0 / 1e6,
            start_azimuth_deg: start_azimuth_deg.rem_euclid(360.0),
            start_unix_ns,
            period_ns: (period_us * 1000.0).round() as u64,
        })
    }

    /// The model.
    pub fn sensor(&self) -> SensorType {
        self.sensor
    }

    /// Time from one packet's first firing to the next one's, ns.
    pub fn packet_period_ns(&self) -> u64 {
        self.period_ns
    }

    /// Packet `index`'s first firing, ns since the stream's start.
    pub fn packet_start_ns(&self, index: u64) -> u64 {
        index * self.period_ns
    }

    /// When packet `index` leaves the sensor (after its last firing: the start of the
    /// next one), ns since the Unix epoch: its capture time.
    pub fn send_time_unix_ns(&self, index: u64) -> u64 {
        self.start_unix_ns + self.packet_start_ns(index + 1)
    }

    /// The azimuth (degrees, `[0, 360)`) at `time_us` after the stream's start.
    fn azimuth_at(&self, time_us: f64) -> f64 {
        (self.start_azimuth_deg + self.deg_per_us * time_us).rem_euclid(360.0)
    }

    /// The laser a channel carries.
    fn laser(&self, channel: usize) -> usize {
        match self.sensor {
            SensorType::Vlp16 => channel % 16,
            _ => channel,
        }
    }

    /// Packet `index`'s firings, block by block, channel by channel (the order
    /// [`Self::encode`] takes the echoes in).
    pub fn firings(&self, index: u64) -> Vec<Firing> {
        let t0 = self.packet_start_ns(index) as f64 / 1000.0;
        let (elevations, offsets) = (
            self.sensor.elevations_deg(),
            self.sensor.azimuth_offsets_deg(),
        );
        let mut out = Vec::with_capacity(FIRINGS_PER_PACKET);
        for block in 0..BLOCKS_PER_PACKET {
            for channel in 0..CHANNELS_PER_BLOCK {
                let laser = self.laser(channel);
                let time_us = t0 + f64::from(self.sensor.firing_offset_us(block, channel));
                let azimuth = self.azimuth_at(time_us) + f64::from(offsets[laser]);
                out.push(Firing {
                    block,
                    channel,
                    laser: laser as u8,
                    azimuth_deg: azimuth.rem_euclid(360.0) % 360.0,
                    elevation_deg: elevations[laser],
                    time_us,
                });
            }
        }
        out
    }

    /// The raw distance of a range: rounded to the model's unit, 0 (no return) when it does
    /// not fit.
    fn raw_distance(&self, range_m: f32) -> u16 {
        let raw = (f64::from(range_m) / f64::from(self.sensor.distance_resolution_m())).round();
        if (1.0..=f64::from(u16::MAX)).contains(&raw) {
            raw as u16
        } else {
            0
        }
    }

    /// Packet `index` with `echoes[i]` for firing `i` of [`Self::firings`] (`None`: no
    /// return).
    pub fn encode(
        &self,
        index: u64,
        echoes: &[Option<Echo>],
    ) -> Result<[u8; PACKET_SIZE], EncodeError> {
        if echoes.len() != FIRINGS_PER_PACKET {
            return Err(EncodeError::EchoCount(echoes.len()));
        }
        let mut b = [0u8; PACKET_SIZE];
        let t0_us = self.packet_start_ns(index) as f64 / 1000.0;
        for block in 0..BLOCKS_PER_PACKET {
            let base = block * BLOCK_SIZE;
            b[base..base + 2].copy_from_slice(&[0xFF, 0xEE]);
            let t = t0_us + f64::from(self.sensor.firing_offset_us(block, 0));
            let azimuth = ((self.azimuth_at(t) * 100.0).round() as u32 % 36_000) as u16;
            b[base + 2..base + 4].copy_from_slice(&azimuth.to_le_bytes());
            for channel in 0..CHANNELS_PER_BLOCK {
                let Some(echo) = echoes[block * CHANNELS_PER_BLOCK + channel] else {
                    continue;
                };
                let off = base + 4 + 3 * channel;
                b[off..off + 2].copy_from_slice(&self.raw_distance(echo.range_m).to_le_bytes());
                b[off + 2] = echo.intensity;
            }
        }
        let tail = BLOCKS_PER_PACKET * BLOCK_SIZE;
        let stamp_us = (self.start_unix_ns + self.packet_start_ns(index)) / 1000 % HOUR_US;
        b[tail..tail + 4].copy_from_slice(&(stamp_us as u32).to_le_bytes());
        b[tail + 4] = STRONGEST;
        b[tail + 5] = self.sensor.product_id().unwrap_or(0);
        Ok(b)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::velodyne::{Decoder, DecoderConfig, Packet, ReturnKind, ReturnMode};

    /// A deterministic echo for every firing: ranges 1–120 m, some firings empty.
    fn echoes(sensor: SensorType, n: usize, salt: u64) -> Vec<Option<Echo>> {
        let mut state = 0x9E37_79B9_7F4A_7C15u64 ^ salt;
        (0..n)
            .map(|_| {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                let max = if sensor == SensorType::Vlp32c {
                    200.0
                } else {
                    120.0
                };
                let range = 1.0 + (state % 1_000_000) as f32 / 1e6 * max;
                (!state.is_multiple_of(7)).then_some(Echo {
                    range_m: range,
                    intensity: (state >> 24) as u8,
                })
            })
            .collect()
    }

    /// Every written return decodes back to its firing: laser, azimuth within 0.01°,
    /// range within half a unit, intensity, time within 1 µs; the empty ones stay empty.
    #[test]
    fn round_trip_through_the_decoder() {
        for sensor in [SensorType::Hdl32e, SensorType::Vlp16, SensorType::Vlp32c] {
            for (spin, start_az) in [(10.0, 180.0), (5.0, 359.99), (20.0, 3.7)] {
                let start_ns = 1_767_225_600_000_000_000 + 3_599_990_000_000;
                let enc = PacketEncoder::new(sensor, spin, start_az, start_ns).unwrap();
                let dec = Decoder::new(sensor, DecoderConfig::default()).unwrap();
                let res = sensor.distance_resolution_m();
                let cal = crate::velodyne::Calibration::for_sensor(sensor).unwrap();
                for index in [0u64, 1, 17, 40_000] {
                    let firings = enc.firings(index);
                    let echo = echoes(sensor, firings.len(), index);
                    let bytes = enc.encode(index, &echo).unwrap();
                    let packet = Packet::parse(&bytes).unwrap();
                    assert_eq!(packet.product(), Some(sensor));
                    assert_eq!(packet.return_mode(), ReturnMode::Strongest);
                    let points = dec.decode(&packet).unwrap().points;
                    let expected: Vec<_> = firings
                        .iter()
                        .zip(&echo)
                        .filter_map(|(f, e)| e.map(|e| (f, e)))
                        .collect();
                    assert_eq!(points.len(), expected.len(), "{sensor} packet {index}");
                    let stamp_base = (start_ns / 1000 % HOUR_US) as f64;
                    for (p, (f, e)) in points.iter().zip(&expected) {
                        let what = format!("{sensor} spin {spin} packet {index}: {f:?} {p:?}");
                        assert_eq!(p.laser, f.laser, "{what}");
                        let daz =
                            (f64::from(p.azimuth_deg) - f.azimuth_deg + 540.0) % 360.0 - 180.0;
                        assert!(daz.abs() <= 0.01, "{what}: azimuth off by {daz}");
                        let vo = cal.lasers[p.laser as usize].vert_offset_correction;
                        let (x, y, z) = (f64::from(p.x), f64::from(p.y), f64::from(p.z) - vo);
                        let range = (x * x + y * y + z * z).sqrt();
                        let dr = (range - f64::from(e.range_m)).abs();
                        assert!(
                            dr <= f64::from(res) / 2.0 + 1e-4,
                            "{what}: range off by {dr}"
                        );
                        assert_eq!((p.intensity * 255.0).round() as u8, e.intensity, "{what}");
                        // Modulo the hour: a stamp just before it may be followed by a
                        // firing past it.
                        let hour = HOUR_US as f64;
                        let dt = (p.time_us - stamp_base - f.time_us).rem_euclid(hour);
                        assert!(dt.min(hour - dt) < 1.0, "{what}: time off by {dt}");
                        assert_eq!(p.return_kind, ReturnKind::Strongest);
                    }
                }
            }
        }
    }

    #[test]
    fn packet_rate_and_refusals() {
        let hz = |s: SensorType| {
            let e = PacketEncoder::new(s, 10.0, 0.0, 0).unwrap();
            1e9 / e.packet_period_ns() as f64
        };
        // The manuals' packet rates: ~1808 (HDL-32E), ~754 (VLP-16), ~1507 (VLP-32C) a second.
        assert!((hz(SensorType::Hdl32e) - 1808.4).abs() < 0.1);
        assert!((hz(SensorType::Vlp16) - 753.5).abs() < 0.1);
        assert!((hz(SensorType::Vlp32c) - 1507.1).abs() < 0.1);
        assert_eq!(
            PacketEncoder::new(SensorType::Hdl64e, 10.0, 0.0, 0).unwrap_err(),
            EncodeError::Unsupported(SensorType::Hdl64e)
        );
        assert!(PacketEncoder::new(SensorType::Vlp16, 30.0, 0.0, 0).is_err());
        let e = PacketEncoder::new(SensorType::Vlp16, 10.0, 0.0, 0).unwrap();
        assert_eq!(e.encode(0, &[]).unwrap_err(), EncodeError::EchoCount(0));
        // A range that does not fit the 16-bit distance is "no return".
        let mut echo = vec![None; FIRINGS_PER_PACKET];
        echo[0] = Some(Echo {
            range_m: 200.0,
            intensity: 9,
        });
        let p = Packet::parse(&e.encode(0, &echo).unwrap()).unwrap();
        assert_eq!(p.blocks[0].distances[0], 0);
        // The VLP-16's second firing sequence is half a block later, for the same lasers.
        let f = e.firings(0);
        assert_eq!((f[1].laser, f[17].laser), (1, 1));
        assert!((f[17].time_us - f[1].time_us - 55.296).abs() < 1e-3);
    }
}
