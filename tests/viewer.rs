//! The live web viewer (`GET /`) in a real headless Chromium, driven over the Chrome
//! DevTools Protocol: the served stack of `cyolo serve --sensor` (real engine, shipped
//! model) gets a real HDL-32E capture replayed over loopback UDP, the page opens the
//! sensor's WebSocket stream and must draw frames, points and (when the detector found
//! something) boxes, with no JavaScript exception; its screenshot is written to
//! `target/tmp/viewer-screenshot.png` (cargo's `CARGO_TARGET_TMPDIR`).
//!
//! Chromium is required: without it the test fails, unless `CYOLO_SKIP_BROWSER=1`.

mod common;

use common::cdp::{self, Cdp, Chromium, Page};
use common::live::{capture, sensor_server};
use common::{Server, Setup, client};
use complex_yolo::sensor::replay::Replay;
use serde_json::Value;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

const WIDTH: u32 = 1280;
const HEIGHT: u32 = 800;
/// The page's background (`BACKGROUND` in viewer.js, `body` in viewer.css).
const BACKGROUND: [u8; 3] = [0x10, 0x14, 0x18];

/// The browser, or `None` when the test is to be skipped; panics when it is missing.
fn chromium() -> Option<PathBuf> {
    if std::env::var("CYOLO_SKIP_BROWSER").is_ok_and(|v| v == "1") {
        eprintln!("skipping the browser test: CYOLO_SKIP_BROWSER=1");
        return None;
    }
    match cdp::find_chromium() {
        Some(p) => Some(p),
        None => panic!(
            "the viewer test needs Chromium and found none on PATH: install Debian's \
             `chromium` (apt-get install --no-install-recommends chromium), point \
             CYOLO_CHROMIUM at a Chromium binary, or set CYOLO_SKIP_BROWSER=1 to skip it"
        ),
    }
}

/// What the page says it drew (`document.body.dataset`).
#[derive(Debug, Default, Clone)]
struct Drawn {
    frames: u64,
    boxes: u64,
    points: u64,
    regions: u64,
    errors: u64,
    last_error: String,
}

async fn drawn(page: &Page, cdp: &mut Cdp) -> Drawn {
    let expr = "(() => { const b = document.body; \
                return b ? JSON.stringify(b.dataset) : null; })()";
    let v = page.evaluate(cdp, expr).await.expect("evaluating the page");
    let Some(text) = v.as_str() else {
        return Drawn::default();
    };
    let d: Value = serde_json::from_str(text).unwrap();
    let n = |k: &str| d[k].as_str().and_then(|s| s.parse().ok()).unwrap_or(0);
    Drawn {
        frames: n("frames"),
        boxes: n("boxes"),
        points: n("points"),
        regions: n("regions"),
        errors: n("errors"),
        last_error: d["lastError"].as_str().unwrap_or_default().to_string(),
    }
}

/// The embedded files are served with their content types and `no-cache`.
async fn check_assets(server: &Server) {
    let c = client();
    for (path, ty, needle) in [
        ("/", "text/html", "viewer.js"),
        ("/viewer.js", "text/javascript", "/stream?points="),
        ("/viewer.css", "text/css", "canvas"),
    ] {
        let r = c.get(server.url(path)).send().await.unwrap();
        assert_eq!(r.status(), 200, "{path}");
        let header = |name: &str| {
            r.headers()
                .get(name)
                .and_then(|v| v.to_str().ok())
                .unwrap_or_default()
                .to_string()
        };
        assert!(header("content-type").starts_with(ty), "{path}");
        assert_eq!(header("cache-control"), "no-cache", "{path}");
        let body = r.text().await.unwrap();
        assert!(body.contains(needle), "{path}");
        assert!(
            !body.contains("http://") && !body.contains("https://"),
            "{path} links out"
        );
    }
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_viewer_draws_a_replayed_capture_in_a_real_browser() {
    let Some(browser_bin) = chromium() else {
        return;
    };
    let Some(path) = capture() else { return };
    let replay = Replay::from_pcap(&path, 2368).unwrap();

    // A pole-mounted sensor that sees all around: the page draws both views' regions.
    let setup = Setup {
        sensors: vec![
            "pole=udp://127.0.0.1:0,type=hdl-32e,cover=surround"
                .parse()
                .unwrap(),
        ],
        ..Setup::default()
    };
    let (server, sensor, addr) = sensor_server(setup, None).await;
    check_assets(&server).await;

    // The capture (0.6 s, 6 rotations) over and over at its recorded pace.
    let stop = Arc::new(AtomicBool::new(false));
    let replaying = {
        let stop = stop.clone();
        tokio::spawn(async move {
            let socket = tokio::net::UdpSocket::bind("127.0.0.1:0").await.unwrap();
            let mut loops = 0u32;
            while !stop.load(Ordering::Relaxed) {
                replay.send(&socket, addr, 1.0, |_| false).await.unwrap();
                loops += 1;
            }
            loops
        })
    };

    let browser = Chromium::launch(&browser_bin, WIDTH, HEIGHT);
    let mut cdp = Cdp::connect(&browser.ws_url).await;
    let page = cdp.open_page(WIDTH, HEIGHT).await;
    let started = Instant::now();
    page.navigate(&mut cdp, &server.url("/?sensor=pole")).await;

    // Frames and points first; then boxes, when the detector found something.
    let mut seen_detections = 0usize;
    let mut last = Drawn::default();
    let mut max_boxes = 0;
    let deadline = started + Duration::from_secs(90);
    let mut boxes_deadline = None;
    while Instant::now() < deadline {
        last = drawn(&page, &mut cdp).await;
        max_boxes = max_boxes.max(last.boxes);
        if let Some(f) = sensor.latest() {
            seen_detections = seen_detections.max(f.detections.len());
        }
        if last.frames >= 3 && last.points > 0 {
            if seen_detections == 0 || max_boxes > 0 {
                break;
            }
            // The detector answered with boxes: the page has 20 s to draw a frame of them.
            let d = *boxes_deadline.get_or_insert(Instant::now() + Duration::from_secs(20));
            if Instant::now() > d {
                break;
            }
        }
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let took = started.elapsed();
    let status = sensor.status();
    eprintln!(
        "page drew {last:?} (most boxes in one poll: {max_boxes}) {took:.1?} after navigating; \
         the server answered {} rotations, most detections in one: {seen_detections}",
        status.detected
    );
    let exceptions: Vec<String> = page
        .events(&cdp, "Runtime.exceptionThrown")
        .into_iter()
        .map(|e| e["params"]["exceptionDetails"].to_string())
        .collect();
    let console: Vec<String> = page
        .events(&cdp, "Runtime.consoleAPICalled")
        .into_iter()
        .map(|e| e["params"]["args"].to_string())
        .collect();
    let context = format!(
        "drawn {last:?}; exceptions {exceptions:?}; console {console:?}; sensor {status:?}; \
         chromium stderr:\n{}",
        browser.stderr_tail()
    );
    assert!(last.frames >= 3, "the page drew too few frames: {context}");
    assert!(last.points > 0, "the page drew no points: {context}");
    assert_eq!(
        last.regions, 2,
        "cover=surround: the regions ahead and behind are drawn: {context}"
    );
    if seen_detections > 0 {
        assert!(
            max_boxes > 0,
            "the server detected boxes the page did not draw: {context}"
        );
    } else {
        eprintln!("note: the detector found nothing on this capture; no boxes were expected");
    }
    assert!(exceptions.is_empty(), "JavaScript exceptions: {context}");
    assert_eq!(
        last.errors, 0,
        "window.onerror: {} ({context})",
        last.last_error
    );

    // The screenshot: a PNG of the viewport whose canvas is not just background.
    let png_bytes = page.screenshot_png(&mut cdp).await;
    // Cargo's scratch folder for integration tests, inside whatever target dir is in use.
    let out = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("viewer-screenshot.png");
    std::fs::write(&out, &png_bytes).unwrap();
    let canvas = page
        .evaluate(
            &mut cdp,
            "(() => { const r = document.getElementById('bev').getBoundingClientRect(); \
             return [r.left, r.top, r.right, r.bottom].map(Math.round); })()",
        )
        .await
        .unwrap();
    let rect: Vec<u32> = serde_json::from_value(canvas).unwrap();
    let (bright, background, total) = canvas_pixels(&png_bytes, &rect);
    eprintln!(
        "screenshot {} ({} bytes): canvas {rect:?}, {bright} of {total} pixels bright, \
         {background} background",
        out.display(),
        png_bytes.len()
    );
    assert!(png_bytes.len() > 10_000, "a suspiciously small screenshot");
    assert!(
        background > total / 4,
        "the canvas is not mostly background"
    );
    assert!(
        bright > 500,
        "too few bright pixels (points, boxes) on the canvas"
    );

    drop(browser);
    stop.store(true, Ordering::Relaxed);
    let loops = tokio::time::timeout(Duration::from_secs(10), replaying)
        .await
        .expect("the replay stops")
        .unwrap();
    eprintln!("replayed the capture {loops} times");
    server.stop().await;
}

/// Decodes the screenshot (it must be `WIDTH` × `HEIGHT` RGB(A) PNG) and counts, inside
/// `rect` (`[left, top, right, bottom]`), the bright pixels (a channel ≥ 128: points,
/// boxes, labels; the grid is darker), the background ones and all.
fn canvas_pixels(png_bytes: &[u8], rect: &[u32]) -> (usize, usize, usize) {
    let mut decoder = png::Decoder::new(std::io::Cursor::new(png_bytes));
    decoder.set_transformations(png::Transformations::normalize_to_color8());
    let mut reader = decoder.read_info().expect("the screenshot is a PNG");
    let mut buf = vec![0; reader.output_buffer_size().expect("a sane PNG size")];
    let info = reader.next_frame(&mut buf).expect("the PNG decodes");
    assert_eq!((info.width, info.height), (WIDTH, HEIGHT));
    let channels = info.color_type.samples();
    assert!(channels >= 3, "{:?}", info.color_type);
    let [left, top, right, bottom] = rect else {
        panic!("canvas rectangle {rect:?}")
    };
    assert!(right > left && bottom > top && *right <= WIDTH && *bottom <= HEIGHT);
    let (mut bright, mut background, mut total) = (0, 0, 0);
    for y in *top..*bottom {
        for x in *left..*right {
            let at = y as usize * info.line_size + x as usize * channels;
            let px = &buf[at..at + 3];
            total += 1;
            if px == BACKGROUND {
                background += 1;
            }
            if px.iter().any(|&c| c >= 128) {
                bright += 1;
            }
        }
    }
    (bright, background, total)
}

#[test]
fn base64_decodes_the_rfc_4648_examples() {
    for (text, plain) in [
        ("", ""),
        ("Zg==", "f"),
        ("Zm8=", "fo"),
        ("Zm9v", "foo"),
        ("Zm9vYg==", "foob"),
        ("Zm9vYmE=", "fooba"),
        ("Zm9vYmFy", "foobar"),
    ] {
        assert_eq!(
            cdp::base64_decode(text).unwrap(),
            plain.as_bytes(),
            "{text}"
        );
    }
    assert_eq!(cdp::base64_decode("Zm9v!"), None);
}
