//! Writing classic libpcap captures of UDP datagrams: the inverse of
//! [`crate::velodyne::pcap::PcapReader`], for simulated sensors (`cyolo synth --pcap`).
//!
//! The file is what `tcpdump -w` would have written on the sensor's network: the classic
//! format, little-endian, microsecond timestamps, link type 1 (Ethernet), every record an
//! Ethernet II frame with an IPv4 header (no options, checksum set, "don't fragment") and a
//! UDP header (checksum 0, which IPv4 allows) around the payload. Addresses default to a
//! Velodyne's factory settings ([`UdpEndpoints::VELODYNE`]: 192.168.1.201 broadcasting to
//! 255.255.255.255, port 2368 to port 2368).

use std::io::Write;
use std::net::Ipv4Addr;

const LINKTYPE_ETHERNET: u32 = 1;
const SNAPLEN: u32 = 65_535;
const ETHERNET_HEADER: usize = 14;
const IPV4_HEADER: usize = 20;
const UDP_HEADER: usize = 8;

/// Errors writing a capture.
#[derive(Debug, thiserror::Error)]
pub enum PcapWriteError {
    /// Underlying I/O error.
    #[error("writing the capture: {0}")]
    Io(#[from] std::io::Error),
    /// A payload too large for one UDP datagram in one Ethernet frame record.
    #[error("a UDP payload of {0} bytes does not fit one datagram")]
    TooLarge(usize),
}

/// Source and destination of the datagrams of a capture.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct UdpEndpoints {
    /// Source MAC address.
    pub src_mac: [u8; 6],
    /// Destination MAC address.
    pub dst_mac: [u8; 6],
    /// Source IPv4 address.
    pub src_ip: Ipv4Addr,
    /// Destination IPv4 address.
    pub dst_ip: Ipv4Addr,
    /// Source UDP port.
    pub src_port: u16,
    /// Destination UDP port.
    pub dst_port: u16,
}

impl UdpEndpoints {
    /// A Velodyne's factory network settings: 192.168.1.201 (a MAC in Velodyne's
    /// 60:76:88 block) broadcasting data packets from port 2368 to port 2368.
    pub const VELODYNE: UdpEndpoints = UdpEndpoints {
        src_mac: [0x60, 0x76, 0x88, 0x00, 0x00, 0x01],
        dst_mac: [0xFF; 6],
        src_ip: Ipv4Addr::new(192, 168, 1, 201),
        dst_ip: Ipv4Addr::BROADCAST,
        src_port: 2368,
        dst_port: 2368,
    };
}

/// Writes UDP datagrams into a classic pcap stream.
#[derive(Debug)]
pub struct PcapWriter<W: Write> {
    writer: W,
    endpoints: UdpEndpoints,
    ip_id: u16,
    records: u64,
}

/// The RFC 791 header checksum.
fn ipv4_checksum(header: &[u8]) -> u16 {
    let mut sum: u32 = header
        .chunks(2)
        .map(|c| u32::from(u16::from_be_bytes([c[0], *c.get(1).unwrap_or(&0)])))
        .sum();
    while sum > 0xFFFF {
        sum = (sum & 0xFFFF) + (sum >> 16);
    }
    !(sum as u16)
}

impl<W: Write> PcapWriter<W> {
    /// Writes the global header; datagrams then go from and to `endpoints`.
    pub fn new(mut writer: W, endpoints: UdpEndpoints) -> Result<Self, PcapWriteError> {
        let mut h = Vec::with_capacity(24);
        h.extend(0xA1B2_C3D4u32.to_le_bytes());
        h.extend(2u16.to_le_bytes());
        h.extend(4u16.to_le_bytes());
        h.extend(0i32.to_le_bytes()); // time zone: UTC
        h.extend(0u32.to_le_bytes()); // timestamp accuracy
        h.extend(SNAPLEN.to_le_bytes());
        h.extend(LINKTYPE_ETHERNET.to_le_bytes());
        writer.write_all(&h)?;
        Ok(Self {
            writer,
            endpoints,
            ip_id: 0,
            records: 0,
        })
    }

    /// Records written so far.
    pub fn records(&self) -> u64 {
        self.records
    }

    /// Appends one datagram captured at `timestamp_ns` (since the Unix epoch; written to
    /// the µs, truncated).
    pub fn write_udp(&mut self, timestamp_ns: u64, payload: &[u8]) -> Result<(), PcapWriteError> {
        let ip_len = IPV4_HEADER + UDP_HEADER + payload.len();
        if ip_len > usize::from(u16::MAX) {
            return Err(PcapWriteError::TooLarge(payload.len()));
        }
        let e = &self.endpoints;
        let mut frame = Vec::with_capacity(ETHERNET_HEADER + ip_len);
        frame.extend(e.dst_mac);
        frame.extend(e.src_mac);
        frame.extend(0x0800u16.to_be_bytes());
        let mut ip = [0u8; IPV4_HEADER];
        ip[0] = 0x45; // version 4, 5 words
        ip[2..4].copy_from_slice(&(ip_len as u16).to_be_bytes());
        ip[4..6].copy_from_slice(&self.ip_id.to_be_bytes());
        ip[6] = 0x40; // don't fragment
        ip[8] = 64; // TTL
        ip[9] = 17; // UDP
        ip[12..16].copy_from_slice(&e.src_ip.octets());
        ip[16..20].copy_from_slice(&e.dst_ip.octets());
        let sum = ipv4_checksum(&ip);
        ip[10..12].copy_from_slice(&sum.to_be_bytes());
        frame.extend(ip);
        frame.extend(e.src_port.to_be_bytes());
        frame.extend(e.dst_port.to_be_bytes());
        frame.extend(((UDP_HEADER + payload.len()) as u16).to_be_bytes());
        frame.extend([0, 0]);
        frame.extend_from_slice(payload);
        self.ip_id = self.ip_id.wrapping_add(1);

        let micros = timestamp_ns / 1000;
        let mut rec = Vec::with_capacity(16);
        rec.extend(((micros / 1_000_000) as u32).to_le_bytes());
        rec.extend(((micros % 1_000_000) as u32).to_le_bytes());
        rec.extend((frame.len() as u32).to_le_bytes());
        rec.extend((frame.len() as u32).to_le_bytes());
        self.writer.write_all(&rec)?;
        self.writer.write_all(&frame)?;
        self.records += 1;
        Ok(())
    }

    /// Flushes and returns the underlying writer.
    pub fn finish(mut self) -> Result<W, PcapWriteError> {
        self.writer.flush()?;
        Ok(self.writer)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::velodyne::PcapReader;

    #[test]
    fn the_reader_reads_what_the_writer_wrote() {
        let mut w = PcapWriter::new(Vec::new(), UdpEndpoints::VELODYNE).unwrap();
        w.write_udp(1_767_225_600_123_456_789, b"first").unwrap();
        w.write_udp(1_767_225_600_124_000_000, &[7u8; 1206])
            .unwrap();
        assert_eq!(w.records(), 2);
        let bytes = w.finish().unwrap();
        let got: Vec<_> = PcapReader::new(&bytes[..])
            .unwrap()
            .map(|r| r.unwrap())
            .collect();
        assert_eq!(got.len(), 2);
        assert_eq!(got[0].payload, b"first");
        assert_eq!((got[0].src_port, got[0].dst_port), (2368, 2368));
        assert_eq!(got[0].timestamp_ns, 1_767_225_600_123_456_000);
        assert_eq!(got[1].payload, vec![7u8; 1206]);
        // The IPv4 header checksums to zero with its checksum field filled in.
        let ip = &bytes[24 + 16 + ETHERNET_HEADER..][..IPV4_HEADER];
        assert_eq!(ipv4_checksum(ip), 0);
        assert_eq!(&ip[16..20], &[255, 255, 255, 255]);
    }
}
