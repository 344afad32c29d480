//! Helpers shared by the Velodyne tests: locating the captures and decoding them.

#![allow(dead_code)]

use std::path::PathBuf;

use complex_yolo::velodyne::{
    DecodedPacket, Decoder, DecoderConfig, Packet, PcapReader, Rotation, RotationAssembler,
    RotationConfig, RotationStats, SensorType,
};

/// UDP port of Velodyne data packets.
pub const DATA_PORT: u16 = 2368;

/// The directory with the real captures: `$VELODYNE_DATA_DIR`, else `shared/data/velodyne`
/// next to or above the crate. `None` when absent, which fails under CI
/// ([`crate::input::missing`]).
pub fn data_dir() -> Option<PathBuf> {
    let manifest = PathBuf::from(env!("CARGO_MANIFEST_DIR"));
    let candidates = std::env::var_os("VELODYNE_DATA_DIR")
        .map(|d| vec![PathBuf::from(d)])
        .unwrap_or_else(|| {
            vec![
                manifest.join("shared/data/velodyne"),
                manifest.join("../shared/data/velodyne"),
            ]
        });
    let found = candidates
        .into_iter()
        .find(|d| d.join("SOURCES.md").is_file());
    if found.is_none() {
        crate::input::missing(
            "the Velodyne captures",
            "set VELODYNE_DATA_DIR to the shared captures (../shared/data/velodyne)",
        );
    }
    found
}

/// The data packets (UDP payloads to port 2368) of a capture, in order.
pub fn data_packets(file: &str) -> Option<Vec<Vec<u8>>> {
    let path = data_dir()?.join(file);
    let reader = PcapReader::open(&path).expect("open capture");
    let packets = reader
        .map(|r| r.expect("readable capture"))
        .filter(|p| p.dst_port == DATA_PORT)
        .map(|p| p.payload)
        .collect();
    Some(packets)
}

/// Decodes payloads and assembles frames with the given sensor type and default settings.
pub fn frames_of(payloads: &[Vec<u8>], sensor: SensorType) -> (Vec<Rotation>, RotationStats) {
    let decoder = Decoder::new(sensor, DecoderConfig::default()).expect("decoder");
    let mut assembler = RotationAssembler::new(RotationConfig::default());
    let mut frames = Vec::new();
    for payload in payloads {
        let packet = Packet::parse(payload).expect("valid packet");
        let decoded: DecodedPacket = decoder.decode(&packet).expect("decodable packet");
        frames.extend(assembler.push(decoded));
    }
    frames.extend(assembler.finish());
    (frames, assembler.stats())
}
