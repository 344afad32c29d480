//! `cyolo synth --sensor-spec FILE.yaml` as a user runs it (issue 25): the shipped spec of
//! a built-in model writes the same files, byte for byte, as `--sensor NAME`; a custom
//! spec (set by its environment variable) makes sequences whose `synth.json` records the
//! whole spec; a bad file, a spec with `--sensor` and a spec with `--pcap` are refused
//! with a clear error and nothing written.

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn cyolo(args: &[&str], env: &[(&str, &str)]) -> Output {
    Command::new(env!("CARGO_BIN_EXE_cyolo"))
        .arg("synth")
        .args(args)
        .env_remove("CYOLO_SYNTH_SENSOR")
        .env_remove("CYOLO_SYNTH_SENSOR_SPEC")
        .envs(env.iter().copied())
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .output()
        .unwrap()
}

fn ok(out: &Output) -> String {
    let text = String::from_utf8_lossy(&out.stdout).to_string();
    assert!(
        out.status.success(),
        "{text}\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
    text
}

fn refused(out: &Output) -> String {
    assert!(
        !out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    String::from_utf8_lossy(&out.stderr).to_string()
}

/// Every file under `dir/sub`, by name.
fn files(dir: &Path, sub: &str) -> Vec<(PathBuf, Vec<u8>)> {
    let mut out: Vec<_> = std::fs::read_dir(dir.join(sub))
        .unwrap()
        .map(|e| {
            let p = e.unwrap().path();
            (p.file_name().unwrap().into(), std::fs::read(&p).unwrap())
        })
        .collect();
    out.sort();
    out
}

fn manifest(dir: &Path) -> serde_json::Value {
    serde_json::from_slice(&std::fs::read(dir.join("synth.json")).unwrap()).unwrap()
}

#[test]
fn a_builtin_models_spec_file_writes_the_same_bytes() {
    let tmp = tempfile::tempdir().unwrap();
    let (a, b) = (tmp.path().join("builtin"), tmp.path().join("spec"));
    let common = ["--frames", "2", "--seed", "4", "--mount", "pole:5"];
    let a_str = a.to_str().unwrap();
    let b_str = b.to_str().unwrap();
    ok(&cyolo(
        &[&common[..], &["--out", a_str, "--sensor", "vlp-16"]].concat(),
        &[],
    ));
    let said = ok(&cyolo(
        &[
            &common[..],
            &[
                "--out",
                b_str,
                "--sensor-spec",
                "configs/sensors/vlp-16.yaml",
            ],
        ]
        .concat(),
        &[],
    ));
    assert!(said.contains("2 vlp-16 frames"), "{said}");
    for sub in ["velodyne", "label_2", "calib", "ImageSets"] {
        let (fa, fb) = (files(&a, sub), files(&b, sub));
        assert!(!fa.is_empty(), "{sub}");
        assert!(fa == fb, "{sub} differs");
    }
    assert!(files(&a, "velodyne")[0].1.len() > 16 * 1000);
    let (ja, jb) = (manifest(&a), manifest(&b));
    assert_eq!(ja["config"]["sensor"], "vlp-16");
    assert!(ja["config"].get("sensor_spec").is_none());
    assert_eq!(jb["config"]["sensor_spec"]["name"], "vlp-16");
    assert_eq!(jb["config"]["sensor_spec"]["elevations_deg"][1], 1.0);
    assert!(jb["config"].get("sensor").is_none());
    assert_eq!(ja["lidar"]["elevations_deg"], jb["lidar"]["elevations_deg"]);
    assert_eq!(ja["level_poses"], jb["level_poses"]);
}

#[test]
fn a_custom_spec_makes_sequences_that_record_it() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("seq");
    let said = ok(&cyolo(
        &[
            "--sequence",
            "--sequences",
            "1",
            "--frames",
            "2",
            "--mount",
            "pole:6",
            "--out",
            out.to_str().unwrap(),
        ],
        &[("CYOLO_SYNTH_SENSOR_SPEC", "configs/sensors/example-40.yaml")],
    ));
    assert!(said.contains("1 example-40 sequences"), "{said}");
    let j = manifest(&out);
    let spec = &j["config"]["synth"]["sensor_spec"];
    assert_eq!(spec["name"], "example-40");
    assert_eq!(spec["elevations_deg"].as_array().unwrap().len(), 40);
    assert_eq!(spec["firing_rate_hz"], 18000.0);
    assert_eq!(j["lidar"]["sensor"], "example-40");
    assert_eq!(j["lidar"]["beams"], 40);
    assert_eq!(j["lidar"]["model"], "simulated sensor spec example-40");
    let frames = files(&out, "training/velodyne/0000");
    assert_eq!(frames.len(), 2);
    // 16-byte points, at most one per laser and firing (40 × 1800).
    for (_, bytes) in &frames {
        assert!(bytes.len().is_multiple_of(16) && bytes.len() > 16 * 10_000);
        assert!(bytes.len() <= 16 * 40 * 1800);
    }
}

#[test]
fn bad_specs_and_spec_with_sensor_or_pcap_are_refused() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("never");
    let out_str = out.to_str().unwrap();
    let bad = tmp.path().join("bad.yaml");
    let good = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("configs/sensors/vlp-16.yaml"),
    )
    .unwrap();
    for (text, field) in [
        (
            good.replace("rotation_hz: 10", "rotation_hz: 10\nspin: 2"),
            "spin",
        ),
        (
            good.replace("min_range_m: 1", "min_range_m: -1"),
            "min_range_m",
        ),
        (
            good.replace("elevations_deg: [-15,", "elevations_deg: [-95,"),
            "elevations_deg[0]",
        ),
    ] {
        std::fs::write(&bad, text).unwrap();
        let err = refused(&cyolo(
            &[
                "--out",
                out_str,
                "--frames",
                "1",
                "--sensor-spec",
                bad.to_str().unwrap(),
            ],
            &[],
        ));
        assert!(err.contains(field) && err.contains("bad.yaml"), "{err}");
        assert!(!out.exists(), "{err}");
    }
    let spec = "configs/sensors/vlp-16.yaml";
    let err = refused(&cyolo(
        &[
            "--out",
            out_str,
            "--sensor",
            "vlp-16",
            "--sensor-spec",
            spec,
        ],
        &[],
    ));
    assert!(err.contains("--sensor-spec"), "{err}");
    let pcap = tmp.path().join("x.pcap");
    let err = refused(&cyolo(
        &[
            "--sequence",
            "--sequences",
            "1",
            "--frames",
            "1",
            "--sensor-spec",
            spec,
            "--pcap",
            pcap.to_str().unwrap(),
        ],
        &[],
    ));
    assert!(err.contains("no packet format"), "{err}");
    assert!(!pcap.exists() && !out.exists());
}
