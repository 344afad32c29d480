//! `cyolo serve` as a real child process, for the tests of what only a process has:
//! signals (SIGHUP reload, SIGTERM drain), its exit status and its log.

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// A running `cyolo serve` on a free loopback port; killed when dropped.
pub struct ServeProcess {
    child: Child,
    port: u16,
    log: tempfile::NamedTempFile,
}

impl ServeProcess {
    /// Starts `cyolo serve --model model` on HTTP only, with `extra` flags, logging to a
    /// temporary file ([`ServeProcess::log`]).
    pub fn start(model: &Path, extra: &[&str]) -> ServeProcess {
        ServeProcess::start_with_env(model, extra, &[])
    }

    /// [`ServeProcess::start`] with the environment variables `env` set too.
    pub fn start_with_env(model: &Path, extra: &[&str], env: &[(&str, &str)]) -> ServeProcess {
        let port = std::net::TcpListener::bind("127.0.0.1:0")
            .unwrap()
            .local_addr()
            .unwrap()
            .port();
        let log = tempfile::NamedTempFile::new().unwrap();
        let child = Command::new(env!("CARGO_BIN_EXE_cyolo"))
            .args(["serve", "--model"])
            .arg(model)
            .args(["--http-addr", &format!("127.0.0.1:{port}")])
            .args(extra)
            .env_remove("CYOLO_GRPC_ADDR")
            .env_remove("CYOLO_ADMIN_ADDR")
            .envs(env.iter().copied())
            .env("RUST_LOG", "info")
            .env("CYOLO_LOG_FORMAT", "json")
            .current_dir(env!("CARGO_MANIFEST_DIR"))
            .stdout(Stdio::null())
            .stderr(log.reopen().unwrap())
            .spawn()
            .unwrap();
        ServeProcess { child, port, log }
    }

    /// `http://127.0.0.1:PORT{path}`.
    pub fn url(&self, path: &str) -> String {
        format!("http://127.0.0.1:{}{path}", self.port)
    }

    /// Sends signal `sig` (`"HUP"`, `"TERM"`) to the server; whether `kill` succeeded.
    pub fn signal(&self, sig: &str) -> bool {
        Command::new("kill")
            .args([format!("-{sig}"), self.child.id().to_string()])
            .status()
            .is_ok_and(|s| s.success())
    }

    /// Polls `/readyz` until it answers 200 (up to a minute).
    pub async fn wait_ready(&self, client: &reqwest::Client) -> bool {
        let url = self.url("/readyz");
        eventually(async || {
            client
                .get(&url)
                .send()
                .await
                .is_ok_and(|r| r.status() == 200)
        })
        .await
    }

    /// Waits until the server is ready ([`ServeProcess::wait_ready`]), failing the test
    /// with its log if it never is: `ServeProcess::start(..).ready().await`.
    pub async fn ready(self) -> ServeProcess {
        let up = self.wait_ready(&super::client()).await;
        assert!(up, "cyolo serve never became ready:\n{}", self.log());
        self
    }

    /// Waits up to a minute for the process to exit; its status, `None` if it did not.
    pub async fn wait_exit(&mut self) -> Option<std::process::ExitStatus> {
        let child = &mut self.child;
        if !eventually(async || child.try_wait().unwrap().is_some()).await {
            return None;
        }
        self.child.try_wait().unwrap()
    }

    /// What the server has logged so far (stderr, one JSON object a line).
    pub fn log(&self) -> String {
        std::fs::read_to_string(self.log.path()).unwrap_or_default()
    }
}

impl Drop for ServeProcess {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// Polls `check` every 100 ms for up to a minute; whether it came true.
pub async fn eventually(mut check: impl AsyncFnMut() -> bool) -> bool {
    for _ in 0..600 {
        if check().await {
            return true;
        }
        tokio::time::sleep(Duration::from_millis(100)).await;
    }
    false
}
