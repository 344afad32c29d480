//! One frame end to end: parse → BEV → engine queue → decode, with per-stage timings
//! and point counts, and the one error type every transport maps to its status codes.
//!
//! This is the one way from points to boxes. The served path ([`Pipeline`]) and the
//! synchronous one of the offline tools and the trainer's validation ([`Detector`], in
//! `detector.rs`) run the same two halves: the BEV encode before the backend and the
//! decode (threshold, rotated NMS, 3D lift) after it.
//!
//! A frame's [`Cover`] (in [`DetectOptions`]) says which views of it the network runs:
//! `front` one, `surround` two (the points as they are and turned by 180°), encoded as
//! one two-frame tensor, queued as one job and run as one batch; the second view's boxes
//! are turned back and the views merged across the seam (`cover.rs`).
//!
//! The BEV map is encoded on the caller's blocking thread with a pooled
//! [`BevEncoder`](crate::bev::BevEncoder) and buffer *before* the job is queued, so the next frame's encoding
//! overlaps this frame's inference on the engine's workers. The buffer travels with the
//! job and comes back with the answer, and goes back to the pool with an encoder (the
//! tensor remembers the cells it holds, so the next encode clears only those).

use crate::bev::BevTensor;
use crate::engine::{Engine, HeadOutput, JobOutput, Refused};
use crate::erpn::Detection3d;
use crate::model::{ModelMeta, Thresholds};
use crate::mount::Cover;
use crate::pointcloud::{self, Point};
use serde::Serialize;
use std::sync::{Arc, RwLock};
use std::time::{Duration, Instant};

mod cover;
mod detector;
mod error;
mod served;
pub use cover::{SEAM_BAND_M, merge_views};
pub use detector::{Detected, Detector};
pub use error::{ErrorKind, IntoEnumIterator, PipelineError, RETRY_AFTER_SECS, cause_chain};
use served::{BevSlot, Encoders, Served};
pub use served::{ModelRef, Retired};

/// How a frame reached the pipeline: the `transport` label of the metrics and logs.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub enum Transport {
    /// `POST /v1/detect` and `/v1/render`.
    Http,
    /// `Detect` and `DetectStream`.
    Grpc,
    /// A live sensor's UDP packets (`cyolo serve --sensor`).
    Udp,
}

impl Transport {
    /// Every transport, in label order.
    pub const ALL: [Transport; 3] = [Transport::Http, Transport::Grpc, Transport::Udp];

    /// The label, e.g. `grpc`.
    pub fn as_str(self) -> &'static str {
        match self {
            Transport::Http => "http",
            Transport::Grpc => "grpc",
            Transport::Udp => "udp",
        }
    }
}

impl std::fmt::Display for Transport {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}

/// A frame as it reaches the pipeline: KITTI `.bin` bytes (HTTP, gRPC) or the points a
/// sensor's rotation decoded to (UDP), already in the detector's frame.
#[derive(Debug, Clone)]
pub enum FrameInput {
    /// Little-endian `x, y, z, reflectance` f32 records, parsed and validated here.
    Bytes(bytes::Bytes),
    /// Decoded points; non-finite ones are dropped and counted, the point limit applies.
    Points(Vec<Point>),
}

impl From<bytes::Bytes> for FrameInput {
    fn from(b: bytes::Bytes) -> Self {
        FrameInput::Bytes(b)
    }
}

impl From<Vec<Point>> for FrameInput {
    fn from(p: Vec<Point>) -> Self {
        FrameInput::Points(p)
    }
}

/// Where the pipeline reports the outcome of every frame, answered or refused, once
/// ([`crate::metrics::Metrics`] implements it). Transports do not record outcomes.
pub trait OutcomeSink: Send + Sync {
    /// One frame's outcome, `elapsed` from its arrival.
    fn record(
        &self,
        transport: Transport,
        outcome: Result<&FrameOutput, &PipelineError>,
        elapsed: Duration,
    );

    /// One sensor frame's time in a stage around the pipeline ([`SensorStage`]).
    fn record_sensor_stage(&self, _stage: SensorStage, _elapsed: Duration) {}
}

/// The stages of a sensor's frame around the pipeline (a UDP rotation, or a frame pushed
/// with a sensor's name), timed from the frame's arrival: a rotation's last packet, a
/// pushed frame's request.
#[derive(Debug, Clone, Copy, PartialEq, Eq, strum::EnumIter, strum::IntoStaticStr)]
#[strum(serialize_all = "snake_case")]
pub enum SensorStage {
    /// A UDP rotation's last packet in the socket buffer: from the kernel's receive time
    /// (`SO_TIMESTAMPNS`) until the sensor's receive thread read it (0 without kernel
    /// timestamps). Part of `slot` and `answered`, which count from the kernel's time.
    Socket,
    /// Arrival until the frame's turn at its sensor's tracker began (the sensor's frame
    /// before it still running): the start of its parse and BEV.
    Slot,
    /// The tracker, zones and (`background=learn`) cluster objects of one answered frame.
    Track,
    /// Arrival until the answer went to the sensor's subscribers (the MQTT publisher
    /// among them): the server's whole path.
    Answered,
}

impl SensorStage {
    /// The `stage` label.
    pub fn as_str(self) -> &'static str {
        self.into()
    }
}

/// The pipeline stages, in order, as they appear in timings and metric labels.
pub const STAGES: [&str; 6] = ["parse", "bev", "queue", "inference", "decode", "total"];

/// Frame-handling limits.
#[derive(Debug, Clone, PartialEq)]
pub struct PipelineConfig {
    /// Frames with more points are refused (`too_large`).
    pub max_points: usize,
    /// Longest a frame may take from arrival to answer before `timeout`.
    pub timeout: Duration,
}

impl Default for PipelineConfig {
    fn default() -> Self {
        PipelineConfig {
            max_points: 400_000,
            timeout: Duration::from_secs(10),
        }
    }
}

/// Per-request post-processing overrides (the model's defaults where `None`) and the
/// views the frame is run in.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct DetectOptions {
    /// Minimum score, in [0, 1].
    pub score: Option<f32>,
    /// NMS rotated-IoU threshold, in [0, 1].
    pub nms_iou: Option<f32>,
    /// The views of the frame the network runs, in one batch ([`Cover::Front`]: the
    /// model's region ahead only; [`Cover::Surround`]: ahead and behind, merged).
    pub cover: Cover,
}

impl DetectOptions {
    /// Checks both thresholds lie in [0, 1].
    pub fn validate(&self) -> Result<(), PipelineError> {
        for (name, v) in [("score", self.score), ("nms", self.nms_iou)] {
            if let Some(v) = v
                && !(0.0..=1.0).contains(&v)
            {
                return Err(PipelineError::BadRequest(format!(
                    "`{name}` must be a number in [0, 1], got {v}"
                )));
            }
        }
        Ok(())
    }

    /// The decode parameters for `meta`.
    pub fn params(&self, meta: &ModelMeta) -> Thresholds {
        Thresholds {
            score: self.score.unwrap_or(meta.defaults.score),
            nms_iou: self.nms_iou.unwrap_or(meta.defaults.nms_iou),
            max_detections: meta.defaults.max_detections,
            pre_nms_top_k: meta.defaults.pre_nms_top_k,
            per_class: self.score.is_none(),
        }
    }
}

/// Point counts of one frame.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, utoipa::ToSchema)]
pub struct Counts {
    /// Points in the frame (all records, non-finite ones included).
    pub points_in: usize,
    /// Non-finite points dropped.
    pub points_dropped: usize,
    /// Points inside the BEV region (the ones encoded), summed over the cover's views.
    pub points_in_region: usize,
}

/// Time spent in each stage of one frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Timings {
    /// Parsing and validating the bytes.
    pub parse: Duration,
    /// BEV encoding.
    pub bev: Duration,
    /// Waiting in the engine queue (and for the batch to fill).
    pub queue: Duration,
    /// The ONNX Runtime run of the frame's batch.
    pub inference: Duration,
    /// Decoding, NMS and 3D lift.
    pub decode: Duration,
    /// Arrival to answer.
    pub total: Duration,
}

/// [`Timings`] in milliseconds, as transports report them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, utoipa::ToSchema)]
pub struct TimingsMs {
    /// Parse, ms.
    pub parse: f64,
    /// BEV encoding, ms.
    pub bev: f64,
    /// Queue wait, ms.
    pub queue: f64,
    /// Inference, ms.
    pub inference: f64,
    /// Decode, ms.
    pub decode: f64,
    /// Total, ms.
    pub total: f64,
}

impl Timings {
    /// `(stage, duration)` in [`STAGES`] order.
    pub fn stages(&self) -> [(&'static str, Duration); 6] {
        [
            ("parse", self.parse),
            ("bev", self.bev),
            ("queue", self.queue),
            ("inference", self.inference),
            ("decode", self.decode),
            ("total", self.total),
        ]
    }

    /// In milliseconds, to the microsecond: the one rounding of the answers' timings
    /// (`0.329`, never `0.32890600000000003`).
    pub fn ms(&self) -> TimingsMs {
        let ms = |d: Duration| (d.as_nanos() as f64 / 1e3).round() / 1e3;
        TimingsMs {
            parse: ms(self.parse),
            bev: ms(self.bev),
            queue: ms(self.queue),
            inference: ms(self.inference),
            decode: ms(self.decode),
            total: ms(self.total),
        }
    }
}

/// The answer for one frame.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameOutput {
    /// Detections in the LiDAR frame, best first per class.
    pub detections: Vec<Detection3d>,
    /// Point counts.
    pub counts: Counts,
    /// Stage timings.
    pub timings: Timings,
    /// Batch items (views of frames) in the micro-batch this frame ran in.
    pub batch_size: usize,
}

/// A frame after parse and BEV, ready to queue.
struct Encoded {
    encoders: Encoders,
    buf: BevTensor,
    front: Front,
}

/// What parse and BEV tell of a frame.
struct Front {
    counts: Counts,
    parse: Duration,
    bev: Duration,
    /// The parsed points, when the caller asked to keep them ([`Pipeline::detect_keeping_points`]).
    points: Option<Vec<Point>>,
}

/// A frame's answer from the engine.
struct Inferred {
    heads: Vec<HeadOutput>,
    queue: Duration,
    inference: Duration,
    batch_size: usize,
}

impl Front {
    /// The frame's answer, its total time measured from `start`, and its points if kept.
    fn output(
        self,
        start: Instant,
        inferred: Inferred,
        detections: Vec<Detection3d>,
        decode: Duration,
    ) -> (FrameOutput, Option<Vec<Point>>) {
        let out = FrameOutput {
            detections,
            counts: self.counts,
            timings: Timings {
                parse: self.parse,
                bev: self.bev,
                queue: inferred.queue,
                inference: inferred.inference,
                decode,
                total: start.elapsed(),
            },
            batch_size: inferred.batch_size,
        };
        (out, self.points)
    }
}

/// Runs frames through parse → BEV → engine → decode. Share it behind an `Arc`. The
/// model in service can be replaced while frames run ([`Pipeline::replace_engine`]).
pub struct Pipeline {
    served: RwLock<Arc<Served>>,
    config: PipelineConfig,
    outcomes: Option<Arc<dyn OutcomeSink>>,
}

impl std::fmt::Debug for Pipeline {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Pipeline")
            .field("engine", &self.current().engine)
            .field("config", &self.config)
            .finish_non_exhaustive()
    }
}

impl Pipeline {
    /// A pipeline over a started engine.
    pub fn new(engine: Arc<Engine>, config: PipelineConfig) -> Self {
        Pipeline {
            served: RwLock::new(Served::new(engine)),
            config,
            outcomes: None,
        }
    }

    /// Reports every frame's outcome to `sink` (the metrics).
    pub fn with_outcomes(mut self, sink: Arc<dyn OutcomeSink>) -> Self {
        self.outcomes = Some(sink);
        self
    }

    /// The model in service now; a frame takes it once and keeps it to its end.
    fn current(&self) -> Arc<Served> {
        self.served
            .read()
            .unwrap_or_else(|e| e.into_inner())
            .clone()
    }

    /// Puts `engine` (started, warmed up) in service for every frame that starts from
    /// now on. Frames already running finish on the old model; the old model comes back
    /// to be [drained](Retired::drain) off the async runtime.
    pub fn replace_engine(&self, engine: Arc<Engine>) -> Retired {
        let new = Served::new(engine);
        let old = std::mem::replace(
            &mut *self.served.write().unwrap_or_else(|e| e.into_inner()),
            new,
        );
        Retired(old)
    }

    /// Logs and records one frame's outcome (the only place that does), and hands it
    /// back. An internal error is logged at `error` with its detail; a refusal at `debug`.
    fn report(
        &self,
        transport: Transport,
        start: Instant,
        outcome: Result<&FrameOutput, &PipelineError>,
    ) {
        match outcome {
            Err(PipelineError::Internal(detail)) => {
                tracing::error!(%transport, error = %detail, "frame failed")
            }
            Err(e) => tracing::debug!(%transport, kind = %e.kind(), error = %e, "frame refused"),
            Ok(_) => {}
        }
        if let Some(sink) = &self.outcomes {
            sink.record(transport, outcome, start.elapsed());
        }
    }

    /// Records one sensor frame's time in `stage` (answered frames only).
    pub fn record_sensor_stage(&self, stage: SensorStage, elapsed: Duration) {
        if let Some(sink) = &self.outcomes {
            sink.record_sensor_stage(stage, elapsed);
        }
    }

    /// Records a frame that its transport refused before it reached the pipeline (bad
    /// media type, a body over the limit, a malformed query) and hands back the error.
    pub fn refuse(
        &self,
        transport: Transport,
        start: Instant,
        error: PipelineError,
    ) -> PipelineError {
        self.report(transport, start, Err(&error));
        error
    }

    /// The engine in service now.
    pub fn engine(&self) -> Arc<Engine> {
        self.current().engine.clone()
    }

    /// The metadata of the model in service now (and through it the file, device,
    /// tensors and engine settings that serve it).
    pub fn meta(&self) -> ModelRef {
        ModelRef(self.engine())
    }

    /// Whether the model in service is loaded and warmed up (`/readyz`, gRPC health).
    pub fn is_ready(&self) -> bool {
        self.current().engine.is_ready()
    }

    /// Frames waiting in the queue of the model in service.
    pub fn queue_depth(&self) -> usize {
        self.current().engine.queue_depth()
    }

    /// The limits.
    pub fn config(&self) -> &PipelineConfig {
        &self.config
    }

    /// Parse and BEV-encode the views of `cover` (CPU work, for a blocking thread); keeps
    /// the parsed points when `keep_points`.
    fn encode(
        &self,
        served: &Served,
        input: &FrameInput,
        cover: Cover,
        keep_points: bool,
    ) -> Result<Encoded, PipelineError> {
        let max = self.config.max_points;
        let t = Instant::now();
        let frame = match input {
            FrameInput::Bytes(bytes) => pointcloud::parse(bytes, max)?,
            FrameInput::Points(points) => pointcloud::check_points(points, max)?,
        };
        let parse = t.elapsed();
        let t = Instant::now();
        let BevSlot {
            mut encoders,
            mut buf,
        } = served.take_slot();
        let Encoders { encoder, turned } = &mut encoders;
        let stats = cover::encode_views(encoder, &frame.points, cover, turned, &mut buf);
        let bev = t.elapsed();
        Ok(Encoded {
            encoders,
            buf,
            front: Front {
                counts: Counts {
                    points_in: frame.points.len() + frame.dropped,
                    points_dropped: frame.dropped,
                    points_in_region: stats.in_region,
                },
                parse,
                bev,
                points: keep_points.then(|| frame.points.into_owned()),
            },
        })
    }

    fn submit(
        &self,
        served: &Served,
        enc: Encoded,
    ) -> Result<(tokio::sync::oneshot::Receiver<JobOutput>, Encoders, Front), PipelineError> {
        let Encoded {
            encoders,
            buf,
            front,
        } = enc;
        match served.engine.submit(buf) {
            Ok(rx) => Ok((rx, encoders, front)),
            Err(Refused { error, input }) => {
                served.put_slot(encoders, input);
                Err(error.into())
            }
        }
    }

    /// Decode, NMS (across the views of the cover) and lift of one frame's heads (batch
    /// items from 0, one a view).
    fn decode(
        served: &Served,
        heads: &[HeadOutput],
        opts: &DetectOptions,
    ) -> Result<Vec<Detection3d>, PipelineError> {
        let meta = served.meta();
        Ok(cover::decode_views(
            meta,
            heads,
            0,
            opts.cover,
            &opts.params(meta),
        )?)
    }

    fn finish(
        served: &Served,
        out: JobOutput,
        encoders: Encoders,
    ) -> Result<Inferred, PipelineError> {
        let JobOutput {
            result,
            input,
            queue,
            inference,
            batch_size,
        } = out;
        served.put_slot(encoders, input);
        let heads = result?;
        Ok(Inferred {
            heads,
            queue,
            inference,
            batch_size,
        })
    }

    /// Runs one frame that arrived by `transport` at `start`, and records its outcome.
    /// Parse, BEV and decode run on tokio's blocking pool; a full queue is refused at
    /// once; the answer is awaited at most [`PipelineConfig::timeout`] from `start`.
    /// Never panics on input.
    pub async fn detect(
        self: &Arc<Self>,
        body: impl Into<FrameInput>,
        opts: DetectOptions,
        transport: Transport,
        start: Instant,
    ) -> Result<FrameOutput, PipelineError> {
        let result = self.run_frame(body.into(), opts, start, false).await;
        self.report(transport, start, result.as_ref().map(|(out, _)| out));
        result.map(|(out, _)| out)
    }

    /// [`Pipeline::detect`], handing back the frame's points as parsed (the finite ones)
    /// with its answer, for a caller that draws them (`/v1/render`): the body is parsed
    /// once.
    pub async fn detect_keeping_points(
        self: &Arc<Self>,
        body: impl Into<FrameInput>,
        opts: DetectOptions,
        transport: Transport,
        start: Instant,
    ) -> Result<(FrameOutput, Vec<Point>), PipelineError> {
        let result = self.run_frame(body.into(), opts, start, true).await;
        self.report(transport, start, result.as_ref().map(|(out, _)| out));
        result.map(|(out, points)| (out, points.unwrap_or_default()))
    }

    async fn run_frame(
        self: &Arc<Self>,
        body: FrameInput,
        opts: DetectOptions,
        start: Instant,
        keep_points: bool,
    ) -> Result<(FrameOutput, Option<Vec<Point>>), PipelineError> {
        opts.validate()?;
        let served = self.current();
        // Refuse at once, before spending CPU on the BEV, when the queue is already full.
        if served.engine.queue_depth() >= served.engine.config().queue_size {
            return Err(PipelineError::QueueFull);
        }
        let (this, model) = (self.clone(), served.clone());
        let enc = tokio::task::spawn_blocking(move || {
            this.encode(&model, &body, opts.cover, keep_points)
        })
        .await
        .map_err(|e| PipelineError::Internal(format!("encode task failed: {e}")))??;
        let (rx, encoders, front) = self.submit(&served, enc)?;
        let left = self.config.timeout.saturating_sub(start.elapsed());
        let mut rx = rx;
        let out = match tokio::time::timeout(left, &mut rx).await {
            Ok(Ok(out)) => out,
            Ok(Err(_)) => {
                return Err(PipelineError::Internal(
                    "inference worker dropped a job".into(),
                ));
            }
            Err(_) => {
                // Still answered by the worker later: recycle its buffer then.
                tokio::spawn(async move {
                    if let Ok(out) = rx.await {
                        served.put_slot(encoders, out.input);
                    }
                });
                return Err(PipelineError::Timeout(self.config.timeout));
            }
        };
        let mut inferred = Self::finish(&served, out, encoders)?;
        let heads = std::mem::take(&mut inferred.heads);
        let t = Instant::now();
        let detections = tokio::task::spawn_blocking(move || Self::decode(&served, &heads, &opts))
            .await
            .map_err(|e| PipelineError::Internal(format!("decode task failed: {e}")))?;
        let decode = t.elapsed();
        Ok(front.output(start, inferred, detections?, decode))
    }
}

#[cfg(test)]
mod tests;
