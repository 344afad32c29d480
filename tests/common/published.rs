//! `cyolo serve` publishing one sensor over MQTT, as the MQTT tests drive it: the real
//! binary with sensor `pole` and site `test` ([`serve`]), the demo capture sent to it
//! ([`capture`], [`replay`]), its counters, metrics and `/readyz` MQTT part read back,
//! and every message checked against `docs/schema/mqtt-*.v1.json` ([`check_schema`]).

use super::process::{ServeProcess, eventually};
use super::{MODEL, client};
use complex_yolo::sensor::Replay;
use complex_yolo::velodyne::SensorType;
use serde_json::Value;
use std::net::SocketAddr;
use std::path::{Path, PathBuf};
use std::time::Duration;

/// The topic prefix the served site publishes under.
pub const PREFIX: &str = "cyolo/test";

/// The JSON Schema validators of the four topics, by topic kind.
pub fn validators() -> Vec<(&'static str, jsonschema::Validator)> {
    ["objects", "events", "zones", "status"]
        .into_iter()
        .map(|kind| {
            let path = Path::new(env!("CARGO_MANIFEST_DIR"))
                .join(format!("docs/schema/mqtt-{kind}.v1.json"));
            let schema: Value =
                serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
            (kind, jsonschema::validator_for(&schema).unwrap())
        })
        .collect()
}

/// Checks `msg` of topic `…/<kind>` against its schema.
pub fn check_schema(validators: &[(&str, jsonschema::Validator)], topic: &str, msg: &Value) {
    let kind = topic.rsplit('/').next().unwrap();
    let (_, v) = validators
        .iter()
        .find(|(k, _)| *k == kind)
        .unwrap_or_else(|| panic!("unexpected topic {topic}"));
    let errors: Vec<String> = v.iter_errors(msg).map(|e| e.to_string()).collect();
    assert!(errors.is_empty(), "{topic}: {errors:?}\n{msg}");
}

/// The demo's simulated HDL-32E sequence (seed 7, 40 rotations, 4 s): cars crossing the
/// demo zones.
pub fn demo_sequence() -> complex_yolo::synth::SequenceConfig {
    use complex_yolo::synth::{SequenceConfig, SynthConfig};
    let d = SequenceConfig::default();
    SequenceConfig {
        sequences: 1,
        synth: SynthConfig {
            sensor: SensorType::Hdl32e,
            seed: 7,
            frames: 40,
            ..d.synth
        },
        ..d
    }
}

/// The demo capture ([`demo_sequence`]) written to `dir` and read back for replay.
pub fn capture(dir: &Path) -> Replay {
    let pcap = dir.join("demo.pcap");
    complex_yolo::synth::write_capture(&demo_sequence(), 0, &pcap).unwrap();
    Replay::from_pcap(&pcap, 2368).unwrap()
}

/// The demo's zones file (`configs/zones-demo.yaml`).
pub fn demo_zones() -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/zones-demo.yaml")
}

/// `cyolo serve` with sensor `pole` (HDL-32E, a free loopback port), site `test`,
/// publishing to `url`, with `extra` flags; ready.
pub async fn serve(url: &str, extra: &[&str]) -> ServeProcess {
    let mut args = vec![
        "--sensor",
        "pole=udp://127.0.0.1:0,type=hdl-32e",
        "--site",
        "test",
        "--mqtt-url",
        url,
    ];
    args.extend_from_slice(extra);
    ServeProcess::start(Path::new(MODEL), &args).ready().await
}

/// `GET path` of `server`, as JSON.
pub async fn get_json(server: &ServeProcess, path: &str) -> Value {
    client()
        .get(server.url(path))
        .send()
        .await
        .unwrap()
        .json()
        .await
        .unwrap()
}

/// The sensor's UDP address and its entry in `/v1/sensors`.
pub async fn pole(server: &ServeProcess) -> (SocketAddr, Value) {
    let list = get_json(server, "/v1/sensors").await;
    let s = list["sensors"][0].clone();
    let url = s["url"].as_str().unwrap();
    (url.strip_prefix("udp://").unwrap().parse().unwrap(), s)
}

/// Waits until every assembled rotation is answered, superseded or refused; the sensor's
/// entry then.
pub async fn settled(server: &ServeProcess) -> Value {
    let mut last = Value::Null;
    for _ in 0..300 {
        let (_, s) = pole(server).await;
        let n = |k: &str| s[k].as_u64().unwrap();
        if n("frames") > 0 && n("frames") == n("detected") + n("superseded") + n("refused") {
            return s;
        }
        last = s;
        tokio::time::sleep(Duration::from_millis(50)).await;
    }
    panic!("rotations still in flight: {last}");
}

/// The sum of the samples of `name` whose labels contain every one of `labels`.
pub async fn metric(server: &ServeProcess, name: &str, labels: &[&str]) -> f64 {
    let text = super::text(client().get(server.url("/metrics"))).await;
    text.lines()
        .filter(|l| l.starts_with(&format!("{name}{{")))
        .filter(|l| labels.iter().all(|want| l.contains(want)))
        .filter_map(|l| l.rsplit(' ').next()?.parse::<f64>().ok())
        .sum()
}

/// `/readyz`'s MQTT part (and that it answered 200).
pub async fn mqtt_ready(server: &ServeProcess) -> Value {
    let r = client().get(server.url("/readyz")).send().await.unwrap();
    assert_eq!(r.status(), 200, "a broker's state never makes /readyz fail");
    r.json::<Value>().await.unwrap()["mqtt"].clone()
}

/// Waits until `/readyz` says the MQTT connection is `up` (fails the test if never).
pub async fn wait_connected(server: &ServeProcess, up: bool) {
    let ok = eventually(async || mqtt_ready(server).await["connected"] == up).await;
    assert!(ok, "MQTT connected never {up}: {}", server.log());
}

/// Sends the capture to the sensor at its recorded pace.
pub async fn replay(capture: &Replay, to: SocketAddr) {
    let socket = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
    capture.send(&socket, to, 1.0, |_| false).await.unwrap();
}

/// The messages of topic kind `kind` (`…/<kind>`), in arrival order.
pub fn of_kind<'a>(msgs: &'a [(String, Value)], kind: &str) -> Vec<&'a Value> {
    let suffix = format!("/{kind}");
    msgs.iter()
        .filter(|(t, _)| t.ends_with(&suffix))
        .map(|(_, v)| v)
        .collect()
}
