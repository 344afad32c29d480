//! SIGTERM under load (issue 13, item 4): `cyolo serve` with clients sending frames as
//! fast as it answers them gets SIGTERM, stops accepting, answers every frame it took,
//! and exits 0. The server's own count of answered frames (its last log line) must equal
//! the answers the clients received: none was lost in the drain.

mod common;

use common::MODEL;
use common::process::{ServeProcess, eventually};
use common::senders::Senders;
use std::ops::ControlFlow;
use std::path::Path;
use std::sync::Arc;
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::Duration;

/// What the clients saw.
#[derive(Default)]
struct Seen {
    ok: AtomicU64,
    /// 503 `unavailable`: refused while shutting down (counted by the server too).
    refused: AtomicU64,
    /// Any other answer: a failure of the drain.
    other: std::sync::Mutex<Vec<String>>,
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn sigterm_under_load_answers_every_accepted_frame_and_exits_0() {
    let mut server = ServeProcess::start(Path::new(MODEL), &[]).ready().await;

    let seen = Arc::new(Seen::default());
    let judge = {
        let seen = seen.clone();
        move |sent: Result<reqwest::Response, reqwest::Error>| {
            let seen = seen.clone();
            async move {
                match sent {
                    Ok(r) if r.status() == 200 => {
                        // The answer counts once its body has arrived whole.
                        if r.bytes().await.is_ok() {
                            seen.ok.fetch_add(1, Ordering::SeqCst);
                        }
                    }
                    Ok(r) => {
                        let status = r.status();
                        let text = r.text().await.unwrap_or_default();
                        if status == 503 && text.contains("\"unavailable\"") {
                            seen.refused.fetch_add(1, Ordering::SeqCst);
                        } else {
                            seen.other.lock().unwrap().push(format!("{status}: {text}"));
                        }
                    }
                    // The listener is closed: the server no longer accepts.
                    Err(e) if e.is_connect() => return ControlFlow::Break(()),
                    // Closed before the request was read (a keep-alive race): not taken.
                    Err(_) => tokio::time::sleep(Duration::from_millis(5)).await,
                }
                ControlFlow::Continue(())
            }
        }
    };
    let senders = Senders::start(4, server.url("/v1/detect"), judge);
    let busy = eventually(async || seen.ok.load(Ordering::SeqCst) >= 12).await;
    assert!(busy, "frames were answered before the signal");
    assert!(server.signal("TERM"), "SIGTERM sent");
    let status = server.wait_exit().await.expect("exits after SIGTERM");
    senders.stop().await;
    assert!(status.success(), "exit status {status}\n{}", server.log());
    let other = seen.other.lock().unwrap().clone();
    assert!(other.is_empty(), "answers other than 200 / 503: {other:?}");

    // The server's own totals, from its last words.
    let log = server.log();
    let drained: serde_json::Value = log
        .lines()
        .filter_map(|l| serde_json::from_str::<serde_json::Value>(l).ok())
        .find(|v| {
            v["message"]
                .as_str()
                .is_some_and(|m| m.starts_with("drained"))
        })
        .unwrap_or_else(|| panic!("no drain line in the log:\n{log}"));
    assert_eq!(
        drained["answered"].as_u64(),
        Some(seen.ok.load(Ordering::SeqCst)),
        "every frame the server answered reached its client: {drained}"
    );
    assert_eq!(
        drained["refused"].as_u64(),
        Some(seen.refused.load(Ordering::SeqCst)),
        "{drained}"
    );
}
