//! Scale-out by sensor (issue 24, item 4): `cyolo serve` processes over one site-wide
//! sensors file, each with its `--shard` (the flag and `CYOLO_SHARD`), on the fake backend.
//! Between them they serve every sensor exactly once; each binds only its own sensors'
//! UDP ports, lists the others with their shard and peer URL, takes a zones file that
//! names sensors it does not serve, refuses a frame pushed for a sensor the other serves
//! (HTTP 421 / gRPC FAILED_PRECONDITION `served_elsewhere`) naming where it is served, and
//! a restart changes the instance epoch.

mod common;

use common::process::ServeProcess;
use common::{MODEL, client, json};
use complex_yolo::grpc::pb;
use std::collections::BTreeSet;
use std::path::Path;

fn free_udp_port() -> u16 {
    let s = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    s.local_addr().unwrap().port()
}

/// Whether a UDP socket can bind `port` on loopback now (false: a server holds it).
fn udp_port_free(port: u16) -> bool {
    std::net::UdpSocket::bind(("127.0.0.1", port)).is_ok()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn two_shards_serve_every_sensor_once_and_point_at_each_other() {
    let dir = tempfile::tempdir().unwrap();
    let names: Vec<String> = (1..=6).map(|i| format!("pole-{i}")).collect();
    let ports: Vec<u16> = names.iter().map(|_| free_udp_port()).collect();
    // pole-1 pinned (`shard: N`) to the instance hashing would not give it.
    let pinned_to = 1 - complex_yolo::sensor::shard::owner("pole-1", 2);
    let mut site = String::from("sensors:\n");
    for (n, p) in names.iter().zip(&ports) {
        let pin = if n == "pole-1" {
            format!(", shard: {pinned_to}")
        } else {
            String::new()
        };
        site.push_str(&format!(
            "  - {{name: {n}, url: \"udp://127.0.0.1:{p}\", type: hdl-32e{pin}}}\n"
        ));
    }
    let site_file = dir.path().join("site.yaml");
    std::fs::write(&site_file, site).unwrap();
    // A zone on every sensor of the site: each instance serves only some of them.
    let mut zones = String::from("zones:\n");
    for n in &names {
        zones.push_str(&format!(
            "  - {{name: gate-{n}, sensor: {n}, line: [[10, -5], [10, 5]]}}\n"
        ));
    }
    let zones_file = dir.path().join("zones.yaml");
    std::fs::write(&zones_file, zones).unwrap();
    let common_flags = |peer: bool| {
        let mut f = vec![
            "--fake-backend".to_string(),
            "--sensor-config".into(),
            site_file.display().to_string(),
            "--zones".into(),
            zones_file.display().to_string(),
        ];
        if peer {
            f.extend([
                "--shard-peer-url".into(),
                "http://cyolo-{index}.cyolo:8080".into(),
            ]);
        }
        f
    };
    let flags0 = common_flags(true);
    let mut flags0: Vec<&str> = flags0.iter().map(String::as_str).collect();
    let grpc_addr = format!("127.0.0.1:{}", common::mosquitto::free_port());
    flags0.extend(["--shard", "0/2", "--grpc-addr", &grpc_addr]);
    let zero = ServeProcess::start(Path::new(MODEL), &flags0);
    let flags1 = common_flags(false);
    let flags1: Vec<&str> = flags1.iter().map(String::as_str).collect();
    let one = ServeProcess::start_with_env(Path::new(MODEL), &flags1, &[("CYOLO_SHARD", "1/2")]);
    // Both start at once, then each is waited for.
    let (zero, one) = (zero.ready().await, one.ready().await);
    let http = client();

    let mut served = Vec::new();
    let mut epochs = Vec::new();
    for (index, server) in [(0u64, &zero), (1, &one)] {
        let list = json(http.get(server.url("/v1/sensors")).send().await.unwrap()).await;
        assert_eq!(list["instance"]["shard"]["index"], index, "{list}");
        assert_eq!(list["instance"]["shard"]["count"], 2, "{list}");
        epochs.push(list["instance"]["epoch_unix_ms"].as_u64().unwrap());
        let here: BTreeSet<String> = list["sensors"]
            .as_array()
            .unwrap()
            .iter()
            .map(|s| s["name"].as_str().unwrap().to_string())
            .collect();
        let elsewhere = list["served_elsewhere"].as_array().unwrap();
        assert_eq!(here.len() + elsewhere.len(), names.len(), "{list}");
        // The pinned sensor is where its pin says, and each entry says how it was placed.
        let placement = |n: &str| if n == "pole-1" { "pinned" } else { "hashed" };
        assert_eq!(
            here.contains("pole-1"),
            u64::from(pinned_to) == index,
            "{list}"
        );
        for s in list["sensors"].as_array().unwrap() {
            assert_eq!(
                s["placement"],
                placement(s["name"].as_str().unwrap()),
                "{s}"
            );
        }
        for e in elsewhere {
            let name = e["name"].as_str().unwrap();
            assert_eq!(e["placement"], placement(name), "{e}");
            assert!(!here.contains(name));
            assert_eq!(e["shard"], 1 - index, "{e}");
            let i = names.iter().position(|n| n == name).unwrap();
            // Not bound here, and not by the other instance either (no packet sent yet
            // would tell): the port this one would have bound is taken by the other.
            assert!(!udp_port_free(ports[i]), "{name} is bound by its instance");
            if index == 0 {
                assert_eq!(e["url"], "http://cyolo-1.cyolo:8080", "{e}");
            } else {
                assert!(e.get("url").is_none(), "no template, no URL: {e}");
            }
        }
        // Its own sensors count their zones; the others' zones were no error at start.
        for name in &here {
            let frame = json(
                http.get(server.url(&format!("/v1/sensors/{name}/detections")))
                    .send()
                    .await
                    .unwrap(),
            )
            .await;
            let zones: Vec<&str> = frame["zones"]
                .as_array()
                .unwrap()
                .iter()
                .map(|z| z["name"].as_str().unwrap())
                .collect();
            assert_eq!(zones, [format!("gate-{name}")], "{frame}");
        }
        let metrics = common::text(http.get(server.url("/metrics"))).await;
        assert!(
            metrics.contains(&format!(
                "cyolo_instance_shard{{count=\"2\",index=\"{index}\"}} 1"
            )),
            "{metrics}"
        );
        assert!(metrics.contains("cyolo_instance_start_time_seconds "));
        served.extend(here);
    }
    served.sort();
    assert_eq!(served, names, "every sensor served exactly once");

    // A frame pushed for a sensor the other instance serves is refused, naming where it
    // is served: its peer URL where a template is configured, else its shard.
    let elsewhere_of = async |server: &ServeProcess| {
        let list = json(http.get(server.url("/v1/sensors")).send().await.unwrap()).await;
        list["served_elsewhere"][0]["name"]
            .as_str()
            .unwrap()
            .to_string()
    };
    let push = async |server: &ServeProcess, sensor: &str| {
        let r = http
            .post(server.url("/v1/detect"))
            .header("content-type", "application/octet-stream")
            .header("x-sensor-id", sensor)
            .header("x-capture-time", "1767225600.1")
            .body(common::frame(0))
            .send()
            .await
            .unwrap();
        (r.status().as_u16(), json(r).await)
    };
    let (of_one, of_zero) = (elsewhere_of(&zero).await, elsewhere_of(&one).await);
    let (status, v) = push(&zero, &of_one).await;
    assert_eq!(
        (status, &v["kind"]),
        (421, &"served_elsewhere".into()),
        "{v}"
    );
    let says = v["error"].as_str().unwrap();
    assert!(
        says.contains(&format!("{of_one:?}")) && says.contains("http://cyolo-1.cyolo:8080"),
        "{says}"
    );
    let (status, v) = push(&one, &of_zero).await;
    assert_eq!(
        (status, &v["kind"]),
        (421, &"served_elsewhere".into()),
        "{v}"
    );
    assert!(v["error"].as_str().unwrap().contains("shard 0"), "{v}");
    // Its latest answer and its stream are refused the same way.
    for path in ["detections", "stream"] {
        let r = http
            .get(zero.url(&format!("/v1/sensors/{of_one}/{path}")))
            .send()
            .await
            .unwrap();
        assert_eq!(r.status(), 421, "{path}");
        let v = json(r).await;
        assert_eq!(v["kind"], "served_elsewhere", "{v}");
    }
    let (status, v) = push(&zero, "no-such-pole").await;
    assert_eq!((status, &v["kind"]), (404, &"unknown_sensor".into()), "{v}");
    let mut grpc = pb::detector_client::DetectorClient::connect(format!("http://{grpc_addr}"))
        .await
        .unwrap();
    let refused = grpc
        .detect(pb::DetectRequest {
            points: common::frame(0).into(),
            sensor_id: of_one.clone(),
            time_s: Some(1_767_225_600.1),
            ..Default::default()
        })
        .await
        .unwrap_err();
    assert_eq!(
        refused.code(),
        tonic::Code::FailedPrecondition,
        "{refused:?}"
    );
    assert!(
        refused.message().contains("http://cyolo-1.cyolo:8080"),
        "{refused:?}"
    );
    let stream = grpc
        .detect_stream(futures_util::stream::iter([pb::DetectRequest {
            points: common::frame(0).into(),
            sensor_id: of_one.clone(),
            time_s: Some(1_767_225_600.1),
            ..Default::default()
        }]))
        .await
        .unwrap();
    let first = stream.into_inner().message().await.unwrap().unwrap();
    let e = first.error.expect("refused in-band");
    assert_eq!(e.kind, "served_elsewhere", "{e:?}");
    assert_eq!(e.code, tonic::Code::FailedPrecondition as i32);
    let sub = grpc
        .subscribe(pb::SubscribeRequest {
            sensor: of_one.clone(),
        })
        .await
        .unwrap_err();
    assert_eq!(sub.code(), tonic::Code::FailedPrecondition, "{sub:?}");
    assert!(
        sub.message().contains("http://cyolo-1.cyolo:8080"),
        "{sub:?}"
    );
    drop(grpc);

    // Shard 0 gone: its ports are free, no other instance took them.
    let list = json(http.get(zero.url("/v1/sensors")).send().await.unwrap()).await;
    let zero_ports: Vec<u16> = list["sensors"]
        .as_array()
        .unwrap()
        .iter()
        .map(|s| {
            let i = names.iter().position(|n| n == s["name"].as_str().unwrap());
            ports[i.unwrap()]
        })
        .collect();
    drop(zero);
    tokio::time::sleep(std::time::Duration::from_millis(300)).await;
    for p in &zero_ports {
        assert!(udp_port_free(*p), "port {p} free once its instance stopped");
    }
    // A restarted instance has a new epoch (track_uid prefix): its tracks start afresh.
    let again = ServeProcess::start(Path::new(MODEL), &flags0).ready().await;
    let list = json(http.get(again.url("/v1/sensors")).send().await.unwrap()).await;
    let epoch = list["instance"]["epoch_unix_ms"].as_u64().unwrap();
    assert!(epoch > epochs[0], "{epoch} after {}", epochs[0]);
    // A bad shard stops the server at start with a clear message.
    let mut bad = ServeProcess::start(Path::new(MODEL), &["--fake-backend", "--shard", "2/2"]);
    let status = bad.wait_exit().await.expect("exits");
    assert!(!status.success());
    assert!(bad.log().contains("INDEX/COUNT"), "{}", bad.log());
    // So does a sensor pinned to an instance the site does not have.
    let pinned = "far=udp://127.0.0.1:0,type=hdl-32e,shard=2";
    let mut bad = ServeProcess::start(
        Path::new(MODEL),
        &["--fake-backend", "--sensor", pinned, "--shard", "0/2"],
    );
    let status = bad.wait_exit().await.expect("exits");
    assert!(!status.success());
    let log = bad.log();
    assert!(
        log.contains("far") && log.contains("shard=2") && log.contains("0..2"),
        "{log}"
    );
}
