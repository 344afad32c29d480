//! The admin routes (`/v1/admin/*`) are safe by default: off on a server without API
//! keys (403 `forbidden` saying what to configure), served on an admin listener of their
//! own with `--admin-addr` (the HTTP port then refuses them, the admin listener serves
//! nothing else), behind the admin key there too when keys are configured. Real servers
//! over the fake backend, and `cyolo serve --admin-addr` as a process on the real model.

mod common;

use common::process::ServeProcess;
use common::{Server, Setup, client, expect_error, json, metrics_text};
use complex_yolo::auth::{KeySet, hash_key};
use std::sync::Arc;

const ADMIN_KEY: &str = "ops-5d2c7e9a1b3f4068";

fn admin_keys(dir: &tempfile::TempDir) -> Arc<KeySet> {
    let path = dir.path().join("keys.txt");
    std::fs::write(&path, format!("ops admin {}\n", hash_key(ADMIN_KEY))).unwrap();
    Arc::new(KeySet::load(&path).unwrap())
}

/// The reload counter of outcome `outcome` in `text`.
fn reloads(text: &str, outcome: &str) -> Option<u64> {
    let series = format!("cyolo_model_reloads_total{{outcome=\"{outcome}\"}} ");
    text.lines()
        .find_map(|l| l.strip_prefix(series.as_str())?.parse().ok())
}

#[tokio::test]
async fn without_keys_or_an_admin_listener_the_admin_routes_are_off() {
    let s = Server::start(Setup::fake()).await;
    let c = client();
    let body = expect_error(
        c.post(s.url("/v1/admin/reload")).send().await.unwrap(),
        403,
        "forbidden",
    )
    .await;
    let msg = body["error"].as_str().unwrap();
    assert!(
        msg.contains("admin routes are off")
            && msg.contains("--api-key-file")
            && msg.contains("--admin-addr"),
        "{msg}"
    );
    expect_error(
        c.get(s.url("/v1/admin/keys")).send().await.unwrap(),
        403,
        "forbidden",
    )
    .await;
    // Routing stays as documented: a wrong method 405, an unknown admin path 404.
    expect_error(
        c.get(s.url("/v1/admin/reload")).send().await.unwrap(),
        405,
        "method_not_allowed",
    )
    .await;
    expect_error(
        c.post(s.url("/v1/admin/nope")).send().await.unwrap(),
        404,
        "not_found",
    )
    .await;
    // No reload was tried; the other routes serve.
    let text = metrics_text(&c, &s).await;
    assert_eq!(reloads(&text, "ok"), Some(0), "{text}");
    assert_eq!(reloads(&text, "refused"), Some(0), "{text}");
    assert_eq!(
        c.get(s.url("/v1/model")).send().await.unwrap().status(),
        200
    );
    s.stop().await;
}

#[tokio::test]
async fn an_admin_listener_serves_the_admin_routes_and_only_those() {
    let s = Server::start(Setup {
        admin: true,
        ..Setup::fake()
    })
    .await;
    let c = client();
    // The HTTP port refuses them and says where they are.
    let body = expect_error(
        c.post(s.url("/v1/admin/reload")).send().await.unwrap(),
        403,
        "forbidden",
    )
    .await;
    assert!(
        body["error"].as_str().unwrap().contains("admin listener"),
        "{body}"
    );
    // The admin listener serves them: the key list (no keys configured), and a reload
    // that this fake service (no model file) refuses with the reason.
    let list = json(c.get(s.admin_url("/v1/admin/keys")).send().await.unwrap()).await;
    assert_eq!(list["enabled"], false, "{list}");
    let body = expect_error(
        c.post(s.admin_url("/v1/admin/reload"))
            .send()
            .await
            .unwrap(),
        422,
        "model_rejected",
    )
    .await;
    assert!(
        body["error"].as_str().unwrap().contains("model file"),
        "{body}"
    );
    // And nothing else.
    for path in ["/v1/model", "/metrics", "/healthz", "/openapi.json"] {
        let body = expect_error(
            c.get(s.admin_url(path)).send().await.unwrap(),
            404,
            "not_found",
        )
        .await;
        assert!(
            body["error"].as_str().unwrap().contains("/v1/admin/* only"),
            "{path}: {body}"
        );
    }
    let text = metrics_text(&c, &s).await;
    assert_eq!(reloads(&text, "refused"), Some(1), "{text}");
    s.stop().await;
}

#[tokio::test]
async fn with_keys_the_admin_listener_needs_the_admin_key_too() {
    let dir = tempfile::tempdir().unwrap();
    let s = Server::start(Setup {
        admin: true,
        auth: Some(admin_keys(&dir)),
        ..Setup::fake()
    })
    .await;
    let c = client();
    let url = s.admin_url("/v1/admin/keys");
    expect_error(c.get(&url).send().await.unwrap(), 401, "unauthorized").await;
    let list = json(c.get(&url).bearer_auth(ADMIN_KEY).send().await.unwrap()).await;
    assert_eq!(list["enabled"], true, "{list}");
    assert_eq!(list["clients"][0]["name"], "ops", "{list}");
    // The HTTP port refuses them even to the admin key: they live on the other listener.
    let r = c
        .get(s.url("/v1/admin/keys"))
        .bearer_auth(ADMIN_KEY)
        .send()
        .await
        .unwrap();
    expect_error(r, 403, "forbidden").await;
    s.stop().await;
}

/// `cyolo serve --admin-addr` on the real model: the reload answers on the admin address
/// and is refused on the HTTP port; `CYOLO_ADMIN_ADDR` sets it too.
#[tokio::test]
async fn serve_takes_an_admin_address() {
    let free_port = || {
        std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port()
    };
    let admin = format!("127.0.0.1:{}", free_port());
    let model = std::path::Path::new(common::MODEL);
    let mut server = ServeProcess::start(model, &["--workers", "1", "--admin-addr", &admin])
        .ready()
        .await;
    let c = client();
    let r = c.post(server.url("/v1/admin/reload")).send().await.unwrap();
    expect_error(r, 403, "forbidden").await;
    let r = c
        .post(format!("http://{admin}/v1/admin/reload"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200, "{}", server.log());
    let report = json(r).await;
    assert!(report["version"].is_string(), "{report}");
    assert!(server.signal("TERM"));
    assert!(server.wait_exit().await.is_some_and(|s| s.success()));
    let log = server.log();
    assert!(log.contains("admin listening"), "{log}");

    // The same from the environment.
    let admin = format!("127.0.0.1:{}", free_port());
    let mut server = ServeProcess::start_with_env(
        model,
        &["--workers", "1"],
        &[("CYOLO_ADMIN_ADDR", admin.as_str())],
    )
    .ready()
    .await;
    let r = c
        .post(format!("http://{admin}/v1/admin/reload"))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200, "{}", server.log());
    assert!(server.signal("TERM"));
    assert!(server.wait_exit().await.is_some_and(|s| s.success()));
}
