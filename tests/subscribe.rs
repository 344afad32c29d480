//! Live subscriptions end to end: a real capture replayed over loopback UDP into the
//! served stack of `cyolo serve --sensor` (real engine, shipped model), read at the same
//! time by a real WebSocket client (`GET /v1/sensors/{name}/stream`) and a real tonic
//! client (`Subscribe`); a subscriber that does not read never slows the sensor; both
//! streams end on shutdown.

mod common;

use common::live::{capture, sensor_server, server_with_sensor, settle};
use common::{Server, Setup};
use complex_yolo::grpc::pb;
use complex_yolo::sensor::SensorState;
use complex_yolo::sensor::replay::Replay;
use futures_util::{SinkExt, StreamExt};
use pb::detector_client::DetectorClient;
use std::sync::atomic::Ordering;
use std::time::Duration;
use tokio_tungstenite::tungstenite::Message;

type Ws =
    tokio_tungstenite::WebSocketStream<tokio_tungstenite::MaybeTlsStream<tokio::net::TcpStream>>;

async fn ws(server: &Server, path: &str) -> Ws {
    let url = format!("ws://{}{path}", server.addr);
    tokio_tungstenite::connect_async(url)
        .await
        .expect("WebSocket opens")
        .0
}

/// The next JSON message of `ws` within 10 s; `None` when it closed.
async fn next_json(ws: &mut Ws) -> Option<serde_json::Value> {
    loop {
        let msg = tokio::time::timeout(Duration::from_secs(10), ws.next())
            .await
            .expect("a message within 10 s")?
            .expect("a WebSocket frame");
        match msg {
            Message::Text(t) => return Some(serde_json::from_str(&t).expect("JSON")),
            Message::Close(_) => return None,
            _ => {}
        }
    }
}

/// The tests of this file one at a time (each replays at full pace over loopback).
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn websocket_and_grpc_subscribers_see_every_answer() {
    let Some(path) = capture() else { return };
    let replay = Replay::from_pcap(&path, 2368).unwrap();
    let _serial = SERIAL.lock().await;
    let (server, sensor, addr) = server_with_sensor(None).await;

    let mut viewer = ws(&server, "/v1/sensors/pole/stream?points=1000").await;
    let mut plain = ws(&server, "/v1/sensors/pole/stream").await;
    let mut grpc = DetectorClient::connect(format!("http://{}", server.grpc_addr))
        .await
        .unwrap()
        .subscribe(pb::SubscribeRequest {
            sensor: "pole".into(),
        })
        .await
        .expect("subscribes")
        .into_inner();
    // Subscribed before any rotation: nothing to send yet; then every answer.
    let socket = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    replay.send(&socket, addr, 1.0, |_| false).await.unwrap();
    settle(&sensor).await;
    let detected = sensor.counters.detected.load(Ordering::Relaxed);
    assert!(detected >= 3, "{:?}", sensor.status());
    let latest = sensor.latest().unwrap();

    let mut seen = Vec::new();
    for _ in 0..detected {
        let v = next_json(&mut viewer).await.expect("open");
        let p = next_json(&mut plain).await.expect("open");
        let g = tokio::time::timeout(Duration::from_secs(10), grpc.next())
            .await
            .unwrap()
            .expect("open")
            .expect("a frame");
        assert_eq!(v["version"], 1);
        assert_eq!(v["sensor"], "pole");
        assert_eq!(v["sequence"], p["sequence"]);
        assert_eq!(v["sequence"].as_u64(), Some(g.sequence));
        assert_eq!(g.version, 1);
        assert_eq!(v["skipped"], 0);
        assert!(v["detections"].is_array() && v["tracks"].is_array() && v["ended"].is_array());
        assert_eq!(v["tracks"].as_array().unwrap().len(), g.tracks.len());
        assert_eq!(
            v["detections"].as_array().unwrap().len(),
            g.detections.len()
        );
        // Without `background=learn` neither answer carries the roadside flags.
        for d in &g.detections {
            assert_eq!((&d.source, d.r#static), (&None, None), "{d:?}");
        }
        for t in &g.tracks {
            assert_eq!((&t.source, t.r#static), (&None, None), "{t:?}");
        }
        for t in v["tracks"].as_array().unwrap() {
            assert!(
                t.get("source").is_none() && t.get("static").is_none(),
                "{t}"
            );
            assert!(t["track_id"].as_u64().unwrap() >= 1);
            assert!(t["class"].is_string() && t["x"].is_number() && t["l"].is_number());
            assert_eq!(t["velocity"].as_array().unwrap().len(), 2);
        }
        // The viewer's cloud: at most 1000 points, x/y/z each, inside the sensor's range.
        let cloud = v["cloud"].as_array().expect("asked for points");
        assert!(!cloud.is_empty() && cloud.len() % 3 == 0 && cloud.len() <= 3000);
        assert!(cloud.iter().all(|c| c.as_f64().unwrap().abs() < 150.0));
        assert!(p.get("cloud").is_none(), "not asked for");
        seen.push(g.sequence);
    }
    assert!(seen.windows(2).all(|w| w[0] < w[1]), "{seen:?}");
    assert_eq!(*seen.last().unwrap(), latest.sequence);

    // A subscriber that joins later gets the latest answer at once.
    let mut late = ws(&server, "/v1/sensors/pole/stream").await;
    let first = next_json(&mut late).await.unwrap();
    assert_eq!(first["sequence"], latest.sequence);
    let status: serde_json::Value = common::client()
        .get(server.url("/v1/sensors"))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap();
    assert_eq!(status["sensors"][0]["subscribers"], 4);

    // Shutdown ends every stream: a close frame on the sockets, the end of the gRPC one.
    let mut server = server;
    server.trigger_shutdown();
    assert!(next_json(&mut viewer).await.is_none());
    assert!(next_json(&mut late).await.is_none());
    let end = tokio::time::timeout(Duration::from_secs(10), grpc.next()).await;
    assert!(matches!(end, Ok(None)), "{end:?}");
    drop(plain);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_subscriber_that_does_not_read_never_slows_the_sensor() {
    let Some(path) = capture() else { return };
    let replay = Replay::from_pcap(&path, 2368).unwrap();
    let _serial = SERIAL.lock().await;
    let (server, sensor, addr) = server_with_sensor(None).await;
    // Asks for the biggest messages and never reads one.
    let stalled = ws(&server, "/v1/sensors/pole/stream?points=30000").await;
    let mut reader = ws(&server, "/v1/sensors/pole/stream").await;
    let socket = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    // Four passes of the capture at its pace: more answers than a subscriber's backlog,
    // and more megabytes than the stalled socket's buffers hold.
    for _ in 0..4 {
        replay.send(&socket, addr, 1.0, |_| false).await.unwrap();
    }
    settle(&sensor).await;
    let c = &sensor.counters;
    let (frames, detected) = (
        c.frames.load(Ordering::Relaxed),
        c.detected.load(Ordering::Relaxed),
    );
    assert_eq!(c.refused.load(Ordering::Relaxed), 0);
    assert!(detected >= 6, "{:?}", sensor.status());
    eprintln!(
        "{frames} rotations, {detected} answered, the stalled subscriber skipped {}",
        c.subscriber_skips.load(Ordering::Relaxed)
    );
    // The reading subscriber saw every answer (skipping none) in order.
    let mut got = 0;
    let mut last = None;
    while got < detected {
        let v = next_json(&mut reader).await.expect("open");
        assert_eq!(v["skipped"], 0, "{v}");
        let seq = v["sequence"].as_u64().unwrap();
        assert!(last.is_none_or(|l| seq > l));
        last = Some(seq);
        got += 1;
    }
    assert!(frames >= detected);
    drop(stalled);
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unknown_sensors_and_bad_queries_are_refused() {
    let _serial = SERIAL.lock().await;
    // Routing only: the deterministic fake backend, no model.
    let (server, _sensor, _addr) = sensor_server(Setup::fake(), None).await;
    let url = format!("ws://{}/v1/sensors/nowhere/stream", server.addr);
    match tokio_tungstenite::connect_async(url).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => assert_eq!(r.status(), 404),
        other => panic!("expected 404, got {other:?}"),
    }
    let url = format!("ws://{}/v1/sensors/pole/stream?points=999999", server.addr);
    match tokio_tungstenite::connect_async(url).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(r)) => assert_eq!(r.status(), 400),
        other => panic!("expected 400, got {other:?}"),
    }
    let status = DetectorClient::connect(format!("http://{}", server.grpc_addr))
        .await
        .unwrap()
        .subscribe(pb::SubscribeRequest {
            sensor: "nowhere".into(),
        })
        .await
        .unwrap_err();
    assert_eq!(status.code(), tonic::Code::NotFound);
    // A client's messages are ignored, its close ends its stream only.
    let mut a = ws(&server, "/v1/sensors/pole/stream").await;
    a.send(Message::text("hello")).await.unwrap();
    a.close(None).await.unwrap();
    server.stop().await;
}

/// The zone names of the sensor's latest answer.
fn zone_names(sensor: &SensorState) -> Vec<String> {
    let latest = sensor.latest().expect("an answer");
    latest.zones.iter().map(|z| z.name.clone()).collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn zones_are_counted_and_reloaded_without_a_restart() {
    let Some(path) = capture() else { return };
    let replay = Replay::from_pcap(&path, 2368).unwrap();
    let _serial = SERIAL.lock().await;
    let dir = tempfile::tempdir().unwrap();
    let file = dir.path().join("zones.yaml");
    std::fs::write(
        &file,
        "zones:\n  - name: region\n    polygon: [[0, -40], [40, -40], [40, 40], [0, 40]]\n    \
         classes: [Car]\n  - name: gate\n    sensor: pole\n    line: [[20, -40], [20, 40]]\n",
    )
    .unwrap();
    let (server, sensor, addr) = server_with_sensor(Some(file.clone())).await;
    let socket = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let mut viewer = ws(&server, "/v1/sensors/pole/stream").await;
    replay.send(&socket, addr, 1.0, |_| false).await.unwrap();
    settle(&sensor).await;
    assert_eq!(zone_names(&sensor), ["region", "gate"]);
    let latest = sensor.latest().unwrap();
    // Every reported Car is inside the region polygon, which spans the whole BEV region
    // (a car coasting unmatched through this frame is still inside until its track ends).
    let cars = latest
        .tracks
        .iter()
        .filter(|t| t.object.class == "Car")
        .count();
    let occupancy = latest.zones[0].occupancy["Car"];
    assert!(occupancy as usize >= cars, "{occupancy} < {cars}");
    let v = next_json(&mut viewer).await.unwrap();
    assert_eq!(v["zones"][0]["kind"], "polygon");
    assert_eq!(v["zones"][1]["vertices"][1][0], 20.0);
    let metrics = common::metrics_text(&common::client(), &server).await;
    let line = format!(
        "cyolo_zone_occupancy{{class=\"Car\",sensor=\"pole\",zone=\"region\"}} {occupancy}"
    );
    assert!(metrics.contains(&line), "{line} not in\n{metrics}");

    // A new file is in force within the reload interval, without a restart.
    std::fs::write(
        &file,
        "zones:\n  - name: second\n    line: [[5, -40], [5, 40]]\n",
    )
    .unwrap();
    tokio::time::sleep(Duration::from_millis(2500)).await;
    replay.send(&socket, addr, 1.0, |_| false).await.unwrap();
    settle(&sensor).await;
    assert_eq!(zone_names(&sensor), ["second"]);
    // A broken one is refused: the zones in force stay.
    std::fs::write(&file, "zones:\n  - name: broken\n    line: [[5, -40]]\n").unwrap();
    tokio::time::sleep(Duration::from_millis(2500)).await;
    replay.send(&socket, addr, 1.0, |_| false).await.unwrap();
    settle(&sensor).await;
    assert_eq!(zone_names(&sensor), ["second"]);
    server.stop().await;
}

/// What a WebSocket client sees when its handshake is refused: the status and the JSON
/// body.
async fn ws_refusal(server: &Server, path: &str) -> (u16, serde_json::Value) {
    let url = format!("ws://{}{path}", server.addr);
    match tokio_tungstenite::connect_async(url).await {
        Err(tokio_tungstenite::tungstenite::Error::Http(resp)) => {
            let body = resp.body().as_deref().unwrap_or_default();
            let v = serde_json::from_slice(body)
                .unwrap_or_else(|e| panic!("{path}: not JSON ({e}): {body:?}"));
            (resp.status().as_u16(), v)
        }
        Err(e) => panic!("{path}: {e}"),
        Ok(_) => panic!("{path}: the WebSocket opened"),
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stream_refusals_are_the_documented_json_errors() {
    let s = Server::start(Setup {
        sensors: vec!["pole=udp://127.0.0.1:0,type=hdl-32e".parse().unwrap()],
        ..Setup::fake()
    })
    .await;
    // A plain GET (no upgrade).
    let c = common::client();
    for (path, status, kind, says) in [
        ("/v1/sensors/nope/stream", 404, "not_found", "nope"),
        (
            "/v1/sensors/nope/stream?points=abc",
            404,
            "not_found",
            "nope",
        ),
        ("/v1/sensors/pole/stream", 400, "bad_request", "WebSocket"),
        (
            "/v1/sensors/pole/stream?points=abc",
            400,
            "bad_request",
            "points",
        ),
    ] {
        let r = c.get(s.url(path)).send().await.unwrap();
        let v = common::expect_error(r, status, kind).await;
        assert!(v["error"].as_str().unwrap().contains(says), "{path}: {v}");
    }
    // A WebSocket client.
    for (path, status, kind) in [
        ("/v1/sensors/nope/stream", 404, "not_found"),
        ("/v1/sensors/pole/stream?points=abc", 400, "bad_request"),
        ("/v1/sensors/pole/stream?points=30001", 400, "bad_request"),
    ] {
        let (got, v) = ws_refusal(&s, path).await;
        assert_eq!(
            (got, v["kind"].as_str()),
            (status, Some(kind)),
            "{path}: {v}"
        );
    }
    s.stop().await;
}
