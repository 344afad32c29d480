//! Pipeline tests with a tiny generated model and real KITTI frames.
use super::*;
use crate::engine::testmodel::{meta, model_bytes};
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

#[test]
fn real_frame_end_to_end() {
    let (_d, p) = pipeline(PipelineConfig::default());
    let bytes = frame(0);
    let out = p.detect_blocking(&bytes, DetectOptions::default()).unwrap();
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
    let fewer = p.detect_blocking(&bytes, strict).unwrap();
    assert!(fewer.detections.len() <= out.detections.len());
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
    let first = rt.block_on(p.detect(a.clone(), opts)).unwrap();
    let other = rt.block_on(p.detect(b, opts)).unwrap();
    let again = rt.block_on(p.detect(a.clone(), opts)).unwrap();
    assert_eq!(first.detections, again.detections);
    assert_eq!(first.counts, again.counts);
    assert_ne!(first.counts, other.counts);
    let sync = p.detect_blocking(&a, opts).unwrap();
    assert_eq!(sync.detections, first.detections);
}

#[test]
fn bad_input_is_an_error_with_a_kind_never_a_panic() {
    let (_d, p) = pipeline(PipelineConfig {
        max_points: 1000,
        ..Default::default()
    });
    let o = DetectOptions::default();
    let kind = |bytes: &[u8], o: DetectOptions| p.detect_blocking(bytes, o).unwrap_err().kind();
    assert_eq!(kind(&[], o), "bad_frame");
    assert_eq!(kind(&[0u8; 17], o), "bad_frame");
    assert_eq!(kind(&frame(0), o), "too_large");
    let bad = DetectOptions {
        score: Some(1.5),
        nms_iou: None,
    };
    assert_eq!(kind(&[0u8; 16], bad), "bad_request");
    let nan = DetectOptions {
        score: None,
        nms_iou: Some(f32::NAN),
    };
    assert_eq!(kind(&[0u8; 16], nan), "bad_request");
    // Non-finite points are dropped and counted; the rest still runs.
    let mut bytes = Vec::new();
    for p in [
        [10.0f32, 0.0, -1.0, 0.5],
        [f32::NAN, 0.0, 0.0, 0.0],
        [5.0, f32::INFINITY, 0.0, 0.0],
    ] {
        bytes.extend(p.iter().flat_map(|v| v.to_le_bytes()));
    }
    let out = p.detect_blocking(&bytes, o).unwrap();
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
        PipelineError::BadRequest(String::new()),
        PipelineError::TooLarge(String::new()),
        PipelineError::UnsupportedMediaType(String::new()),
        PipelineError::QueueFull,
        PipelineError::Timeout(Duration::from_secs(1)),
        PipelineError::Unavailable,
        PipelineError::Internal("secret detail".into()),
    ];
    let statuses: Vec<u16> = all.iter().map(|e| e.http_status()).collect();
    assert_eq!(statuses, [400, 400, 413, 415, 503, 504, 503, 500]);
    for e in &all {
        assert_eq!(e.mapping().kind, e.kind());
    }
    assert_eq!(
        PipelineError::QueueFull.mapping().grpc,
        "RESOURCE_EXHAUSTED"
    );
    assert_eq!(
        PipelineError::QueueFull.retry_after(),
        Some(RETRY_AFTER_SECS)
    );
    assert!(!all[7].public_message().contains("secret"));
}
