//! A small Chrome DevTools Protocol client for the browser test: headless Chromium in a
//! fresh profile ([`Chromium`], killed with its whole process group on drop) and one page
//! driven over the browser's WebSocket ([`Cdp`], [`Page`]).
//!
//! Only what the viewer test needs: open a page target, navigate, evaluate an expression,
//! capture a screenshot, and collect the events that arrive meanwhile (uncaught
//! exceptions, console messages).

use futures_util::{SinkExt, StreamExt};
use serde_json::{Value, json};
use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::sync::{Arc, Mutex, mpsc};
use std::time::Duration;
use tokio::net::TcpStream;
use tokio_tungstenite::tungstenite::Message;
use tokio_tungstenite::{MaybeTlsStream, WebSocketStream};

/// Longest wait for one DevTools answer.
const CALL_TIMEOUT: Duration = Duration::from_secs(30);

/// The Chromium binary: `$CYOLO_CHROMIUM`, else `chromium` or `chromium-browser` on `PATH`.
pub fn find_chromium() -> Option<PathBuf> {
    if let Some(p) = std::env::var_os("CYOLO_CHROMIUM") {
        return Some(PathBuf::from(p));
    }
    let path = std::env::var_os("PATH")?;
    std::env::split_paths(&path)
        .flat_map(|dir| ["chromium", "chromium-browser"].map(|name| dir.join(name)))
        .find(|p| p.is_file())
}

/// A headless Chromium with remote debugging on a free port and a throw-away profile.
pub struct Chromium {
    child: Child,
    /// The browser's DevTools WebSocket (`ws://127.0.0.1:PORT/devtools/browser/ID`).
    pub ws_url: String,
    stderr: Arc<Mutex<Vec<String>>>,
    _profile: tempfile::TempDir,
}

impl Chromium {
    /// Starts `binary` headless (its own process group) and waits for the `DevTools
    /// listening on ws://...` line of its stderr.
    pub fn launch(binary: &Path, width: u32, height: u32) -> Chromium {
        use std::os::unix::process::CommandExt;
        let profile = tempfile::tempdir().expect("a temporary profile directory");
        let mut child = Command::new(binary)
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-background-networking",
                "--disable-dev-shm-usage",
                "--no-first-run",
                "--no-default-browser-check",
                "--remote-debugging-port=0",
                &format!("--window-size={width},{height}"),
                &format!("--user-data-dir={}", profile.path().display()),
                "about:blank",
            ])
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .process_group(0)
            .spawn()
            .unwrap_or_else(|e| panic!("starting {}: {e}", binary.display()));
        // Read stderr for the whole life of the browser (a full pipe would block it),
        // handing the DevTools address over once it appears.
        let stderr = Arc::new(Mutex::new(Vec::new()));
        let (tx, rx) = mpsc::channel();
        let pipe = child.stderr.take().expect("piped stderr");
        let lines = stderr.clone();
        std::thread::spawn(move || {
            for line in BufReader::new(pipe).lines().map_while(Result::ok) {
                if let Some(at) = line.find("ws://")
                    && line.contains("DevTools listening on")
                {
                    let _ = tx.send(line[at..].trim().to_string());
                }
                let mut kept = lines.lock().unwrap();
                kept.push(line);
                if kept.len() > 200 {
                    kept.remove(0);
                }
            }
        });
        let mut browser = Chromium {
            child,
            ws_url: String::new(),
            stderr,
            _profile: profile,
        };
        match rx.recv_timeout(Duration::from_secs(60)) {
            Ok(url) => browser.ws_url = url,
            Err(_) => panic!(
                "{} printed no DevTools address within 60 s; its stderr:\n{}",
                binary.display(),
                browser.stderr_tail()
            ),
        }
        browser
    }

    /// The last lines Chromium wrote to stderr (for failure messages).
    pub fn stderr_tail(&self) -> String {
        self.stderr.lock().unwrap().join("\n")
    }
}

impl Drop for Chromium {
    fn drop(&mut self) {
        // The browser and its renderer, GPU and zygote processes share the process group
        // it was started in; kill them all, then reap the browser.
        let group = format!("-{}", self.child.id());
        let _ = Command::new("kill")
            .args(["-KILL", "--", &group])
            .stderr(Stdio::null())
            .status();
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// A DevTools connection to the browser (flat sessions: one socket for every target).
pub struct Cdp {
    ws: WebSocketStream<MaybeTlsStream<TcpStream>>,
    next_id: u64,
    /// Events received so far (`method`, `params`, `sessionId`), oldest first.
    pub events: Vec<Value>,
}

impl Cdp {
    /// Connects to a browser's DevTools WebSocket.
    pub async fn connect(ws_url: &str) -> Cdp {
        let (ws, _) = tokio_tungstenite::connect_async(ws_url)
            .await
            .unwrap_or_else(|e| panic!("connecting to DevTools at {ws_url}: {e}"));
        Cdp {
            ws,
            next_id: 1,
            events: Vec::new(),
        }
    }

    /// Sends one command (to a page when `session` is given) and waits for its answer,
    /// keeping the events that arrive meanwhile; the `result`, or the protocol's error.
    pub async fn call(
        &mut self,
        session: Option<&str>,
        method: &str,
        params: Value,
    ) -> Result<Value, String> {
        let id = self.next_id;
        self.next_id += 1;
        let mut msg = json!({ "id": id, "method": method, "params": params });
        if let Some(s) = session {
            msg["sessionId"] = json!(s);
        }
        self.ws
            .send(Message::text(msg.to_string()))
            .await
            .map_err(|e| format!("{method}: sending: {e}"))?;
        let deadline = tokio::time::Instant::now() + CALL_TIMEOUT;
        loop {
            let next = tokio::time::timeout_at(deadline, self.ws.next())
                .await
                .map_err(|_| format!("{method}: no answer within {CALL_TIMEOUT:?}"))?;
            let text = match next {
                Some(Ok(Message::Text(t))) => t,
                Some(Ok(Message::Close(_))) | None => {
                    return Err(format!("{method}: DevTools closed the connection"));
                }
                Some(Ok(_)) => continue,
                Some(Err(e)) => return Err(format!("{method}: {e}")),
            };
            let v: Value = serde_json::from_str(&text).map_err(|e| format!("{method}: {e}"))?;
            if v["id"] == json!(id) {
                return match v.get("error") {
                    Some(e) => Err(format!("{method}: {e}")),
                    None => Ok(v["result"].clone()),
                };
            }
            if v.get("method").is_some() {
                self.events.push(v);
            }
        }
    }

    /// Opens a new page target of `width` × `height` CSS pixels and attaches to it,
    /// with the `Page` and `Runtime` domains enabled.
    pub async fn open_page(&mut self, width: u32, height: u32) -> Page {
        let target = self
            .call(None, "Target.createTarget", json!({ "url": "about:blank" }))
            .await
            .expect("Target.createTarget");
        let target_id = target["targetId"].as_str().expect("targetId").to_string();
        let attached = self
            .call(
                None,
                "Target.attachToTarget",
                json!({ "targetId": target_id, "flatten": true }),
            )
            .await
            .expect("Target.attachToTarget");
        let session = attached["sessionId"]
            .as_str()
            .expect("sessionId")
            .to_string();
        for method in ["Page.enable", "Runtime.enable"] {
            self.call(Some(&session), method, json!({}))
                .await
                .unwrap_or_else(|e| panic!("{e}"));
        }
        self.call(
            Some(&session),
            "Emulation.setDeviceMetricsOverride",
            json!({ "width": width, "height": height, "deviceScaleFactor": 1, "mobile": false }),
        )
        .await
        .expect("Emulation.setDeviceMetricsOverride");
        Page { session }
    }
}

/// One attached page target.
pub struct Page {
    /// Its flat-session id.
    pub session: String,
}

impl Page {
    /// Navigates to `url` (returns once the navigation is committed).
    pub async fn navigate(&self, cdp: &mut Cdp, url: &str) {
        let r = cdp
            .call(Some(&self.session), "Page.navigate", json!({ "url": url }))
            .await
            .unwrap_or_else(|e| panic!("{e}"));
        assert!(r.get("errorText").is_none(), "navigating to {url}: {r}");
    }

    /// Evaluates `expression` in the page and returns its value (JSON-serialisable
    /// results only); an exception thrown by the expression is an `Err`.
    pub async fn evaluate(&self, cdp: &mut Cdp, expression: &str) -> Result<Value, String> {
        let r = cdp
            .call(
                Some(&self.session),
                "Runtime.evaluate",
                json!({ "expression": expression, "returnByValue": true }),
            )
            .await?;
        if let Some(e) = r.get("exceptionDetails") {
            return Err(format!("{expression}: {e}"));
        }
        Ok(r["result"]["value"].clone())
    }

    /// A PNG screenshot of the page's viewport.
    pub async fn screenshot_png(&self, cdp: &mut Cdp) -> Vec<u8> {
        let r = cdp
            .call(
                Some(&self.session),
                "Page.captureScreenshot",
                json!({ "format": "png" }),
            )
            .await
            .unwrap_or_else(|e| panic!("{e}"));
        base64_decode(r["data"].as_str().expect("screenshot data")).expect("base64 screenshot")
    }

    /// The events of this page so far whose method is `method`.
    pub fn events<'a>(&self, cdp: &'a Cdp, method: &str) -> Vec<&'a Value> {
        cdp.events
            .iter()
            .filter(|e| e["sessionId"] == json!(self.session) && e["method"] == json!(method))
            .collect()
    }
}

/// Standard base64 (RFC 4648, `=` padding) to bytes; `None` on a character outside it.
pub fn base64_decode(text: &str) -> Option<Vec<u8>> {
    fn sextet(c: u8) -> Option<u32> {
        Some(match c {
            b'A'..=b'Z' => c - b'A',
            b'a'..=b'z' => c - b'a' + 26,
            b'0'..=b'9' => c - b'0' + 52,
            b'+' => 62,
            b'/' => 63,
            _ => return None,
        } as u32)
    }
    let digits = text.trim_end_matches('=').as_bytes();
    let mut out = Vec::with_capacity(digits.len() * 3 / 4);
    for chunk in digits.chunks(4) {
        let mut word = 0u32;
        for (i, &c) in chunk.iter().enumerate() {
            word |= sextet(c)? << (18 - 6 * i);
        }
        let bytes = word.to_be_bytes();
        out.extend_from_slice(&bytes[1..chunk.len()]);
    }
    Some(out)
}
