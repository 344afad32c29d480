//! One sensor frame through the pipeline to the sensor's track state, whatever carried it:
//! a UDP rotation ([`super::ingest`]), or a frame pushed over HTTP (`x-sensor-id` with
//! `x-capture-time`) or gRPC (`sensor_id` with `time_s`), [`push`]. Either way the frame
//! runs with the sensor's pose and cover, down to the tracker's low score, through the
//! sensor's one tracker and zones at its capture time, and its answer ([`SensorFrame`])
//! becomes the sensor's latest and goes to every subscriber (WebSocket, gRPC `Subscribe`,
//! the MQTT publisher).
//!
//! A sensor's frames go one at a time, in capture order: a frame waits for the one before
//! it to be tracked, and a frame captured no later than the last one the tracker took is
//! refused ([`PipelineError::StaleFrame`], counted in the sensor's `refused`): the tracker
//! never goes back in time, and its `dt` is the difference of capture times. A UDP
//! rotation's capture time is when its last packet arrived (on the sensor's monotonic
//! clock anchored to the Unix epoch, [`SensorState::unix_s`]); a pushed frame's is the one
//! it carries, seconds since the Unix epoch (UTC), at most [`MAX_AHEAD_S`] ahead of the
//! server's clock.

use super::frame::{Tracked, cloud_split};
use super::hub::{
    CLOUD_MAX_POINTS, FrameDetection, FrameStatus, SENSOR_FRAME_VERSION, SensorFrame, SensorHub,
    SensorState, cloud_subset,
};
use super::roadside::{self, LabelledPoints};
use crate::background::Label;
use crate::erpn::Detection3d;
use crate::pipeline::{
    DetectOptions, FrameInput, FrameOutput, Pipeline, PipelineError, SensorStage, Transport,
};
use std::sync::Arc;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant, SystemTime};

/// How far ahead of the server's clock a pushed frame's capture time may be, seconds: a
/// frame from further ahead would hold the sensor's tracker there and make every later
/// frame stale.
pub const MAX_AHEAD_S: f64 = 10.0;

/// A frame on its way to a sensor's tracker.
#[derive(Debug)]
pub struct SensorInput {
    /// Its sequence number ([`SensorState::next_sequence`]).
    pub sequence: u64,
    /// When it arrived (its last packet, or the request): the pipeline's start.
    pub arrived: Instant,
    /// A UDP rotation's: how long its last packet waited in the socket buffer.
    pub socket_wait: Option<Duration>,
    /// Its capture time, seconds since the Unix epoch: the tracker's time.
    pub captured_unix_s: f64,
    /// Its points (a rotation's, in the detector's frame) or bytes (already posed, or
    /// with the identity pose).
    pub points: FrameInput,
    /// Packets in the rotation (0 for a pushed frame).
    pub packets: usize,
    /// Gaps inside the rotation (0 for a pushed frame).
    pub gaps: usize,
    /// With `background=learn`, one background label a point (UDP rotations only).
    pub labels: Option<Vec<Label>>,
}

/// A frame pushed for a sensor by a client (HTTP or gRPC).
#[derive(Debug)]
pub struct Pushed {
    /// The sensor's name.
    pub sensor: String,
    /// The frame's capture time, seconds since the Unix epoch (UTC).
    pub captured_unix_s: f64,
    /// The raw frame (KITTI `.bin` records) in the sensor's own frame: its pose is applied.
    pub body: bytes::Bytes,
    /// When the request arrived.
    pub arrived: Instant,
    /// The request's score and NMS thresholds (its cover, when it names one, must be the
    /// sensor's).
    pub opts: DetectOptions,
    /// Whether the request named a cover (`opts.cover` then must be the sensor's).
    pub cover_asked: bool,
}

/// What a sensor frame gave: the pipeline's output (every detection down to the
/// detections' lowest score asked, for the transport's own answer) and the sensor's answer.
#[derive(Debug)]
pub struct Answered {
    /// The pipeline's output.
    pub output: FrameOutput,
    /// The sensor's answer, as subscribers got it.
    pub frame: Arc<SensorFrame>,
}

/// Runs `pushed` as a frame of its sensor in `hub` over `transport`: refused (recorded by
/// `pipeline` under `transport`, nothing tracked) when the hub has no such sensor
/// ([`PipelineError::UnknownSensor`], or [`PipelineError::ServedElsewhere`] for a sensor
/// of the site another instance serves), the sensor learns its background
/// (`background=learn` takes UDP rotations only), the request names another cover than
/// the sensor's, the thresholds are out of range, the capture time is not finite or too
/// far ahead, or the frame is stale.
pub async fn push(
    hub: &SensorHub,
    pipeline: &Arc<Pipeline>,
    pushed: Pushed,
    transport: Transport,
) -> Result<Answered, PipelineError> {
    let arrived = pushed.arrived;
    let refuse = |e: PipelineError| pipeline.refuse(transport, arrived, e);
    let state = match hub.get(&pushed.sensor) {
        Some(s) => s,
        None => return Err(refuse(unknown(hub, &pushed.sensor))),
    };
    let checked = check(state, &pushed).and_then(|()| {
        let pose = &state.spec().pose;
        if pose.is_identity() {
            return Ok(FrameInput::Bytes(pushed.body.clone()));
        }
        let max = pipeline.config().max_points;
        let mut points = crate::pointcloud::parse(&pushed.body, max)?
            .points
            .into_owned();
        pose.transform_points(&mut points);
        Ok(FrameInput::Points(points))
    });
    let points = checked.map_err(refuse)?;
    state.count_pushed(arrived);
    let input = SensorInput {
        sequence: state.next_sequence(),
        arrived,
        socket_wait: None,
        captured_unix_s: pushed.captured_unix_s,
        points,
        packets: 0,
        gaps: 0,
        labels: None,
    };
    answer(state, pipeline, input, pushed.opts.score, transport).await
}

/// Why `pushed` may not go to `state`'s tracker, if it may not.
fn check(state: &SensorState, pushed: &Pushed) -> Result<(), PipelineError> {
    let name = state.name();
    if state.roadside().is_some() {
        return Err(PipelineError::BadRequest(format!(
            "sensor {name:?} learns its background from its UDP rotations \
             (background=learn): it takes no pushed frames"
        )));
    }
    let cover = state.spec().cover;
    if pushed.cover_asked && pushed.opts.cover != cover {
        return Err(PipelineError::BadRequest(format!(
            "sensor {name:?} runs cover={cover}: a frame of it cannot ask cover={}",
            pushed.opts.cover
        )));
    }
    pushed.opts.validate()?;
    let t = pushed.captured_unix_s;
    let now = SystemTime::now()
        .duration_since(SystemTime::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64());
    if !t.is_finite() || t < 0.0 {
        return Err(PipelineError::BadRequest(format!(
            "capture time must be seconds since the Unix epoch, got {t}"
        )));
    }
    if t > now + MAX_AHEAD_S {
        return Err(PipelineError::BadRequest(format!(
            "capture time {t:.3} is {:.1} s ahead of the server's clock (at most {MAX_AHEAD_S} s)",
            t - now
        )));
    }
    Ok(())
}

/// The refusal of a request for sensor `name` (its latest answer, its stream, a
/// subscription), which `hub` does not serve: [`PipelineError::ServedElsewhere`] naming
/// where, when another instance of the site serves it, else [`PipelineError::NotFound`].
pub fn not_here(hub: &SensorHub, name: &str) -> PipelineError {
    elsewhere(hub, name)
        .unwrap_or_else(|| PipelineError::NotFound(format!("no sensor named {name:?}")))
}

/// The refusal of a frame for sensor `name`, which `hub` does not serve: where it is
/// served, when it is a sensor of the site another instance serves.
fn unknown(hub: &SensorHub, name: &str) -> PipelineError {
    if let Some(e) = elsewhere(hub, name) {
        return e;
    }
    let served: Vec<&str> = hub.sensors().iter().map(|s| s.name()).collect();
    PipelineError::UnknownSensor(if served.is_empty() {
        format!("no sensor named {name:?}: this instance serves none (`--sensor`)")
    } else {
        format!(
            "no sensor named {name:?} here (served: {})",
            served.join(", ")
        )
    })
}

/// Where the site's sensor `name` is served, if another instance serves it.
fn elsewhere(hub: &SensorHub, name: &str) -> Option<PipelineError> {
    hub.served_elsewhere(name).map(|e| {
        let shard = e.shard;
        PipelineError::ServedElsewhere(match &e.url {
            Some(url) => format!(
                "sensor {name:?} is served by shard {shard} at {url}, not by this instance: \
                 send its frames there"
            ),
            None => format!(
                "sensor {name:?} is served by shard {shard}, not by this instance: send its \
                 frames there (with --shard-peer-url this would name its URL)"
            ),
        })
    })
}

/// Runs `input` through `pipeline` and `state`'s tracker, zones and subscribers, after the
/// sensor's frame before it; `score`: the lowest score the caller's own answer shows.
pub async fn answer(
    state: &SensorState,
    pipeline: &Arc<Pipeline>,
    input: SensorInput,
    score: Option<f32>,
    transport: Transport,
) -> Result<Answered, PipelineError> {
    let _turn = state.turn().lock().await;
    let SensorInput {
        sequence,
        arrived,
        socket_wait,
        captured_unix_s,
        points,
        packets,
        gaps,
        labels,
    } = input;
    let slot = arrived.elapsed();
    if let Some(last) = state.last_tracked_s()
        && captured_unix_s <= last
    {
        state.counters.refused.fetch_add(1, Ordering::Relaxed);
        let e = PipelineError::StaleFrame(format!(
            "sensor {:?}: frame captured at {captured_unix_s:.3} s, not after its last tracked \
             frame ({last:.3} s); a sensor's frames are tracked in capture order",
            state.name()
        ));
        return Err(pipeline.refuse(transport, arrived, e));
    }
    // Down to the tracker's low score: those may extend a track; the answer's detections
    // are the ones at the model's default score.
    let meta = pipeline.meta();
    let lowest = state.track_low_score().min(meta.min_default_score());
    let opts = DetectOptions {
        score: Some(score.map_or(lowest, |s| s.min(lowest))),
        nms_iou: None,
        cover: state.spec().cover,
    };
    // The points kept for viewers and, with `background=learn`, the points in the
    // detector frame with their labels (foreground first in the kept points, so viewers
    // can colour them): taken before a rotation's points go to the pipeline, after a
    // pushed frame's bytes were parsed there.
    let (result, n, (cloud, cloud_foreground), labelled) = match points {
        FrameInput::Points(p) => {
            let labelled = state.roadside().and(labels).map(|labels| {
                let xyz = p.iter().map(|q| [q.x, q.y, q.z]).collect();
                LabelledPoints { xyz, labels }
            });
            let cloud = match &labelled {
                Some(l) => {
                    let (c, k) = cloud_split(&p, &l.labels, CLOUD_MAX_POINTS);
                    (c, Some(k))
                }
                None => (cloud_subset(&p, CLOUD_MAX_POINTS), None),
            };
            let n = p.len();
            let out = pipeline.detect(p, opts, transport, arrived).await;
            (out, n, cloud, labelled)
        }
        bytes @ FrameInput::Bytes(_) => {
            let r = pipeline
                .detect_keeping_points(bytes, opts, transport, arrived)
                .await;
            match r {
                Ok((out, p)) => {
                    let cloud = cloud_subset(&p, CLOUD_MAX_POINTS);
                    (Ok(out), p.len(), (cloud, None), None)
                }
                Err(e) => (Err(e), 0, (cloud_subset(&[], 0), None), None),
            }
        }
    };
    let output = match result {
        Ok(out) => out,
        Err(e) => {
            // The pipeline logged and counted it under `transport`.
            state.counters.refused.fetch_add(1, Ordering::Relaxed);
            return Err(e);
        }
    };
    let shown = |d: &Detection3d| d.score >= meta.default_score(&d.class);
    let network = output.detections.clone();
    let t = Instant::now();
    let (tracked, detections) =
        answer_rotation(state, network, labelled.as_ref(), shown, captured_unix_s);
    let track = t.elapsed();
    let frame = Arc::new(SensorFrame {
        version: SENSOR_FRAME_VERSION,
        status: FrameStatus::Answered,
        sensor: state.name().to_string(),
        sequence,
        received_unix_ms: (captured_unix_s * 1000.0) as u64,
        instance_epoch_unix_ms: super::shard::instance_epoch(),
        points: n,
        points_in_region: output.counts.points_in_region,
        packets,
        gaps,
        detections,
        tracks: tracked.tracks,
        ended: tracked.ended,
        zones: tracked.zones,
        zone_events: tracked.zone_events,
        timings_ms: output.timings.ms(),
        cloud,
        cloud_foreground,
    });
    // Recorded before the answer is out: whoever sees the answer sees its stages counted.
    if let Some(wait) = socket_wait {
        pipeline.record_sensor_stage(SensorStage::Socket, wait);
    }
    pipeline.record_sensor_stage(SensorStage::Slot, slot);
    pipeline.record_sensor_stage(SensorStage::Track, track);
    pipeline.record_sensor_stage(SensorStage::Answered, arrived.elapsed());
    state.publish_shared(frame.clone());
    Ok(Answered { output, frame })
}

/// What a live sensor makes of one rotation's network detections (every one down to the
/// tracker's low score), at capture time `t` (Unix seconds): with `background=learn` (`labelled`: the rotation's points in the
/// detector frame and their background labels) the static marks and the clusters none of
/// those detections explains ([`roadside::combine`]) join them, the tracker runs on
/// them all ([`SensorState::track_at`]) and the objects are recorded; without, the
/// tracker runs on the detections ([`SensorState::track_at`]). Returns the tracks and the
/// answer's detections: those `shown` (at the model's default score) and every cluster.
/// Every sensor frame is answered through it ([`answer`]), and `cyolo track-eval` evaluates
/// the same path on recorded sequences.
pub fn answer_rotation(
    state: &SensorState,
    mut network: Vec<Detection3d>,
    labelled: Option<&LabelledPoints>,
    shown: impl Fn(&Detection3d) -> bool,
    t: f64,
) -> (Tracked, Vec<FrameDetection>) {
    let Some((cfg, points)) = state.roadside().zip(labelled) else {
        let tracked = state.track_at(&network, None, t);
        network.retain(&shown);
        return (
            tracked,
            network.into_iter().map(FrameDetection::plain).collect(),
        );
    };
    // Every detection the tracker gets explains a cluster: one under a low-scoring box is
    // the object the tracker follows through that box.
    let c = roadside::combine(points, network, |_| true, cfg);
    let holds = |h: &crate::track::HoldCandidate| roadside::hold::holds(h, points, cfg);
    let tracked = state.track_holding(&c.detections, Some(&c.flags), t, holds);
    let first_cluster = c.detections.len() - c.clusters;
    let answer: Vec<FrameDetection> = c
        .detections
        .into_iter()
        .zip(c.flags)
        .enumerate()
        .filter(|(i, (d, _))| *i >= first_cluster || shown(d))
        .map(|(_, (detection, f))| FrameDetection {
            detection,
            source: Some(f.source),
            is_static: Some(f.is_static),
        })
        .collect();
    let classes = answer[answer.len() - c.clusters..]
        .iter()
        .map(|d| d.detection.class.as_str());
    state.record_objects(points.xyz.len(), c.foreground_points, classes);
    (tracked, answer)
}
