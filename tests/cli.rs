//! One shape everywhere (issue 26, item 4): `cyolo detect FRAME.bin` prints what
//! `POST /v1/detect` answers for the same frame (the file's stem as its frame id): the same
//! keys in the same order, the same counts and detections written the same way; only the
//! timings' values differ.

mod common;

use common::{KITTI, MODEL, Server, Setup, client};
use std::process::Command;

/// The positions of `keys` in `text` (as `"key"`), in the order they appear.
fn key_order<'a>(text: &str, keys: &[&'a str]) -> Vec<&'a str> {
    let mut found: Vec<(usize, &str)> = keys
        .iter()
        .filter_map(|k| text.find(&format!("\"{k}\"")).map(|i| (i, *k)))
        .collect();
    found.sort();
    found.into_iter().map(|(_, k)| k).collect()
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn cyolo_detect_prints_what_v1_detect_answers() {
    let path = format!("{KITTI}/velodyne/000003.bin");
    let out = Command::new(env!("CARGO_BIN_EXE_cyolo"))
        .args(["detect", &path, "--model", MODEL])
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .expect("cyolo detect runs");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let printed = String::from_utf8(out.stdout).unwrap();

    let s = Server::start(Setup::default()).await;
    let answered = client()
        .post(s.url("/v1/detect"))
        .header("content-type", "application/octet-stream")
        .header("x-frame-id", "000003")
        .body(std::fs::read(&path).unwrap())
        .send()
        .await
        .unwrap()
        .text()
        .await
        .unwrap();
    s.stop().await;

    let a: serde_json::Value = serde_json::from_str(&printed).expect("cyolo detect prints JSON");
    let b: serde_json::Value = serde_json::from_str(&answered).unwrap();
    let keys: Vec<&str> = b.as_object().unwrap().keys().map(String::as_str).collect();
    let mut printed_keys: Vec<&str> = a.as_object().unwrap().keys().map(String::as_str).collect();
    printed_keys.sort();
    let mut sorted = keys.clone();
    sorted.sort();
    assert_eq!(printed_keys, sorted, "the same keys\n{printed}\n{answered}");
    assert_eq!(
        key_order(&printed, &keys),
        key_order(&answered, &keys),
        "in the same order"
    );
    for k in keys.iter().filter(|k| **k != "timings_ms") {
        assert_eq!(a[k], b[k], "{k}");
    }
    assert!(!b["detections"].as_array().unwrap().is_empty());
    let timing_keys = |v: &serde_json::Value| {
        let mut k: Vec<String> = v["timings_ms"]
            .as_object()
            .unwrap()
            .keys()
            .cloned()
            .collect();
        k.sort();
        k
    };
    assert_eq!(timing_keys(&a), timing_keys(&b));
    // Numbers are written the same way: a detection's score as the server writes it.
    let score = b["detections"][0]["score"].to_string();
    assert!(printed.contains(&score) && score.len() < 12, "{score}");
}
