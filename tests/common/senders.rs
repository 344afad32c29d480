//! Clients that keep sending frames while a test does something to the server (reload,
//! SIGTERM): one task per sender, each POSTing its own frame to `/v1/detect` back to back
//! until the test stops them or the sender's judge says to stop.

use super::{client, frame};
use std::future::Future;
use std::ops::ControlFlow;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use tokio::task::JoinHandle;

/// Running senders; [`Senders::stop`] ends them and waits for each.
pub struct Senders {
    stop: Arc<AtomicBool>,
    tasks: Vec<JoinHandle<()>>,
}

impl Senders {
    /// Starts `n` senders to `url`, sender `i` sending [`frame`]`(i)`. Every send's result
    /// goes to `judge`, which records it and says whether the sender goes on.
    pub fn start<J, F>(n: usize, url: String, judge: J) -> Senders
    where
        J: Fn(Result<reqwest::Response, reqwest::Error>) -> F + Clone + Send + Sync + 'static,
        F: Future<Output = ControlFlow<()>> + Send,
    {
        let stop = Arc::new(AtomicBool::new(false));
        let tasks = (0..n)
            .map(|i| {
                let (stop, url, judge) = (stop.clone(), url.clone(), judge.clone());
                tokio::spawn(async move {
                    let (c, body) = (client(), frame(i));
                    while !stop.load(Ordering::SeqCst) {
                        let sent = c
                            .post(&url)
                            .header("content-type", "application/octet-stream")
                            .body(body.clone())
                            .send()
                            .await;
                        if judge(sent).await.is_break() {
                            break;
                        }
                    }
                })
            })
            .collect();
        Senders { stop, tasks }
    }

    /// Stops every sender after its request in flight and waits for them (a sender's
    /// panic fails the test here).
    pub async fn stop(self) {
        self.stop.store(true, Ordering::SeqCst);
        for t in self.tasks {
            t.await.expect("a sender panicked");
        }
    }
}
