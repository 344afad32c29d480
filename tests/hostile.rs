//! Hostile inputs against the served stack of `cyolo serve` (over the deterministic fake
//! backend, real pipeline, decoder and sockets): every one gets its precise answer (status and `kind`), and the
//! server goes on answering good frames and `/healthz`. Point values, sizes, content
//! types, query values and gRPC message limits here; broken clients (bodies cut short,
//! stalled bodies and headers, slow readers) in `tests/hostile_clients.rs`.
//!
//! The refusals already covered elsewhere are not repeated here: an empty body, a body
//! of 5 / 15 / 33 bytes, a real frame over a small body limit, `application/json` and a
//! missing content type, `score=1.5|-1`, `nms=abc|2`, `format=xml`, unknown parameters
//! (`tests/http.rs`, `tests/router.rs`); gRPC score/nms/point-limit refusals and a
//! message well over the limit (`tests/grpc.rs`).

mod common;

use common::hostile::*;
use common::{Server, Setup, client, frame, post_frame};
use complex_yolo::grpc::{GrpcConfig, pb};
use complex_yolo::pointcloud::Point;
use pb::detector_client::DetectorClient;
use serde_json::Value;
use tokio::io::{AsyncWriteExt, BufReader};
use tokio::net::TcpStream;

// ---------------------------------------------------------------- point values

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn non_finite_points_are_dropped_and_counted() {
    let s = Server::start(Setup::fake()).await;
    let c = client();
    let nans = [
        f32::NAN,
        -f32::NAN,
        f32::from_bits(0x7f80_0001), // signalling NaN
        f32::from_bits(0x7fc0_dead), // NaN with a payload
    ];
    let bad: Vec<f32> = nans
        .into_iter()
        .chain([f32::INFINITY, f32::NEG_INFINITY])
        .collect();

    // All points non-finite, in each field: all dropped, answered on an empty map.
    let mut empty_map: Option<Value> = None;
    for (i, &v) in bad.iter().enumerate() {
        for field in 0..4 {
            let mut p = [20.0, 0.0, -1.0, 0.5];
            p[field] = v;
            let pts = vec![Point::new(p[0], p[1], p[2], p[3]); 1000];
            let a = expect_ok(post_frame(&c, &s, "", raw(&pts)).await).await;
            let counts = &a["counts"];
            assert_eq!(counts["points_in"], 1000, "{v} in field {field}: {a}");
            assert_eq!(counts["points_dropped"], 1000, "{v} in field {field}: {a}");
            assert_eq!(counts["points_in_region"], 0, "{v} in field {field}: {a}");
            // Every empty map gives the same detections (whatever the network makes of it).
            match &empty_map {
                None => empty_map = Some(a["detections"].clone()),
                Some(d) => assert_eq!(&a["detections"], d, "{v} in field {field}"),
            }
            if i > 1 {
                break; // the other NaNs: one field is enough
            }
        }
    }

    // Mixed into a real frame: exactly the non-finite ones dropped, the rest answered as
    // the clean frame is.
    let clean_bytes = frame(0);
    let clean = expect_ok(post_frame(&c, &s, "", clean_bytes.clone()).await).await;
    let clean_pts = points(&clean_bytes);
    let n = clean_pts.len();
    let mut pts = Vec::new();
    let mut dropped = 0;
    for (i, p) in clean_pts.into_iter().enumerate() {
        pts.push(p);
        if i % 23 == 0 {
            let mut p = Point::new(20.0, 1.0, -1.0, 0.3);
            let v = bad[dropped % bad.len()];
            match dropped % 4 {
                0 => p.x = v,
                1 => p.y = v,
                2 => p.z = v,
                _ => p.r = v,
            }
            pts.push(p);
            dropped += 1;
        }
    }
    let a = expect_ok(post_frame(&c, &s, "", raw(&pts)).await).await;
    assert_eq!(a["counts"]["points_in"], n + dropped, "{a}");
    assert_eq!(a["counts"]["points_dropped"], dropped, "{a}");
    assert_eq!(
        a["counts"]["points_in_region"], clean["counts"]["points_in_region"],
        "{a}"
    );
    assert_eq!(a["detections"], clean["detections"]);
    let m = s.metrics.render().unwrap();
    assert!(m.contains("cyolo_points_dropped_total "), "{m}");
    assert_alive(&s).await;
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn huge_finite_values_are_kept_and_fall_outside_the_map() {
    let s = Server::start(Setup::fake()).await;
    let c = client();
    let empty =
        expect_ok(post_frame(&c, &s, "", raw(&[Point::new(f32::NAN, 0.0, 0.0, 0.0)])).await).await;
    // Finite, so not dropped; outside the BEV region (x, y) or height range (z), so
    // not encoded: the answer is the empty map's.
    let mut far = Vec::new();
    for v in [1e30, -1e30, f32::MAX, f32::MIN] {
        far.push(Point::new(v, 0.0, -1.0, 0.5));
        far.push(Point::new(20.0, v, -1.0, 0.5));
        far.push(Point::new(20.0, 0.0, v, 0.5));
        far.push(Point::new(v, v, v, 0.5));
    }
    let a = expect_ok(post_frame(&c, &s, "", raw(&far)).await).await;
    assert_eq!(a["counts"]["points_in"], far.len(), "{a}");
    assert_eq!(a["counts"]["points_dropped"], 0, "{a}");
    assert_eq!(a["counts"]["points_in_region"], 0, "{a}");
    assert_eq!(a["detections"], empty["detections"]);

    // Mixed into a real frame: counted in, not in the region, detections unchanged.
    let clean_bytes = frame(0);
    let clean = expect_ok(post_frame(&c, &s, "", clean_bytes.clone()).await).await;
    let clean_pts = points(&clean_bytes);
    let n = clean_pts.len();
    let mut pts = Vec::new();
    let mut added = 0;
    for (i, p) in clean_pts.into_iter().enumerate() {
        pts.push(p);
        if i % 29 == 0 {
            pts.push(far[added % far.len()]);
            added += 1;
        }
    }
    let a = expect_ok(post_frame(&c, &s, "", raw(&pts)).await).await;
    assert_eq!(a["counts"]["points_in"], n + added, "{a}");
    assert_eq!(a["counts"]["points_dropped"], 0, "{a}");
    assert_eq!(
        a["counts"]["points_in_region"], clean["counts"]["points_in_region"],
        "{a}"
    );
    assert_eq!(a["detections"], clean["detections"]);

    // A huge reflectance inside the map: the intensity channel is capped at 1 (a
    // negative reflectance reads as 0), so the frame is answered as with reflectance 1
    // (or 0) there. Uncapped, one such point overflowed the network and blanked every
    // detection of the frame.
    let with_r = |every: usize, r: f32| {
        let mut pts = points(&clean_bytes);
        for p in pts.iter_mut().step_by(every) {
            p.r = r;
        }
        raw(&pts)
    };
    for every in [10, 100_000] {
        for (r, reads_as) in [(1e30, 1.0), (f32::MAX, 1.0), (2.0, 1.0), (-1e30, 0.0)] {
            let a = expect_ok(post_frame(&c, &s, "", with_r(every, r)).await).await;
            let b = expect_ok(post_frame(&c, &s, "", with_r(every, reads_as)).await).await;
            assert_eq!(a["counts"]["points_dropped"], 0, "{r}: {a}");
            assert_eq!(
                a["counts"]["points_in_region"], clean["counts"]["points_in_region"],
                "{r}: {a}"
            );
            assert_eq!(a["detections"], b["detections"], "{r} every {every}");
        }
    }
    // One such point among a real frame's: the frame's objects are still found.
    let a = expect_ok(post_frame(&c, &s, "", with_r(100_000, 1e30)).await).await;
    assert!(
        !clean["detections"].as_array().unwrap().is_empty(),
        "the test needs a frame with detections"
    );
    let (got, want) = (
        a["detections"].as_array().unwrap(),
        clean["detections"].as_array().unwrap(),
    );
    assert_eq!(got.len(), want.len(), "{a}");
    for (g, w) in got.iter().zip(want) {
        assert_eq!(g["class"], w["class"]);
        for k in ["x", "y"] {
            let d = g[k].as_f64().unwrap() - w[k].as_f64().unwrap();
            assert!(d.abs() < 0.1, "{g} vs {w}");
        }
    }
    assert_alive(&s).await;
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn degenerate_frames_are_answered() {
    let s = Server::start(Setup::fake()).await;
    let c = client();
    // Exactly one point, in the map.
    let one = raw(&[Point::new(20.0, 0.0, -1.0, 0.5)]);
    let a = expect_ok(post_frame(&c, &s, "", one).await).await;
    assert_eq!(a["counts"]["points_in"], 1, "{a}");
    assert_eq!(a["counts"]["points_in_region"], 1, "{a}");
    // 100k points in one BEV cell (density saturates, nothing overflows).
    let cell = raw(&vec![Point::new(20.01, 0.01, -1.0, 0.5); 100_000]);
    let a = expect_ok(post_frame(&c, &s, "", cell.clone()).await).await;
    assert_eq!(a["counts"]["points_in"], 100_000, "{a}");
    assert_eq!(a["counts"]["points_in_region"], 100_000, "{a}");
    // The same through /v1/render: a PNG.
    let r = c
        .post(s.url("/v1/render"))
        .header("content-type", "application/octet-stream")
        .body(cell)
        .send()
        .await
        .unwrap();
    assert_eq!(r.status(), 200);
    assert_eq!(r.headers()["content-type"], "image/png");
    assert_eq!(&r.bytes().await.unwrap()[..4], b"\x89PNG");
    assert_alive(&s).await;
    s.stop().await;
}

// ---------------------------------------------------------------- sizes

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn frames_over_the_limits_are_413() {
    let s = Server::start(Setup::fake()).await;
    let max_points = s.pipeline.config().max_points;
    let limit = complex_yolo::http::DEFAULT_BODY_LIMIT;
    assert!(
        (max_points + 1) * 16 < limit,
        "the test needs max-points under the body limit"
    );

    // 2 million points (32 MB), 4x the body limit. A raw client, so that the answer is
    // read while the rest is still being written (the server answers and closes early).
    let n = 2_000_000usize;
    let stream = TcpStream::connect(s.addr).await.unwrap();
    let (rd, mut wr) = stream.into_split();
    let writer = tokio::spawn(async move {
        wr.write_all(post_head("/v1/detect", n * 16).as_bytes())
            .await?;
        let chunk = cycled(4096);
        let mut sent = 0;
        while sent < n * 16 {
            wr.write_all(&chunk).await?;
            sent += chunk.len();
        }
        std::io::Result::Ok(sent)
    });
    let mut rd = BufReader::new(rd);
    let r = next_answer(&mut rd, "answered").await;
    assert_eq!(r.status, 413, "{r:?}");
    let v = r.json();
    assert_eq!(v["kind"], "too_large", "{v}");
    assert!(
        v["error"].as_str().unwrap().contains(&limit.to_string()),
        "{v}"
    );
    drop(rd);
    // The writer ends: either it got all out, or the closed connection stopped it.
    let _ = tokio::time::timeout(SOON, writer)
        .await
        .expect("writer ends");

    // One point over --max-points, well under the body limit: too many points.
    let c = client();
    let msg = expect_error(
        post_frame(&c, &s, "", cycled(max_points + 1)).await,
        413,
        "too_large",
    )
    .await;
    assert!(msg.contains(&max_points.to_string()), "{msg}");
    assert!(msg.contains(&(max_points + 1).to_string()), "{msg}");
    // Exactly --max-points is answered.
    let a = expect_ok(post_frame(&c, &s, "", cycled(max_points)).await).await;
    assert_eq!(a["counts"]["points_in"], max_points);

    assert_eq!(frames_total(&s.metrics, "http", "too_large"), 2);
    assert_alive(&s).await;
    s.stop().await;
}

// ---------------------------------------------------------------- content types

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn only_octet_stream_bodies_are_taken() {
    let s = Server::start(Setup::fake()).await;
    let c = client();
    let one = raw(&[Point::new(20.0, 0.0, -1.0, 0.5)]);
    // The media type is compared case-insensitively, parameters ignored.
    for ct in [
        "application/octet-stream",
        "Application/Octet-Stream",
        "APPLICATION/OCTET-STREAM; charset=binary",
        "application/octet-stream;foo=bar",
    ] {
        let r = c
            .post(s.url("/v1/detect"))
            .header("content-type", ct)
            .body(one.clone())
            .send()
            .await
            .unwrap();
        assert_eq!(expect_ok(r).await["counts"]["points_in"], 1, "{ct}");
    }
    // Anything else is 415, on both frame routes, before the body is looked at.
    for ct in [
        "",
        "application/octet-streamx",
        "application/x-octet-stream",
        "octet-stream",
        "*/*",
        "application/*",
        "text/plain; application/octet-stream",
        "multipart/form-data; boundary=x",
    ] {
        for path in ["/v1/detect", "/v1/render"] {
            let r = c
                .post(s.url(path))
                .header("content-type", ct)
                .body(one.clone())
                .send()
                .await
                .unwrap();
            let msg = expect_error(r, 415, "unsupported_media_type").await;
            assert!(msg.contains("application/octet-stream"), "{ct:?}: {msg}");
        }
    }
    // Bytes that are not UTF-8 in the header: still 415, not a panic.
    let mut stream = TcpStream::connect(s.addr).await.unwrap();
    let mut req = b"POST /v1/detect HTTP/1.1\r\nHost: localhost\r\nContent-Type: application/octet-stream\xff\xfe\r\nContent-Length: 16\r\nConnection: close\r\n\r\n".to_vec();
    req.extend_from_slice(&one);
    stream.write_all(&req).await.unwrap();
    let mut rd = BufReader::new(stream);
    let r = read_response(&mut rd).await.unwrap().expect("an answer");
    assert_eq!(r.status, 415, "{r:?}");
    assert_eq!(r.json()["kind"], "unsupported_media_type");
    assert_eq!(
        frames_total(&s.metrics, "http", "unsupported_media_type"),
        17
    );
    assert_alive(&s).await;
    s.stop().await;
}

/// A file of another format as whole 16-byte "records" (as a file that happens to fit
/// would be): cut to 1 MiB at most, padded with zeros to a multiple of 16.
fn whole_records(mut bytes: Vec<u8>) -> Vec<u8> {
    bytes.truncate(1 << 20);
    bytes.resize(bytes.len().next_multiple_of(16), 0);
    bytes
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn files_of_other_formats_are_refused_as_what_they_are() {
    let s = Server::start(Setup::fake()).await;
    let c = client();
    let capture = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../shared/data/velodyne/hdl32_example.pcap"
    );
    let files = [
        (
            std::fs::read(capture).unwrap(),
            "a pcap capture",
            "cyolo decode",
        ),
        (
            b"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\n".to_vec(),
            "a PCD point cloud file",
            "f32 x, y, z, reflectance",
        ),
        (vec![0x1f, 0x8b, 0x08, 0x00, 0, 0, 0, 0], "gzip", "gunzip"),
    ];
    for (bytes, what, how) in &files {
        let body = whole_records(bytes.clone());
        for path in ["/v1/detect", "/v1/render"] {
            let r = c
                .post(s.url(path))
                .header("content-type", "application/octet-stream")
                .body(body.clone())
                .send()
                .await
                .unwrap();
            let msg = expect_error(r, 415, "not_a_frame").await;
            assert!(msg.contains(what) && msg.contains(how), "{path}: {msg}");
        }
    }
    // gRPC refuses the capture the same way.
    let channel = tonic::transport::Channel::from_shared(format!("http://{}", s.grpc_addr))
        .unwrap()
        .connect()
        .await
        .unwrap();
    let e = DetectorClient::new(channel)
        .detect(pb::DetectRequest {
            points: whole_records(files[0].0.clone()).into(),
            ..Default::default()
        })
        .await
        .expect_err("a capture is not a frame");
    assert_eq!(e.code(), tonic::Code::InvalidArgument, "{e:?}");
    assert!(e.message().contains("cyolo decode"), "{e:?}");
    assert_eq!(frames_total(&s.metrics, "http", "not_a_frame"), 6);
    assert_eq!(frames_total(&s.metrics, "grpc", "not_a_frame"), 1);
    assert_alive(&s).await;
    s.stop().await;
}

// ---------------------------------------------------------------- queries

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn absurd_query_values_are_400() {
    let s = Server::start(Setup::fake()).await;
    let c = client();
    let one = raw(&[Point::new(20.0, 0.0, -1.0, 0.5)]);
    let cases = [
        ("?score=1e9", "score"),
        ("?score=NaN", "score"),
        ("?score=nan", "score"),
        ("?score=inf", "score"),
        ("?score=-inf", "score"),
        ("?score=", "score"),
        ("?score", "score"),
        ("?score=0.5%00", "score"),
        ("?score=1e-400x", "score"),
        ("?nms=inf", "nms"),
        ("?nms=-1e-3", "nms"),
        ("?nms=1.0000001", "nms"),
        ("?format=nonsense", "format"),
        ("?format=JSON", "format"),
        ("?format=", "format"),
        // Every occurrence is checked, even one a later one would override.
        ("?score=2&score=0.5", "score"),
        ("?score=0.5&score=2", "score"),
        ("?format=xml&format=json", "format"),
        ("?%ZZ=1", "%ZZ"),
        ("?score=0.5&=1", "``"),
    ];
    for path in ["/v1/detect", "/v1/render"] {
        for (q, name) in cases {
            if path == "/v1/render" && name == "format" {
                continue; // render takes no `format` at all
            }
            let r = c
                .post(s.url(&format!("{path}{q}")))
                .header("content-type", "application/octet-stream")
                .body(one.clone())
                .send()
                .await
                .unwrap();
            let msg = expect_error(r, 400, "bad_request").await;
            assert!(msg.contains(name), "{path}{q}: {msg}");
        }
    }
    // Repeated valid parameters: the last one wins.
    let r = post_frame(&c, &s, "?format=json&format=kitti", frame(0)).await;
    assert_eq!(r.status(), 200);
    let ct = r.headers()["content-type"].to_str().unwrap().to_string();
    assert!(ct.starts_with("text/plain"), "{ct}");
    for (repeated, last) in [
        (
            "?format=kitti&format=json&score=0.9&score=0.2",
            "?score=0.2",
        ),
        ("?score=0.2&score=0.9", "?score=0.9"),
        ("?nms=0.9&nms=0.1", "?nms=0.1"),
    ] {
        let a = expect_ok(post_frame(&c, &s, repeated, frame(0)).await).await;
        let b = expect_ok(post_frame(&c, &s, last, frame(0)).await).await;
        assert_eq!(a["detections"], b["detections"], "{repeated} is {last}");
    }
    // Boundary spellings that parse to values in [0, 1] are accepted.
    for q in ["?score=-0", "?score=+0.5", "?score=1e-50", "?nms=%200.5%20"] {
        expect_ok(post_frame(&c, &s, q, one.clone()).await).await;
    }
    assert_alive(&s).await;
    s.stop().await;
}

// ---------------------------------------------------------------- gRPC

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn grpc_messages_at_and_one_byte_over_the_limit() {
    use prost::Message;
    let limit = 1 << 20;
    let s = Server::start(Setup {
        grpc: GrpcConfig {
            max_message_bytes: limit,
            ..GrpcConfig::default()
        },
        ..Setup::fake()
    })
    .await;
    let channel = tonic::transport::Channel::from_shared(format!("http://{}", s.grpc_addr))
        .unwrap()
        .connect()
        .await
        .unwrap();
    let mut c = DetectorClient::new(channel);
    // A request of exactly `limit` encoded bytes: points, padded with the frame id.
    let exactly = |extra: usize| {
        let points = cycled((limit - 64) / 16);
        let mut req = pb::DetectRequest {
            points: points.into(),
            ..Default::default()
        };
        for pad in 0..64 {
            req.frame_id = "f".repeat(pad);
            if req.encoded_len() == limit + extra {
                return req;
            }
        }
        panic!("no padding gives {} bytes", limit + extra);
    };
    let at = exactly(0);
    let n = at.points.len() / 16;
    let r = c
        .detect(at)
        .await
        .expect("a message at the limit is answered");
    assert_eq!(r.into_inner().counts.unwrap().points_in as usize, n);
    let over = exactly(1);
    let e = c.detect(over).await.expect_err("one byte over is refused");
    assert_eq!(e.code(), tonic::Code::OutOfRange, "{e:?}");
    assert_eq!(frames_total(&s.metrics, "grpc", "ok"), 1);
    // The same connection still answers.
    let r = c
        .detect(pb::DetectRequest {
            points: cycled(50_000).into(),
            frame_id: "after".into(),
            ..Default::default()
        })
        .await
        .expect("answered");
    assert_eq!(r.into_inner().frame_id, "after");
    assert_alive(&s).await;
    s.stop().await;
}
