//! Live sensors end to end: a real capture replayed over loopback UDP into the served stack
//! of `cyolo serve --sensor` (real engine, shipped model), its rotations checked against
//! decoding the same capture offline and, point by point, against the `velodyne-decoder`
//! reference's output (`VELODYNE_REFERENCE_DIR`, which `make test` makes), the
//! detections, `/v1/sensors`, the metrics, and lost packets; over the fake backend, a
//! sensor that sends nothing (silent, waiting) and zone files the service refuses; and the
//! README's demo: a simulated capture with the demo zones gives moving tracks and zone
//! counts.

mod common;

use common::live::{capture, sensor_server, server_with_sensor, settle};
use common::{Setup, client, json, metrics_text};
use complex_yolo::sensor::SensorState;
use complex_yolo::sensor::replay::Replay;
use complex_yolo::velodyne::{
    Decoder, DecoderConfig, Packet, RotationAssembler, RotationConfig, SensorType,
};
use std::sync::atomic::Ordering;
use std::time::Duration;

/// Point counts of the rotations the live assembler emits for these packets (no
/// `finish`: a live stream's last rotation stays open).
fn offline_rotations(replay: &Replay, skip: impl Fn(usize) -> bool) -> Vec<usize> {
    let decoder = Decoder::new(SensorType::Hdl32e, DecoderConfig::default()).unwrap();
    let mut assembler = RotationAssembler::new(RotationConfig::default());
    let mut counts = Vec::new();
    for (i, (_, payload)) in replay.packets().iter().enumerate() {
        if skip(i) {
            continue;
        }
        let packet = Packet::parse(payload).unwrap();
        if let Some(r) = assembler.push(decoder.decode(&packet).unwrap()) {
            counts.push(r.points.len());
        }
    }
    counts
}

/// The tests of this file one at a time: each runs a server and replays at full pace, and
/// two at once on two cores make the kernel drop datagrams.
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// Waits (at most 5 s) until the sensor has read `n` datagrams; how many it read.
async fn wait_for_packets(sensor: &SensorState, n: u64) -> u64 {
    for _ in 0..500 {
        if sensor.counters.packets.load(Ordering::Relaxed) >= n {
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    sensor.counters.packets.load(Ordering::Relaxed)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_replayed_capture_is_detected_rotation_by_rotation() {
    let Some(path) = capture() else { return };
    let replay = Replay::from_pcap(&path, 2368).unwrap();
    let expected = offline_rotations(&replay, |_| false);
    assert!(expected.len() >= 4, "{expected:?}");

    let _serial = SERIAL.lock().await;
    let (server, sensor, addr) = server_with_sensor(None).await;
    let socket = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    // A datagram that is not a data packet is counted and changes nothing.
    socket
        .send_to(b"not a velodyne packet", addr)
        .await
        .unwrap();
    // The recorded pace (10 rotations a second): every rotation is answered before the
    // next one is complete, so none is superseded on an idle machine.
    let stats = replay.send(&socket, addr, 1.0, |_| false).await.unwrap();
    assert_eq!(stats.sent as usize, replay.len());
    let received = wait_for_packets(&sensor, replay.len() as u64 + 1).await;
    settle(&sensor).await;

    let status = sensor.status();
    assert_eq!(status.bad_packets, 1);
    assert_eq!(status.refused, 0);
    assert!(status.detected >= 1);
    let latest = sensor.latest().expect("an answered rotation");
    // Loopback UDP may drop a datagram when the two cores are busy (the kernel's receive
    // buffer is capped by net.core.rmem_max): then only the counts that cannot depend
    // on it are checked exactly.
    let dropped = replay.len() as u64 + 1 - received;
    assert!(
        dropped <= 8,
        "the kernel dropped {dropped} of {} datagrams",
        replay.len()
    );
    if dropped == 0 {
        assert_eq!(status.frames as usize, expected.len(), "{status:?}");
        assert_eq!(status.lost_packets, 0);
        assert_eq!(latest.points, expected[latest.sequence as usize]);
    } else {
        eprintln!("note: loopback dropped {dropped} datagrams");
        assert!(status.frames as usize + 1 >= expected.len(), "{status:?}");
        assert!(status.lost_packets >= 1);
    }
    assert!(latest.points_in_region > 1000);
    for d in &latest.detections {
        assert!(d.score.is_finite() && d.box3d.x.is_finite() && d.box3d.l > 0.0);
    }

    let c = client();
    let list: serde_json::Value = c
        .get(server.url("/v1/sensors"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(list["sensors"][0]["name"], "pole");
    assert_eq!(list["sensors"][0]["type"], "hdl-32e");
    assert_eq!(list["sensors"][0]["url"], format!("udp://{addr}"));
    assert_eq!(list["sensors"][0]["frames"], status.frames);
    let resp = c
        .get(server.url("/v1/sensors/pole/detections"))
        .send()
        .await
        .unwrap();
    assert_eq!(resp.status(), 200);
    let frame: serde_json::Value = resp.json().await.unwrap();
    assert_eq!(frame["sequence"], latest.sequence);
    assert_eq!(
        frame["detections"].as_array().unwrap().len(),
        latest.detections.len()
    );
    let missing = c
        .get(server.url("/v1/sensors/nowhere/detections"))
        .send()
        .await
        .unwrap();
    assert_eq!(missing.status(), 404);

    let metrics = metrics_text(&c, &server).await;
    let line = format!(
        "cyolo_frames_total{{outcome=\"ok\",transport=\"udp\"}} {}",
        status.detected
    );
    assert!(metrics.contains(&line), "{line} not in\n{metrics}");
    let line = format!(
        "cyolo_sensor_frames_total{{sensor=\"pole\"}} {}",
        status.frames
    );
    assert!(metrics.contains(&line), "{line} not in\n{metrics}");
    assert!(metrics.contains("cyolo_sensor_bad_packets_total{sensor=\"pole\"} 1"));
    // Every answered rotation is timed around the pipeline too, and its whole path in the
    // server (last packet to subscribers) holds its turn, the pipeline and the tracker.
    let sum = |series: &str| -> f64 {
        let prefix = format!("{series} ");
        metrics
            .lines()
            .find_map(|l| l.strip_prefix(&prefix))
            .unwrap_or_else(|| panic!("{series} not in\n{metrics}"))
            .parse()
            .unwrap()
    };
    let sensor_stage = |what: &str, stage: &str| {
        sum(&format!(
            "cyolo_sensor_stage_duration_seconds_{what}{{stage=\"{stage}\"}}"
        ))
    };
    for stage in ["socket", "slot", "track", "answered"] {
        assert_eq!(
            sensor_stage("count", stage),
            status.detected as f64,
            "{stage}"
        );
    }
    let answered = sensor_stage("sum", "answered");
    let pipeline = sum("cyolo_stage_duration_seconds_sum{stage=\"total\"}");
    assert!(
        pipeline > 0.0 && answered >= pipeline,
        "{answered} < {pipeline}"
    );
    assert!(answered >= sensor_stage("sum", "slot") + sensor_stage("sum", "track"));
    // The slot counts from the kernel's receive time, the socket wait within it.
    assert!(sensor_stage("sum", "slot") >= sensor_stage("sum", "socket"));
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn lost_packets_leave_a_gap_and_frames_keep_coming() {
    let Some(path) = capture() else { return };
    let replay = Replay::from_pcap(&path, 2368).unwrap();
    // Ten packets lost in the second rotation.
    let lost = |i: usize| (250..260).contains(&i);
    let expected = offline_rotations(&replay, lost);
    let _serial = SERIAL.lock().await;
    let (server, sensor, addr) = server_with_sensor(None).await;
    let socket = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let sent = replay.send(&socket, addr, 1.0, lost).await.unwrap().sent;
    let received = wait_for_packets(&sensor, sent).await;
    settle(&sensor).await;
    let status = sensor.status();
    // Datagrams the kernel dropped on a busy machine are lost packets too.
    let dropped = sent - received;
    assert!(
        dropped <= 8,
        "the kernel dropped {dropped} of {sent} datagrams"
    );
    assert!(status.frames as usize + 1 >= expected.len(), "{status:?}");
    assert!(status.lost_packets >= 10, "{status:?}");
    if dropped == 0 {
        assert_eq!(status.frames as usize, expected.len());
        assert_eq!(status.lost_packets, 10, "{status:?}");
        let metrics = server.metrics.render().unwrap();
        assert!(metrics.contains("cyolo_sensor_packets_lost_total{sensor=\"pole\"} 10"));
    }
    assert!(status.detected >= 1);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_burst_faster_than_the_detector_keeps_the_newest_rotation() {
    let Some(path) = capture() else { return };
    let replay = Replay::from_pcap(&path, 2368).unwrap();
    let _serial = SERIAL.lock().await;
    let (server, sensor, addr) = server_with_sensor(None).await;
    let socket = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    // As fast as loopback goes, three times over: rotations come far faster than inference.
    for _ in 0..3 {
        replay.send(&socket, addr, 0.0, |_| false).await.unwrap();
        tokio::time::sleep(Duration::from_millis(30)).await;
    }
    settle(&sensor).await;
    let status = sensor.status();
    // The kernel may drop datagrams of such a burst: count what arrived.
    assert!(status.frames >= 3, "{status:?}");
    assert_eq!(
        status.detected + status.superseded + status.refused,
        status.frames
    );
    assert_eq!(status.refused, 0);
    // The last rotation assembled is the one answered last: the newest won.
    let latest = sensor.latest().unwrap();
    assert_eq!(latest.sequence + 1, status.frames);
    server.stop().await;
}

/// The reference decoder's rotations of [`common::live::CAPTURE`]: points per rotation and
/// every point's `[x, y, z]` (see `scripts/velodyne_reference.py`), when
/// `VELODYNE_REFERENCE_DIR` names its output.
fn reference_rotations() -> Option<(Vec<usize>, Vec<[f32; 3]>)> {
    let Some(dir) = std::env::var_os("VELODYNE_REFERENCE_DIR") else {
        common::input::missing(
            "the reference decoder's output (VELODYNE_REFERENCE_DIR)",
            "run `make velodyne-ref` (scripts/velodyne-reference.sh) and set \
             VELODYNE_REFERENCE_DIR to its output, as `make unit` does",
        );
        return None;
    };
    let dir = std::path::Path::new(&dir).join("hdl32_example");
    let index = std::fs::read_to_string(dir.join("rotations.csv")).unwrap();
    let counts = index
        .lines()
        .skip(1)
        .filter_map(|l| l.split(',').nth(1)?.parse().ok())
        .collect();
    // Eight f32 a point: x, y, z, intensity, time, column, ring, return type.
    let raw = std::fs::read(dir.join("points.f32")).unwrap();
    let f = |c: &[u8], i: usize| f32::from_le_bytes(c[4 * i..4 * i + 4].try_into().unwrap());
    let points = raw
        .chunks_exact(32)
        .map(|c| [f(c, 0), f(c, 1), f(c, 2)])
        .collect();
    Some((counts, points))
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn served_rotations_match_the_reference_decoder_point_by_point() {
    let Some(path) = capture() else { return };
    let Some((ref_counts, ref_points)) = reference_rotations() else {
        return;
    };
    let starts: Vec<usize> = ref_counts
        .iter()
        .scan(0, |at, &n| {
            let start = *at;
            *at += n;
            Some(start)
        })
        .collect();
    let replay = Replay::from_pcap(&path, 2368).unwrap();
    let _serial = SERIAL.lock().await;
    let (server, sensor, addr) = server_with_sensor(None).await;
    let mut frames = sensor.subscribe();
    let socket = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    replay.send(&socket, addr, 1.0, |_| false).await.unwrap();
    let received = wait_for_packets(&sensor, replay.len() as u64).await;
    settle(&sensor).await;
    let dropped = replay.len() as u64 - received;
    // Every rotation the server answered, as its subscribers get it: its point count and
    // its cloud (every `stride`-th point, in the detector's frame; the pose is identity)
    // against the reference's same rotation.
    let mut compared = 0;
    let mut max_err = 0f32;
    while let Ok(frame) = frames.try_recv() {
        if frame.gaps > 0 {
            // A datagram the kernel dropped under load: not the reference's rotation.
            assert!(
                dropped > 0,
                "a gap with no datagram lost: {}",
                frame.sequence
            );
            continue;
        }
        let seq = frame.sequence as usize;
        assert!(
            seq < ref_counts.len(),
            "rotation {seq} beyond the reference's"
        );
        if dropped > 0 && frame.points != ref_counts[seq] {
            continue;
        }
        assert_eq!(frame.points, ref_counts[seq], "points of rotation {seq}");
        let stride = frame.points.div_ceil(frame.cloud.len().max(1)).max(1);
        assert_eq!(frame.cloud.len(), frame.points.div_ceil(stride));
        for (k, p) in frame.cloud.iter().enumerate() {
            let r = ref_points[starts[seq] + k * stride];
            let err =
                ((p[0] - r[0]).powi(2) + (p[1] - r[1]).powi(2) + (p[2] - r[2]).powi(2)).sqrt();
            assert!(
                err <= 0.01,
                "rotation {seq} point {}: {p:?} vs {r:?}",
                k * stride
            );
            max_err = max_err.max(err);
        }
        compared += 1;
    }
    // The live stream's last rotation stays open; on an idle machine every other one is
    // answered (a busy one may supersede a few).
    let answered = sensor.status().detected as usize;
    assert!(compared >= 1 && compared + 2 >= answered.min(ref_counts.len() - 1) / 2);
    eprintln!(
        "{compared} served rotations equal the reference's (max error {:.2} mm, {dropped} datagrams dropped)",
        max_err * 1000.0
    );
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_silent_sensor_is_reported_and_answers_a_waiting_frame() {
    let dir = tempfile::tempdir().unwrap();
    let zones = dir.path().join("zones.yaml");
    std::fs::write(
        &zones,
        "zones:\n  - name: area\n    polygon: [[5, -5], [15, -5], [15, 5], [5, 5]]\n  \
         - name: gate\n    sensor: pole\n    line: [[20, -10], [20, 10]]\n    classes: [Car]\n",
    )
    .unwrap();
    let setup = Setup {
        sensor_silent_after: Some(Duration::from_millis(400)),
        ..Setup::fake()
    };
    let (server, sensor, addr) = sensor_server(setup, Some(zones)).await;
    let c = client();
    // Before any rotation: 200 and an empty frame marked `waiting`, its zones at 0.
    let r = c
        .get(server.url("/v1/sensors/pole/detections"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let v = json(r).await;
    assert_eq!(v["status"], "waiting", "{v}");
    assert_eq!(v["sensor"], "pole");
    assert_eq!(v["points"], 0);
    assert!(v["detections"].as_array().unwrap().is_empty());
    assert!(v["tracks"].as_array().unwrap().is_empty());
    assert_eq!(v["zones"][0]["name"], "area");
    assert_eq!(v["zones"][0]["counts"]["Cyclist"]["in"], 0);
    assert_eq!(v["zones"][0]["counts"]["Cyclist"]["dwell_s_total"], 0.0);
    assert!(
        v["zones"][1]["counts"]["Car"]
            .get("dwell_s_total")
            .is_none()
    );
    // An unknown sensor is still 404.
    let r = c
        .get(server.url("/v1/sensors/nowhere/detections"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 404);
    // Every zone's series exist at 0 from the start, for every class it counts.
    let m = metrics_text(&c, &server).await;
    for want in [
        "cyolo_zone_crossings_total{class=\"Pedestrian\",direction=\"in\",sensor=\"pole\",zone=\"area\"} 0",
        "cyolo_zone_crossings_total{class=\"Cyclist\",direction=\"out\",sensor=\"pole\",zone=\"area\"} 0",
        "cyolo_zone_occupancy{class=\"Car\",sensor=\"pole\",zone=\"area\"} 0",
        "cyolo_zone_crossings_total{class=\"Car\",direction=\"in\",sensor=\"pole\",zone=\"gate\"} 0",
    ] {
        assert!(m.contains(want), "missing {want} in\n{m}");
    }
    assert!(
        !m.contains("class=\"Pedestrian\",direction=\"in\",sensor=\"pole\",zone=\"gate\""),
        "the gate counts cars only"
    );
    // No packet past the threshold: silent in /v1/sensors, /readyz (still 200), metrics.
    tokio::time::sleep(Duration::from_millis(600)).await;
    let list = json(c.get(server.url("/v1/sensors")).send().await.unwrap()).await;
    assert_eq!(list["sensors"][0]["reception"], "silent", "{list}");
    assert!(list["sensors"][0]["since_last_packet_s"].is_null());
    assert_eq!(list["sensors"][0]["silent_after_s"], 0.4);
    let r = c.get(server.url("/readyz")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let ready = json(r).await;
    assert_eq!(ready["status"], "ready");
    assert_eq!(ready["sensors"]["pole"], "silent", "{ready}");
    let m = metrics_text(&c, &server).await;
    assert!(m.contains("cyolo_sensor_silent{sensor=\"pole\"} 1"), "{m}");
    // A datagram (even one that is not a data packet) ends the silence.
    let socket = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    socket.send_to(&[0u8; 64], addr).await.unwrap();
    for _ in 0..100 {
        if sensor.counters.packets.load(Ordering::Relaxed) > 0 {
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let list = json(c.get(server.url("/v1/sensors")).send().await.unwrap()).await;
    assert_eq!(list["sensors"][0]["reception"], "receiving", "{list}");
    assert!(list["sensors"][0]["since_last_packet_s"].as_f64().unwrap() < 0.4);
    let m = metrics_text(&c, &server).await;
    assert!(m.contains("cyolo_sensor_silent{sensor=\"pole\"} 0"), "{m}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_zone_file_that_would_count_nothing_is_refused_at_start() {
    use complex_yolo::engine::WorkerBackend;
    use complex_yolo::service::{Service, ServiceConfig};
    let dir = tempfile::tempdir().unwrap();
    let zones = dir.path().join("zones.yaml");
    for (yaml, want) in [
        (
            "zones:\n  - name: stop\n    line: [[5, -5], [5, 5]]\n    classes: [car]\n",
            "zone \"stop\": unknown class \"car\" (did you mean \"Car\"?)",
        ),
        (
            "zones:\n  - name: walk\n    line: [[5, -5], [5, 5]]\n    classes: [Pedestrain]\n",
            "zone \"walk\": unknown class \"Pedestrain\" (did you mean \"Pedestrian\"?)",
        ),
        (
            "zones:\n  - name: gate\n    sensor: pol\n    line: [[5, -5], [5, 5]]\n",
            "zone \"gate\": sensor \"pol\" is not configured (did you mean \"pole\"?)",
        ),
    ] {
        std::fs::write(&zones, yaml).unwrap();
        let config = ServiceConfig {
            sensors: vec!["pole=udp://127.0.0.1:0,type=hdl-32e".parse().unwrap()],
            zones: Some(zones.clone()),
            ..ServiceConfig::default()
        };
        let backend = Setup::fake().fake.unwrap();
        let e = Service::from_backends(vec![Box::new(backend) as WorkerBackend], config)
            .unwrap_err()
            .to_string();
        assert!(e.contains(want), "{e}");
    }
}

/// The README's demo end to end: a simulated HDL-32E capture (`cyolo synth --sequence
/// --pcap`, the demo's seed, 4 s of traffic) replayed at its pace into the served stack
/// (real engine, shipped model) with the shipped demo zones: moving tracks with speeds,
/// zone counts and their Prometheus series above 0, no lost packets, also when the
/// capture is replayed again from its start (`cyolo replay --loop`).
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_simulated_demo_capture_gives_tracks_speeds_and_zone_counts() {
    let dir = tempfile::tempdir().unwrap();
    let pcap = dir.path().join("demo.pcap");
    let cfg = common::published::demo_sequence();
    let report = complex_yolo::synth::write_capture(&cfg, 0, &pcap).unwrap();
    assert_eq!(report.frames, 40);
    let mut replay = Replay::from_pcap(&pcap, 2368).unwrap();
    assert_eq!(replay.len() as u64, report.packets);
    // Not whole turns: the loop jumps back by a third of a turn.
    replay.truncate(replay.len() - 60);
    let zones = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/zones-demo.yaml");

    let _serial = SERIAL.lock().await;
    let (server, sensor, addr) = server_with_sensor(Some(zones)).await;
    let socket = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let sending = {
        let replay = replay.clone();
        tokio::spawn(async move {
            // Twice, as `--loop` does: the jump back to the start is no packet loss.
            for _ in 0..2 {
                replay.send(&socket, addr, 1.0, |_| false).await.unwrap();
            }
        })
    };
    // Every answered rotation's moving tracks, by id: the fastest speed seen.
    let mut moving = std::collections::BTreeMap::<u64, f32>::new();
    let mut seen = u64::MAX;
    while !sending.is_finished() {
        if let Some(f) = sensor.latest()
            && f.sequence != seen
        {
            seen = f.sequence;
            for t in f.tracks.iter().filter(|t| t.speed() > 2.0) {
                let v = moving.entry(t.track_id).or_default();
                *v = v.max(t.speed());
            }
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    sending.await.unwrap();
    let sent = 2 * replay.len() as u64;
    let dropped = sent - wait_for_packets(&sensor, sent).await;
    settle(&sensor).await;
    let status = sensor.status();
    // Only what loopback dropped on a busy machine is lost (none on an idle one).
    assert!(
        status.lost_packets <= dropped,
        "{dropped} dropped: {status:?}"
    );
    assert!(status.frames >= 70, "{status:?}");
    // Cars at 30-60 km/h: tracked at town speeds, not standing and not flying.
    assert!(moving.len() >= 2, "moving tracks: {moving:?}");
    assert!(
        moving.values().any(|v| (5.0..25.0).contains(v)),
        "speeds: {moving:?}"
    );
    let latest = sensor.latest().expect("an answered rotation");
    let count = |zone: &str| -> u64 {
        let z = latest.zones.iter().find(|z| z.name == zone).expect(zone);
        z.counts.values().map(|c| c.inward + c.outward).sum()
    };
    assert!(count("street-line") > 0, "{:?}", latest.zones);
    assert!(count("near-lanes") > 0, "{:?}", latest.zones);

    let c = client();
    let frame = json(
        c.get(server.url("/v1/sensors/pole/detections"))
            .send()
            .await
            .unwrap(),
    )
    .await;
    assert!(!frame["tracks"].as_array().unwrap().is_empty(), "{frame}");
    let metrics = metrics_text(&c, &server).await;
    let crossed: f64 = metrics
        .lines()
        .filter(|l| l.starts_with("cyolo_zone_crossings_total{") && l.contains("sensor=\"pole\""))
        .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
        .sum();
    assert!(crossed > 0.0, "{metrics}");
    let line = format!(
        "cyolo_sensor_packets_lost_total{{sensor=\"pole\"}} {}",
        status.lost_packets
    );
    assert!(metrics.contains(&line), "{line} not in\n{metrics}");
    server.stop().await;
}
