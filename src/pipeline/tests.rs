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
        ..DetectOptions::default()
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
        ..DetectOptions::default()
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
        ..DetectOptions::default()
    };
    assert_eq!(kind(&[0u8; 16], bad), ErrorKind::BadRequest);
    let nan = DetectOptions {
        score: None,
        nms_iou: Some(f32::NAN),
        ..DetectOptions::default()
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

/// A gRPC code as the spec writes it: `NotFound` → `NOT_FOUND`.
fn grpc_name(code: tonic::Code) -> String {
    let mut out = String::new();
    for (i, c) in format!("{code:?}").chars().enumerate() {
        if c.is_ascii_uppercase() && i > 0 {
            out.push('_');
        }
        out.push(c.to_ascii_uppercase());
    }
    out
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
        PipelineError::UnknownSensor(String::new()),
        PipelineError::ServedElsewhere(String::new()),
        PipelineError::MethodNotAllowed(String::new()),
        PipelineError::StaleFrame(String::new()),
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
            400, 415, 400, 401, 403, 404, 404, 421, 405, 409, 413, 415, 422, 503, 504, 503, 500
        ]
    );
    let mut names = std::collections::HashSet::new();
    for k in ErrorKind::iter() {
        assert!(names.insert(k.as_str()), "{k} named twice");
        assert_ne!(k.grpc_code(), tonic::Code::Ok, "{k}");
        assert!(k.http_status().is_client_error() || k.http_status().is_server_error());
        // The README's error table has a row for every kind, with this table's HTTP
        // status and gRPC code.
        let readme = include_str!("../../README.md");
        let row = readme
            .lines()
            .find(|l| l.starts_with(&format!("| `{k}` |")))
            .unwrap_or_else(|| panic!("README misses `{k}`"));
        let cols: Vec<&str> = row.split('|').map(str::trim).collect();
        let http = k.http_status().as_u16().to_string();
        assert!(cols[2].starts_with(&http), "README's {k}: {row}");
        assert_eq!(cols[3], grpc_name(k.grpc_code()), "README's {k}: {row}");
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

mod cover {
    //! `cover=surround` through both halves: the fake backend for the plumbing (one batch
    //! of two views, the second view's box turned back), the shipped model for detections.
    use super::*;
    use crate::engine::fake::FakeBackend;
    use crate::engine::{EngineConfig, WorkerBackend};
    use crate::mount::Cover;
    use crate::pointcloud::Point;

    fn fake_pipeline() -> Arc<Pipeline> {
        let backend = Box::new(FakeBackend::new(meta(64, 128, &[8, 16]))) as WorkerBackend;
        let engine = Engine::from_backends(vec![backend], EngineConfig::default(), None).unwrap();
        assert!(engine.wait_ready(Duration::from_secs(10)));
        Arc::new(Pipeline::new(Arc::new(engine), PipelineConfig::default()))
    }

    /// A car-sized block of points centred at `(x, y)`, `len` metres along x.
    fn block(x: f32, y: f32, len: f32) -> Vec<Point> {
        let n = (len / 0.1) as usize;
        (0..n)
            .flat_map(|i| {
                (0..16).map(move |j| Point {
                    x: x - len / 2.0 + 0.05 + i as f32 * 0.1,
                    y: y - 0.75 + j as f32 * 0.1,
                    z: -1.0,
                    r: 0.3,
                })
            })
            .collect()
    }

    fn run(p: &Arc<Pipeline>, points: Vec<Point>, cover: Cover) -> FrameOutput {
        let rt = tokio::runtime::Builder::new_current_thread()
            .enable_all()
            .build()
            .unwrap();
        let opts = DetectOptions {
            cover,
            ..DetectOptions::default()
        };
        rt.block_on(p.detect(points, opts, Transport::Udp, Instant::now()))
            .unwrap()
    }

    #[test]
    fn a_car_behind_the_sensor_comes_back_where_it_is_heading_backwards() {
        let p = fake_pipeline();
        let car = block(-15.0, 4.0, 3.0);
        let front = run(&p, car.clone(), Cover::Front);
        assert!(front.detections.is_empty(), "{:?}", front.detections);
        assert_eq!((front.batch_size, front.counts.points_in_region), (1, 0));
        let out = run(&p, car.clone(), Cover::Surround);
        assert_eq!(out.batch_size, 2, "both views in one batch");
        assert_eq!(out.counts.points_in_region, car.len());
        assert_eq!(out.detections.len(), 1, "{:?}", out.detections);
        let b = out.detections[0].box3d;
        assert!((b.x + 15.0).abs() < 0.5 && (b.y - 4.0).abs() < 0.5, "{b:?}");
        // The fake sees every car heading along its view's +x: behind, that is −x.
        assert!((b.yaw.abs() - std::f32::consts::PI).abs() < 1e-3, "{b:?}");
        // Ahead, surround gives what front gives.
        let ahead = block(15.0, -4.0, 3.0);
        let f = run(&p, ahead.clone(), Cover::Front).detections;
        let s = run(&p, ahead, Cover::Surround).detections;
        assert_eq!(f, s);
        assert!(f[0].box3d.yaw.abs() < 1e-3);
    }

    #[test]
    fn a_car_on_the_seam_is_not_doubled() {
        let p = fake_pipeline();
        // 6 m of points across x = 0: each view sees half and reports a car on its side.
        let out = run(&p, block(0.0, 5.0, 6.0), Cover::Surround);
        assert_eq!(out.detections.len(), 1, "{:?}", out.detections);
        assert!((out.detections[0].box3d.y - 5.0).abs() < 0.5);
        // Two cars, one ahead and one behind, well off the seam: two boxes.
        let mut two = block(12.0, 5.0, 3.0);
        two.extend(block(-20.0, -6.0, 3.0));
        // (The fake sees one car a view, at the view's centroid.)
        let out = run(&p, two, Cover::Surround);
        assert_eq!(out.detections.len(), 2, "{:?}", out.detections);
    }

    #[test]
    fn the_shipped_model_finds_a_turned_frame_behind_the_sensor() {
        crate::engine::init_runtime(None).unwrap();
        let model = concat!(env!("CARGO_MANIFEST_DIR"), "/models/complex-yolo-v1.onnx");
        let config = EngineConfig {
            device: crate::engine::Device::Cpu,
            intra_threads: 1,
            workers: 1,
            ..EngineConfig::default()
        };
        let score = Some(0.3);
        let mut front = Detector::load(std::path::Path::new(model), &config)
            .unwrap()
            .with_min_score(score);
        // The first KITTI frame where the shipped model finds a car clear of the seam.
        let (points, seen) = (0..20)
            .map(|i| {
                let points = crate::pointcloud::parse(&frame(i), 400_000)
                    .unwrap()
                    .points
                    .into_owned();
                let seen = front.detect(&points).unwrap().detections;
                (points, seen)
            })
            .find(|(_, seen)| seen.iter().any(|d| d.class == "Car" && d.box3d.x > 3.0))
            .expect("the shipped model finds a car in one of the first 20 frames");
        let cars: Vec<_> = seen
            .iter()
            .filter(|d| d.class == "Car" && d.box3d.x > 3.0)
            .collect();
        // The same street behind the sensor: every point turned by 180° about z.
        let turned: Vec<Point> = points
            .iter()
            .map(|p| Point {
                x: -p.x,
                y: -p.y,
                ..*p
            })
            .collect();
        let blind = front.detect(&turned).unwrap().detections;
        assert!(blind.iter().all(|d| d.box3d.x >= 0.0));
        let mut around = Detector::load(std::path::Path::new(model), &config)
            .unwrap()
            .with_min_score(score)
            .with_cover(Cover::Surround);
        let found = around.detect(&turned).unwrap();
        for car in &cars {
            let c = car.box3d;
            let hit = found.detections.iter().find(|d| {
                d.class == "Car" && (d.box3d.x + c.x).abs() < 1e-3 && (d.box3d.y + c.y).abs() < 1e-3
            });
            let Some(d) = hit else {
                panic!("car {c:?} not found behind: {:?}", found.detections)
            };
            let turn = crate::geometry::normalize_angle(d.box3d.yaw - c.yaw);
            assert!(
                (turn.abs() - std::f32::consts::PI).abs() < 1e-4,
                "{c:?} -> {d:?}"
            );
            assert_eq!((d.box3d.l, d.box3d.w, d.score), (c.l, c.w, car.score));
        }
    }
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
