//! `cyolo background` on the real static capture `vlp-16-test-90deg-1-50-frames.pcap`
//! (Kitware's VeloView test data, an indoor scene that stands still for most of its 49
//! rotations): the learned background and the objects found, as the command prints and
//! writes them (`--json`). Fails under CI when the captures are missing.

use serde_json::Value;
use std::process::Command;

#[test]
fn the_static_capture_is_background_once_learned() {
    let Some(dir) = crate::common::data_dir() else {
        return;
    };
    let pcap = dir.join("vlp-16-test-90deg-1-50-frames.pcap");
    let out = tempfile::tempdir().unwrap();
    let json = out.path().join("background.json");
    let run = Command::new(env!("CARGO_BIN_EXE_cyolo"))
        .arg("background")
        .arg("--pcap")
        .arg(&pcap)
        .args(["--sensor", "vlp-16", "--json"])
        .arg(&json)
        .output()
        .expect("run cyolo background");
    let stdout = String::from_utf8_lossy(&run.stdout);
    let stderr = String::from_utf8_lossy(&run.stderr);
    assert!(run.status.success(), "{stdout}\n{stderr}");
    // The packets say HDL-32E; the configured VLP-16 wins, and the command says so.
    assert!(stderr.contains("the packets say hdl-32e"), "{stderr}");
    let v: Value = serde_json::from_slice(&std::fs::read(&json).unwrap()).unwrap();
    let rotations = v["rotations"].as_array().unwrap();
    assert_eq!(rotations.len(), 49, "complete rotations");
    let f = |k: usize, key: &str| rotations[k][key].as_f64().unwrap();
    // Nothing is known before learn_rotations (10) rotations have been seen ...
    for k in 0..9 {
        assert_eq!(f(k, "unknown_fraction"), 1.0, "rotation {k}");
        assert_eq!(f(k, "learned_fraction"), 0.0, "rotation {k}");
    }
    // ... then the cells are learned and the still scene is background.
    assert_eq!(
        v["learned_after_rotations"], 10,
        "{}",
        v["learned_after_rotations"]
    );
    for r in &rotations[12..30] {
        let g = |key: &str| r[key].as_f64().unwrap();
        assert!(g("learned_fraction") > 0.95, "{r}");
        assert!(g("background_fraction") > 0.99, "{r}");
        assert!(g("foreground_fraction") < 0.01, "{r}");
    }
    let mean = v["mean_background_fraction_learned"].as_f64().unwrap();
    assert!(mean > 0.98, "{mean}");
    // Something in the scene changes near the end (the foreground grows), and the last
    // rotation's foreground gives clusters of at least the minimum points.
    assert!(f(48, "foreground_fraction") > f(20, "foreground_fraction"));
    let objects = v["objects"].as_array().unwrap();
    assert!(!objects.is_empty(), "{stdout}");
    for o in objects {
        assert!(o["points"].as_u64().unwrap() >= 5, "{o}");
        let class = o["class"].as_str().unwrap();
        assert!(
            ["Car", "Pedestrian", "Cyclist", "Unknown"].contains(&class),
            "{o}"
        );
        // Indoors: every object within the room.
        assert!(
            o["x"].as_f64().unwrap().hypot(o["y"].as_f64().unwrap()) < 15.0,
            "{o}"
        );
    }
    assert!(stdout.contains("learned after 10 rotations"), "{stdout}");
}
