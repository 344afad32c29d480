//! The `Detector` service: requests → [`Pipeline::detect`] → responses, errors → status
//! (the messages built in [`super::convert`]); a tracker per `DetectStream`, or a live
//! sensor's own for a frame that names it with its capture time ([`crate::sensor::push`]);
//! `Subscribe` relays a live sensor's answers.

use super::GrpcConfig;
use super::pb;
use super::{convert, subscribe};
use crate::erpn::Detection3d;
use crate::metrics::Metrics;
use crate::pipeline::{DetectOptions, FrameOutput, Pipeline, PipelineError, Transport};
use crate::sensor::{Answered, Pushed, SensorHub};
use crate::track::{TrackFrame, Tracker, TrackerConfig};
use futures_util::{Stream, StreamExt};
use std::pin::Pin;
use std::sync::Arc;
use std::time::Instant;
use tokio::sync::watch;
use tonic::{Request, Response, Status, Streaming};

const TRANSPORT: Transport = Transport::Grpc;

/// The `complex_yolo.v1.Detector` implementation over a shared [`Pipeline`].
#[derive(Clone, Debug)]
pub struct DetectorService {
    pipeline: Arc<Pipeline>,
    metrics: Arc<Metrics>,
    config: Arc<GrpcConfig>,
    stop: watch::Receiver<bool>,
    sensors: SensorHub,
    tracker: Arc<TrackerConfig>,
}

impl DetectorService {
    /// A service over `pipeline`; streams stop reading new frames once `stop` turns true.
    pub fn new(
        pipeline: Arc<Pipeline>,
        metrics: Arc<Metrics>,
        config: GrpcConfig,
        stop: watch::Receiver<bool>,
    ) -> Self {
        DetectorService {
            pipeline,
            metrics,
            config: Arc::new(config),
            stop,
            sensors: SensorHub::default(),
            tracker: Arc::new(TrackerConfig::default()),
        }
    }

    /// The same service with `sensors` behind `Subscribe` and the frames that name one
    /// (`sensor_id` with `time_s`), and `tracker` the settings of every stream's tracker.
    pub fn with_tracking(mut self, sensors: SensorHub, tracker: TrackerConfig) -> Self {
        self.sensors = sensors;
        self.tracker = Arc::new(tracker);
        self
    }

    /// Runs one request's frame (the pipeline records the outcome).
    async fn run(&self, req: pb::DetectRequest) -> Result<FrameOutput, PipelineError> {
        let start = Instant::now();
        let cover =
            convert::cover(&req.cover).map_err(|e| self.pipeline.refuse(TRANSPORT, start, e))?;
        let opts = DetectOptions {
            score: req.score,
            nms_iou: req.nms,
            cover,
        };
        self.pipeline
            .detect(req.points, opts, TRANSPORT, start)
            .await
    }

    /// A response to `ident`'s frame with only the identity, `sequence` and model set.
    fn header(&self, ident: Identity, sequence: u64) -> pb::DetectResponse {
        let meta = self.pipeline.meta();
        pb::DetectResponse {
            frame_id: ident.frame_id,
            sensor_id: ident.sensor_id,
            timestamp: ident.timestamp,
            sequence,
            model_name: meta.name.clone(),
            model_version: meta.version.clone(),
            ..Default::default()
        }
    }

    /// The response to `ident`'s answered frame.
    fn response(&self, ident: Identity, sequence: u64, out: FrameOutput) -> pb::DetectResponse {
        let ms = out.timings.ms();
        pb::DetectResponse {
            detections: out.detections.iter().map(convert::detection).collect(),
            counts: Some(convert::counts(&out.counts)),
            timings_ms: Some(convert::timings(&ms)),
            batch_size: out.batch_size as u32,
            ..self.header(ident, sequence)
        }
    }

    /// Runs a frame of live sensor `sensor` captured at `time_s` (Unix seconds) through
    /// the sensor's track state.
    async fn push(
        &self,
        req: pb::DetectRequest,
        sensor: &str,
        time_s: f64,
    ) -> Result<Answered, PipelineError> {
        let start = Instant::now();
        let cover =
            convert::cover(&req.cover).map_err(|e| self.pipeline.refuse(TRANSPORT, start, e))?;
        let pushed = Pushed {
            sensor: sensor.to_string(),
            captured_unix_s: time_s,
            body: req.points,
            arrived: start,
            opts: DetectOptions {
                score: req.score,
                nms_iou: req.nms,
                cover,
            },
            cover_asked: !req.cover.is_empty(),
        };
        crate::sensor::push(&self.sensors, &self.pipeline, pushed, TRANSPORT).await
    }

    /// The response to `ident`'s frame of a live sensor: the detections at the request's
    /// score (or each class's default), the sensor's tracks, ended tracks and zones.
    fn sensor_response(
        &self,
        ident: Identity,
        sequence: u64,
        asked: Option<f32>,
        a: Answered,
    ) -> pb::DetectResponse {
        let Answered { mut output, frame } = a;
        let meta = self.pipeline.meta();
        output
            .detections
            .retain(|d| d.score >= asked.unwrap_or_else(|| meta.default_score(&d.class)));
        pb::DetectResponse {
            tracks: frame.tracks.iter().map(convert::tracked).collect(),
            ended: frame.ended.iter().map(convert::track_end).collect(),
            zones: frame.zones.iter().map(convert::zone).collect(),
            zone_events: frame.zone_events.iter().map(convert::zone_event).collect(),
            sensor_sequence: Some(frame.sequence),
            ..self.response(ident, sequence, output)
        }
    }

    /// A stream frame's answer (detections, or the error in-band) and, when it was
    /// answered, the detections its tracker takes: down to the tracker's low score. A
    /// live sensor's frame is tracked by the sensor and gives the stream's tracker none.
    async fn answer(
        &self,
        mut req: pb::DetectRequest,
        sequence: u64,
    ) -> (pb::DetectResponse, Option<Vec<Detection3d>>) {
        let ident = Identity::take(&mut req);
        if let Some(time_s) = sensor_time(&ident, &req) {
            let (asked, sensor) = (req.score, ident.sensor_id.clone());
            return match self.push(req, &sensor, time_s).await {
                Ok(a) => (self.sensor_response(ident, sequence, asked, a), None),
                Err(e) => (self.refused(ident, sequence, &e), None),
            };
        }
        let meta = self.pipeline.meta();
        // The answer holds what the request's score (or each class's default) lets through.
        let asked = req.score;
        let lowest = asked.unwrap_or_else(|| meta.min_default_score());
        if lowest.is_finite() && (0.0..=1.0).contains(&lowest) {
            req.score = Some(lowest.min(self.tracker.low_score));
        }
        match self.run(req).await {
            Ok(mut out) => {
                let all = out.detections.clone();
                out.detections
                    .retain(|d| d.score >= asked.unwrap_or_else(|| meta.default_score(&d.class)));
                (self.response(ident, sequence, out), Some(all))
            }
            Err(e) => (self.refused(ident, sequence, &e), None),
        }
    }

    /// A refused stream frame's in-band answer.
    fn refused(&self, ident: Identity, sequence: u64, e: &PipelineError) -> pb::DetectResponse {
        pb::DetectResponse {
            error: Some(convert::frame_error(e)),
            ..self.header(ident, sequence)
        }
    }
}

/// The identity fields a response echoes.
struct Identity {
    frame_id: String,
    sensor_id: String,
    timestamp: String,
}

/// The capture time of a live sensor's frame: a request with a sensor id and `time_s`.
fn sensor_time(ident: &Identity, req: &pb::DetectRequest) -> Option<f64> {
    req.time_s.filter(|_| !ident.sensor_id.is_empty())
}

impl Identity {
    /// Moves the identity fields out of `req` (the frame needs only the rest).
    fn take(req: &mut pb::DetectRequest) -> Self {
        Identity {
            frame_id: std::mem::take(&mut req.frame_id),
            sensor_id: std::mem::take(&mut req.sensor_id),
            timestamp: std::mem::take(&mut req.timestamp),
        }
    }
}

/// A stream's tracker and its clock.
struct StreamTracker {
    tracker: Tracker,
    opened: Instant,
}

impl StreamTracker {
    /// Runs the tracker on a frame's detections at `time_s` (the request's capture time)
    /// or, without one, at `received` on the stream's clock, and fills the answer's tracks.
    fn apply(
        &mut self,
        mut resp: pb::DetectResponse,
        detections: Option<Vec<Detection3d>>,
        time_s: Option<f64>,
        received: Instant,
    ) -> pb::DetectResponse {
        let Some(detections) = detections else {
            return resp;
        };
        let t = time_s.filter(|t| t.is_finite()).unwrap_or_else(|| {
            received
                .saturating_duration_since(self.opened)
                .as_secs_f64()
        });
        let TrackFrame { tracks, ended, .. } = self.tracker.update(&detections, t);
        resp.tracks = tracks.iter().map(convert::tracked).collect();
        resp.ended = ended.iter().map(convert::track_end).collect();
        resp
    }
}

/// Decrements the open-stream gauge when the stream it lives in is dropped.
struct StreamGauge(Arc<Metrics>);

impl StreamGauge {
    fn open(metrics: Arc<Metrics>) -> Self {
        metrics.add_streams(1);
        StreamGauge(metrics)
    }
}

impl Drop for StreamGauge {
    fn drop(&mut self) {
        self.0.add_streams(-1);
    }
}

type ResponseStream = Pin<Box<dyn Stream<Item = Result<pb::DetectResponse, Status>> + Send>>;

#[tonic::async_trait]
impl pb::detector_server::Detector for DetectorService {
    async fn detect(
        &self,
        request: Request<pb::DetectRequest>,
    ) -> Result<Response<pb::DetectResponse>, Status> {
        let mut req = request.into_inner();
        let ident = Identity::take(&mut req);
        if let Some(time_s) = sensor_time(&ident, &req) {
            let (asked, sensor) = (req.score, ident.sensor_id.clone());
            return match self.push(req, &sensor, time_s).await {
                Ok(a) => Ok(Response::new(self.sensor_response(ident, 0, asked, a))),
                Err(e) => Err(convert::status(&e)),
            };
        }
        match self.run(req).await {
            Ok(out) => Ok(Response::new(self.response(ident, 0, out))),
            Err(e) => Err(convert::status(&e)),
        }
    }

    type DetectStreamStream = ResponseStream;

    async fn detect_stream(
        &self,
        request: Request<Streaming<pb::DetectRequest>>,
    ) -> Result<Response<Self::DetectStreamStream>, Status> {
        let inbound = request.into_inner();
        let gauge = StreamGauge::open(self.metrics.clone());
        let mut stop = self.stop.clone();
        let stopped = async move {
            let _ = stop.wait_for(|s| *s).await;
        };
        let this = self.clone();
        let mut tracker = StreamTracker {
            tracker: Tracker::new(self.tracker.as_ref().clone()),
            opened: Instant::now(),
        };
        let answers = inbound
            .take_until(stopped)
            .enumerate()
            .map(move |(sequence, msg)| {
                let this = this.clone();
                let received = Instant::now();
                async move {
                    match msg {
                        Ok(req) => {
                            let time_s = req.time_s;
                            let (resp, dets) = this.answer(req, sequence as u64).await;
                            Ok((resp, dets, time_s, received))
                        }
                        Err(status) => Err(status),
                    }
                }
            })
            .buffered(self.config.stream_window.max(1))
            // In request order: the tracker sees the frames as the sensor sent them.
            .map(move |item| {
                let _open = &gauge;
                item.map(|(resp, dets, time_s, received)| {
                    tracker.apply(resp, dets, time_s, received)
                })
            });
        Ok(Response::new(Box::pin(answers)))
    }

    type SubscribeStream = subscribe::FrameStream;

    async fn subscribe(
        &self,
        request: Request<pb::SubscribeRequest>,
    ) -> Result<Response<Self::SubscribeStream>, Status> {
        let name = request.into_inner().sensor;
        let sensor = self
            .sensors
            .get(&name)
            .ok_or_else(|| convert::status(&crate::sensor::answer::not_here(&self.sensors, &name)))?
            .clone();
        Ok(Response::new(subscribe::frames(sensor, self.stop.clone())))
    }

    async fn get_model(
        &self,
        _request: Request<pb::GetModelRequest>,
    ) -> Result<Response<pb::GetModelResponse>, Status> {
        let meta = self.pipeline.meta();
        let metadata_json = serde_json::to_string(&*meta).map_err(|e| {
            convert::status(&PipelineError::Internal(format!("model metadata: {e}")))
        })?;
        Ok(Response::new(pb::GetModelResponse {
            name: meta.name.clone(),
            version: meta.version.clone(),
            device: meta.device().to_string(),
            metadata_json,
        }))
    }
}
