//! Minimal reader for classic libpcap captures of Velodyne UDP traffic.
//!
//! Supports the classic format (not pcapng) in both byte orders, with microsecond
//! (`a1b2c3d4`) or nanosecond (`a1b23c4d`) timestamps, link type 1 (Ethernet, optionally with
//! one or more 802.1Q VLAN tags). [`PcapReader`] yields the IPv4 UDP datagrams; anything else
//! (ARP, IPv6, TCP, IP fragments) is skipped. A truncated file gives an error, never a panic.

use std::fs::File;
use std::io::{BufReader, Read};
use std::path::Path;

const LINKTYPE_ETHERNET: u32 = 1;
/// Largest record accepted (a guard against garbage lengths).
const MAX_RECORD: u32 = 256 * 1024;

/// Errors reading a capture.
#[derive(Debug, thiserror::Error)]
pub enum PcapError {
    /// Underlying I/O error.
    #[error("pcap I/O error: {0}")]
    Io(#[from] std::io::Error),
    /// The file does not start with a classic pcap magic number.
    #[error("not a classic pcap file (magic {0:08x}; pcapng is not supported)")]
    BadMagic(u32),
    /// The capture's link type is not Ethernet.
    #[error("unsupported pcap link type {0} (only 1, Ethernet, is supported)")]
    LinkType(u32),
    /// The file ends inside a header or a record.
    #[error("truncated pcap file: {0}")]
    Truncated(&'static str),
    /// A record header gives an impossible length.
    #[error("pcap record {index} claims {len} captured bytes (limit {MAX_RECORD})")]
    BadRecord {
        /// 0-based record index.
        index: u64,
        /// The captured length it claims.
        len: u32,
    },
}

/// One IPv4 UDP datagram from a capture.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct UdpPacket {
    /// Capture timestamp, nanoseconds since the Unix epoch.
    pub timestamp_ns: u64,
    /// UDP source port.
    pub src_port: u16,
    /// UDP destination port (2368 for Velodyne data, 8308 for position packets by default).
    pub dst_port: u16,
    /// The UDP payload.
    pub payload: Vec<u8>,
}

/// Reads IPv4 UDP datagrams from a classic pcap stream.
#[derive(Debug)]
pub struct PcapReader<R> {
    reader: R,
    big_endian: bool,
    nanos: bool,
    records: u64,
}

impl PcapReader<BufReader<File>> {
    /// Opens a capture file.
    pub fn open(path: impl AsRef<Path>) -> Result<Self, PcapError> {
        Self::new(BufReader::new(File::open(path)?))
    }
}

/// Reads exactly `buf.len()` bytes; `Ok(false)` on a clean end of file before any byte.
fn read_full(
    reader: &mut impl Read,
    buf: &mut [u8],
    what: &'static str,
) -> Result<bool, PcapError> {
    let mut filled = 0;
    while filled < buf.len() {
        match reader.read(&mut buf[filled..]) {
            Ok(0) if filled == 0 => return Ok(false),
            Ok(0) => return Err(PcapError::Truncated(what)),
            Ok(n) => filled += n,
            Err(e) if e.kind() == std::io::ErrorKind::Interrupted => {}
            Err(e) => return Err(e.into()),
        }
    }
    Ok(true)
}

fn be16(b: &[u8], at: usize) -> Option<u16> {
    let s = b.get(at..at + 2)?;
    Some(u16::from_be_bytes([s[0], s[1]]))
}

/// Extracts (src port, dst port, payload) from an Ethernet frame carrying IPv4 UDP.
fn udp_of_ethernet(frame: &[u8]) -> Option<(u16, u16, &[u8])> {
    let mut off = 12;
    let mut ethertype = be16(frame, off)?;
    while ethertype == 0x8100 || ethertype == 0x88A8 {
        off += 4;
        ethertype = be16(frame, off)?;
    }
    if ethertype != 0x0800 {
        return None;
    }
    let ip = frame.get(off + 2..)?;
    let first = *ip.first()?;
    if first >> 4 != 4 {
        return None;
    }
    let ihl = usize::from(first & 0x0F) * 4;
    let total_len = usize::from(be16(ip, 2)?);
    let frag = be16(ip, 6)?;
    // Skip fragments (more-fragments flag or non-zero offset) and non-UDP.
    if ihl < 20 || frag & 0x3FFF != 0 || *ip.get(9)? != 17 {
        return None;
    }
    let ip = ip.get(..total_len.min(ip.len()))?;
    let udp = ip.get(ihl..)?;
    let src = be16(udp, 0)?;
    let dst = be16(udp, 2)?;
    let udp_len = usize::from(be16(udp, 4)?);
    if udp_len < 8 {
        return None;
    }
    let payload = udp.get(8..udp_len)?;
    Some((src, dst, payload))
}

impl<R: Read> PcapReader<R> {
    /// Reads the global header. Fails on an unknown magic, a non-Ethernet link type or a
    /// header shorter than 24 bytes.
    pub fn new(mut reader: R) -> Result<Self, PcapError> {
        let mut h = [0u8; 24];
        if !read_full(&mut reader, &mut h, "global header")? {
            return Err(PcapError::Truncated("empty file"));
        }
        let magic_le = u32::from_le_bytes([h[0], h[1], h[2], h[3]]);
        let (big_endian, nanos) = match magic_le {
            0xA1B2_C3D4 => (false, false),
            0xA1B2_3C4D => (false, true),
            0xD4C3_B2A1 => (true, false),
            0x4D3C_B2A1 => (true, true),
            m => return Err(PcapError::BadMagic(m)),
        };
        let mut this = Self {
            reader,
            big_endian,
            nanos,
            records: 0,
        };
        let link = this.u32_of(&h[20..24]) & 0x0FFF_FFFF;
        if link != LINKTYPE_ETHERNET {
            return Err(PcapError::LinkType(link));
        }
        this.records = 0;
        Ok(this)
    }

    fn u32_of(&self, b: &[u8]) -> u32 {
        let a = [b[0], b[1], b[2], b[3]];
        if self.big_endian {
            u32::from_be_bytes(a)
        } else {
            u32::from_le_bytes(a)
        }
    }

    /// The next IPv4 UDP datagram, `Ok(None)` at the end of the capture.
    pub fn next_udp(&mut self) -> Result<Option<UdpPacket>, PcapError> {
        loop {
            let mut h = [0u8; 16];
            if !read_full(&mut self.reader, &mut h, "record header")? {
                return Ok(None);
            }
            let index = self.records;
            self.records += 1;
            let sec = u64::from(self.u32_of(&h[0..4]));
            let frac = u64::from(self.u32_of(&h[4..8]));
            let caplen = self.u32_of(&h[8..12]);
            if caplen > MAX_RECORD {
                return Err(PcapError::BadRecord { index, len: caplen });
            }
            let mut data = vec![0u8; caplen as usize];
            if !read_full(&mut self.reader, &mut data, "record data")? && caplen > 0 {
                return Err(PcapError::Truncated("record data"));
            }
            let timestamp_ns = sec * 1_000_000_000 + if self.nanos { frac } else { frac * 1000 };
            if let Some((src_port, dst_port, payload)) = udp_of_ethernet(&data) {
                return Ok(Some(UdpPacket {
                    timestamp_ns,
                    src_port,
                    dst_port,
                    payload: payload.to_vec(),
                }));
            }
        }
    }
}

impl<R: Read> Iterator for PcapReader<R> {
    type Item = Result<UdpPacket, PcapError>;

    fn next(&mut self) -> Option<Self::Item> {
        self.next_udp().transpose()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A capture with one UDP datagram, in the chosen byte order and resolution.
    fn capture(big_endian: bool, nanos: bool, payload: &[u8]) -> Vec<u8> {
        let w32 = |v: u32| {
            if big_endian {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            }
        };
        let w16 = |v: u16| {
            if big_endian {
                v.to_be_bytes()
            } else {
                v.to_le_bytes()
            }
        };
        let mut f = Vec::new();
        f.extend(w32(if nanos { 0xA1B2_3C4D } else { 0xA1B2_C3D4 }));
        f.extend(w16(2));
        f.extend(w16(4));
        f.extend(w32(0));
        f.extend(w32(0));
        f.extend(w32(65535));
        f.extend(w32(1));
        let mut frame = vec![0u8; 12];
        frame.extend([0x08, 0x00]);
        let total = 20 + 8 + payload.len();
        let mut ip = vec![
            0x45,
            0,
            (total >> 8) as u8,
            total as u8,
            0,
            0,
            0x40,
            0,
            64,
            17,
        ];
        ip.extend([0u8; 10]);
        frame.extend(ip);
        frame.extend(2368u16.to_be_bytes());
        frame.extend(2368u16.to_be_bytes());
        frame.extend(((8 + payload.len()) as u16).to_be_bytes());
        frame.extend([0, 0]);
        frame.extend(payload);
        f.extend(w32(10));
        f.extend(w32(500));
        f.extend(w32(frame.len() as u32));
        f.extend(w32(frame.len() as u32));
        f.extend(frame);
        f
    }

    #[test]
    fn both_byte_orders_and_resolutions() {
        for (be, ns) in [(false, false), (false, true), (true, false), (true, true)] {
            let data = capture(be, ns, b"hello");
            let mut r = PcapReader::new(&data[..]).expect("header");
            let p = r.next_udp().expect("ok").expect("packet");
            assert_eq!(p.payload, b"hello");
            assert_eq!(p.dst_port, 2368);
            let frac = if ns { 500 } else { 500_000 };
            assert_eq!(p.timestamp_ns, 10_000_000_000 + frac);
            assert!(r.next_udp().expect("ok").is_none());
        }
    }

    #[test]
    fn truncation_is_an_error() {
        let data = capture(false, false, &[7u8; 50]);
        for cut in 1..data.len() {
            let res = PcapReader::new(&data[..cut]).and_then(|mut r| r.next_udp());
            if cut < 24 {
                assert!(res.is_err(), "cut {cut}");
            } else if cut == 24 {
                assert!(matches!(res, Ok(None)));
            } else {
                assert!(matches!(res, Err(PcapError::Truncated(_))), "cut {cut}");
            }
        }
        assert!(matches!(
            PcapReader::new(&[0u8; 24][..]),
            Err(PcapError::BadMagic(0))
        ));
    }
}
