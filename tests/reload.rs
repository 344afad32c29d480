//! Hot model reload against the real stack: `POST /v1/admin/reload` swaps in a new model
//! file while clients keep sending frames (none fails), refuses a corrupt file or one
//! whose metadata does not match its tensors with the reason (the old model keeps
//! serving), and `cyolo serve` does the same on SIGHUP.

mod common;

use common::process::{ServeProcess, eventually};
use common::senders::Senders;
use common::{Server, Setup, client, expect_error, json, metrics_text};
use complex_yolo::model::METADATA_KEY;
use complex_yolo::onnx;
use std::ops::ControlFlow;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicUsize, Ordering};
use std::time::Duration;

/// Writes the repository model to `to` with its metadata changed by `edit` (by rename,
/// as an operator replaces a served file).
fn write_variant(to: &Path, edit: impl FnOnce(&mut serde_json::Value)) {
    let mut model = onnx::read_model(common::MODEL).expect("repository model");
    let entry = model
        .metadata_props
        .iter_mut()
        .find(|e| e.key == METADATA_KEY)
        .expect("metadata entry");
    let mut meta: serde_json::Value = serde_json::from_str(&entry.value).unwrap();
    edit(&mut meta);
    entry.value = meta.to_string();
    let tmp = to.with_extension("tmp");
    onnx::write_model(&model, &tmp).unwrap();
    std::fs::rename(&tmp, to).unwrap();
}

fn replace_bytes(to: &Path, bytes: &[u8]) {
    let tmp = to.with_extension("tmp");
    std::fs::write(&tmp, bytes).unwrap();
    std::fs::rename(&tmp, to).unwrap();
}

async fn served_version(s: &Server) -> String {
    let v = json(client().get(s.url("/v1/model")).send().await.unwrap()).await;
    v["version"].as_str().unwrap().to_string()
}

async fn reload(s: &Server) -> reqwest::Response {
    client()
        .post(s.admin_url("/v1/admin/reload"))
        .send()
        .await
        .unwrap()
}

fn served_copy(dir: &Path) -> PathBuf {
    let path = dir.join("served.onnx");
    std::fs::copy(common::MODEL, &path).unwrap();
    path
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn reload_swaps_the_model_without_failing_a_frame_and_refuses_bad_files() {
    let dir = tempfile::tempdir().unwrap();
    let path = served_copy(dir.path());
    let s = Server::start(Setup {
        model: path.clone(),
        admin: true,
        ..Setup::default()
    })
    .await;
    let original = served_version(&s).await;

    // Clients keep sending frames through every reload below.
    let (ok, failed) = (Arc::new(AtomicUsize::new(0)), Arc::new(AtomicUsize::new(0)));
    let judge = {
        let (ok, failed) = (ok.clone(), failed.clone());
        move |sent: Result<reqwest::Response, reqwest::Error>| {
            let counter = match sent.expect("request sent").status() {
                reqwest::StatusCode::OK => ok.clone(),
                _ => failed.clone(),
            };
            async move {
                counter.fetch_add(1, Ordering::SeqCst);
                ControlFlow::Continue(())
            }
        }
    };
    let senders = Senders::start(3, s.url("/v1/detect"), judge);

    // A valid new model goes into service.
    write_variant(&path, |m| m["version"] = "reload-test-2".into());
    let r = reload(&s).await;
    assert_eq!(r.status(), 200);
    let report = json(r).await;
    assert_eq!(report["version"], "reload-test-2", "{report}");
    assert_eq!(report["previous_version"], original.as_str(), "{report}");
    assert_eq!(served_version(&s).await, "reload-test-2");

    // A corrupt file and one whose metadata contradicts its tensors are refused with the
    // reason; the model in service stays.
    replace_bytes(&path, b"this is not an ONNX model");
    let body = expect_error(reload(&s).await, 422, "model_rejected").await;
    let msg = body["error"].as_str().unwrap();
    assert!(
        msg.contains("old model keeps serving") && msg.contains("served.onnx"),
        "{msg}"
    );
    write_variant(&path, |m| {
        m["version"] = "wrong-grid".into();
        m["bev"]["rows"] = 96.into();
    });
    let body = expect_error(reload(&s).await, 422, "model_rejected").await;
    assert!(
        body["error"].as_str().unwrap().contains("served.onnx"),
        "{body}"
    );
    std::fs::remove_file(&path).unwrap();
    expect_error(reload(&s).await, 422, "model_rejected").await;
    assert_eq!(served_version(&s).await, "reload-test-2");

    // Frames kept flowing during all of it, every one answered.
    tokio::time::sleep(Duration::from_millis(300)).await;
    senders.stop().await;
    assert_eq!(
        failed.load(Ordering::SeqCst),
        0,
        "a frame failed during a reload"
    );
    assert!(ok.load(Ordering::SeqCst) > 3, "the senders ran");

    let text = metrics_text(&client(), &s).await;
    assert!(
        text.contains("cyolo_model_reloads_total{outcome=\"ok\"} 1"),
        "{text}"
    );
    assert!(
        text.contains("cyolo_model_reloads_total{outcome=\"refused\"} 3"),
        "{text}"
    );
    assert!(
        text.contains("version=\"reload-test-2\""),
        "model_info names the new model"
    );
    assert!(
        !text.contains(&format!("version=\"{original}\"")),
        "only the model in service"
    );
    s.stop().await;
}

#[tokio::test]
async fn a_service_without_a_model_file_refuses_reloads() {
    use complex_yolo::engine::fake::{self, FakeBackend};
    let backend = FakeBackend::new(fake::meta(64, 128, &[8, 16]));
    let service =
        complex_yolo::service::Service::from_backends(vec![Box::new(backend)], Default::default())
            .unwrap();
    let err = service.reload().await.unwrap_err();
    assert!(
        err.to_string().contains("not started from a model file"),
        "{err}"
    );
}

/// `cyolo serve` reloads the model file on SIGHUP and still exits 0 on SIGTERM.
#[tokio::test]
async fn serve_reloads_on_sighup() {
    let dir = tempfile::tempdir().unwrap();
    let path = served_copy(dir.path());
    let mut server = ServeProcess::start(&path, &["--workers", "1"])
        .ready()
        .await;
    let c = client();
    write_variant(&path, |m| m["version"] = "sighup-test".into());
    assert!(server.signal("HUP"), "SIGHUP sent");
    let reloaded = eventually(async || match c.get(server.url("/v1/model")).send().await {
        Ok(r) => r.text().await.is_ok_and(|b| b.contains("sighup-test")),
        Err(_) => false,
    })
    .await;
    assert!(reloaded, "SIGHUP put the new model in service");
    assert!(server.signal("TERM"), "SIGTERM sent");
    let status = server.wait_exit().await.expect("exits after SIGTERM");
    assert!(status.success(), "exits 0 on SIGTERM: {status}");
    assert!(server.log().contains("reload"), "{}", server.log());
}
