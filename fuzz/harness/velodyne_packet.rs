//! `velodyne_packet`: Velodyne UDP payloads, pcap captures and rotation assembly.

use complex_yolo::velodyne::{
    Calibration, DecodedPacket, Decoder, DecoderConfig, LaserCorrection, PACKET_SIZE, Packet,
    PacketError, PcapReader, RotationAssembler, RotationConfig, SensorType,
};
use std::sync::OnceLock;

/// A plausible HDL-64E calibration with every correction term in use.
fn hdl64e_calibration() -> Calibration {
    let lasers = (0..64)
        .map(|id| {
            let f = id as f64;
            let mut l = LaserCorrection::simple(
                id,
                (f * 0.37).sin() * 0.08,
                (2.0 - f * (26.9 / 63.0)).to_radians(),
            );
            l.dist_correction = 1.2 + 0.005 * f;
            l.dist_correction_x = 1.25 + 0.004 * f;
            l.dist_correction_y = 1.22 + 0.003 * f;
            l.vert_offset_correction = 0.21 - 0.001 * f;
            l.horiz_offset_correction = if id % 2 == 0 { 0.026 } else { -0.026 };
            l.focal_distance = 10.0 + f * 0.1;
            l.focal_slope = 1.2;
            l.min_intensity = f64::from((id % 5) as u8);
            l.max_intensity = 255.0 - f64::from((id % 7) as u8);
            l
        })
        .collect();
    Calibration::new(lasers, 0.002).expect("a valid calibration")
}

fn decoders() -> &'static [Decoder] {
    static DECODERS: OnceLock<Vec<Decoder>> = OnceLock::new();
    DECODERS.get_or_init(|| {
        let mut all: Vec<Decoder> = SensorType::ALL
            .iter()
            .filter(|&&s| s != SensorType::Hdl64e)
            .map(|&s| Decoder::new(s, DecoderConfig::default()).expect("fixed-table decoder"))
            .collect();
        all.push(
            Decoder::with_calibration(
                SensorType::Hdl64e,
                hdl64e_calibration(),
                DecoderConfig::default(),
            )
            .expect("HDL-64E decoder"),
        );
        // A range filter too.
        all.push(
            Decoder::new(
                SensorType::Vlp32c,
                DecoderConfig {
                    min_range_m: 1.0,
                    max_range_m: 60.0,
                },
            )
            .expect("filtered decoder"),
        );
        all
    })
}

fn check_decoded(decoder: &Decoder, d: &DecodedPacket) {
    let sensor = decoder.sensor();
    assert!([12, 6, 3].contains(&d.columns), "{} columns", d.columns);
    assert!(d.first_azimuth < 36_000 && d.last_azimuth < 36_000);
    assert!(
        d.column_step.is_finite() && d.column_step >= 0.0,
        "column step {}",
        d.column_step
    );
    assert!(
        d.points.len() <= 12 * 32,
        "{} points from one packet",
        d.points.len()
    );
    for p in &d.points {
        assert!(
            p.x.is_finite() && p.y.is_finite() && p.z.is_finite() && p.time_us.is_finite(),
            "{sensor}: non-finite point {p:?}"
        );
        assert!(
            (0.0..=1.0).contains(&p.intensity),
            "{sensor}: intensity {} outside 0..=1",
            p.intensity
        );
        assert!(
            (0.0..360.0).contains(&p.azimuth_deg),
            "{sensor}: azimuth {} outside [0, 360) in {p:?}",
            p.azimuth_deg
        );
        assert!(
            usize::from(p.laser) < sensor.num_lasers(),
            "{sensor}: laser {}",
            p.laser
        );
        assert!(
            p.time_us >= f64::from(d.timestamp_us),
            "{sensor}: firing before the packet"
        );
    }
}

/// Decodes one UDP payload with every decoder; returns the decoded packets (per decoder).
fn decode_all(payload: &[u8]) -> Vec<Option<DecodedPacket>> {
    let parsed = Packet::parse(payload);
    if payload.len() != PACKET_SIZE {
        assert_eq!(parsed, Err(PacketError::WrongLength(payload.len())));
    }
    decoders()
        .iter()
        .map(|decoder| {
            let via_bytes = decoder.decode_bytes(payload);
            if let Ok(p) = &parsed {
                let _ = p.product();
                let _ = p.return_mode();
                assert_eq!(
                    via_bytes,
                    decoder.decode(p),
                    "decode_bytes ≠ parse + decode"
                );
            } else {
                assert!(via_bytes.is_err());
            }
            let d = via_bytes.ok()?;
            check_decoded(decoder, &d);
            Some(d)
        })
        .collect()
}

/// Velodyne data: the input as one UDP payload (`Packet::parse`, then every decoder:
/// HDL-32E, VLP-16, VLP-32C, HDL-64E with a full calibration, a range-filtered VLP-32C);
/// and, when it starts with a pcap magic, as a capture (`PcapReader`) whose datagrams
/// go through the decoders and a rotation assembler per decoder, which must neither
/// lose nor invent points.
pub fn velodyne_packet(data: &[u8]) {
    decode_all(data);

    let Ok(reader) = PcapReader::new(std::io::Cursor::new(data)) else {
        return;
    };
    let n = decoders().len();
    let mut assemblers: Vec<RotationAssembler> = (0..n)
        .map(|_| RotationAssembler::new(RotationConfig::default()))
        .collect();
    let mut pushed = vec![0usize; n];
    let mut emitted = vec![0usize; n];
    for item in reader.take(256) {
        let Ok(udp) = item else { break };
        for (i, d) in decode_all(&udp.payload).into_iter().enumerate() {
            if let Some(d) = d {
                pushed[i] += d.points.len();
                if let Some(frame) = assemblers[i].push(d) {
                    emitted[i] += frame.points.len();
                    assert!(frame.packets > 0);
                }
            }
        }
    }
    for (i, a) in assemblers.iter_mut().enumerate() {
        if let Some(frame) = a.finish() {
            emitted[i] += frame.points.len();
        }
        assert_eq!(
            emitted[i], pushed[i],
            "the rotation assembler lost or invented points"
        );
        assert_eq!(a.stats().points, pushed[i] as u64);
    }
}
