//! `cyolo track-pool` on real `cyolo track-eval` output: two pole-mounted sequences of
//! different seeds, scored with the shipped model through the roadside path, pool to
//! their summed counts (MOTA of the sums, the breakdown summed too); a run scored with
//! another region or another model file is refused by name, as are a path given twice and
//! a file that is not a track-eval result, and nothing is written then.

use complex_yolo::synth::{SequenceConfig, SynthConfig, generate_sequences};
use complex_yolo::velodyne::SensorType;
use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn cyolo(args: &[&str], paths: &[&Path]) -> Output {
    let mut cmd = Command::new(env!("CARGO_BIN_EXE_cyolo"));
    cmd.args(args)
        .args(paths)
        .current_dir(env!("CARGO_MANIFEST_DIR"));
    cmd.output().expect("cyolo runs")
}

fn ok(o: &Output) -> String {
    let stdout = String::from_utf8_lossy(&o.stdout).to_string();
    assert!(
        o.status.success(),
        "{stdout}\n{}",
        String::from_utf8_lossy(&o.stderr)
    );
    stdout
}

fn refused(o: &Output) -> String {
    assert!(
        !o.status.success(),
        "{}",
        String::from_utf8_lossy(&o.stdout)
    );
    String::from_utf8_lossy(&o.stderr).to_string()
}

/// A pole-mounted HDL-32E sequence of 30 frames, tracked with `--region REGION` and
/// `--model MODEL`; the folder holding its track_eval.json.
fn scored(root: &Path, seed: u64, region: &str, model: &Path) -> PathBuf {
    let data = root.join(format!("pole-{seed}"));
    if !data.exists() {
        let cfg = SequenceConfig {
            synth: SynthConfig {
                frames: 30,
                seed,
                threads: 2,
                out: data.clone(),
                sensor: SensorType::Hdl32e,
                mount: complex_yolo::synth::Mount::Pole { height: 5.0 },
                ..SynthConfig::default()
            },
            sequences: 1,
            dt_s: 0.1,
        };
        generate_sequences(&cfg).unwrap();
    }
    let name = model.file_stem().unwrap().to_string_lossy();
    let out = root.join(format!("eval-{seed}-{region}-{name}"));
    ok(&cyolo(
        &[
            "track-eval",
            "--level",
            "synth",
            "--cover",
            "surround",
            "--background",
            "learn",
            "--fov",
            "false",
            "--region",
            region,
            "--data",
        ],
        &[&data, Path::new("--model"), model, Path::new("--out"), &out],
    ));
    out
}

fn json(path: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(path).unwrap()).unwrap()
}

#[test]
fn track_pool_sums_two_evaluations_and_refuses_mixed_rules() {
    let dir = tempfile::tempdir().unwrap();
    let shipped = Path::new(env!("CARGO_MANIFEST_DIR")).join("models/complex-yolo-v1.onnx");
    let a = scored(dir.path(), 51, "circle", &shipped);
    let b = scored(dir.path(), 52, "circle", &shipped);
    let pooled = dir.path().join("pooled");
    let stdout = ok(&cyolo(
        &["track-pool"],
        &[&a, &b.join("track_eval.json"), Path::new("--out"), &pooled],
    ));
    assert!(
        stdout.contains("Pooled over 2 track-eval runs (60 frames)"),
        "{stdout}"
    );
    assert!(stdout.contains("| **pooled** | 60 |"), "{stdout}");
    assert!(stdout.contains("| class | 0–10 m | 10–20 m |"), "{stdout}");

    let (ja, jb) = (
        json(&a.join("track_eval.json")),
        json(&b.join("track_eval.json")),
    );
    let p = json(&pooled.join("track_pool.json"));
    assert!(pooled.join("track_pool.md").is_file());
    assert_eq!(p["region"], "circle");
    assert_eq!(p["cover"], "surround");
    assert_eq!(p["frames"], 60);
    let n = |j: &serde_json::Value, path: &[&str]| -> u64 {
        path.iter().fold(j, |v, k| &v[*k]).as_u64().unwrap()
    };
    for class in ["Car", "Pedestrian", "Cyclist"] {
        for key in [
            "gt",
            "matches",
            "false_positives",
            "misses",
            "id_switches",
            "idtp",
        ] {
            let path = ["classes", class, key];
            assert_eq!(n(&p, &path), n(&ja, &path) + n(&jb, &path), "{class} {key}");
        }
    }
    for key in ["gt", "matches", "false_positives", "misses", "id_switches"] {
        let path = ["overall", key];
        assert_eq!(n(&p, &path), n(&ja, &path) + n(&jb, &path), "overall {key}");
    }
    let car = &p["classes"]["Car"];
    assert!(n(&p, &["classes", "Car", "gt"]) > 20, "{car}");
    // The pooled MOTA is that of the summed counts.
    let errors = ["misses", "false_positives", "id_switches"]
        .iter()
        .map(|k| n(&p, &["overall", k]))
        .sum::<u64>() as f64;
    let mota = 1.0 - errors / n(&p, &["overall", "gt"]) as f64;
    let got = p["overall"]["mota"].as_f64().unwrap();
    assert!((got - mota).abs() < 1e-9, "{got} against {mota}");
    // The breakdown is summed band by band.
    for band in 0..4 {
        let g = |j: &serde_json::Value| {
            j["classes"]["Car"]["breakdown"]["range"][band]["gt"]
                .as_u64()
                .unwrap()
        };
        assert_eq!(g(&p), g(&ja) + g(&jb), "band {band}");
    }

    // A run scored in another region does not add up with these.
    let other = scored(dir.path(), 52, "model", &shipped);
    let refused_out = dir.path().join("refused");
    let err = refused(&cyolo(
        &["track-pool"],
        &[&a, &other, Path::new("--out"), &refused_out],
    ));
    assert!(err.contains("different region"), "{err}");
    assert!(!refused_out.exists(), "nothing is written when refused");
    // Nor one counted from another frame (`--score-from`).
    let mut later = jb.clone();
    later["score_from_frame"] = 10.into();
    let later_dir = dir.path().join("later");
    std::fs::create_dir_all(&later_dir).unwrap();
    std::fs::write(later_dir.join("track_eval.json"), later.to_string()).unwrap();
    let err = refused(&cyolo(&["track-pool"], &[&a, &later_dir]));
    assert!(err.contains("different first counted frames"), "{err}");
    // Nor one of another model file, though its name in the metadata is the same.
    let copy = dir.path().join("copy.onnx");
    std::fs::copy(&shipped, &copy).unwrap();
    let other = scored(dir.path(), 52, "circle", &copy);
    let err = refused(&cyolo(&["track-pool"], &[&a, &other]));
    assert!(err.contains("different model files"), "{err}");
    // The same run twice, and a file that is not a track-eval result.
    let err = refused(&cyolo(&["track-pool"], &[&a, &a.join("track_eval.json")]));
    assert!(err.contains("given twice"), "{err}");
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{\"classes\": {\"Car\": {\"gt\": 3}}}").unwrap();
    let err = refused(&cyolo(&["track-pool"], &[&bad]));
    assert!(err.contains("not a track-eval count object"), "{err}");
    let err = refused(&cyolo(&["track-pool"], &[&dir.path().join("missing")]));
    assert!(err.contains("reading"), "{err}");
}
