//! `sensor::replay` over loopback: a capture replayed to a UDP socket and decoded on
//! arrival gives the same rotations as decoding the file; dropped packets give a gap, not a
//! stall.

use complex_yolo::sensor::replay::Replay;
use complex_yolo::velodyne::SensorType;
use std::net::UdpSocket;
use std::time::Duration;

const CAPTURE: &str = "hdl32_example.pcap";
/// Replay pace. Real time (the capture lasts about half a second) keeps the receiver ahead of
/// the sender even on a busy machine, so loopback drops nothing.
const SPEED: f64 = 1.0;

/// Replays the capture's data packets to a loopback socket, leaving out those `skip` picks,
/// and returns the payloads received, in arrival order.
fn replay_and_receive(skip: impl Fn(usize) -> bool) -> Option<Vec<Vec<u8>>> {
    let path = crate::common::data_dir()?.join(CAPTURE);
    let replay = Replay::from_pcap(&path, crate::common::DATA_PORT).expect("load capture");
    let expected = (0..replay.len()).filter(|&i| !skip(i)).count();

    // The receiver: a blocking socket on its own thread, reading until it has every packet
    // or nothing came for a second.
    let rx = UdpSocket::bind("127.0.0.1:0").expect("bind receiver");
    rx.set_read_timeout(Some(Duration::from_secs(1))).unwrap();
    let to = rx.local_addr().unwrap();
    let receiver = std::thread::spawn(move || {
        let mut got = Vec::new();
        let mut buf = vec![0u8; 65_536];
        while got.len() < expected {
            match rx.recv_from(&mut buf) {
                Ok((n, _)) => got.push(buf[..n].to_vec()),
                Err(_) => break,
            }
        }
        got
    });

    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let stats = rt.block_on(async {
        let tx = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
        replay.send(&tx, to, SPEED, skip).await.expect("send")
    });
    assert_eq!(stats.sent as usize, expected);
    assert_eq!(stats.sent + stats.skipped, replay.len() as u64);
    // Paced: the replay takes about as long as the capture.
    let span = replay.span().as_secs_f64() / SPEED;
    assert!(
        stats.elapsed.as_secs_f64() >= span * 0.95,
        "{stats:?}, span {span}"
    );
    let got = receiver.join().unwrap();
    assert_eq!(got.len(), expected, "loopback lost packets");
    Some(got)
}

#[test]
fn replayed_capture_decodes_like_the_file() {
    let Some(file) = crate::common::data_packets(CAPTURE) else {
        return;
    };
    let Some(received) = replay_and_receive(|_| false) else {
        return;
    };
    assert_eq!(received, file, "same payloads in the same order");
    let (direct, direct_stats) = crate::common::frames_of(&file, SensorType::Hdl32e);
    let (live, live_stats) = crate::common::frames_of(&received, SensorType::Hdl32e);
    assert!(direct.len() >= 3, "{} frames", direct.len());
    assert_eq!(live.len(), direct.len());
    let counts = |frames: &[complex_yolo::velodyne::Rotation]| {
        frames
            .iter()
            .map(|f| (f.points.len(), f.packets, f.complete))
            .collect::<Vec<_>>()
    };
    assert_eq!(counts(&live), counts(&direct));
    assert_eq!(live_stats, direct_stats);
    assert_eq!(live_stats.gaps, 0);
}

#[test]
fn dropped_packets_in_a_replay_give_a_gap_not_a_stall() {
    let Some(file) = crate::common::data_packets(CAPTURE) else {
        return;
    };
    let (full, _) = crate::common::frames_of(&file, SensorType::Hdl32e);
    // Ten consecutive packets in the middle of the second rotation.
    let first = full[0].packets + full[1].packets / 2;
    let dropped = first..first + 10;
    let skip = {
        let dropped = dropped.clone();
        move |i: usize| dropped.contains(&i)
    };
    let Some(received) = replay_and_receive(skip) else {
        return;
    };
    assert_eq!(received.len(), file.len() - 10);
    let (lossy, stats) = crate::common::frames_of(&received, SensorType::Hdl32e);
    assert_eq!(lossy.len(), full.len(), "still one frame per rotation");
    assert_eq!(stats.gaps, 1);
    assert_eq!(
        stats.timeouts, 0,
        "cut at the azimuth, not by the stall timer"
    );
    assert_eq!(lossy[1].gaps, 1, "the gap is in the second rotation");
    assert_eq!(lossy[1].packets, full[1].packets - 10);
    assert!(lossy[1].points.len() < full[1].points.len());
    for (i, (a, b)) in full.iter().zip(&lossy).enumerate() {
        if i != 1 {
            assert_eq!(a.points.len(), b.points.len(), "frame {i}");
            assert_eq!(b.gaps, 0, "frame {i}");
        }
    }
}
