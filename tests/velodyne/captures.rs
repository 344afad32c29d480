//! Tests on the real captures in `shared/data/velodyne` (no reference decoder needed).

use complex_yolo::velodyne::{Packet, ReturnMode, SensorType};

/// (file, product the packets report, data packets in the capture)
const CAPTURES: [(&str, SensorType, usize); 5] = [
    ("hdl32_example.pcap", SensorType::Hdl32e, 876),
    ("velodyne_vlp16.pcap", SensorType::Hdl32e, 84),
    ("velodyne_vlp32.pcap", SensorType::Hdl32e, 91),
    ("velodyne_example.pcap", SensorType::Vlp16, 84),
    (
        "vlp-16-test-90deg-1-50-frames.pcap",
        SensorType::Hdl32e,
        1902,
    ),
];

#[test]
fn product_byte_detection() {
    for (file, product, count) in CAPTURES {
        let Some(payloads) = crate::common::data_packets(file) else {
            return;
        };
        assert_eq!(payloads.len(), count, "{file}");
        for payload in &payloads {
            let packet = Packet::parse(payload).expect("valid packet");
            assert_eq!(packet.product(), Some(product), "{file}");
            assert_eq!(packet.return_mode(), ReturnMode::Strongest, "{file}");
        }
    }
}

#[test]
fn every_capture_decodes_into_rotations() {
    for (file, product, _) in CAPTURES {
        let Some(payloads) = crate::common::data_packets(file) else {
            return;
        };
        let (frames, stats) = crate::common::frames_of(&payloads, product);
        assert!(!frames.is_empty(), "{file}");
        assert_eq!(stats.packets as usize, payloads.len(), "{file}");
        let points: usize = frames.iter().map(|f| f.points.len()).sum();
        assert_eq!(points as u64, stats.points, "{file}");
        assert_eq!(stats.gaps, 0, "{file} has no lost packets");
        for f in &frames {
            for p in &f.points {
                assert!(p.x.is_finite() && p.y.is_finite() && p.z.is_finite());
                assert!((0.0..=1.0).contains(&p.intensity));
                assert!((0.0..360.0).contains(&p.azimuth_deg), "{p:?}");
            }
        }
        eprintln!(
            "{file}: {} frames, points per frame {:?}",
            frames.len(),
            frames.iter().map(|f| f.points.len()).collect::<Vec<_>>()
        );
    }
}

#[test]
fn dropped_packets_give_a_gap_not_a_stall() {
    let Some(payloads) = crate::common::data_packets("hdl32_example.pcap") else {
        return;
    };
    let (full, _) = crate::common::frames_of(&payloads, SensorType::Hdl32e);
    // Drop 10 packets in the middle of the capture and the 3 around a cut.
    let cut_packet = full[0].packets + full[1].packets - 1;
    let dropped: Vec<usize> = (400..410).chain(cut_packet - 1..=cut_packet + 1).collect();
    let kept: Vec<Vec<u8>> = payloads
        .iter()
        .enumerate()
        .filter(|(i, _)| !dropped.contains(i))
        .map(|(_, p)| p.clone())
        .collect();
    let (lossy, stats) = crate::common::frames_of(&kept, SensorType::Hdl32e);
    assert_eq!(lossy.len(), full.len(), "still one frame per rotation");
    assert_eq!(stats.gaps, 2);
    let total_full: usize = full.iter().map(|f| f.points.len()).sum();
    let total_lossy: usize = lossy.iter().map(|f| f.points.len()).sum();
    assert!(total_lossy < total_full);
    let with_gap = lossy.iter().filter(|f| f.gaps > 0).count();
    assert_eq!(with_gap, 2);
    for (a, b) in full.iter().zip(&lossy) {
        assert!(b.points.len() <= a.points.len() + 400 * 32);
    }
}

#[test]
fn configured_type_wins_over_product_byte() {
    // The packets say HDL-32E; decoding them as VLP-16 is allowed (the caller logs it).
    let Some(payloads) = crate::common::data_packets("velodyne_vlp16.pcap") else {
        return;
    };
    let (frames, _) = crate::common::frames_of(&payloads, SensorType::Vlp16);
    assert!(frames.iter().all(|f| f.points.iter().all(|p| p.laser < 16)));
}
