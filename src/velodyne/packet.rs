//! Parsing of one 1206-byte Velodyne data packet.
//!
//! Layout (all integers little-endian): 12 data blocks of 100 bytes, each a 2-byte flag
//! (bytes `FF EE`, or for the HDL-64E `FF EE` = upper block, lasers 0–31, and `FF DD` = lower
//! block, lasers 32–63), the azimuth as u16 in 0.01°, then 32 × (distance u16, intensity u8);
//! then a u32 timestamp in µs past the hour, the return-mode byte (0x37 strongest, 0x38 last,
//! 0x39 dual) and the product id byte (see [`SensorType::product_id`]). Turning a packet into
//! points is [`crate::velodyne::decode`]'s job.

use super::sensor::SensorType;

/// Size of a data packet's UDP payload in bytes.
pub const PACKET_SIZE: usize = 1206;
/// Data blocks per packet.
pub const BLOCKS_PER_PACKET: usize = 12;
/// Channels (distance + intensity pairs) per block.
pub const CHANNELS_PER_BLOCK: usize = 32;
const BLOCK_SIZE: usize = 4 + 3 * CHANNELS_PER_BLOCK;
const UPPER_FLAG: u16 = 0xEEFF;
const LOWER_FLAG: u16 = 0xDDFF;
const FULL_CIRCLE: i32 = 36_000;

/// Errors parsing a packet.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum PacketError {
    /// The payload is not 1206 bytes long.
    #[error("Velodyne data packet must be {PACKET_SIZE} bytes, got {0}")]
    WrongLength(usize),
    /// A block does not start with a known flag.
    #[error(
        "block {block} has flag bytes {:02x} {:02x}, expected ff ee (or ff dd for HDL-64E lower blocks)",
        .flag & 0xff, .flag >> 8
    )]
    BadBlockFlag {
        /// Block index (0..12).
        block: usize,
        /// The flag as read (little-endian u16).
        flag: u16,
    },
    /// A block's azimuth is above 360° (exactly 360.00° is read as 0°).
    #[error("block {block} has azimuth {azimuth} (0.01°), must be at most 36000")]
    BadAzimuth {
        /// Block index (0..12).
        block: usize,
        /// The raw azimuth.
        azimuth: u16,
    },
}

/// Which data block bank a block belongs to.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum BlockFlag {
    /// Flag `FF EE`: every block of 16/32-laser models; HDL-64E lasers 0–31.
    Upper,
    /// Flag `FF DD`: HDL-64E lasers 32–63.
    Lower,
}

/// One data block: an azimuth and 32 (distance, intensity) measurements.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Block {
    /// The block's bank flag.
    pub flag: BlockFlag,
    /// Azimuth of the block's first firing, 0.01° units, `0..36000`.
    pub azimuth: u16,
    /// Raw distances (units of the distance resolution; 0 = no return).
    pub distances: [u16; CHANNELS_PER_BLOCK],
    /// Raw intensities.
    pub intensities: [u8; CHANNELS_PER_BLOCK],
}

/// The packet's return mode byte.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum ReturnMode {
    /// 0x37: strongest return only.
    Strongest,
    /// 0x38: last return only.
    Last,
    /// 0x39: both, in pairs of blocks.
    Dual,
    /// Any other value (e.g. HDL-64E status bytes, old HDL-32E firmware); decoded as
    /// single-return "strongest".
    Other(u8),
}

impl ReturnMode {
    /// Interprets the return-mode byte.
    pub fn from_byte(byte: u8) -> Self {
        match byte {
            0x37 => Self::Strongest,
            0x38 => Self::Last,
            0x39 => Self::Dual,
            b => Self::Other(b),
        }
    }
}

/// A parsed data packet.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Packet {
    /// The 12 data blocks.
    pub blocks: [Block; BLOCKS_PER_PACKET],
    /// Timestamp of the first firing, µs past the hour.
    pub timestamp_us: u32,
    /// Return-mode byte (offset 1204).
    pub return_mode_byte: u8,
    /// Product id byte (offset 1205).
    pub product_byte: u8,
}

fn u16_at(bytes: &[u8], offset: usize) -> u16 {
    match bytes.get(offset..offset + 2) {
        Some(b) => u16::from_le_bytes([b[0], b[1]]),
        None => 0,
    }
}

impl Packet {
    /// Parses a UDP payload. Fails on a wrong length, an unknown block flag or an azimuth
    /// above 360°; never panics.
    pub fn parse(bytes: &[u8]) -> Result<Self, PacketError> {
        if bytes.len() != PACKET_SIZE {
            return Err(PacketError::WrongLength(bytes.len()));
        }
        let mut blocks: [Block; BLOCKS_PER_PACKET] = std::array::from_fn(|_| Block {
            flag: BlockFlag::Upper,
            azimuth: 0,
            distances: [0; CHANNELS_PER_BLOCK],
            intensities: [0; CHANNELS_PER_BLOCK],
        });
        for (i, block) in blocks.iter_mut().enumerate() {
            let base = i * BLOCK_SIZE;
            let flag = u16_at(bytes, base);
            block.flag = match flag {
                UPPER_FLAG => BlockFlag::Upper,
                LOWER_FLAG => BlockFlag::Lower,
                _ => return Err(PacketError::BadBlockFlag { block: i, flag }),
            };
            let azimuth = u16_at(bytes, base + 2);
            // Real sensors occasionally report exactly 360.00°: that is 0°.
            block.azimuth = match i32::from(azimuth) {
                a if a < FULL_CIRCLE => azimuth,
                FULL_CIRCLE => 0,
                _ => return Err(PacketError::BadAzimuth { block: i, azimuth }),
            };
            for ch in 0..CHANNELS_PER_BLOCK {
                let off = base + 4 + 3 * ch;
                block.distances[ch] = u16_at(bytes, off);
                block.intensities[ch] = bytes.get(off + 2).copied().unwrap_or(0);
            }
        }
        let tail = BLOCKS_PER_PACKET * BLOCK_SIZE;
        let ts = bytes.get(tail..tail + 4).unwrap_or(&[0; 4]);
        Ok(Self {
            blocks,
            timestamp_us: u32::from_le_bytes([ts[0], ts[1], ts[2], ts[3]]),
            return_mode_byte: bytes.get(tail + 4).copied().unwrap_or(0),
            product_byte: bytes.get(tail + 5).copied().unwrap_or(0),
        })
    }

    /// The model named by the product byte, if any. The configured model is what the
    /// decoder uses; callers compare the two to log a mismatch (the HDL-64E reports none).
    pub fn product(&self) -> Option<SensorType> {
        SensorType::from_product_id(self.product_byte)
    }

    /// The return mode byte, interpreted.
    pub fn return_mode(&self) -> ReturnMode {
        ReturnMode::from_byte(self.return_mode_byte)
    }
}

/// Builders of synthetic packets for unit tests.
#[cfg(test)]
pub(crate) mod test_util {
    use super::*;

    /// A packet with every block `FF EE` at azimuth `az0 + i * step`, all channels empty,
    /// timestamp 123456 µs.
    pub(crate) fn blank_packet(az0: u16, step: u16, mode: u8, product: u8) -> Vec<u8> {
        let mut b = vec![0u8; PACKET_SIZE];
        for i in 0..BLOCKS_PER_PACKET {
            let base = i * BLOCK_SIZE;
            b[base] = 0xFF;
            b[base + 1] = 0xEE;
            let az = (u32::from(az0) + i as u32 * u32::from(step)) % 36000;
            b[base + 2..base + 4].copy_from_slice(&(az as u16).to_le_bytes());
        }
        b[1200..1204].copy_from_slice(&123_456u32.to_le_bytes());
        b[1204] = mode;
        b[1205] = product;
        b
    }

    /// Sets one channel's distance and intensity.
    pub(crate) fn set(b: &mut [u8], block: usize, ch: usize, dist: u16, intensity: u8) {
        let off = block * BLOCK_SIZE + 4 + 3 * ch;
        b[off..off + 2].copy_from_slice(&dist.to_le_bytes());
        b[off + 2] = intensity;
    }

    /// Sets one block's flag byte (0xEE upper, 0xDD lower) and azimuth.
    pub(crate) fn set_block(b: &mut [u8], block: usize, flag: u8, azimuth: u16) {
        let base = block * BLOCK_SIZE;
        b[base + 1] = flag;
        b[base + 2..base + 4].copy_from_slice(&azimuth.to_le_bytes());
    }
}

#[cfg(test)]
mod tests {
    use super::test_util::*;
    use super::*;
    use crate::velodyne::decode::{DecodeError, Decoder, DecoderConfig};

    #[test]
    fn parse_errors() {
        assert_eq!(Packet::parse(&[]), Err(PacketError::WrongLength(0)));
        assert_eq!(
            Packet::parse(&[0; 1207]),
            Err(PacketError::WrongLength(1207))
        );
        let mut b = blank_packet(0, 20, 0x37, 0x22);
        b[300] = 0x12;
        let err = Packet::parse(&b).expect_err("bad flag");
        assert_eq!(
            err,
            PacketError::BadBlockFlag {
                block: 3,
                flag: 0xEE12
            }
        );
        assert!(err.to_string().contains("12 ee"), "{err}");
        let mut b = blank_packet(0, 20, 0x37, 0x22);
        b[402..404].copy_from_slice(&36001u16.to_le_bytes());
        assert!(matches!(
            Packet::parse(&b),
            Err(PacketError::BadAzimuth { block: 4, .. })
        ));
        b[402..404].copy_from_slice(&36000u16.to_le_bytes());
        assert_eq!(Packet::parse(&b).map(|p| p.blocks[4].azimuth), Ok(0));
        let mut lower = blank_packet(0, 20, 0x37, 0x21);
        lower[1] = 0xDD;
        let d = Decoder::new(SensorType::Hdl32e, DecoderConfig::default()).expect("decoder");
        assert!(matches!(
            d.decode_bytes(&lower),
            Err(DecodeError::LowerBlock { block: 0, .. })
        ));
        assert!(Decoder::new(SensorType::Hdl64e, DecoderConfig::default()).is_err());
    }

    #[test]
    fn random_bytes_never_panic() {
        let decoders: Vec<Decoder> = [SensorType::Vlp16, SensorType::Hdl32e, SensorType::Vlp32c]
            .into_iter()
            .map(|s| Decoder::new(s, DecoderConfig::default()).expect("decoder"))
            .collect();
        let mut state = 0x1234_5678_u32;
        for len in [0, 1, 100, 1205, 1206, 1206, 1206, 1207, 3000] {
            let mut b: Vec<u8> = (0..len)
                .map(|_| {
                    state ^= state << 13;
                    state ^= state >> 17;
                    state ^= state << 5;
                    state as u8
                })
                .collect();
            for d in &decoders {
                let _ = d.decode_bytes(&b);
            }
            if len == PACKET_SIZE {
                for i in 0..BLOCKS_PER_PACKET {
                    b[i * BLOCK_SIZE] = 0xFF;
                    b[i * BLOCK_SIZE + 1] = 0xEE;
                    b[i * BLOCK_SIZE + 3] &= 0x7F;
                }
                b[1204] = if len % 2 == 0 { 0x39 } else { 0x37 };
                for d in &decoders {
                    let _ = d.decode_bytes(&b);
                }
            }
        }
    }
}
