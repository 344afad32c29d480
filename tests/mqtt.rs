//! MQTT publishing against a real broker: Debian's `mosquitto` on a free loopback port,
//! the real `cyolo serve` binary (real engine, shipped model) fed a simulated capture over
//! UDP, and `mosquitto_sub` reading back. Every answered rotation arrives in order with
//! its tracks, zone events arrive, the retained zones and status exist, the last will
//! says `offline` when the server is killed (and a SIGTERM says `shutdown`); a broker
//! restart loses only what the queue bound lets go (and every loss is counted); a broker
//! frozen mid-stream (SIGSTOP) never slows the detector, its drops count as `queue_full`,
//! and messages flow again when it goes on; a wrong password is refused with a clear
//! log line and metric; TLS with a generated CA works and a foreign CA is refused. Every
//! message is checked against `docs/schema/mqtt-*.v1.json`. Frames pushed over HTTP for
//! the sensor are published like its rotations, with their capture time.
//!
//! Without `mosquitto` installed these tests fail under CI and are skipped, saying so,
//! otherwise.

mod common;

use common::client;
use common::mosquitto::{self, Broker, BrokerConfig, Subscriber, ca_and_server_cert, retained};
use common::process::eventually;
use common::published::{
    PREFIX, capture, check_schema, demo_zones, metric, mqtt_ready, of_kind, pole, replay, serve,
    settled, validators, wait_connected,
};
use serde_json::Value;
use std::time::Duration;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_answered_rotation_arrives_in_order_with_tracks_events_zones_and_status() {
    if !mosquitto::installed() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let capture = capture(dir.path());
    let broker = Broker::start(dir.path(), &BrokerConfig::default());
    let sub = Subscriber::start(&broker, &format!("{PREFIX}/#"), "test-main", &[]);
    let zones = demo_zones();
    let server = serve(
        &broker.url(),
        &[
            "--zones",
            zones.to_str().unwrap(),
            "--mqtt-zones-interval-s",
            "1",
        ],
    )
    .await;
    wait_connected(&server, true).await;
    let (addr, _) = pole(&server).await;
    replay(&capture, addr).await;
    let status = settled(&server).await;
    let answered = status["detected"].as_u64().unwrap();
    assert!(answered >= 20, "{status}");
    // Every answered rotation handed to the broker, then read back.
    let published = async || {
        metric(
            &server,
            "cyolo_mqtt_published_total",
            &["sensor=\"pole\"", "topic_kind=\"objects\""],
        )
        .await as u64
    };
    assert!(eventually(async || published().await == answered).await);
    let ok =
        eventually(async || of_kind(&sub.messages(), "objects").len() as u64 == answered).await;
    let msgs = sub.messages();
    assert!(
        ok,
        "{} of {answered} objects messages",
        of_kind(&msgs, "objects").len()
    );

    let validators = validators();
    for (topic, m) in &msgs {
        check_schema(&validators, topic, m);
    }
    let objects = of_kind(&msgs, "objects");
    let seqs: Vec<u64> = objects
        .iter()
        .map(|m| m["sequence"].as_u64().unwrap())
        .collect();
    assert!(
        seqs.windows(2).all(|w| w[0] < w[1]),
        "out of order: {seqs:?}"
    );
    assert_eq!(seqs.last().copied(), status["last_sequence"].as_u64());
    let tracked = objects
        .iter()
        .filter(|m| !m["objects"].as_array().unwrap().is_empty())
        .count();
    assert!(
        tracked >= answered as usize / 2,
        "{tracked} of {answered} with tracks"
    );
    assert!(
        objects.iter().any(|m| m["objects"]
            .as_array()
            .unwrap()
            .iter()
            .any(|o| o["speed"].as_f64().unwrap() > 2.0)),
        "no moving track"
    );
    assert_eq!(
        objects[0]["sensor_pose"]["position"],
        serde_json::json!([0.0, 0.0, 0.0])
    );
    // Every track's `track_uid` is the instance epoch (the `status` message's) and its ID.
    let epoch = of_kind(&msgs, "status")
        .first()
        .and_then(|m| m["instance_epoch_unix_ms"].as_u64())
        .expect("status with the instance epoch");
    for o in objects
        .iter()
        .flat_map(|m| m["objects"].as_array().unwrap())
    {
        let want = format!("{epoch}-{}", o["track_id"].as_u64().unwrap());
        assert_eq!(o["track_uid"].as_str(), Some(want.as_str()), "{o}");
    }

    // Zone events, each of a published rotation and of a track it shows (or that ended).
    let events = of_kind(&msgs, "events");
    assert!(!events.is_empty(), "no zone event");
    for e in &events {
        let seq = e["sequence"].as_u64().unwrap();
        let frame = objects
            .iter()
            .find(|m| m["sequence"].as_u64() == Some(seq))
            .unwrap_or_else(|| panic!("events of unpublished rotation {seq}"));
        for ev in e["events"].as_array().unwrap() {
            let shown = frame["objects"]
                .as_array()
                .unwrap()
                .iter()
                .any(|o| o["track_id"] == ev["track_id"]);
            assert!(shown || ev["speed"].is_null(), "{ev} not in rotation {seq}");
        }
    }
    assert!(
        events
            .iter()
            .flat_map(|e| e["events"].as_array().unwrap())
            .any(|ev| ev["zone"] == "street-line" && ev["kind"] == "cross")
    );

    // Retained: the zones' counts (the line was crossed) and `online`.
    let zones = retained(&broker, &format!("{PREFIX}/pole/zones"), &[]).expect("retained zones");
    check_schema(&validators, "x/zones", &zones);
    let line = zones["zones"]
        .as_array()
        .unwrap()
        .iter()
        .find(|z| z["name"] == "street-line")
        .unwrap();
    let crossed: u64 = line["counts"]
        .as_object()
        .unwrap()
        .values()
        .map(|c| c["in"].as_u64().unwrap() + c["out"].as_u64().unwrap())
        .sum();
    assert!(crossed > 0, "{zones}");
    let online = retained(&broker, &format!("{PREFIX}/pole/status"), &[]).expect("status");
    check_schema(&validators, "x/status", &online);
    assert_eq!(online["state"], "online");
    assert!(!online["model"]["name"].as_str().unwrap().is_empty());

    // Killed (no clean disconnect): the broker sends the last will.
    drop(server);
    let mut offline = Value::Null;
    for _ in 0..50 {
        offline = retained(&broker, &format!("{PREFIX}/pole/status"), &[]).unwrap_or_default();
        if offline["state"] == "offline" {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    check_schema(&validators, "x/status", &offline);
    assert_eq!(offline["state"], "offline", "{offline}");
    assert_eq!(offline["reason"], "connection_lost");
}

/// Frames pushed over HTTP for a sensor (`x-sensor-id`, `x-capture-time`) join its track
/// state, so the publisher sends them like its rotations: one `objects` message each, in
/// order, with the capture time the frame carried.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn frames_pushed_over_http_are_published_with_their_capture_time() {
    if !mosquitto::installed() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let broker = Broker::start(dir.path(), &BrokerConfig::default());
    let sub = Subscriber::start(&broker, &format!("{PREFIX}/pole/objects"), "test-push", &[]);
    let server = serve(&broker.url(), &[]).await;
    wait_connected(&server, true).await;
    let validators = validators();
    let c = client();
    let first_ms = std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .unwrap()
        .as_millis() as u64
        - 60_000;
    let frame = std::fs::read(format!("{}/velodyne/000003.bin", common::KITTI)).unwrap();
    for k in 0..5u64 {
        let t = format!("{:.3}", (first_ms + 100 * k) as f64 / 1000.0);
        let r = c
            .post(server.url("/v1/detect"))
            .header("content-type", "application/octet-stream")
            .header("x-sensor-id", "pole")
            .header("x-capture-time", t)
            .body(frame.clone())
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 200, "{}", server.log());
        let v: Value = r.json().await.unwrap();
        assert_eq!(v["sensor_sequence"], k, "{v}");
    }
    assert!(
        eventually(async || sub.messages().len() == 5).await,
        "{}",
        server.log()
    );
    let msgs = sub.messages();
    for (k, (topic, m)) in msgs.iter().enumerate() {
        check_schema(&validators, topic, m);
        assert_eq!(m["sequence"], k as u64, "{m}");
        assert_eq!(m["capture_unix_ms"], first_ms + 100 * k as u64, "{m}");
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_broker_restart_loses_at_most_what_the_queue_bound_lets_go() {
    if !mosquitto::installed() {
        return;
    }
    const QUEUE: u64 = 5;
    let dir = tempfile::tempdir().unwrap();
    let capture = capture(dir.path());
    let config = BrokerConfig {
        persistent: true,
        ..BrokerConfig::default()
    };
    let mut broker = Broker::start(dir.path(), &config);
    // A persistent session: the broker keeps what comes while the reader reconnects.
    let sub = Subscriber::start(
        &broker,
        &format!("{PREFIX}/pole/objects"),
        "test-restart",
        &[],
    );
    tokio::time::sleep(Duration::from_millis(300)).await;
    let queue = QUEUE.to_string();
    let server = serve(
        &broker.url(),
        &["--mqtt-queue", &queue, "--mqtt-zones-interval-s", "3600"],
    )
    .await;
    wait_connected(&server, true).await;
    let (addr, _) = pole(&server).await;
    let sending = {
        let capture = capture.clone();
        tokio::spawn(async move { replay(&capture, addr).await })
    };
    tokio::time::sleep(Duration::from_millis(800)).await;
    let detected = async || pole(&server).await.1["detected"].as_u64().unwrap();
    broker.stop();
    let at_stop = detected().await;
    tokio::time::sleep(Duration::from_secs(2)).await;
    // Down, reported, and the detector keeps answering.
    assert_eq!(mqtt_ready(&server).await["connected"], false);
    broker.restart();
    wait_connected(&server, true).await;
    let at_reconnect = detected().await;
    sending.await.unwrap();
    let status = settled(&server).await;
    let answered = status["detected"].as_u64().unwrap();
    let outage = at_reconnect - at_stop;
    assert!(
        outage > QUEUE + 2,
        "the outage ({outage} rotations) must outrun the queue"
    );

    let published = async || {
        metric(
            &server,
            "cyolo_mqtt_published_total",
            &["topic_kind=\"objects\""],
        )
        .await as u64
    };
    let dropped =
        async || metric(&server, "cyolo_mqtt_dropped_total", &["sensor=\"pole\""]).await as u64;
    assert!(eventually(async || published().await + dropped().await >= answered).await);
    tokio::time::sleep(Duration::from_secs(1)).await;
    let received = of_kind(&sub.messages(), "objects").len() as u64;
    let lost = answered - received;
    let dropped = dropped().await;
    let full = metric(
        &server,
        "cyolo_mqtt_dropped_total",
        &["reason=\"queue_full\""],
    )
    .await;
    assert!(full >= 1.0, "the queue never overflowed");
    // Every message counted as dropped is missing; at most a few more went down with the
    // broker's socket (written, never read).
    assert!(
        lost >= dropped && lost <= dropped + 3,
        "lost {lost}, dropped {dropped}"
    );
    // The queue kept its bound's worth of the outage.
    assert!(
        lost + QUEUE <= outage,
        "lost {lost} of {outage} with a queue of {QUEUE}"
    );
    let errors = metric(
        &server,
        "cyolo_mqtt_connection_errors_total",
        &["sensor=\"pole\""],
    )
    .await;
    assert!(errors >= 1.0);
    assert!(
        server.log().contains("MQTT connection lost"),
        "{}",
        server.log()
    );
}

/// A broker that stops reading (SIGSTOP: its TCP connections stay open, nothing is read
/// or acknowledged) never slows the detector: every rotation is answered and an HTTP frame
/// too while the window of unacknowledged QoS 1 messages (the `zones` every 50 ms here)
/// and then the bounded queue fill, the queue's drops count as `queue_full` (none
/// `lagged`: the publisher kept up with the sensor), `/readyz` stays 200, and once the
/// broker goes on (SIGCONT) the newest rotation, which the queue kept, arrives.
#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stopped_broker_never_slows_the_detector_and_its_drops_count_as_queue_full() {
    if !mosquitto::installed() {
        return;
    }
    const QUEUE: f64 = 5.0;
    let dir = tempfile::tempdir().unwrap();
    let capture = capture(dir.path());
    let broker = Broker::start(dir.path(), &BrokerConfig::default());
    let sub = Subscriber::start(
        &broker,
        &format!("{PREFIX}/pole/objects"),
        "test-stall",
        &[],
    );
    let queue = QUEUE.to_string();
    let zones = demo_zones();
    let flags = ["--mqtt-queue", &queue, "--mqtt-zones-interval-s", "0.05"];
    let server = serve(
        &broker.url(),
        &[&["--zones", zones.to_str().unwrap()], &flags[..]].concat(),
    )
    .await;
    wait_connected(&server, true).await;
    let (addr, _) = pole(&server).await;
    let sending = {
        let capture = capture.clone();
        tokio::spawn(async move { replay(&capture, addr).await })
    };
    tokio::time::sleep(Duration::from_millis(500)).await;
    assert!(broker.pause(), "SIGSTOP the broker");
    let dropped = async |reason: &str| {
        let r = format!("reason=\"{reason}\"");
        metric(
            &server,
            "cyolo_mqtt_dropped_total",
            &["sensor=\"pole\"", &r],
        )
        .await
    };
    let full = eventually(async || dropped("queue_full").await >= 1.0).await;
    assert!(full, "the queue never overflowed: {}", server.log());
    // Still frozen: the detector answers a pushed frame and every rotation of the capture.
    let frame = std::fs::read(format!("{}/velodyne/000003.bin", common::KITTI)).unwrap();
    let r = client()
        .post(server.url("/v1/detect"))
        .header("content-type", "application/octet-stream")
        .body(frame)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    sending.await.unwrap();
    let status = settled(&server).await;
    let n = |k: &str| status[k].as_u64().unwrap();
    assert!(n("detected") >= 20, "{status}");
    assert_eq!(n("refused"), 0, "{status}");
    assert_eq!(n("frames"), n("detected") + n("superseded"), "{status}");
    let ready = mqtt_ready(&server).await;
    assert!(ready["sensors"]["pole"].is_object(), "{ready}");
    let depth = async || metric(&server, "cyolo_mqtt_queue_depth", &["sensor=\"pole\""]).await;
    assert!(
        eventually(async || depth().await == QUEUE).await,
        "queue depth {}",
        depth().await
    );
    assert_eq!(
        dropped("lagged").await,
        0.0,
        "the publisher fell behind the sensor"
    );
    assert_eq!(dropped("shutdown").await, 0.0);
    let before = of_kind(&sub.messages(), "objects").len();

    // Going on, the broker reads what waited; the newest rotation was kept and arrives.
    assert!(broker.resume(), "SIGCONT the broker");
    let last = status["last_sequence"].as_u64().unwrap();
    let arrived = async || {
        of_kind(&sub.messages(), "objects")
            .iter()
            .any(|m| m["sequence"].as_u64() == Some(last))
    };
    assert!(
        eventually(arrived).await,
        "rotation {last} never arrived: {}",
        server.log()
    );
    assert!(of_kind(&sub.messages(), "objects").len() > before);
    assert!(eventually(async || depth().await == 0.0).await);
    wait_connected(&server, true).await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_wrong_password_is_refused_with_a_clear_log_and_metric() {
    if !mosquitto::installed() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let config = BrokerConfig {
        user: Some(("cyolo".into(), "right-horse".into())),
        ..BrokerConfig::default()
    };
    let broker = Broker::start(dir.path(), &config);
    let wrong = dir.path().join("wrong");
    std::fs::write(&wrong, "battery-staple\n").unwrap();
    let server = serve(
        &broker.url(),
        &[
            "--mqtt-username",
            "cyolo",
            "--mqtt-password-file",
            wrong.to_str().unwrap(),
        ],
    )
    .await;
    let refused = async || {
        metric(
            &server,
            "cyolo_mqtt_connection_errors_total",
            &["reason=\"not_authorized\""],
        )
        .await
            + metric(
                &server,
                "cyolo_mqtt_connection_errors_total",
                &["reason=\"bad_credentials\""],
            )
            .await
    };
    assert!(
        eventually(async || refused().await >= 1.0).await,
        "{}",
        server.log()
    );
    let ready = mqtt_ready(&server).await;
    assert_eq!(ready["sensors"]["pole"]["connected"], false);
    let why = ready["sensors"]["pole"]["last_error"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(
        why.contains("refused") && why.contains("--mqtt-password-file"),
        "{why}"
    );
    let log = server.log();
    assert!(
        log.contains("MQTT connection failed") && log.contains("refused"),
        "{log}"
    );
    assert!(
        !log.contains("battery-staple"),
        "the password is in the log"
    );
    assert_eq!(
        metric(&server, "cyolo_mqtt_connected", &["sensor=\"pole\""]).await,
        0.0
    );
    drop(server);

    let right = dir.path().join("right");
    std::fs::write(&right, "right-horse\n").unwrap();
    let server = serve(
        &broker.url(),
        &[
            "--mqtt-username",
            "cyolo",
            "--mqtt-password-file",
            right.to_str().unwrap(),
        ],
    )
    .await;
    wait_connected(&server, true).await;
    let status = retained(
        &broker,
        &format!("{PREFIX}/pole/status"),
        &["-u", "cyolo", "-P", "right-horse"],
    )
    .expect("status");
    assert_eq!(status["state"], "online");

    // A clean stop (SIGTERM) says `offline` with reason `shutdown`, not the last will.
    assert!(server.signal("TERM"));
    let mut offline = Value::Null;
    for _ in 0..50 {
        let creds = ["-u", "cyolo", "-P", "right-horse"];
        offline = retained(&broker, &format!("{PREFIX}/pole/status"), &creds).unwrap_or_default();
        if offline["state"] == "offline" {
            break;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    assert_eq!(offline["state"], "offline", "{offline}\n{}", server.log());
    assert_eq!(offline["reason"], "shutdown", "{offline}\n{}", server.log());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn tls_with_a_generated_ca_works_and_a_foreign_ca_is_refused() {
    if !mosquitto::installed() {
        return;
    }
    let dir = tempfile::tempdir().unwrap();
    let (ca, cert, key) = ca_and_server_cert(dir.path(), "site");
    let (foreign, _, _) = ca_and_server_cert(dir.path(), "foreign");
    let config = BrokerConfig {
        tls: Some((ca.clone(), cert, key)),
        ..BrokerConfig::default()
    };
    let broker = Broker::start(dir.path(), &config);
    let url = format!("mqtts://localhost:{}", broker.port);
    let server = serve(&url, &["--mqtt-ca-file", foreign.to_str().unwrap()]).await;
    let tls = async || {
        metric(
            &server,
            "cyolo_mqtt_connection_errors_total",
            &["reason=\"tls\""],
        )
        .await
    };
    assert!(
        eventually(async || tls().await >= 1.0).await,
        "{}",
        server.log()
    );
    let why = mqtt_ready(&server).await["sensors"]["pole"]["last_error"]
        .as_str()
        .unwrap()
        .to_string();
    assert!(why.contains("TLS"), "{why}");
    drop(server);

    let server = serve(&url, &["--mqtt-ca-file", ca.to_str().unwrap()]).await;
    wait_connected(&server, true).await;
    assert_eq!(mqtt_ready(&server).await["broker"], url);
    let cafile = ca.to_str().unwrap();
    let status = retained(
        &broker,
        &format!("{PREFIX}/pole/status"),
        &["--cafile", cafile, "--insecure"],
    )
    .expect("status over TLS");
    assert_eq!(status["state"], "online");
}
