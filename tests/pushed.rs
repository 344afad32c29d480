//! One track state per sensor, whatever carried its frames (issue 24 item 1), over the fake
//! backend: a simulated HDL-32E capture of one car driving across a counting line is
//! replayed over UDP into sensor `u`, and the very rotations it decodes to (decoded here
//! by the library's decoder and assembler, as the server does) are pushed over gRPC
//! `DetectStream` with `sensor_id` and `time_s` into sensor `g`, and over HTTP with
//! `x-sensor-id` and `x-capture-time` into sensor `h`. The three sensors give the same
//! tracks (IDs, classes, positions: exactly between gRPC and HTTP, whose capture times are
//! the same; within a few centimetres for UDP, whose capture time is the arrival of each
//! rotation's last packet) and the same zone events. A gRPC `Subscribe` client of `h`
//! sees every frame pushed over HTTP. A stale frame, an unknown sensor and a capture time
//! far ahead are refused and change nothing. One sensor fed over HTTP and gRPC in turn
//! tracks as one fed over HTTP alone.

mod common;

use common::live::settle;
use common::{Server, Setup, client, expect_error, json};
use complex_yolo::grpc::pb;
use complex_yolo::pointcloud::{Point, to_bytes};
use complex_yolo::sensor::ingest::to_point;
use complex_yolo::sensor::replay::Replay;
use complex_yolo::sensor::{SensorFrame, SensorSpec, SensorState};
use complex_yolo::velodyne::{
    Decoder, DecoderConfig, Echo, FIRINGS_PER_PACKET, Packet, PacketEncoder, PcapReader,
    PcapWriter, RotationAssembler, SensorType, UdpEndpoints,
};
use futures_util::StreamExt;
use std::path::Path;
use std::sync::Arc;
use std::time::{Duration, SystemTime};

/// Rotations (10 Hz) of the capture.
const ROTATIONS: usize = 30;
/// The car drives along +y at this speed (m/s), at x = 15 m, from y = -4.5 m.
const SPEED: f64 = 3.0;

/// The car's box at `t` seconds: `[min, max]` corners.
fn car_at(t: f64) -> ([f64; 3], [f64; 3]) {
    let y = -4.5 + SPEED * t;
    ([14.1, y - 2.1, -1.73], [15.9, y + 2.1, -0.3])
}

/// Range along the unit ray `d` from the origin to the box, if it meets it.
fn hit((lo, hi): ([f64; 3], [f64; 3]), d: [f64; 3]) -> Option<f64> {
    let (mut near, mut far) = (0.0_f64, f64::INFINITY);
    for i in 0..3 {
        if d[i].abs() < 1e-12 {
            if lo[i] > 0.0 || hi[i] < 0.0 {
                return None;
            }
            continue;
        }
        let (a, b) = (lo[i] / d[i], hi[i] / d[i]);
        near = near.max(a.min(b));
        far = far.min(a.max(b));
    }
    (near <= far && near > 0.0).then_some(near)
}

/// Writes the capture (one car, nothing else, from a level HDL-32E at the origin) to
/// `path`, starting at `start_ns` (Unix ns).
fn write_capture(path: &Path, start_ns: u64) {
    let enc = PacketEncoder::new(SensorType::Hdl32e, 10.0, 180.0, start_ns).unwrap();
    let packets = (ROTATIONS as u64 * 100_000_000) / enc.packet_period_ns() + 8;
    let file = std::fs::File::create(path).unwrap();
    let mut w = PcapWriter::new(std::io::BufWriter::new(file), UdpEndpoints::VELODYNE).unwrap();
    for k in 0..packets {
        let car = car_at(enc.packet_start_ns(k) as f64 / 1e9);
        let echoes: Vec<Option<Echo>> = enc
            .firings(k)
            .iter()
            .map(|f| {
                let (az, el) = (
                    f.azimuth_deg.to_radians(),
                    f64::from(f.elevation_deg).to_radians(),
                );
                let d = [el.cos() * az.cos(), -el.cos() * az.sin(), el.sin()];
                hit(car, d).map(|r| Echo {
                    range_m: r as f32,
                    intensity: 120,
                })
            })
            .collect();
        assert_eq!(echoes.len(), FIRINGS_PER_PACKET);
        let payload = enc.encode(k, &echoes).unwrap();
        w.write_udp(enc.send_time_unix_ns(k), &payload).unwrap();
    }
    w.finish().unwrap();
}

/// The rotations a sensor of `spec` assembles from the capture: each one's capture time
/// (the record time of the packet that completed it, Unix s) and points as frame bytes.
fn rotations(path: &Path, spec: &SensorSpec) -> Vec<(f64, Vec<u8>)> {
    let decoder = Decoder::new(SensorType::Hdl32e, DecoderConfig::default()).unwrap();
    let mut assembler = RotationAssembler::new(spec.rotation());
    let mut out = Vec::new();
    for udp in PcapReader::open(path).unwrap() {
        let udp = udp.unwrap();
        let packet = Packet::parse(&udp.payload).unwrap();
        if let Some(r) = assembler.push(decoder.decode(&packet).unwrap()) {
            let points: Vec<Point> = r.points.iter().map(to_point).collect();
            out.push((udp.timestamp_ns as f64 / 1e9, to_bytes(&points)));
        }
    }
    out
}

/// Reads `n` answers of `sensor` from now on (its broadcast, as every subscriber does).
fn collect(sensor: &SensorState, n: usize) -> tokio::task::JoinHandle<Vec<Arc<SensorFrame>>> {
    let mut rx = sensor.subscribe();
    tokio::spawn(async move {
        let mut got = Vec::new();
        while got.len() < n {
            match tokio::time::timeout(Duration::from_secs(60), rx.recv()).await {
                Ok(Ok(f)) => got.push(f),
                other => panic!("after {} answers: {other:?}", got.len()),
            }
        }
        got
    })
}

/// A frame's tracks (ID, class, x, y) and zone events (zone, kind, direction, track, class).
type Seen = (Vec<(u64, String, f32, f32)>, Vec<String>);

fn seen(f: &SensorFrame) -> Seen {
    let tracks = f
        .tracks
        .iter()
        .map(|t| {
            let b = &t.object;
            (t.track_id, b.class.clone(), b.box3d.x, b.box3d.y)
        })
        .collect();
    let events = f
        .zone_events
        .iter()
        .map(|e| {
            let v = serde_json::to_value(e).unwrap();
            format!(
                "{} {} {} {} {}",
                e.zone, v["kind"], e.direction, e.track_id, e.class
            )
        })
        .collect();
    (tracks, events)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_same_frames_over_udp_grpc_and_http_give_the_same_tracks_and_zone_events() {
    let dir = tempfile::tempdir().unwrap();
    let zones = dir.path().join("zones.yaml");
    std::fs::write(
        &zones,
        "zones:\n  - name: middle\n    line: [[10, 0], [20, 0]]\n",
    )
    .unwrap();
    // An hour ago, on the hour: pushed capture times lie in the past.
    let now_s = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .unwrap()
        .as_secs();
    let start_ns = (now_s / 3600 - 1) * 3600 * 1_000_000_000;
    let pcap = dir.path().join("car.pcap");
    write_capture(&pcap, start_ns);
    let specs: Vec<SensorSpec> = ["u", "g", "h"]
        .iter()
        .map(|n| {
            format!("{n}=udp://127.0.0.1:0,type=hdl-32e")
                .parse()
                .unwrap()
        })
        .collect();
    let frames = rotations(&pcap, &specs[0]);
    assert!(frames.len() >= ROTATIONS - 1, "{} rotations", frames.len());
    let n = frames.len();

    let server = Server::start(Setup {
        sensors: specs,
        zones: Some(zones),
        ..Setup::fake()
    })
    .await;
    let [u, g, h] = ["u", "g", "h"].map(|s| server.sensors.get(s).unwrap().clone());
    let mut addr = None;
    for _ in 0..200 {
        addr = u.bound();
        if addr.is_some() && g.bound().is_some() && h.bound().is_some() {
            break;
        }
        tokio::time::sleep(Duration::from_millis(10)).await;
    }
    let addr = addr.expect("the sensors are bound");

    // UDP: the capture at its recorded pace.
    let from_udp = collect(&u, n);
    let replay = Replay::from_pcap(&pcap, 0).unwrap();
    let socket = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    replay.send(&socket, addr, 1.0, |_| false).await.unwrap();
    let from_udp = from_udp.await.unwrap();
    settle(&u).await;
    let c = &u.counters;
    assert_eq!(c.superseded.load(std::sync::atomic::Ordering::Relaxed), 0);

    // gRPC: one stream of sensor g's frames with their capture times.
    let from_grpc = collect(&g, n);
    let mut grpc =
        pb::detector_client::DetectorClient::connect(format!("http://{}", server.grpc_addr))
            .await
            .unwrap();
    let times: Vec<String> = frames.iter().map(|(t, _)| format!("{t:.6}")).collect();
    let requests: Vec<pb::DetectRequest> = frames
        .iter()
        .zip(&times)
        .enumerate()
        .map(|(k, ((_, body), t))| pb::DetectRequest {
            points: body.clone().into(),
            frame_id: format!("f{k}"),
            sensor_id: "g".into(),
            time_s: Some(t.parse().unwrap()),
            ..Default::default()
        })
        .collect();
    let mut answers = grpc
        .detect_stream(tokio_stream::iter(requests))
        .await
        .unwrap()
        .into_inner();
    let mut grpc_answers = Vec::new();
    while let Some(r) = answers.next().await {
        grpc_answers.push(r.unwrap());
    }
    let from_grpc = from_grpc.await.unwrap();

    // HTTP: each frame to sensor h, with a real gRPC subscriber of h listening.
    let mut sub = grpc
        .subscribe(pb::SubscribeRequest { sensor: "h".into() })
        .await
        .unwrap()
        .into_inner();
    let subscriber = tokio::spawn(async move {
        let mut got = Vec::new();
        while let Some(f) = sub.next().await {
            got.push(f.unwrap());
        }
        got
    });
    tokio::time::sleep(Duration::from_millis(200)).await;
    let from_http = collect(&h, n);
    let http = client();
    let mut http_answers = Vec::new();
    for ((_, body), t) in frames.iter().zip(&times) {
        let r = http
            .post(server.url("/v1/detect"))
            .header("content-type", "application/octet-stream")
            .header("x-sensor-id", "h")
            .header("x-capture-time", t)
            .body(body.clone())
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200);
        http_answers.push(json(r).await);
    }
    let from_http = from_http.await.unwrap();

    // The same tracks and zone events, frame by frame.
    let [su, sg, sh] =
        [&from_udp, &from_grpc, &from_http].map(|f| f.iter().map(|f| seen(f)).collect::<Vec<_>>());
    assert_eq!(sg, sh, "gRPC and HTTP frames of the same capture times");
    assert!(sh.iter().any(|(t, _)| !t.is_empty()), "no track confirmed");
    let events: Vec<&String> = sh.iter().flat_map(|(_, e)| e).collect();
    assert_eq!(events.len(), 1, "one crossing of the line: {events:?}");
    for (k, (a, b)) in su.iter().zip(&sh).enumerate() {
        assert_eq!(a.1, b.1, "zone events of rotation {k}");
        let ids = |s: &Seen| s.0.iter().map(|t| (t.0, t.1.clone())).collect::<Vec<_>>();
        assert_eq!(ids(a), ids(b), "tracks of rotation {k}");
        for (x, y) in a.0.iter().zip(&b.0) {
            let d = (x.2 - y.2).hypot(x.3 - y.3);
            assert!(d < 0.1, "rotation {k}: track {} {d} m apart", x.0);
        }
    }
    for f in [&from_udp, &from_grpc, &from_http] {
        let seq: Vec<u64> = f.iter().map(|f| f.sequence).collect();
        assert_eq!(seq, (0..n as u64).collect::<Vec<_>>());
    }
    // Pushed frames keep their capture time; a UDP rotation's is its arrival.
    let first_ms = (frames[0].0 * 1000.0) as u64;
    assert_eq!(from_http[0].received_unix_ms, first_ms);
    assert!(from_udp[0].received_unix_ms >= now_s * 1000);
    // Every frame names the instance epoch that makes its track IDs unique across restarts.
    let epoch = complex_yolo::sensor::shard::instance_epoch();
    for f in from_udp.iter().chain(&from_grpc).chain(&from_http) {
        assert_eq!(f.instance_epoch_unix_ms, epoch);
    }

    // The answers carry the sensor's tracks and zones.
    for (k, (r, f)) in grpc_answers.iter().zip(&from_grpc).enumerate() {
        assert!(r.error.is_none(), "{r:?}");
        assert_eq!(r.sensor_sequence, Some(f.sequence));
        let ids: Vec<u64> = r.tracks.iter().map(|t| t.track_id).collect();
        assert_eq!(
            ids,
            f.tracks.iter().map(|t| t.track_id).collect::<Vec<_>>(),
            "{k}"
        );
        assert_eq!(r.zone_events.len(), f.zone_events.len());
        assert_eq!(r.zones.len(), 1);
    }
    for (a, f) in http_answers.iter().zip(&from_http) {
        assert_eq!(a["sensor_sequence"], f.sequence);
        assert_eq!(a["sensor_id"], "h");
        let ids: Vec<u64> = a["tracks"]
            .as_array()
            .unwrap()
            .iter()
            .map(|t| t["track_id"].as_u64().unwrap())
            .collect();
        assert_eq!(ids, f.tracks.iter().map(|t| t.track_id).collect::<Vec<_>>());
        assert_eq!(
            a["zone_events"].as_array().unwrap().len(),
            f.zone_events.len()
        );
        assert!(a["detections"].is_array() && a["zones"].is_array());
    }

    // Refusals change nothing: a stale frame, an unknown sensor, a time far ahead.
    let post = |sensor: &str, t: String| {
        http.post(server.url("/v1/detect"))
            .header("content-type", "application/octet-stream")
            .header("x-sensor-id", sensor)
            .header("x-capture-time", t)
            .body(frames[0].1.clone())
            .send()
    };
    let stale = post("h", times[n - 1].clone()).await.unwrap();
    let v = expect_error(stale, 409, "stale_frame").await;
    assert!(
        v["error"].as_str().unwrap().contains("capture order"),
        "{v}"
    );
    let unknown = post("nope", times[0].clone()).await.unwrap();
    let v = expect_error(unknown, 404, "unknown_sensor").await;
    assert!(v["error"].as_str().unwrap().contains("u, g, h"), "{v}");
    let ahead = post("h", format!("{}", now_s + 3600)).await.unwrap();
    expect_error(ahead, 400, "bad_request").await;
    let unary = grpc
        .detect(pb::DetectRequest {
            points: frames[0].1.clone().into(),
            sensor_id: "g".into(),
            time_s: Some(frames[0].0),
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(unary.code(), tonic::Code::Aborted, "{unary:?}");
    assert_eq!(h.latest().unwrap().sequence, n as u64 - 1);
    assert_eq!(g.latest().unwrap().sequence, n as u64 - 1);
    // Without a capture time, x-sensor-id is only echoed: an untracked answer.
    let plain = http
        .post(server.url("/v1/detect"))
        .header("content-type", "application/octet-stream")
        .header("x-sensor-id", "h")
        .body(frames[0].1.clone())
        .send()
        .await
        .unwrap();
    let v = json(plain).await;
    assert_eq!(v["sensor_id"], "h");
    assert!(
        v.get("tracks").is_none() && v.get("sensor_sequence").is_none(),
        "{v}"
    );

    server.stop().await;
    let subscribed = subscriber.await.unwrap();
    let seq: Vec<u64> = subscribed.iter().map(|f| f.sequence).collect();
    assert_eq!(
        seq,
        (0..n as u64).collect::<Vec<_>>(),
        "the subscriber of h"
    );
    for (s, f) in subscribed.iter().zip(&from_http) {
        let ids: Vec<u64> = s.tracks.iter().map(|t| t.track_id).collect();
        assert_eq!(ids, f.tracks.iter().map(|t| t.track_id).collect::<Vec<_>>());
        assert_eq!(s.zone_events.len(), f.zone_events.len());
        assert_eq!(s.instance_epoch_unix_ms, Some(f.instance_epoch_unix_ms));
    }
}

/// One sensor fed by two transports at once, frame by frame (HTTP, then gRPC `Detect`,
/// then HTTP, …), has one tracker: the same tracks and zone events as a sensor fed the
/// same frames over HTTP alone, IDs continuing across the transports.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_sensor_fed_over_http_and_grpc_in_turn_has_one_track_state() {
    let dir = tempfile::tempdir().unwrap();
    let zones = dir.path().join("zones.yaml");
    std::fs::write(
        &zones,
        "zones:\n  - name: middle\n    line: [[10, 0], [20, 0]]\n",
    )
    .unwrap();
    let now_s = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .unwrap()
        .as_secs();
    let pcap = dir.path().join("car.pcap");
    write_capture(&pcap, (now_s / 3600 - 1) * 3600 * 1_000_000_000);
    let specs: Vec<SensorSpec> = ["m", "h"]
        .iter()
        .map(|n| {
            format!("{n}=udp://127.0.0.1:0,type=hdl-32e")
                .parse()
                .unwrap()
        })
        .collect();
    let frames = rotations(&pcap, &specs[0]);
    let n = frames.len();
    let server = Server::start(Setup {
        sensors: specs,
        zones: Some(zones),
        ..Setup::fake()
    })
    .await;
    let [m, h] = ["m", "h"].map(|s| server.sensors.get(s).unwrap().clone());
    let (from_m, from_h) = (collect(&m, n), collect(&h, n));
    let http = client();
    let mut grpc =
        pb::detector_client::DetectorClient::connect(format!("http://{}", server.grpc_addr))
            .await
            .unwrap();
    let post = |sensor: &'static str, body: Vec<u8>, t: f64| {
        http.post(server.url("/v1/detect"))
            .header("content-type", "application/octet-stream")
            .header("x-sensor-id", sensor)
            .header("x-capture-time", format!("{t:.6}"))
            .body(body)
            .send()
    };
    for (k, (t, body)) in frames.iter().enumerate() {
        let t: f64 = format!("{t:.6}").parse().unwrap();
        assert_eq!(post("h", body.clone(), t).await.unwrap().status(), 200);
        if k % 2 == 0 {
            assert_eq!(post("m", body.clone(), t).await.unwrap().status(), 200);
        } else {
            let r = grpc
                .detect(pb::DetectRequest {
                    points: body.clone().into(),
                    sensor_id: "m".into(),
                    time_s: Some(t),
                    ..Default::default()
                })
                .await
                .unwrap()
                .into_inner();
            assert_eq!(r.sensor_sequence, Some(k as u64));
        }
    }
    let (from_m, from_h) = (from_m.await.unwrap(), from_h.await.unwrap());
    let [sm, sh] = [&from_m, &from_h].map(|f| f.iter().map(|f| seen(f)).collect::<Vec<_>>());
    assert_eq!(sm, sh);
    assert!(sm.iter().any(|(_, e)| !e.is_empty()), "no zone event");
    let ids: std::collections::BTreeSet<u64> =
        sm.iter().flat_map(|(t, _)| t.iter().map(|t| t.0)).collect();
    assert_eq!(ids.len(), 1, "one car, one track: {ids:?}");
    server.stop().await;
}
