//! `grpc_detect`: the gRPC `Detector.Detect` call over the fake backend, through the
//! generated client and server in process (tonic's encoding, message limit and decoding,
//! the auth interceptor, the service, the pipeline).

use super::byte;
use super::served::{MAX_MESSAGE_BYTES, MAX_POINTS, served};
use complex_yolo::grpc::pb;
use complex_yolo::grpc::pb::detector_client::DetectorClient;
use complex_yolo::grpc::pb::detector_server::DetectorServer;
use complex_yolo::grpc::{AuthInterceptor, DEFAULT_MAX_MESSAGE_BYTES, DetectorService, GrpcConfig};
use complex_yolo::mount::Cover;
use complex_yolo::pipeline::DetectOptions;
use complex_yolo::pointcloud::POINT_BYTES;
use prost::Message;
use std::sync::OnceLock;
use tonic::Code;
use tonic::service::interceptor::InterceptedService;

/// The Detector service as `grpc::serve` stacks it (message limits, interceptor; no keys).
type Server = InterceptedService<DetectorServer<DetectorService>, AuthInterceptor>;

/// The status codes that say the client asked for something wrong.
const CLIENT_ERRORS: [Code; 7] = [
    Code::InvalidArgument,
    Code::NotFound,
    Code::OutOfRange,
    Code::ResourceExhausted,
    Code::FailedPrecondition,
    Code::Unauthenticated,
    Code::PermissionDenied,
];

/// Bytes before the points of an input that is not a `DetectRequest` message.
const RAW_HEADER: usize = 3;

struct Grpc {
    server: Server,
    /// Keeps the service's stop signal open (it would read as "stopped" once dropped).
    _stop: tokio::sync::watch::Sender<bool>,
}

fn grpc() -> &'static Grpc {
    static GRPC: OnceLock<Grpc> = OnceLock::new();
    GRPC.get_or_init(|| {
        let service = &served().service;
        let config = GrpcConfig {
            max_message_bytes: MAX_MESSAGE_BYTES,
            ..GrpcConfig::default()
        };
        let (stop, stop_rx) = tokio::sync::watch::channel(false);
        let detector = DetectorService::new(
            service.pipeline().clone(),
            service.metrics().clone(),
            config,
            stop_rx,
        );
        let server = DetectorServer::new(detector)
            .max_decoding_message_size(MAX_MESSAGE_BYTES)
            .max_encoding_message_size(DEFAULT_MAX_MESSAGE_BYTES.max(MAX_MESSAGE_BYTES));
        let interceptor = AuthInterceptor::new(None, service.metrics().clone());
        Grpc {
            server: InterceptedService::new(server, interceptor),
            _stop: stop,
        }
    })
}

/// A threshold from one input byte: 0–200 in [0, 1] by steps of 0.005, then edge values
/// (NaN, ±∞, −0, just outside [0, 1], the smallest normal and subnormal), then 2 to 48.
fn threshold(b: u8) -> f32 {
    match b {
        0..=200 => f32::from(b) / 200.0,
        201 => f32::NAN,
        202 => f32::INFINITY,
        203 => f32::NEG_INFINITY,
        204 => -0.0,
        205 => -1e-7,
        206 => 1.0 + f32::EPSILON,
        207 => f32::MIN_POSITIVE,
        208 => 1e-45,
        _ => f32::from(b - 207),
    }
}

/// The request an input stands for: the input decoded as a `DetectRequest` message; or,
/// when it does not decode (every input whose first byte is below 8 does not: field 0),
/// a well-formed request whose points are the input past [`RAW_HEADER`] bytes: byte 0
/// says which of `score` (bit 0, from byte 1), `nms` (bit 1, from byte 2) and the
/// identity fields and `time_s` (bit 2) are set.
fn request_of(data: &[u8]) -> pb::DetectRequest {
    if let Ok(req) = pb::DetectRequest::decode(data) {
        return req;
    }
    let flags = byte(data, 0);
    let ids = flags & 4 != 0;
    let text = |s: &str| if ids { s.to_string() } else { String::new() };
    pb::DetectRequest {
        points: prost::bytes::Bytes::copy_from_slice(data.get(RAW_HEADER..).unwrap_or(&[])),
        score: (flags & 1 != 0).then(|| threshold(byte(data, 1))),
        nms: (flags & 2 != 0).then(|| threshold(byte(data, 2))),
        frame_id: text("frame-0"),
        sensor_id: text("fuzz"),
        timestamp: text("2011-09-26T13:02:25.964Z"),
        time_s: ids.then_some(1.5),
        cover: String::new(),
    }
}

/// The status the documented rules give `req`, `Code::Ok` when it must be answered: the
/// transport's message limit first, then the options, then the frame (a file of another
/// format, recognised by its magic, is refused whatever its length).
fn expected_code(req: &pb::DetectRequest) -> Code {
    let cover = if req.cover.is_empty() {
        Ok(Cover::Front)
    } else {
        req.cover.parse::<Cover>()
    };
    let opts = DetectOptions {
        score: req.score,
        nms_iou: req.nms,
        cover: cover.clone().unwrap_or_default(),
    };
    let len = req.points.len();
    if req.encoded_len() > MAX_MESSAGE_BYTES {
        Code::OutOfRange
    } else if !req.sensor_id.is_empty() && req.time_s.is_some() {
        // A live sensor's frame; the served stack has no sensors.
        Code::NotFound
    } else if cover.is_err()
        || opts.validate().is_err()
        || len == 0
        || complex_yolo::pointcloud::sniff(&req.points).is_some()
        || !len.is_multiple_of(POINT_BYTES)
    {
        Code::InvalidArgument
    } else if len / POINT_BYTES > MAX_POINTS {
        Code::ResourceExhausted
    } else {
        Code::Ok
    }
}

/// The gRPC API over the fake backend: the input as a `DetectRequest` message (or, when
/// it does not decode, as the points of one; see [`request_of`]) sent with the generated
/// client straight into the served `Detector` (no socket). The answer is OK with the
/// identity echoed, consistent counts and finite detections scored in [threshold, 1], or
/// a client-error status (never `INTERNAL`, `UNKNOWN`, …), each as the documented rules
/// predict for the request.
pub fn grpc_detect(data: &[u8]) {
    let req = request_of(data);
    let want = expected_code(&req);
    let s = served();
    let mut client = DetectorClient::new(grpc().server.clone());
    let answer = s.runtime.block_on(client.detect(req.clone()));
    let what = || {
        format!(
            "{} points bytes, score {:?}, nms {:?}, message {} bytes",
            req.points.len(),
            req.score,
            req.nms,
            req.encoded_len()
        )
    };
    let resp = match answer {
        Ok(resp) => resp.into_inner(),
        Err(status) => {
            assert!(
                CLIENT_ERRORS.contains(&status.code()),
                "{:?} ({}) for {}",
                status.code(),
                status.message(),
                what()
            );
            assert_eq!(status.code(), want, "{} for {}", status.message(), what());
            return;
        }
    };
    assert_eq!(want, Code::Ok, "answered OK, for {}", what());
    assert_eq!(resp.frame_id, req.frame_id, "frame_id not echoed");
    assert_eq!(resp.sensor_id, req.sensor_id, "sensor_id not echoed");
    assert_eq!(resp.timestamp, req.timestamp, "timestamp not echoed");
    assert_eq!(resp.sequence, 0);
    assert!(resp.error.is_none(), "a unary answer with an in-band error");
    let engine = s.service.engine();
    let meta = engine.meta();
    assert_eq!(
        (resp.model_name.as_str(), resp.model_version.as_str()),
        (meta.name.as_str(), meta.version.as_str())
    );
    let counts = resp.counts.expect("an answer carries counts");
    let records = req.points.len() / POINT_BYTES;
    let dropped = req
        .points
        .chunks_exact(POINT_BYTES)
        .filter(|r| {
            r.chunks_exact(4)
                .any(|v| !f32::from_le_bytes([v[0], v[1], v[2], v[3]]).is_finite())
        })
        .count();
    assert_eq!(counts.points_in, records as u64, "points_in");
    assert_eq!(counts.points_dropped, dropped as u64, "points_dropped");
    assert!(
        counts.points_in_region <= (records - dropped) as u64,
        "{} points in the region of {} finite ones",
        counts.points_in_region,
        records - dropped
    );
    assert!(resp.timings_ms.is_some(), "an answer carries timings");
    assert!(resp.batch_size >= 1, "batch size {}", resp.batch_size);
    assert!(
        resp.tracks.is_empty() && resp.ended.is_empty(),
        "tracks in Detect"
    );
    let threshold = req.score.unwrap_or(meta.defaults.score);
    assert!(resp.detections.len() <= meta.defaults.max_detections);
    for d in &resp.detections {
        assert!(
            d.score.is_finite() && d.score >= threshold && d.score <= 1.0,
            "score {} (threshold {threshold})",
            d.score
        );
        assert!(
            [d.x, d.y, d.z, d.l, d.w, d.h, d.yaw]
                .iter()
                .all(|v| v.is_finite()),
            "non-finite detection {d:?}"
        );
        assert!(
            meta.classes.iter().any(|c| c.name == d.class_name),
            "class {:?}",
            d.class_name
        );
    }
}
