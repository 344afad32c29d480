//! The detection service end to end: the served stack of `cyolo serve` on port 0 and real
//! KITTI frames over HTTP. The smoke test (`detect_answers_a_real_frame`), the rendering
//! and the model description run the shipped ONNX model through ONNX Runtime; errors,
//! limits, the queue, readiness and shutdown run over the deterministic fake backend
//! (`Setup::fake`), which needs neither.

mod common;

use common::{
    Server, Setup, car_block, client, expect_error, frame, json, metrics_text, post_frame,
};
use complex_yolo::engine::{EngineConfig, EngineError, OnnxModel};
use complex_yolo::http::HttpConfig;
use complex_yolo::model::MetaError;
use complex_yolo::pipeline::PipelineConfig;
use std::time::Duration;

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn detect_answers_a_real_frame() {
    let s = Server::start(Setup::default()).await;
    let c = client();
    let bytes = frame(0);
    let n = bytes.len() / 16;
    let r = c
        .post(s.url("/v1/detect?score=0.3&nms=0.4"))
        .header("content-type", "application/octet-stream")
        .header("x-frame-id", "frame-42")
        .header("x-sensor-id", "hdl64-front")
        .header("x-timestamp", "2011-09-26T13:02:25.964Z")
        .body(bytes.clone())
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    let h = r.headers().clone();
    assert_eq!(h["x-frame-id"], "frame-42");
    assert_eq!(h["x-sensor-id"], "hdl64-front");
    assert_eq!(h["x-timestamp"], "2011-09-26T13:02:25.964Z");
    let inference: f64 = h["x-inference-time-ms"].to_str().unwrap().parse().unwrap();
    let total: f64 = h["x-total-time-ms"].to_str().unwrap().parse().unwrap();
    assert!(inference > 0.0 && total >= inference, "{inference} {total}");
    let v = json(r).await;
    assert_eq!(v["frame_id"], "frame-42");
    assert_eq!(v["sensor_id"], "hdl64-front");
    assert_eq!(v["timestamp"], "2011-09-26T13:02:25.964Z");
    assert_eq!(v["model"]["name"], s.engine.meta().name.as_str());
    assert_eq!(v["model"]["version"], s.engine.meta().version.as_str());
    assert_eq!(v["counts"]["points_in"], n);
    assert_eq!(v["counts"]["points_dropped"], 0);
    let in_region = v["counts"]["points_in_region"].as_u64().unwrap() as usize;
    assert!(in_region > 1000 && in_region < n, "{in_region}");
    for stage in ["parse", "bev", "queue", "inference", "decode", "total"] {
        let t = v["timings_ms"][stage].as_f64().unwrap_or(-1.0);
        assert!(t >= 0.0, "{stage}: {v}");
    }
    assert!(v["timings_ms"]["inference"].as_f64().unwrap() > 0.0);
    let dets = v["detections"].as_array().unwrap();
    let classes: Vec<&str> = s.engine.meta().class_names();
    for d in dets {
        assert!(classes.contains(&d["class"].as_str().unwrap()), "{d}");
        let score = d["score"].as_f64().unwrap();
        assert!((0.3..=1.0).contains(&score), "{d}");
        for k in ["x", "y", "z", "l", "w", "h", "yaw"] {
            assert!(d[k].is_number(), "{k} in {d}");
        }
    }
    assert!(dets.len() <= s.engine.meta().defaults.max_detections);

    // The alias, without identity headers: nulls, and no echoed headers.
    let r = c
        .post(s.url("/detect"))
        .header("content-type", "application/octet-stream")
        .body(frame(1))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert!(r.headers().get("x-frame-id").is_none());
    let v = json(r).await;
    assert!(v["frame_id"].is_null());
    assert_eq!(v["counts"]["points_in"], frame(1).len() / 16);

    // KITTI label lines: 15 fields plus the score.
    let r = post_frame(&c, &s, "?format=kitti&score=0.5", frame(0)).await;
    assert_eq!(r.status(), 200);
    assert!(
        r.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/plain")
    );
    let text = r.text().await.unwrap();
    for line in text.lines() {
        let fields: Vec<&str> = line.split_whitespace().collect();
        assert_eq!(fields.len(), 16, "{line}");
        assert!(classes.contains(&fields[0]), "{line}");
        let score: f32 = fields[15].parse().unwrap();
        assert!(score >= 0.5, "{line}");
    }
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn render_answers_a_png_of_the_bev_grid() {
    let s = Server::start(Setup::default()).await;
    let c = client();
    let r = c
        .post(s.url("/v1/render?score=0.3&nms=0.4"))
        .header("content-type", "application/octet-stream")
        .header("x-frame-id", "frame-7")
        .body(frame(0))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["content-type"], "image/png");
    assert_eq!(r.headers()["x-frame-id"], "frame-7");
    let inference: f64 = r.headers()["x-inference-time-ms"]
        .to_str()
        .unwrap()
        .parse()
        .unwrap();
    assert!(inference > 0.0, "{inference}");
    let png = r.bytes().await.unwrap();
    assert_eq!(&png[..8], b"\x89PNG\r\n\x1a\n", "PNG signature");
    let img = complex_yolo::render::decode_png(&png).expect("a valid PNG");
    // One pixel a BEV cell: forward is up, so rows are the height.
    let bev = &s.engine.meta().bev;
    assert_eq!(
        (img.width as usize, img.height as usize),
        (bev.cols, bev.rows)
    );
    let lit = img.data.chunks(3).filter(|p| p != &[0, 0, 0]).count();
    assert!(lit > 1000, "{lit} lit pixels: the points are drawn");

    // Errors are the JSON errors of /v1/detect, identity echoed.
    let r = c
        .post(s.url("/v1/render"))
        .header("content-type", "application/octet-stream")
        .header("x-frame-id", "bad-one")
        .body(vec![1u8; 5])
        .send()
        .await
        .unwrap();
    assert_eq!(r.headers()["x-frame-id"], "bad-one");
    expect_error(r, 400, "bad_frame").await;
    let r = c
        .post(s.url("/v1/render"))
        .header("content-type", "application/octet-stream")
        .send()
        .await
        .unwrap();
    expect_error(r, 400, "bad_frame").await;
    for q in ["?score=2", "?format=json"] {
        let r = c
            .post(s.url(&format!("/v1/render{q}")))
            .header("content-type", "application/octet-stream")
            .body(vec![0u8; 16])
            .send()
            .await
            .unwrap();
        expect_error(r, 400, "bad_request").await;
    }
    let r = c
        .post(s.url("/v1/render"))
        .header("content-type", "text/plain")
        .body(frame(1))
        .send()
        .await
        .unwrap();
    expect_error(r, 415, "unsupported_media_type").await;
    expect_error(
        c.get(s.url("/v1/render")).send().await.unwrap(),
        405,
        "method_not_allowed",
    )
    .await;
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn every_error_has_its_status_and_kind() {
    let setup = Setup {
        pipeline: PipelineConfig {
            max_points: 100_000,
            ..PipelineConfig::default()
        },
        http: HttpConfig {
            body_limit: 1 << 20,
            ..HttpConfig::default()
        },
        ..Setup::fake()
    };
    let s = Server::start(setup).await;
    let c = client();
    expect_error(post_frame(&c, &s, "", Vec::new()).await, 400, "bad_frame").await;
    let v = expect_error(
        post_frame(&c, &s, "", vec![0u8; 33]).await,
        400,
        "bad_frame",
    )
    .await;
    assert!(v["error"].as_str().unwrap().contains("33"), "{v}");
    // Over the 1 MiB body limit: a real 1.8 MB frame.
    let r = post_frame(&c, &s, "", frame(0)).await;
    // The unread rest of the body ends the connection, and the answer says so.
    assert_eq!(r.headers()["connection"], "close");
    let v = expect_error(r, 413, "too_large").await;
    assert!(v["error"].as_str().unwrap().contains("limit"), "{v}");
    let r = c
        .post(s.url("/v1/detect"))
        .header("content-type", "application/json")
        .body("{}")
        .send()
        .await
        .unwrap();
    expect_error(r, 415, "unsupported_media_type").await;
    let r = c
        .post(s.url("/v1/detect"))
        .body(vec![0u8; 16])
        .send()
        .await
        .unwrap();
    expect_error(r, 415, "unsupported_media_type").await;
    for q in [
        "?score=1.5",
        "?score=-1",
        "?nms=abc",
        "?nms=2",
        "?format=xml",
        "?threshold=0.5",
    ] {
        let r = post_frame(&c, &s, q, vec![0u8; 16]).await;
        let v = expect_error(r, 400, "bad_request").await;
        let name = q[1..].split('=').next().unwrap();
        assert!(v["error"].as_str().unwrap().contains(name), "{q}: {v}");
    }
    // Boundary values are accepted.
    let r = post_frame(&c, &s, "?score=1&nms=0", vec![0u8; 16]).await;
    assert_eq!(r.status(), 200);
    expect_error(
        c.get(s.url("/nope")).send().await.unwrap(),
        404,
        "not_found",
    )
    .await;
    expect_error(
        c.get(s.url("/v1/detect")).send().await.unwrap(),
        405,
        "method_not_allowed",
    )
    .await;
    // Errors keep the identity headers.
    let r = c
        .post(s.url("/v1/detect"))
        .header("content-type", "application/octet-stream")
        .header("x-frame-id", "bad-one")
        .body(vec![1u8; 5])
        .send()
        .await
        .unwrap();
    assert_eq!(r.headers()["x-frame-id"], "bad-one");
    expect_error(r, 400, "bad_frame").await;
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn too_many_points_is_413() {
    let setup = Setup {
        pipeline: PipelineConfig {
            max_points: 50_000,
            ..PipelineConfig::default()
        },
        ..Setup::fake()
    };
    let s = Server::start(setup).await;
    let c = client();
    let v = expect_error(post_frame(&c, &s, "", frame(2)).await, 413, "too_large").await;
    assert!(v["error"].as_str().unwrap().contains("50000"), "{v}");
    let ok = frame(2)[..16 * 50_000].to_vec();
    assert_eq!(post_frame(&c, &s, "", ok).await.status(), 200);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn slow_answers_are_504() {
    let setup = Setup {
        pipeline: PipelineConfig {
            timeout: Duration::from_millis(1),
            ..PipelineConfig::default()
        },
        // Each run takes 50 ms, the deadline is 1 ms.
        ..Setup::fake_slow(Duration::from_millis(50))
    };
    let s = Server::start(setup).await;
    let c = client();
    expect_error(post_frame(&c, &s, "", frame(0)).await, 504, "timeout").await;
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn a_full_queue_is_503_with_retry_after_and_the_rest_is_answered() {
    let setup = Setup {
        engine: EngineConfig {
            queue_size: 1,
            ..Setup::default().engine
        },
        ..Setup::fake_slow(Duration::from_millis(30))
    };
    let s = Server::start(setup).await;
    let c = client();
    let body = frame(3);
    let reqs = (0..16).map(|_| {
        let (c, url, body) = (c.clone(), s.url("/v1/detect"), body.clone());
        tokio::spawn(async move {
            c.post(url)
                .header("content-type", "application/octet-stream")
                .body(body)
                .send()
                .await
                .unwrap()
        })
    });
    let mut ok = 0;
    let mut full = 0;
    for r in futures_join(reqs.collect()).await {
        match r.status().as_u16() {
            200 => {
                ok += 1;
                let v = json(r).await;
                assert_eq!(v["counts"]["points_in"], body.len() / 16);
            }
            503 => {
                full += 1;
                assert_eq!(r.headers()["retry-after"], "1");
                expect_error(r, 503, "queue_full").await;
            }
            other => panic!("unexpected status {other}: {}", r.text().await.unwrap()),
        }
    }
    assert!(
        full >= 1,
        "a queue of 1 under 16 concurrent frames must refuse some"
    );
    assert!(ok >= 1, "some frames must be answered");
    assert_eq!(ok + full, 16);
    let m = metrics_text(&c, &s).await;
    assert!(
        m.contains(&format!("cyolo_errors_total{{kind=\"queue_full\"}} {full}")),
        "{m}"
    );
    assert!(
        m.contains(&format!(
            "cyolo_frames_total{{outcome=\"ok\",transport=\"http\"}} {ok}"
        )),
        "{m}"
    );
    s.stop().await;
}

async fn futures_join<T: Send + 'static>(handles: Vec<tokio::task::JoinHandle<T>>) -> Vec<T> {
    let mut out = Vec::with_capacity(handles.len());
    for h in handles {
        out.push(h.await.unwrap());
    }
    out
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn info_routes_describe_the_service() {
    let s = Server::start(Setup::default()).await;
    let c = client();
    let r = c.get(s.url("/healthz")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    let r = c.get(s.url("/readyz")).send().await.unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(json(r).await["status"], "ready");

    let v = json(c.get(s.url("/v1/model")).send().await.unwrap()).await;
    let meta = s.engine.meta();
    assert_eq!(v["name"], meta.name.as_str());
    assert_eq!(v["device"], "cpu");
    assert_eq!(v["requested_device"], "cpu");
    assert_eq!(v["inputs"][0]["name"], "bev");
    assert_eq!(v["inputs"][0]["shape"][1], 3);
    assert_eq!(v["inputs"][0]["shape"][2], meta.bev.rows);
    assert_eq!(v["outputs"].as_array().unwrap().len(), meta.heads.len());
    assert_eq!(v["metadata"]["bev"]["cols"], meta.bev.cols);
    assert_eq!(
        v["metadata"]["classes"].as_array().unwrap().len(),
        meta.classes.len()
    );

    let doc = json(c.get(s.url("/openapi.json")).send().await.unwrap()).await;
    assert_eq!(doc["openapi"], "3.1.0");
    for p in [
        "/v1/detect",
        "/v1/render",
        "/healthz",
        "/readyz",
        "/v1/model",
        "/metrics",
    ] {
        assert!(doc["paths"][p].is_object(), "{p}");
    }

    let before = c.get(s.url("/metrics")).send().await.unwrap();
    assert!(
        before.headers()["content-type"]
            .to_str()
            .unwrap()
            .starts_with("text/plain")
    );
    let before = before.text().await.unwrap();
    assert!(!before.contains("cyolo_points_total 1"), "{before}");
    assert!(
        before.contains("cyolo_model_info{device=\"cpu\""),
        "{before}"
    );
    let mut points = 0;
    for i in [0, 1] {
        let b = frame(i);
        points += b.len() / 16;
        assert_eq!(post_frame(&c, &s, "", b).await.status(), 200);
    }
    assert_eq!(post_frame(&c, &s, "", vec![0; 3]).await.status(), 400);
    let m = metrics_text(&c, &s).await;
    for want in [
        "cyolo_frames_total{outcome=\"ok\",transport=\"http\"} 2".to_string(),
        "cyolo_frames_total{outcome=\"bad_frame\",transport=\"http\"} 1".to_string(),
        "cyolo_errors_total{kind=\"bad_frame\"} 1".to_string(),
        format!("cyolo_points_total {points}"),
        "cyolo_points_dropped_total 0".to_string(),
        "cyolo_stage_duration_seconds_count{stage=\"inference\"} 2".to_string(),
        "cyolo_request_duration_seconds_count{transport=\"http\"} 3".to_string(),
        "cyolo_batch_size_count".to_string(),
        "cyolo_queue_depth 0".to_string(),
        "cyolo_frames_per_second".to_string(),
    ] {
        assert!(m.contains(&want), "missing {want:?} in\n{m}");
    }
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn readyz_is_503_until_warmed_up() {
    // The warm-up run takes 300 ms.
    let setup = Setup {
        engine: EngineConfig {
            max_batch: 16,
            ..Setup::default().engine
        },
        wait_ready: false,
        ..Setup::fake_slow(Duration::from_millis(300))
    };
    let s = Server::start(setup).await;
    let c = client();
    let r = c.get(s.url("/readyz")).send().await.unwrap();
    if !s.engine.is_ready() {
        assert_eq!(r.status(), 503);
        assert_eq!(json(r).await["status"], "warming_up");
    }
    let e = s.engine.clone();
    assert!(
        tokio::task::spawn_blocking(move || e.wait_ready(Duration::from_secs(120)))
            .await
            .unwrap()
    );
    assert_eq!(c.get(s.url("/readyz")).send().await.unwrap().status(), 200);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 4)]
async fn graceful_shutdown_answers_what_was_accepted() {
    let mut s = Server::start(Setup::fake_slow(Duration::from_millis(100))).await;
    let c = client();
    let reqs: Vec<_> = (0..4)
        .map(|i| {
            let (c, url, body) = (c.clone(), s.url("/v1/detect"), frame(i));
            tokio::spawn(async move {
                c.post(url)
                    .header("content-type", "application/octet-stream")
                    .body(body)
                    .send()
                    .await
                    .map(|r| r.status().as_u16())
            })
        })
        .collect();
    // Let the requests arrive (4 frames at 100 ms of inference each are still in flight).
    let deadline = std::time::Instant::now() + Duration::from_secs(10);
    let mut queued = 0;
    while queued < 2 && std::time::Instant::now() < deadline {
        tokio::time::sleep(Duration::from_millis(2)).await;
        queued = queued.max(s.engine.queue_depth());
    }
    s.trigger_shutdown();
    let handle = s.handle.take().unwrap();
    // Every request the server accepted is answered; one that had not connected yet when
    // the shutdown began (a loaded machine) is refused at connect, never cut off.
    let mut answered = 0;
    for r in futures_join(reqs).await {
        match r {
            Ok(status) => {
                assert_eq!(status, 200);
                answered += 1;
            }
            Err(e) => assert!(e.is_connect(), "an accepted request was cut off: {e}"),
        }
    }
    assert!(
        answered >= queued.min(4),
        "{answered} answered, {queued} were queued"
    );
    handle.await.unwrap().unwrap();
    // Stopped: no new connections.
    assert!(c.get(s.url("/healthz")).send().await.is_err());
}

#[test]
fn broken_models_are_refused_naming_the_problem() {
    let dir = tempfile::tempdir().unwrap();
    let cfg = EngineConfig::default();

    let garbage = dir.path().join("garbage.onnx");
    std::fs::write(&garbage, b"\x00\x01 definitely not protobuf \xff\xfe").unwrap();
    let err = OnnxModel::load(&garbage, &cfg).unwrap_err();
    assert!(matches!(err, EngineError::Model { .. }), "{err}");
    assert!(err.to_string().contains("garbage.onnx"), "{err}");

    let mut model = complex_yolo::onnx::read_model(common::MODEL).unwrap();
    model.metadata_props.clear();
    let bare = dir.path().join("bare.onnx");
    complex_yolo::onnx::write_model(&model, &bare).unwrap();
    let err = OnnxModel::load(&bare, &cfg).unwrap_err();
    assert!(
        matches!(
            err,
            EngineError::Meta {
                source: MetaError::Missing,
                ..
            }
        ),
        "{err}"
    );
    let msg = err.to_string();
    assert!(
        msg.contains("complex_yolo") && msg.contains("bare.onnx"),
        "{msg}"
    );

    // Metadata that disagrees with the tensors: one class fewer than the heads hold.
    let mut model = complex_yolo::onnx::read_model(common::MODEL).unwrap();
    let entry = model
        .metadata_props
        .iter_mut()
        .find(|e| e.key == "complex_yolo")
        .unwrap();
    let mut meta = complex_yolo::model::ModelMeta::from_json(&entry.value).unwrap();
    meta.classes.pop();
    entry.value = meta.to_json();
    let wrong = dir.path().join("wrong.onnx");
    complex_yolo::onnx::write_model(&model, &wrong).unwrap();
    let msg = OnnxModel::load(&wrong, &cfg).unwrap_err().to_string();
    assert!(
        msg.contains("do not match") && msg.contains("axis 1"),
        "{msg}"
    );

    // The real one loads.
    let ok = OnnxModel::load(std::path::Path::new(common::MODEL), &cfg).unwrap();
    assert_eq!(ok.outputs().len(), ok.meta().heads.len());
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn surround_cover_over_http_and_in_the_sensor_list() {
    let setup = Setup {
        sensors: vec![
            "pole=udp://127.0.0.1:0,type=vlp-16,cover=surround"
                .parse()
                .unwrap(),
            "roof=udp://127.0.0.1:0,type=vlp-16".parse().unwrap(),
        ],
        ..Setup::fake()
    };
    let s = Server::start(setup).await;
    let c = client();
    // A car behind the sensor: front does not see it, surround finds it heading backwards.
    let v = json(post_frame(&c, &s, "", car_block(-15.0, 4.0, 3.0)).await).await;
    assert_eq!(v["detections"].as_array().unwrap().len(), 0, "{v}");
    let r = post_frame(&c, &s, "?cover=surround", car_block(-15.0, 4.0, 3.0)).await;
    assert_eq!(r.status(), 200);
    let v = json(r).await;
    let dets = v["detections"].as_array().unwrap();
    assert_eq!(dets.len(), 1, "{v}");
    let (x, y, yaw) = (
        dets[0]["x"].as_f64().unwrap(),
        dets[0]["y"].as_f64().unwrap(),
        dets[0]["yaw"].as_f64().unwrap(),
    );
    assert!((x + 15.0).abs() < 0.5 && (y - 4.0).abs() < 0.5, "{v}");
    assert!((yaw.abs() - std::f64::consts::PI).abs() < 1e-3, "{v}");
    // On the seam: one car, not two.
    let v = json(post_frame(&c, &s, "?cover=surround", car_block(0.0, 5.0, 6.0)).await).await;
    assert_eq!(v["detections"].as_array().unwrap().len(), 1, "{v}");
    // `/v1/render` takes the cover too (it draws the region ahead: the box behind is off
    // the picture, not an error).
    let r = c
        .post(s.url("/v1/render?cover=surround"))
        .header("content-type", "application/octet-stream")
        .body(car_block(-15.0, 4.0, 3.0))
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["content-type"], "image/png");
    // A cover that does not exist is refused, naming the choices.
    let e = expect_error(
        post_frame(&c, &s, "?cover=all", vec![0u8; 16]).await,
        400,
        "bad_request",
    )
    .await;
    let msg = e["error"].as_str().unwrap();
    assert!(
        msg.contains("cover") && msg.contains("front or surround"),
        "{msg}"
    );
    // The sensor list names each sensor's cover and the region of each view.
    let list = json(c.get(s.url("/v1/sensors")).send().await.unwrap()).await;
    let by_name = |n: &str| {
        list["sensors"]
            .as_array()
            .unwrap()
            .iter()
            .find(|x| x["name"] == n)
            .unwrap()
            .clone()
    };
    let (pole, roof) = (by_name("pole"), by_name("roof"));
    assert_eq!(pole["cover"], "surround");
    assert_eq!(roof["cover"], "front");
    let views = pole["views"].as_array().unwrap();
    assert_eq!(views.len(), 2, "{pole}");
    assert_eq!(views[0]["view"], "ahead");
    assert_eq!(views[1]["view"], "behind");
    let region = &s.engine.meta().bev.region;
    assert_eq!(views[0]["region"]["x_max"], region.x_max as f64);
    assert_eq!(views[1]["region"]["x_min"], -region.x_max as f64);
    assert_eq!(views[1]["region"]["y_max"], -region.y_min as f64);
    assert_eq!(roof["views"].as_array().unwrap().len(), 1);
}
