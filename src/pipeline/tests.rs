//! Pipeline tests with a tiny generated model and real KITTI frames.
use super::*;
use crate::engine::fake::meta;
use crate::engine::testmodel::model_bytes;
use crate::engine::{Device, EngineConfig};

const KITTI: &str = concat!(
    env!("CARGO_MANIFEST_DIR"),
    "/../shared/data/kitti/training/velodyne"
);

fn pipeline(config: PipelineConfig) -> (tempfile::TempDir, Arc<Pipeline>) {
    let dir = tempfile::tempdir().unwrap();
    let mut m = meta(64, 128, &[8, 16]);
    m.defaults.score = 0.2;
    let path = dir.path().join("m.onnx");
    std::fs::write(&path, model_bytes(&m, Some(&m.to_json()))).unwrap();
    let cfg = EngineConfig {
        device: Device::Cpu,
        intra_threads: 1,
        ..EngineConfig::default()
    };
    let engine = Arc::new(Engine::start(&path, cfg, None).unwrap());
    (dir, Arc::new(Pipeline::new(engine, config)))
}

fn frame(i: usize) -> Vec<u8> {
    std::fs::read(format!("{KITTI}/{i:06}.bin")).unwrap()
}

/// Runs `bytes` through [`Pipeline::detect`], the path every transport takes, on a
/// runtime of its own.
fn detect(
    p: &Arc<Pipeline>,
    bytes: &[u8],
    opts: DetectOptions,
) -> Result<FrameOutput, PipelineError> {
    let rt = tokio::runtime::Builder::new_current_thread()
        .enable_all()
        .build()
        .unwrap();
    let body = bytes::Bytes::copy_from_slice(bytes);
    rt.block_on(p.detect(body, opts, Transport::Http, Instant::now()))
}

#[test]
fn real_frame_end_to_end() {
    let (_d, p) = pipeline(PipelineConfig::default());
    let bytes = frame(0);
    let out = detect(&p, &bytes, DetectOptions::default()).unwrap();
    assert_eq!(out.counts.points_in, bytes.len() / 16);
    assert_eq!(out.counts.points_dropped, 0);
    assert!(out.counts.points_in_region > 1000);
    assert!(out.counts.points_in_region < out.counts.points_in);
    assert!(out.timings.inference > Duration::ZERO && out.timings.bev > Duration::ZERO);
    assert!(out.timings.total >= out.timings.inference);
    assert_eq!(out.batch_size, 1);
    for d in &out.detections {
        assert!(d.score >= 0.2 && d.score <= 1.0, "{d:?}");
    }
    // A stricter threshold never yields more detections.
    let strict = DetectOptions {
        score: Some(0.9),
        nms_iou: None,
    };
    let fewer = detect(&p, &bytes, strict).unwrap();
    assert!(fewer.detections.len() <= out.detections.len());
}

#[test]
fn each_class_is_answered_at_its_own_score_unless_the_request_names_one() {
    let m = meta(64, 128, &[8, 16]);
    let params = |o: DetectOptions| o.params(&m);
    let served = params(DetectOptions::default());
    assert!(
        served.per_class,
        "no score asked: the classes' own scores apply"
    );
    let asked = params(DetectOptions {
        score: Some(0.3),
        nms_iou: None,
    });
    assert!(!asked.per_class && asked.score == 0.3);
    let mut picky = m.clone();
    picky.classes[0].score = Some(0.9);
    assert_eq!(picky.class_score(0, &served), 0.9);
    assert_eq!(picky.class_score(0, &asked), 0.3);
}

#[test]
fn pooled_encoders_give_the_same_answer_every_time() {
    let (_d, p) = pipeline(PipelineConfig::default());
    let rt = tokio::runtime::Builder::new_multi_thread()
        .worker_threads(2)
        .enable_all()
        .build()
        .unwrap();
    let a = bytes::Bytes::from(frame(0));
    let b = bytes::Bytes::from(frame(1));
    let opts = DetectOptions::default();
    let first = rt
        .block_on(p.detect(a.clone(), opts, Transport::Http, Instant::now()))
        .unwrap();
    let other = rt
        .block_on(p.detect(b, opts, Transport::Http, Instant::now()))
        .unwrap();
    let again = rt
        .block_on(p.detect(a.clone(), opts, Transport::Http, Instant::now()))
        .unwrap();
    assert_eq!(first.detections, again.detections);
    assert_eq!(first.counts, again.counts);
    assert_ne!(first.counts, other.counts);
    // Keeping the points changes nothing of the answer; they are the frame's, as parsed.
    let (kept, points) = rt
        .block_on(p.detect_keeping_points(a.clone(), opts, Transport::Http, Instant::now()))
        .unwrap();
    assert_eq!(kept.detections, first.detections);
    assert_eq!(kept.counts, first.counts);
    assert_eq!(
        points[..],
        *crate::pointcloud::parse(&a, usize::MAX).unwrap().points
    );
}

#[test]
fn bad_input_is_an_error_with_a_kind_never_a_panic() {
    let (_d, p) = pipeline(PipelineConfig {
        max_points: 1000,
        ..Default::default()
    });
    let o = DetectOptions::default();
    let kind = |bytes: &[u8], o: DetectOptions| detect(&p, bytes, o).unwrap_err().kind();
    assert_eq!(kind(&[], o), ErrorKind::BadFrame);
    assert_eq!(kind(&[0u8; 17], o), ErrorKind::BadFrame);
    assert_eq!(kind(&frame(0), o), ErrorKind::TooLarge);
    let bad = DetectOptions {
        score: Some(1.5),
        nms_iou: None,
    };
    assert_eq!(kind(&[0u8; 16], bad), ErrorKind::BadRequest);
    let nan = DetectOptions {
        score: None,
        nms_iou: Some(f32::NAN),
    };
    assert_eq!(kind(&[0u8; 16], nan), ErrorKind::BadRequest);
    // Non-finite points are dropped and counted; the rest still runs.
    let mut bytes = Vec::new();
    for p in [
        [10.0f32, 0.0, -1.0, 0.5],
        [f32::NAN, 0.0, 0.0, 0.0],
        [5.0, f32::INFINITY, 0.0, 0.0],
    ] {
        bytes.extend(p.iter().flat_map(|v| v.to_le_bytes()));
    }
    let out = detect(&p, &bytes, o).unwrap();
    assert_eq!(
        out.counts,
        Counts {
            points_in: 3,
            points_dropped: 2,
            points_in_region: 1
        }
    );
}

#[test]
fn error_table_covers_every_kind() {
    let all = [
        PipelineError::BadFrame(String::new()),
        PipelineError::NotAFrame(String::new()),
        PipelineError::BadRequest(String::new()),
        PipelineError::Unauthorized(String::new()),
        PipelineError::Forbidden(String::new()),
        PipelineError::NotFound(String::new()),
        PipelineError::MethodNotAllowed(String::new()),
        PipelineError::TooLarge(String::new()),
        PipelineError::UnsupportedMediaType(String::new()),
        PipelineError::ModelRejected(String::new()),
        PipelineError::QueueFull,
        PipelineError::Timeout(Duration::from_secs(1)),
        PipelineError::Unavailable,
        PipelineError::Internal("secret detail".into()),
    ];
    // Every kind (derived list, so a new variant is in it) has exactly one error here.
    let kinds: Vec<ErrorKind> = all.iter().map(PipelineError::kind).collect();
    assert_eq!(kinds, ErrorKind::iter().collect::<Vec<_>>());
    let statuses: Vec<u16> = all.iter().map(|e| e.http_status().as_u16()).collect();
    assert_eq!(
        statuses,
        [
            400, 415, 400, 401, 403, 404, 405, 413, 415, 422, 503, 504, 503, 500
        ]
    );
    let mut names = std::collections::HashSet::new();
    for k in ErrorKind::iter() {
        assert!(names.insert(k.as_str()), "{k} named twice");
        assert_ne!(k.grpc_code(), tonic::Code::Ok, "{k}");
        assert!(k.http_status().is_client_error() || k.http_status().is_server_error());
        // The README's error table has a row for every kind.
        let readme = include_str!("../../README.md");
        assert!(
            readme.contains(&format!("| `{k}` |")),
            "README misses `{k}`"
        );
    }
    assert_eq!(
        PipelineError::QueueFull.kind().grpc_code(),
        tonic::Code::ResourceExhausted
    );
    assert_eq!(
        PipelineError::QueueFull.retry_after(),
        Some(RETRY_AFTER_SECS)
    );
    let internal = all.last().unwrap();
    assert_eq!(internal.kind(), ErrorKind::Internal);
    assert!(!internal.public_message().contains("secret"));
}

#[test]
fn api_key_refusals_are_401_and_403() {
    use crate::auth::{Denial, Role};
    for (denial, kind, http, grpc) in [
        (
            Denial::Missing,
            ErrorKind::Unauthorized,
            401,
            tonic::Code::Unauthenticated,
        ),
        (
            Denial::Unknown,
            ErrorKind::Unauthorized,
            401,
            tonic::Code::Unauthenticated,
        ),
        (
            Denial::Forbidden {
                client: "ingest".into(),
                role: Role::Detect,
                needed: Role::Admin,
            },
            ErrorKind::Forbidden,
            403,
            tonic::Code::PermissionDenied,
        ),
    ] {
        let e = PipelineError::from(denial.clone());
        assert_eq!(e.kind(), kind, "{denial:?}");
        assert_eq!(e.http_status().as_u16(), http);
        assert_eq!(kind.grpc_code(), grpc);
        assert_eq!(e.public_message(), denial.to_string());
        assert_eq!(e.retry_after(), None);
    }
    assert_eq!(ErrorKind::Unauthorized.as_str(), "unauthorized");
    assert_eq!(ErrorKind::Forbidden.as_str(), "forbidden");
}

#[test]
fn cause_chains_name_each_cause_once() {
    #[derive(Debug, thiserror::Error)]
    #[error("inference failed: {0}")]
    struct Outer(#[source] Inner);
    #[derive(Debug, thiserror::Error)]
    #[error("output missing")]
    struct Inner;
    // The outer message already ends with the source's: not repeated.
    assert_eq!(
        cause_chain(&Outer(Inner)),
        "inference failed: output missing"
    );
    #[derive(Debug, thiserror::Error)]
    #[error("run failed")]
    struct Plain(#[source] Inner);
    assert_eq!(cause_chain(&Plain(Inner)), "run failed: output missing");
}

#[test]
fn timings_are_reported_to_the_microsecond() {
    let t = Timings {
        parse: Duration::from_nanos(328_906),
        bev: Duration::from_nanos(1_999_500),
        total: Duration::from_millis(50),
        ..Timings::default()
    };
    let ms = t.ms();
    assert_eq!(
        (ms.parse, ms.bev, ms.queue, ms.total),
        (0.329, 2.0, 0.0, 50.0)
    );
    let json = serde_json::to_string(&ms).unwrap();
    assert!(json.contains("\"parse\":0.329,"), "{json}");
}
