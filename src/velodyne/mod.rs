//! Velodyne LiDAR input: UDP data packets, pcap captures and rotation frames.
//!
//! Module map:
//!
//! * [`sensor`]: the supported models ([`SensorType`]), their product id byte, fixed laser
//!   tables (elevation, azimuth offsets), firing timing and distance resolution;
//! * [`calib`]: per-laser [`Calibration`] (the ROS velodyne driver's YAML format, needed for
//!   the HDL-64E; built from the fixed tables for the other models) and the correction math
//!   that turns one raw return into a point;
//! * [`packet`]: parsing of one 1206-byte data [`Packet`] (blocks, timestamp, factory bytes);
//! * [`decode`]: the [`Decoder`] that turns a packet into points (azimuth interpolation
//!   between firings, dual returns, calibration);
//! * [`encode`]: the inverse of [`decode`]: a [`PacketEncoder`] lists a packet's firings
//!   (laser, time, azimuth) at a spin rate and writes the echoes found into a data packet;
//! * [`pcap`]: a minimal classic-libpcap reader ([`PcapReader`]) yielding IPv4 UDP payloads;
//! * [`pcap_writer`]: its inverse ([`PcapWriter`]): UDP datagrams in Ethernet/IPv4 frames;
//! * [`rotation`]: the [`RotationAssembler`] that groups decoded packets into one [`Rotation`] per
//!   rotation and counts packets, points and gaps.
//!
//! # Coordinate convention
//!
//! Points are in the project's LiDAR frame: **x forward, y left, z up**, metres, origin on the
//! rotation axis at the height of the optical centre (each laser's vertical beam offset is
//! applied). Velodyne's manuals give, for a return at range `r`, elevation `ω`
//! and azimuth `α` (measured clockwise seen from above, 0 along the sensor's +y axis, which is
//! "forward" when the sensor is mounted cable-backwards):
//! `x_v = r·cos ω·sin α`, `y_v = r·cos ω·cos α`, `z_v = r·sin ω`. This module rotates that frame
//! so that azimuth 0 is +x and azimuth 90° (clockwise) is −y (the right):
//! `x = r·cos ω·cos α`, `y = −r·cos ω·sin α`, `z = r·sin ω` (that is `x = y_v`, `y = −x_v`),
//! the same convention as the `velodyne-decoder` reference and ROS (REP 103).
//!
//! [`SensorPoint::azimuth_deg`] keeps the sensor's own convention (clockwise from forward,
//! in `[0, 360)`), so `atan2(y, x) = −azimuth`.
//!
//! # Intensity
//!
//! [`SensorPoint::intensity`] is the raw reflectivity byte divided by 255 (so in `0..=1`); for
//! calibrated HDL-64E lasers the focal-distance correction is applied first and the result is
//! clamped to the laser's `[min_intensity, max_intensity]` before the division.

pub mod calib;
pub mod decode;
pub mod encode;
pub mod packet;
pub mod pcap;
pub mod pcap_writer;
pub mod rotation;
pub mod sensor;

pub use calib::{CalibError, Calibration, CorrectedReturn, LaserCorrection};
pub use decode::{DecodeError, DecodedPacket, Decoder, DecoderConfig};
pub use encode::{Echo, EncodeError, FIRINGS_PER_PACKET, Firing, PacketEncoder};
pub use packet::{Block, BlockFlag, PACKET_SIZE, Packet, PacketError, ReturnMode};
pub use pcap::{PcapError, PcapReader, UdpPacket};
pub use pcap_writer::{PcapWriteError, PcapWriter, UdpEndpoints};
pub use rotation::{Rotation, RotationAssembler, RotationConfig, RotationStats};
pub use sensor::{SensorType, UnknownSensorType};

/// Which return of a laser firing a point is (bit flags: `Both = Strongest | Last`, the
/// same values as the reference decoder's return type).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, serde::Serialize, serde::Deserialize)]
#[repr(u8)]
pub enum ReturnKind {
    /// The strongest return (also every point of a packet in "strongest" single-return mode).
    Strongest = 1,
    /// The last return (also every point of a packet in "last" single-return mode).
    Last = 2,
    /// Dual-return mode where the strongest and the last return were the same echo: kept once.
    Both = 3,
}

/// One decoded LiDAR return, in the project's LiDAR frame (x forward, y left, z up; metres).
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct SensorPoint {
    /// Forward coordinate (m).
    pub x: f32,
    /// Left coordinate (m).
    pub y: f32,
    /// Up coordinate (m).
    pub z: f32,
    /// Reflectivity scaled to `0..=1` (raw byte / 255, see the module docs).
    pub intensity: f32,
    /// Laser id as numbered in the packet (0-based; 0..64 for the HDL-64E, upper block first).
    pub laser: u8,
    /// Azimuth of this return (degrees, clockwise seen from above, 0 = forward, `[0, 360)`),
    /// interpolated between firings and including the laser's azimuth offset.
    pub azimuth_deg: f32,
    /// Firing time in µs past the hour: the packet's timestamp plus the firing's offset
    /// within the packet (can exceed 3.6e9 by a few hundred µs right at the hour).
    pub time_us: f64,
    /// Which return this is.
    pub return_kind: ReturnKind,
}
