//! Roadside mode on a live sensor (`background=learn`, issue 25): a simulated capture of
//! an HDL-32E on a 5 m pole (`cyolo synth --sequence --mount pole:5 --pcap`, traffic all
//! around it) replayed at its pace into the served stack (real engine, shipped model,
//! `cover=front`). The sensor learns its background from the first rotations
//! (`/v1/sensors` goes from `learning` to `ready`, with the metrics), the foreground the
//! network does not explain (everything behind the sensor, at least) becomes cluster
//! objects that the tracker follows with `source: "cluster"`, and the learned state is
//! saved at shutdown and loaded by the next start (`--background-state-dir`). The live
//! viewer, in a real headless Chromium, draws those cluster objects (dashed), colours the
//! foreground points apart from the background ones and shows the background's state (skipped with `CYOLO_SKIP_BROWSER=1`). A real gRPC subscriber
//! (`Subscribe`) sees the same `source` and `static` flags as the library's frames.

mod common;

use common::live::{sensor_server, settle};
use common::{Setup, client, json, metrics_text};
use complex_yolo::cluster::Source;
use complex_yolo::grpc::pb;
use complex_yolo::sensor::StateFile;
use complex_yolo::sensor::replay::Replay;
use complex_yolo::synth::{Mount, SequenceConfig, SynthConfig, write_capture};
use complex_yolo::velodyne::SensorType;
use futures_util::StreamExt;
use serde_json::Value;
use std::collections::{BTreeMap, BTreeSet, HashSet};
use std::path::Path;
use std::time::Duration;

/// The tests of this file one at a time: each replays at full pace on two cores.
static SERIAL: tokio::sync::Mutex<()> = tokio::sync::Mutex::const_new(());

/// Frames (rotations, 10 Hz) of the simulated capture.
const FRAMES: usize = 60;

/// Writes the pole capture to `path`; the sensor spec that replays it with
/// `background=learn`.
fn pole_capture(path: &Path) -> String {
    let d = SequenceConfig::default();
    let cfg = SequenceConfig {
        sequences: 1,
        synth: SynthConfig {
            sensor: SensorType::Hdl32e,
            seed: 25,
            frames: FRAMES,
            mount: Mount::Pole { height: 5.0 },
            ..d.synth
        },
        ..d
    };
    let report = write_capture(&cfg, 0, path).unwrap();
    assert_eq!(report.frames, FRAMES);
    let pose: Vec<String> = report.pose.iter().map(|v| v.to_string()).collect();
    format!(
        "pole=udp://127.0.0.1:0,type=hdl-32e,pose={},background=learn",
        pose.join(",")
    )
}

/// The sensor's `background` object of `GET /v1/sensors`.
async fn background(c: &reqwest::Client, server: &common::Server) -> Value {
    let list = json(c.get(server.url("/v1/sensors")).send().await.unwrap()).await;
    list["sensors"][0]["background"].clone()
}

/// The value of the series `name{sensor="pole"...}` in a scrape (summed over the other
/// labels), `None` when there is none.
fn series(metrics: &str, name: &str) -> Option<f64> {
    let prefix = format!("{name}{{");
    let values: Vec<f64> = metrics
        .lines()
        .filter(|l| l.starts_with(&prefix) && l.contains("sensor=\"pole\""))
        .filter_map(|l| l.rsplit(' ').next()?.parse().ok())
        .collect();
    (!values.is_empty()).then(|| values.iter().sum())
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_pole_capture_learns_its_background_and_tracks_cluster_objects() {
    let dir = tempfile::tempdir().unwrap();
    let pcap = dir.path().join("pole.pcap");
    let spec = pole_capture(&pcap);
    let replay = Replay::from_pcap(&pcap, 2368).unwrap();
    let state = StateFile {
        dir: dir.path().join("state"),
        // Saved at shutdown only.
        every: Duration::from_secs(3600),
    };
    let setup = Setup {
        sensors: vec![spec.parse().unwrap()],
        background_state: Some(state.clone()),
        ..Setup::default()
    };

    let _serial = SERIAL.lock().await;
    let (server, sensor, addr) = sensor_server(setup.clone(), None).await;
    let c = client();
    let before = background(&c, &server).await;
    assert_eq!(before["mode"], "learn", "{before}");
    assert_eq!(before["state"], "learning", "{before}");
    assert_eq!(before["rotations"], 0, "{before}");
    assert_eq!(before["learned_fraction"], 0.0, "{before}");

    // A gRPC subscriber reads every answer until the server shuts down.
    let mut grpc =
        pb::detector_client::DetectorClient::connect(format!("http://{}", server.grpc_addr))
            .await
            .unwrap()
            .subscribe(pb::SubscribeRequest {
                sensor: "pole".into(),
            })
            .await
            .expect("subscribes")
            .into_inner();
    let subscriber = tokio::spawn(async move {
        let mut frames = Vec::new();
        while let Some(f) = grpc.next().await {
            frames.push(f.expect("a frame"));
        }
        frames
    });

    let socket = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    let sending = {
        let replay = replay.clone();
        tokio::spawn(async move { replay.send(&socket, addr, 1.0, |_| false).await })
    };
    // Every answered rotation: the background state it was answered in, and every
    // confirmed track's source and static flag.
    let mut states = Vec::new();
    let mut sources = BTreeMap::<u64, HashSet<Source>>::new();
    let mut moving_clusters = BTreeSet::new();
    let mut unflagged = 0;
    let mut seen = u64::MAX;
    while !sending.is_finished() {
        if let Some(f) = sensor.latest()
            && f.sequence != seen
        {
            seen = f.sequence;
            let b = sensor.status().background.expect("background=learn");
            states.push(b.state);
            for t in &f.tracks {
                match (t.source, t.is_static) {
                    (Some(s), Some(_)) => {
                        sources.entry(t.track_id).or_default().insert(s);
                        if s == Source::Cluster && t.speed() > 2.0 {
                            moving_clusters.insert(t.track_id);
                        }
                    }
                    _ => unflagged += 1,
                }
            }
            for d in &f.detections {
                assert!(d.source.is_some() && d.is_static.is_some(), "{d:?}");
            }
        }
        tokio::time::sleep(Duration::from_millis(20)).await;
    }
    sending.await.unwrap().unwrap();
    // The last rotation is closed 0.3 s after its last packet.
    tokio::time::sleep(Duration::from_millis(600)).await;
    settle(&sensor).await;

    // Learning first, then ready, and never back.
    use complex_yolo::sensor::BackgroundState::{Learning, Ready};
    assert_eq!(states.first(), Some(&Learning), "{states:?}");
    assert_eq!(states.last(), Some(&Ready), "{states:?}");
    let turned = states.windows(2).filter(|w| w[0] != w[1]).count();
    assert_eq!(turned, 1, "{states:?}");

    let after = background(&c, &server).await;
    assert_eq!(after["state"], "ready", "{after}");
    let learned = after["learned_fraction"].as_f64().unwrap();
    assert!(learned > 0.9, "{after}");
    let rotations = after["rotations"].as_u64().unwrap();
    let frames = sensor.status().frames;
    assert_eq!(
        rotations, frames,
        "every assembled rotation is learned from"
    );
    assert!(frames as usize >= FRAMES - 2, "{frames}");
    let fg = after["foreground_fraction"].as_f64().unwrap();
    assert!(fg > 0.0 && fg < 0.3, "{after}");
    assert!(after["foreground_points"].as_u64().unwrap() > 0, "{after}");
    assert!(after["age_s"].as_f64().unwrap() > 4.0, "{after}");

    // The tracker follows cluster objects, moving ones among them; every track says
    // where it came from.
    assert_eq!(unflagged, 0, "tracks without source / static");
    let cluster_tracks = sources
        .values()
        .filter(|s| s.contains(&Source::Cluster))
        .count();
    eprintln!(
        "{} tracks, {cluster_tracks} with cluster detections, moving: {moving_clusters:?}; {after}",
        sources.len()
    );
    assert!(cluster_tracks >= 2, "tracks by source: {sources:?}");
    assert!(
        !moving_clusters.is_empty(),
        "no moving cluster track: {sources:?}"
    );

    // The answer over HTTP says the same: each detection and track has its flags.
    let frame = json(
        c.get(server.url("/v1/sensors/pole/detections"))
            .send()
            .await
            .unwrap(),
    )
    .await;
    for d in frame["detections"].as_array().unwrap() {
        assert!(d["source"] == "network" || d["source"] == "cluster", "{d}");
        assert!(d["static"].is_boolean(), "{d}");
    }
    for t in frame["tracks"].as_array().unwrap() {
        assert!(t["source"].is_string() && t["static"].is_boolean(), "{t}");
    }

    let metrics = metrics_text(&c, &server).await;
    let latest = sensor.latest().expect("answered");
    server.stop().await;

    // gRPC says the same: every detection and track of every frame has both flags, the
    // tracker's cluster objects come through as "cluster", and the last frame's flags are
    // the library's.
    let frames = subscriber.await.unwrap();
    let words = |s: Source| match s {
        Source::Network => "network",
        Source::Cluster => "cluster",
    };
    let mut grpc_cluster_tracks = BTreeSet::new();
    for f in &frames {
        for d in &f.detections {
            let source = d.source.as_deref();
            assert!(matches!(source, Some("network" | "cluster")), "{d:?}");
            assert!(d.r#static.is_some(), "{d:?}");
        }
        for t in &f.tracks {
            assert!(t.r#static.is_some(), "{t:?}");
            match t.source.as_deref() {
                Some("cluster") => {
                    grpc_cluster_tracks.insert(t.track_id);
                }
                Some("network") => {}
                other => panic!("track {} source {other:?}", t.track_id),
            }
            let b = t.r#box.as_ref().unwrap();
            assert_eq!((&b.source, b.r#static), (&None, None), "the track has them");
        }
    }
    assert!(
        !grpc_cluster_tracks.is_empty(),
        "no cluster track over gRPC"
    );
    let last = frames.last().expect("frames over gRPC");
    assert_eq!(last.sequence, latest.sequence);
    let flags = |f: &pb::SensorFrame| {
        let d: Vec<_> = f
            .detections
            .iter()
            .map(|d| (d.source.clone(), d.r#static))
            .collect();
        let t: Vec<_> = f
            .tracks
            .iter()
            .map(|t| (t.track_id, t.source.clone(), t.r#static))
            .collect();
        (d, t)
    };
    let want = (
        latest
            .detections
            .iter()
            .map(|d| (d.source.map(|s| words(s).to_string()), d.is_static))
            .collect::<Vec<_>>(),
        latest
            .tracks
            .iter()
            .map(|t| {
                let s = t.source.map(|s| words(s).to_string());
                (t.track_id, s, t.is_static)
            })
            .collect::<Vec<_>>(),
    );
    assert_eq!(flags(last), want);

    assert_eq!(
        series(&metrics, "cyolo_sensor_background_ready"),
        Some(1.0),
        "{metrics}"
    );
    assert_eq!(
        series(&metrics, "cyolo_sensor_background_rotations"),
        Some(rotations as f64)
    );
    let fraction = series(&metrics, "cyolo_sensor_background_learned_fraction").unwrap();
    assert!((fraction - learned).abs() < 1e-9, "{fraction} vs {learned}");
    assert!(series(&metrics, "cyolo_sensor_cluster_objects_total").unwrap() > 0.0);
    assert!(series(&metrics, "cyolo_sensor_foreground_fraction").is_some());

    // Saved at shutdown; the next start begins ready with what was learned.
    let file = state.dir.join("pole.background");
    assert!(file.is_file(), "{}", file.display());
    let (server, _sensor, _addr) = sensor_server(setup, None).await;
    let again = background(&c, &server).await;
    assert_eq!(again["state"], "ready", "{again}");
    // The receive thread learns the open last rotation too when the sensor stops.
    let loaded = again["rotations"].as_u64().unwrap();
    assert!((rotations..=rotations + 1).contains(&loaded), "{again}");
    assert!(again["learned_fraction"].as_f64().unwrap() > 0.9, "{again}");
    server.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_viewer_draws_cluster_objects_and_the_background_state() {
    use common::cdp::{self, Cdp, Chromium};
    if std::env::var("CYOLO_SKIP_BROWSER").is_ok_and(|v| v == "1") {
        eprintln!("skipping the browser test: CYOLO_SKIP_BROWSER=1");
        return;
    }
    let browser_bin = cdp::find_chromium().expect(
        "the viewer test needs Chromium (Debian's `chromium`, or CYOLO_CHROMIUM); \
         CYOLO_SKIP_BROWSER=1 skips it",
    );
    let dir = tempfile::tempdir().unwrap();
    let pcap = dir.path().join("pole.pcap");
    let spec = pole_capture(&pcap);
    let replay = Replay::from_pcap(&pcap, 2368).unwrap();
    let setup = Setup {
        sensors: vec![spec.parse().unwrap()],
        ..Setup::default()
    };
    let _serial = SERIAL.lock().await;
    let (server, sensor, addr) = sensor_server(setup, None).await;
    let sending = tokio::spawn(async move {
        let socket = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
        replay.send(&socket, addr, 1.0, |_| false).await
    });
    let browser = Chromium::launch(&browser_bin, 1280, 800);
    let mut cdp = Cdp::connect(&browser.ws_url).await;
    let page = cdp.open_page(1280, 800).await;
    page.navigate(&mut cdp, &server.url("/?sensor=pole")).await;
    // Until the capture ends: the most cluster boxes one draw had, and the panel's text.
    let expr = "(() => { const b = document.body; if (!b) return null; \
                return JSON.stringify({ clusters: b.dataset.clusters || '0', \
                foreground: b.dataset.foreground || null, points: b.dataset.points || '0', \
                panel: (document.getElementById('status') || b).textContent }); })()";
    let (mut clusters, mut panel) = (0u64, String::new());
    // The most foreground points one draw coloured, and that draw's points.
    let (mut foreground, mut points) = (0u64, 0u64);
    let num = |v: &Value| v.as_str().and_then(|n| n.parse::<u64>().ok());
    while !sending.is_finished() {
        if let Ok(Value::String(text)) = page.evaluate(&mut cdp, expr).await {
            let v: Value = serde_json::from_str(&text).unwrap();
            let n = v["clusters"]
                .as_str()
                .and_then(|n| n.parse().ok())
                .unwrap_or(0);
            clusters = clusters.max(n);
            if let Some(fg) = num(&v["foreground"])
                && fg > foreground
            {
                foreground = fg;
                points = num(&v["points"]).unwrap_or(0);
            }
            panel = v["panel"].as_str().unwrap_or_default().to_string();
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    sending.await.unwrap().unwrap();
    let exceptions: Vec<String> = page
        .events(&cdp, "Runtime.exceptionThrown")
        .into_iter()
        .map(|e| e["params"]["exceptionDetails"].to_string())
        .collect();
    let context = format!(
        "panel {panel:?}; exceptions {exceptions:?}; sensor {:?}; chromium stderr:\n{}",
        sensor.status(),
        browser.stderr_tail()
    );
    assert!(exceptions.is_empty(), "JavaScript exceptions: {context}");
    assert!(clusters > 0, "no cluster box drawn: {context}");
    // Background and foreground points coloured apart (`cloud_foreground`): some points
    // of a draw foreground, most of them background.
    assert!(
        foreground > 0 && foreground * 2 < points,
        "foreground {foreground} of {points} points drawn: {context}"
    );
    assert!(panel.contains("ready"), "the background's state: {context}");
    assert!(panel.contains("clusters"), "{context}");
    drop(browser);
    server.stop().await;
}
