//! The gRPC API end to end: a real tonic server on port 0, the generated tonic client,
//! real KITTI frames. The unary smoke test and tracking run the real engine on the
//! repository model; refusals, stream order, cancellation, shutdown, health and reflection
//! run over the deterministic fake backend (`Setup::fake`: no model, no ONNX Runtime).

mod common;

use common::{Server, Setup, car_block, frame, request};
use complex_yolo::grpc::{GrpcConfig, SERVICE_NAME, pb};
use complex_yolo::metrics::Metrics;
use complex_yolo::pipeline::{DetectOptions, PipelineConfig, Transport};
use pb::detector_client::DetectorClient;
use std::time::{Duration, Instant};
use tokio::sync::mpsc;
use tokio_stream::StreamExt;
use tokio_stream::wrappers::ReceiverStream;
use tonic::Code;
use tonic::transport::Channel;

/// The served stack (`common::Server`), reached over gRPC.
struct GrpcServer(Server);

impl std::ops::Deref for GrpcServer {
    type Target = Server;
    fn deref(&self) -> &Server {
        &self.0
    }
}

impl GrpcServer {
    async fn start(setup: Setup, config: GrpcConfig) -> GrpcServer {
        GrpcServer(
            Server::start(Setup {
                grpc: config,
                ..setup
            })
            .await,
        )
    }

    async fn channel(&self) -> Channel {
        Channel::from_shared(format!("http://{}", self.grpc_addr))
            .unwrap()
            .connect()
            .await
            .expect("connects")
    }

    async fn client(&self) -> DetectorClient<Channel> {
        DetectorClient::new(self.channel().await)
    }

    /// Triggers graceful shutdown and waits for the server to stop.
    async fn stop(self) {
        self.0.stop().await;
    }

    /// Waits up to 10 s for the open-stream gauge to reach `n`.
    async fn wait_streams(&self, n: i64) {
        for _ in 0..200 {
            if self.metrics.streams() == n {
                return;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        panic!("open streams {} != {n}", self.metrics.streams());
    }
}

/// Opens a `DetectStream` fed from the returned sender.
async fn open_stream(
    c: &mut DetectorClient<Channel>,
) -> (
    mpsc::Sender<pb::DetectRequest>,
    tonic::Streaming<pb::DetectResponse>,
) {
    let (tx, rx) = mpsc::channel(8);
    let answers = c
        .detect_stream(ReceiverStream::new(rx))
        .await
        .expect("stream opens")
        .into_inner();
    (tx, answers)
}

/// The `cyolo_frames_total` sample for `transport="grpc"` and `outcome`, 0 if absent.
fn frames_total(metrics: &Metrics, outcome: &str) -> u64 {
    let text = metrics.render().unwrap();
    text.lines()
        .filter(|l| l.starts_with("cyolo_frames_total{"))
        .filter(|l| {
            l.contains("transport=\"grpc\"") && l.contains(&format!("outcome=\"{outcome}\""))
        })
        .filter_map(|l| l.rsplit(' ').next()?.parse().ok())
        .next()
        .unwrap_or(0)
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unary_detect_answers_a_real_frame_as_the_pipeline_does() {
    let s = GrpcServer::start(Setup::default(), GrpcConfig::default()).await;
    let mut c = s.client().await;
    let bytes = frame(0);
    let mut req = request(bytes.clone(), "frame-42");
    req.score = Some(0.3);
    req.nms = Some(0.4);
    let r = c.detect(req).await.expect("answered").into_inner();
    assert_eq!(r.frame_id, "frame-42");
    assert_eq!(r.sensor_id, "hdl64-front");
    assert_eq!(r.timestamp, "2011-09-26T13:02:25.964Z");
    assert_eq!(r.sequence, 0);
    assert!(r.error.is_none());
    assert_eq!(r.model_name, s.engine.meta().name);
    assert_eq!(r.model_version, s.engine.meta().version);
    let counts = r.counts.unwrap();
    assert_eq!(counts.points_in as usize, bytes.len() / 16);
    assert!(counts.points_in_region > 1000 && counts.points_in_region < counts.points_in);
    let t = r.timings_ms.unwrap();
    assert!(t.inference > 0.0 && t.total >= t.inference, "{t:?}");
    assert_eq!(r.batch_size, 1);

    // The same boxes as the pipeline gives directly.
    let opts = DetectOptions {
        score: Some(0.3),
        nms_iou: Some(0.4),
        ..DetectOptions::default()
    };
    // (Run as an HTTP frame so the gRPC counts below stay the client's.)
    let direct = s
        .pipeline
        .detect(
            bytes::Bytes::from(bytes),
            opts,
            Transport::Http,
            Instant::now(),
        )
        .await
        .unwrap();
    assert_eq!(r.detections.len(), direct.detections.len());
    for (g, d) in r.detections.iter().zip(&direct.detections) {
        assert_eq!(g.class_name, d.class);
        assert!(g.score >= 0.3);
        for (a, b) in [
            (g.score, d.score),
            (g.x, d.box3d.x),
            (g.y, d.box3d.y),
            (g.z, d.box3d.z),
            (g.l, d.box3d.l),
            (g.w, d.box3d.w),
            (g.h, d.box3d.h),
            (g.yaw, d.box3d.yaw),
        ] {
            assert!((a - b).abs() < 1e-5, "{g:?} vs {d:?}");
        }
    }
    assert_eq!(frames_total(&s.metrics, "ok"), 1);

    let m = c
        .get_model(pb::GetModelRequest {})
        .await
        .unwrap()
        .into_inner();
    assert_eq!(m.name, s.engine.meta().name);
    assert_eq!(m.device, "cpu");
    let meta: serde_json::Value = serde_json::from_str(&m.metadata_json).unwrap();
    assert_eq!(meta["bev"]["rows"], s.engine.meta().bev.rows);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn unary_refusals_carry_the_error_tables_codes_and_change_nothing() {
    let setup = Setup {
        pipeline: PipelineConfig {
            max_points: 130_000,
            ..PipelineConfig::default()
        },
        ..Setup::fake()
    };
    let config = GrpcConfig {
        max_message_bytes: 3 << 20,
        ..GrpcConfig::default()
    };
    let s = GrpcServer::start(setup, config).await;
    let mut c = s.client().await;
    let good = frame(1);
    let code = |r: Result<tonic::Response<pb::DetectResponse>, tonic::Status>| match r {
        Ok(_) => panic!("answered"),
        Err(status) => {
            assert!(!status.message().is_empty());
            status.code()
        }
    };
    let odd = good[..good.len() - 3].to_vec();
    assert_eq!(
        code(c.detect(request(odd, "odd")).await),
        Code::InvalidArgument
    );
    assert_eq!(
        code(c.detect(request(Vec::new(), "empty")).await),
        Code::InvalidArgument
    );
    for score in [1.5, -0.1, f32::NAN] {
        let mut req = request(good.clone(), "score");
        req.score = Some(score);
        assert_eq!(code(c.detect(req).await), Code::InvalidArgument, "{score}");
    }
    let mut req = request(good.clone(), "nms");
    req.nms = Some(f32::INFINITY);
    assert_eq!(code(c.detect(req).await), Code::InvalidArgument);
    let mut req = request(good.clone(), "cover");
    req.cover = "sideways".into();
    let status = c.detect(req).await.expect_err("refused");
    assert_eq!(status.code(), Code::InvalidArgument);
    let msg = status.message();
    assert!(
        msg.contains("cover") && msg.contains("front or surround"),
        "{msg}"
    );
    // 140k points: within the message limit, over the pipeline's point limit.
    let many = good
        .iter()
        .copied()
        .cycle()
        .take(140_000 * 16)
        .collect::<Vec<u8>>();
    assert_eq!(
        code(c.detect(request(many, "many")).await),
        Code::ResourceExhausted
    );
    // Over the message limit: the transport refuses it.
    let huge = vec![0u8; 4 << 20];
    assert_eq!(
        code(c.detect(request(huge, "huge")).await),
        Code::OutOfRange
    );

    assert_eq!(frames_total(&s.metrics, "bad_frame"), 2);
    assert_eq!(frames_total(&s.metrics, "bad_request"), 5);
    assert_eq!(frames_total(&s.metrics, "too_large"), 1);
    // The server still answers, on the same connection.
    let r = c.detect(request(good, "after")).await.expect("answered");
    assert_eq!(r.into_inner().frame_id, "after");
    assert_eq!(frames_total(&s.metrics, "ok"), 1);
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_surround_request_finds_the_car_behind_the_sensor() {
    let s = GrpcServer::start(Setup::fake(), GrpcConfig::default()).await;
    let mut c = s.client().await;
    let behind = car_block(-15.0, 4.0, 3.0);
    let front = c
        .detect(request(behind.clone(), "front"))
        .await
        .unwrap()
        .into_inner();
    assert!(front.detections.is_empty(), "{front:?}");
    let mut req = request(behind, "surround");
    req.cover = "surround".into();
    let r = c.detect(req).await.unwrap().into_inner();
    assert_eq!(r.batch_size, 2, "both views in one batch");
    assert_eq!(r.detections.len(), 1, "{r:?}");
    let d = &r.detections[0];
    assert!((d.x + 15.0).abs() < 0.5 && (d.y - 4.0).abs() < 0.5, "{d:?}");
    assert!((d.yaw.abs() - std::f32::consts::PI).abs() < 1e-3, "{d:?}");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn stream_answers_in_order_with_refusals_in_band() {
    let s = GrpcServer::start(Setup::fake(), GrpcConfig::default()).await;
    let mut c = s.client().await;
    let frames: Vec<Vec<u8>> = (0..6)
        .map(|i| if i == 2 { vec![1, 2, 3] } else { frame(i) })
        .collect();
    let requests: Vec<pb::DetectRequest> = frames
        .iter()
        .enumerate()
        .map(|(i, f)| request(f.clone(), &format!("f{i}")))
        .collect();
    let mut answers = c
        .detect_stream(tokio_stream::iter(requests))
        .await
        .expect("stream opens")
        .into_inner();
    let mut got = Vec::new();
    while let Some(r) = answers.next().await {
        got.push(r.expect("in-band answers only"));
    }
    assert_eq!(got.len(), 6);
    for (i, r) in got.iter().enumerate() {
        assert_eq!(r.sequence, i as u64);
        assert_eq!(r.frame_id, format!("f{i}"));
        assert_eq!(r.sensor_id, "hdl64-front");
        if i == 2 {
            let e = r.error.as_ref().expect("refused in-band");
            assert_eq!(e.kind, "bad_frame");
            assert_eq!(e.code, Code::InvalidArgument as i32);
            assert!(!e.message.is_empty());
            assert!(r.counts.is_none() && r.detections.is_empty());
        } else {
            assert!(r.error.is_none(), "{r:?}");
            assert_eq!(r.counts.unwrap().points_in as usize, frames[i].len() / 16);
        }
    }
    assert_eq!(frames_total(&s.metrics, "ok"), 5);
    assert_eq!(frames_total(&s.metrics, "bad_frame"), 1);
    s.wait_streams(0).await;
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_client_that_goes_away_cancels_its_stream() {
    let s = GrpcServer::start(
        Setup::fake_slow(Duration::from_millis(20)),
        GrpcConfig::default(),
    )
    .await;
    let mut c = s.client().await;
    let (tx, mut answers) = open_stream(&mut c).await;
    for i in 0..3 {
        tx.send(request(frame(i), &format!("f{i}"))).await.unwrap();
    }
    let first = answers.next().await.unwrap().unwrap();
    assert_eq!(first.sequence, 0);
    s.wait_streams(1).await;
    // The client goes: the call is cancelled, the server drops the stream.
    drop(answers);
    drop(tx);
    drop(c);
    s.wait_streams(0).await;
    let mut c = s.client().await;
    let r = c
        .detect(request(frame(3), "after"))
        .await
        .expect("still serving");
    assert_eq!(r.into_inner().frame_id, "after");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn shutdown_answers_the_frames_in_flight_then_ends_streams() {
    let s = GrpcServer::start(
        Setup::fake_slow(Duration::from_millis(50)),
        GrpcConfig::default(),
    )
    .await;
    let mut c = s.client().await;
    let (tx, mut answers) = open_stream(&mut c).await;
    tx.send(request(frame(0), "f0")).await.unwrap();
    let first = answers.next().await.unwrap().unwrap();
    assert_eq!(first.frame_id, "f0");
    tx.send(request(frame(1), "f1")).await.unwrap();
    let stopping = tokio::spawn(s.stop());
    // The stream ends (the request side is still open) with every answer it owes.
    let mut rest = Vec::new();
    while let Some(r) = tokio::time::timeout(Duration::from_secs(60), answers.next())
        .await
        .expect("the stream ends")
    {
        rest.push(r.expect("ends cleanly"));
    }
    assert!(rest.len() <= 1, "{rest:?}");
    if let Some(r) = rest.first() {
        assert_eq!(r.frame_id, "f1");
        assert!(r.error.is_none());
    }
    drop(tx);
    tokio::time::timeout(Duration::from_secs(60), stopping)
        .await
        .expect("server stops")
        .unwrap();
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn health_and_reflection_describe_the_service() {
    use tonic_health::pb::health_check_response::ServingStatus;
    use tonic_health::pb::{HealthCheckRequest, health_client::HealthClient};
    use tonic_reflection::pb::v1::ServerReflectionRequest;
    use tonic_reflection::pb::v1::server_reflection_client::ServerReflectionClient;
    use tonic_reflection::pb::v1::server_reflection_request::MessageRequest;
    use tonic_reflection::pb::v1::server_reflection_response::MessageResponse;

    let s = GrpcServer::start(Setup::fake(), GrpcConfig::default()).await;
    let mut health = HealthClient::new(s.channel().await);
    for service in ["", SERVICE_NAME] {
        let mut status = ServingStatus::Unknown;
        for _ in 0..100 {
            let r = health
                .check(HealthCheckRequest {
                    service: service.into(),
                })
                .await
                .unwrap();
            status = r.into_inner().status();
            if status == ServingStatus::Serving {
                break;
            }
            tokio::time::sleep(Duration::from_millis(50)).await;
        }
        assert_eq!(status, ServingStatus::Serving, "{service:?}");
    }
    let unknown = health
        .check(HealthCheckRequest {
            service: "no.such.Service".into(),
        })
        .await;
    assert_eq!(unknown.unwrap_err().code(), Code::NotFound);

    let mut reflection = ServerReflectionClient::new(s.channel().await);
    let req = ServerReflectionRequest {
        host: String::new(),
        message_request: Some(MessageRequest::ListServices(String::new())),
    };
    let mut answers = reflection
        .server_reflection_info(tokio_stream::iter([req]))
        .await
        .unwrap()
        .into_inner();
    let r = answers.next().await.unwrap().unwrap();
    let Some(MessageResponse::ListServicesResponse(list)) = r.message_response else {
        panic!("{r:?}");
    };
    let names: Vec<&str> = list.service.iter().map(|s| s.name.as_str()).collect();
    assert!(names.contains(&SERVICE_NAME), "{names:?}");
    assert!(names.contains(&"grpc.health.v1.Health"), "{names:?}");
    assert_eq!(SERVICE_NAME, "complex_yolo.v1.Detector");
    s.stop().await;
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn a_stream_tracks_its_objects_with_stable_ids() {
    let s = GrpcServer::start(Setup::default(), GrpcConfig::default()).await;
    let mut c = s.client().await;
    // The real frame with the most detections, sent as a static scene 10 times at 10 Hz.
    let mut best = (Vec::new(), 0);
    for i in 0..6 {
        let f = frame(i);
        let out = s
            .pipeline
            .detect(
                bytes::Bytes::from(f.clone()),
                DetectOptions::default(),
                Transport::Grpc,
                Instant::now(),
            )
            .await
            .unwrap();
        if out.detections.len() > best.1 {
            best = (f, out.detections.len());
        }
    }
    let (points, n) = best;
    assert!(n >= 1, "no real frame has a detection");
    // No sensor id: the stream's own tracker, on the stream's clock (with a sensor id,
    // `time_s` would make it a live sensor's frame; tests/pushed.rs).
    let requests: Vec<pb::DetectRequest> = (0..10)
        .map(|k| pb::DetectRequest {
            time_s: Some(100.0 + 0.1 * k as f64),
            sensor_id: String::new(),
            ..request(points.clone(), &format!("f{k}"))
        })
        .collect();
    let mut answers = c
        .detect_stream(tokio_stream::iter(requests))
        .await
        .expect("stream opens")
        .into_inner();
    let mut got = Vec::new();
    while let Some(r) = answers.next().await {
        got.push(r.expect("answered"));
    }
    assert_eq!(got.len(), 10);
    // Not confirmed before the third hit (min_hits 3), then every detection is a track.
    assert!(got[0].tracks.is_empty() && got[1].tracks.is_empty());
    let ids: Vec<u64> = got[2].tracks.iter().map(|t| t.track_id).collect();
    assert!(!ids.is_empty(), "{:?}", got[2]);
    for r in &got[2..] {
        let now: Vec<u64> = r.tracks.iter().map(|t| t.track_id).collect();
        assert_eq!(now, ids, "IDs stay put on a static scene");
        for t in &r.tracks {
            let b = t.r#box.as_ref().unwrap();
            assert!(b.score >= 0.2 && b.l > 0.0);
            assert!(t.vx.hypot(t.vy) < 0.5, "a parked object moves: {t:?}");
            assert_eq!(t.hits, t.age + 1);
        }
        assert!(r.ended.is_empty());
    }
    // A second stream has its own tracker: IDs start again from 1.
    let mut again = c
        .detect_stream(tokio_stream::iter(vec![request(points.clone(), "x"); 3]))
        .await
        .unwrap()
        .into_inner();
    let mut last = None;
    while let Some(r) = again.next().await {
        last = Some(r.unwrap());
    }
    let min_id = last.unwrap().tracks.iter().map(|t| t.track_id).min();
    assert_eq!(min_id, Some(1));
    s.stop().await;
}
