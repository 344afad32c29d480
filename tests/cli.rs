//! One shape everywhere (issue 26, item 4): `cyolo detect FRAME.bin` prints what
//! `POST /v1/detect` answers for the same frame (the file's stem as its frame id): the same
//! keys in the same order, the same counts and detections written the same way; only the
//! timings' values differ. Also the command line's own conduct: where it finds the
//! default model, and that a reader closing stdout early ends a command quietly.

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
    let request = client()
        .post(s.url("/v1/detect"))
        .header("content-type", "application/octet-stream")
        .header("x-frame-id", "000003")
        .body(std::fs::read(&path).unwrap());
    let answered = common::text(request).await;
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

/// `cyolo` at `exe`, run in `dir` with neither CYOLO_MODEL nor the eval variables set
/// (unless `env` sets them).
fn cyolo_in(
    exe: &std::path::Path,
    dir: &std::path::Path,
    args: &[&str],
    env: &[(&str, &str)],
) -> std::process::Output {
    Command::new(exe)
        .args(args)
        .current_dir(dir)
        .env_remove("CYOLO_MODEL")
        .env_remove("CYOLO_EVAL_PRED")
        .envs(env.iter().copied())
        .output()
        .expect("cyolo runs")
}

/// The model `cyolo info --json` read, run as `cyolo_in` runs it.
fn model_read(exe: &std::path::Path, dir: &std::path::Path) -> std::path::PathBuf {
    let out = cyolo_in(exe, dir, &["info", "--json"], &[]);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stderr}");
    let doc: serde_json::Value = serde_json::from_slice(&out.stdout).unwrap();
    doc["path"].as_str().unwrap().into()
}

/// Works from anywhere (issue 26, item 5): outside the checkout the built binary reads the
/// checkout's model, and a binary installed under a prefix reads
/// `PREFIX/share/complex-yolo/models/`, before the checkout's.
#[test]
fn the_default_model_is_found_next_to_the_binary() {
    let tmp = tempfile::tempdir_in(env!("CARGO_TARGET_TMPDIR")).unwrap();
    let built = std::path::Path::new(env!("CARGO_BIN_EXE_cyolo"));
    let read = model_read(built, tmp.path());
    assert_eq!(
        read.canonicalize().unwrap(),
        std::path::Path::new(MODEL).canonicalize().unwrap()
    );

    let prefix = tmp.path().join("prefix");
    let models = prefix.join("share/complex-yolo/models");
    std::fs::create_dir_all(prefix.join("bin")).unwrap();
    std::fs::create_dir_all(&models).unwrap();
    let exe = prefix.join("bin/cyolo");
    // A hard link where it can (the same file system), a copy else: not a symbolic link,
    // which the executable's path resolves through.
    if std::fs::hard_link(built, &exe).is_err() {
        std::fs::copy(built, &exe).unwrap();
    }
    std::fs::copy(MODEL, models.join("complex-yolo-v1.onnx")).unwrap();
    let read = model_read(&exe, tmp.path());
    assert_eq!(
        read,
        prefix.join("bin/../share/complex-yolo/models/complex-yolo-v1.onnx")
    );
    // CYOLO_MODEL (like --model) comes before any default.
    let out = cyolo_in(
        &exe,
        tmp.path(),
        &["info", "--json"],
        &[("CYOLO_MODEL", "nope.onnx")],
    );
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("nope.onnx"));
}

/// `cyolo eval` reads CYOLO_MODEL like the other commands; `--pred` given as a flag
/// wins over a CYOLO_MODEL exported for them, and the two given as flags are refused.
#[test]
fn eval_reads_cyolo_model() {
    let tmp = tempfile::tempdir().unwrap();
    let exe = std::path::Path::new(env!("CARGO_BIN_EXE_cyolo"));
    let pred = tmp.path().join("pred");
    std::fs::create_dir_all(&pred).unwrap();
    let pred = pred.to_str().unwrap();
    let base = ["eval", "--data", KITTI, "--limit", "1", "--out"];
    let args = |out: &str, more: &[&'static str]| -> Vec<String> {
        let mut v: Vec<String> = base.iter().map(|s| s.to_string()).collect();
        v.push(tmp.path().join(out).display().to_string());
        v.extend(more.iter().map(|s| s.to_string()));
        v
    };
    let run = |args: &[String], env: &[(&str, &str)]| {
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        cyolo_in(exe, tmp.path(), &args, env)
    };
    // The model from the environment: it runs, and writes its detections.
    let out = run(&args("m", &[]), &[("CYOLO_MODEL", MODEL)]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(tmp.path().join("m/pred").is_dir());
    assert!(tmp.path().join("m/eval.json").is_file());
    // --pred as a flag, CYOLO_MODEL exported (to a file that is not there): --pred wins.
    let mut a = args("p", &[]);
    a.extend(["--pred".to_string(), pred.to_string()]);
    let out = run(&a, &[("CYOLO_MODEL", "/nonexistent/model.onnx")]);
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert!(!tmp.path().join("p/pred").exists());
    // Both as flags: refused, saying so.
    a.extend(["--model".to_string(), MODEL.to_string()]);
    let out = run(&a, &[]);
    assert!(!out.status.success());
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(stderr.contains("exclude each other"), "{stderr}");
    // Neither: clap says what is missing.
    let out = run(&args("n", &[]), &[]);
    assert!(!out.status.success());
}

/// A reader that closes stdout before reading it all (`cyolo info MODEL | head -1`) ends
/// the command quietly: exit 0, no panic and no error on stderr. The pipe's read end is
/// closed before the command starts, so its first write already fails (the pipe's buffer
/// can not hide the closing, however little the command prints).
#[test]
fn a_closed_stdout_ends_a_command_quietly() {
    let frame = format!("{KITTI}/velodyne/000003.bin");
    let commands: [&[&str]; 3] = [
        &["info", MODEL],
        &["info", "--json", MODEL],
        &["detect", &frame, "--model", MODEL],
    ];
    for args in commands {
        let (reader, writer) = std::io::pipe().unwrap();
        drop(reader);
        let out = Command::new(env!("CARGO_BIN_EXE_cyolo"))
            .args(args)
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .stdout(writer)
            .output()
            .expect("cyolo runs");
        let stderr = String::from_utf8_lossy(&out.stderr);
        assert!(
            !stderr.contains("panicked") && !stderr.contains("Broken pipe"),
            "{args:?}: {stderr}"
        );
        assert!(!stderr.contains("Error:"), "{args:?}: {stderr}");
        assert_eq!(out.status.code(), Some(0), "{args:?}: {stderr}");
    }
    // Only stdout's closing is quiet: a command that fails still says so and exits 1.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = Command::new(env!("CARGO_BIN_EXE_cyolo"))
        .args(["info", "/nonexistent/model.onnx"])
        .stdout(writer)
        .output()
        .expect("cyolo runs");
    assert_eq!(out.status.code(), Some(1));
    assert!(String::from_utf8_lossy(&out.stderr).contains("nonexistent"));
}
