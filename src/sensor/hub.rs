//! The live state of every configured sensor: counters, the newest pending frame (one
//! slot: a newer rotation replaces an older one that has not started, the drop is
//! counted), its tracker, and the latest answer with a broadcast to subscribers.

use super::silence::{Reception, Silence};
use super::spec::SensorSpec;
use crate::erpn::Detection3d;
use crate::model::Region;
use crate::mount::{Cover, View};
use crate::pipeline::TimingsMs;
use crate::pointcloud::Point;
use crate::track::{TrackEvent, TrackFrame, TrackedObject, Tracker, TrackerConfig};
use crate::zone::{ZoneConfig, ZoneCounter, ZoneEvent, ZoneStatus};
use serde::Serialize;
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant, SystemTime};
use tokio::sync::{Notify, broadcast, watch};

/// One rotation waiting for the detector.
#[derive(Debug)]
pub struct PendingFrame {
    /// Sequence number of the rotation (from 0, per sensor).
    pub sequence: u64,
    /// When its last packet arrived.
    pub arrived: Instant,
    /// Wall-clock time of the same moment.
    pub arrived_wall: SystemTime,
    /// Its points in the detector's frame (the sensor's pose applied).
    pub points: Vec<Point>,
    /// Packets in the rotation.
    pub packets: usize,
    /// Gaps (lost packets) inside it.
    pub gaps: usize,
}

/// The version of [`SensorFrame`]'s JSON (its `version` field): raised when a field
/// changes meaning or goes away; new fields may appear within a version.
pub const SENSOR_FRAME_VERSION: u32 = 1;

/// Most points a frame keeps for viewers ([`SensorFrame::cloud`]).
pub const CLOUD_MAX_POINTS: usize = 30_000;

/// Whether a [`SensorFrame`] is a rotation's answer.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "snake_case")]
pub enum FrameStatus {
    /// The answer of a rotation.
    Answered,
    /// No rotation of the sensor answered yet (`/v1/sensors/{name}/detections` only):
    /// sequence, time and counts are 0, the lists empty but for the zones at 0.
    Waiting,
}

/// A sensor frame's answer, as `/v1/sensors/{name}/detections` and subscribers see it.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct SensorFrame {
    /// Schema version, [`SENSOR_FRAME_VERSION`].
    pub version: u32,
    /// `answered`, or `waiting` before the sensor's first answered rotation.
    pub status: FrameStatus,
    /// The sensor.
    pub sensor: String,
    /// Sequence number of the rotation (from 0; a skipped number was dropped).
    pub sequence: u64,
    /// When the rotation's last packet arrived, ms since the Unix epoch.
    pub received_unix_ms: u64,
    /// Points in the rotation.
    pub points: usize,
    /// Points inside the model's BEV region, summed over the views of the sensor's cover
    /// (with `surround`, the region ahead and the one behind).
    pub points_in_region: usize,
    /// Packets in the rotation.
    pub packets: usize,
    /// Gaps (lost packets) inside the rotation.
    pub gaps: usize,
    /// Detections in the detector's frame.
    pub detections: Vec<Detection3d>,
    /// Confirmed tracks after this frame (the sensor's tracker), by ID.
    pub tracks: Vec<TrackedObject>,
    /// Tracks that ended with this frame.
    pub ended: Vec<TrackEvent>,
    /// The sensor's zones after this frame: counts by class, occupancy.
    pub zones: Vec<ZoneStatus>,
    /// Zone events of this frame (enter, exit, cross).
    pub zone_events: Vec<ZoneEvent>,
    /// Per-stage timings, ms (total: last packet to answer).
    pub timings_ms: TimingsMs,
    /// An evenly strided subset of the rotation's points (at most [`CLOUD_MAX_POINTS`]),
    /// `[x, y, z]` after the pose, for viewers; sent only to subscribers that ask.
    #[serde(skip)]
    pub cloud: Arc<[[f32; 3]]>,
}

/// What the tracker and the zones made of one frame.
#[derive(Debug, Clone)]
pub struct Tracked {
    /// Confirmed tracks.
    pub tracks: Vec<TrackedObject>,
    /// Tracks that ended.
    pub ended: Vec<TrackEvent>,
    /// Zone statuses.
    pub zones: Vec<ZoneStatus>,
    /// Zone events.
    pub zone_events: Vec<ZoneEvent>,
}

/// Every `stride`-th point of `points` so that at most `max` remain, as `[x, y, z]`.
pub fn cloud_subset(points: &[Point], max: usize) -> Arc<[[f32; 3]]> {
    if max == 0 {
        return Arc::from(Vec::new());
    }
    let stride = points.len().div_ceil(max).max(1);
    points
        .iter()
        .step_by(stride)
        .map(|p| [p.x, p.y, p.z])
        .collect()
}

/// Counters of one sensor (also exported as Prometheus series).
#[derive(Debug, Default)]
pub struct SensorCounters {
    /// UDP datagrams received.
    pub packets: AtomicU64,
    /// Datagrams that were not a data packet of the configured model.
    pub bad_packets: AtomicU64,
    /// Packets missing in azimuth gaps (estimated).
    pub lost_packets: AtomicU64,
    /// Rotations assembled.
    pub frames: AtomicU64,
    /// Rotations answered by the detector.
    pub detected: AtomicU64,
    /// Rotations replaced in the slot by a newer one before the detector took them.
    pub superseded: AtomicU64,
    /// Rotations the pipeline refused (queue full, too many points, ...).
    pub refused: AtomicU64,
    /// Answers subscribers skipped because they read too slowly (summed over them).
    pub subscriber_skips: AtomicU64,
}

/// One sensor's shared state.
#[derive(Debug)]
pub struct SensorState {
    spec: SensorSpec,
    /// Its counters.
    pub counters: SensorCounters,
    pending: Mutex<Option<PendingFrame>>,
    wake: Notify,
    closed: AtomicBool,
    latest: Mutex<Option<Arc<SensorFrame>>>,
    updates: broadcast::Sender<Arc<SensorFrame>>,
    finished: watch::Sender<bool>,
    tracker: Mutex<Tracker>,
    zones: Mutex<ZoneCounter>,
    zone_config: Arc<ZoneConfig>,
    epoch: Instant,
    fps: Mutex<FpsWindow>,
    bound: OnceLock<SocketAddr>,
    silence: Silence,
}

/// Rotations assembled in the last few seconds, for a frames-per-second figure.
#[derive(Debug, Default)]
struct FpsWindow {
    times: std::collections::VecDeque<Instant>,
}

const FPS_WINDOW_SECS: f64 = 5.0;

/// Answers a subscriber may fall behind before it skips the oldest.
const SUBSCRIBER_BACKLOG: usize = 16;

impl FpsWindow {
    fn push(&mut self, t: Instant) {
        self.times.push_back(t);
        self.trim(t);
    }

    fn trim(&mut self, now: Instant) {
        while let Some(&front) = self.times.front() {
            if now.duration_since(front).as_secs_f64() > FPS_WINDOW_SECS {
                self.times.pop_front();
            } else {
                break;
            }
        }
    }

    fn rate(&mut self, now: Instant) -> f64 {
        self.trim(now);
        self.times.len() as f64 / FPS_WINDOW_SECS
    }
}

impl SensorState {
    /// Fresh state for `spec`, tracking with the default [`TrackerConfig`], no zones.
    pub fn new(spec: SensorSpec) -> Self {
        Self::with_tracking(spec, TrackerConfig::default(), Arc::default())
    }

    /// Fresh state for `spec`, tracking with `tracker`, counting the zones of `zones`.
    pub fn with_tracking(spec: SensorSpec, tracker: TrackerConfig, zones: Arc<ZoneConfig>) -> Self {
        let epoch = Instant::now();
        SensorState {
            zones: Mutex::new(ZoneCounter::new(&spec.name)),
            zone_config: zones,
            spec,
            counters: SensorCounters::default(),
            pending: Mutex::new(None),
            wake: Notify::new(),
            closed: AtomicBool::new(false),
            latest: Mutex::new(None),
            updates: broadcast::channel(SUBSCRIBER_BACKLOG).0,
            finished: watch::channel(false).0,
            tracker: Mutex::new(Tracker::new(tracker)),
            epoch,
            fps: Mutex::new(FpsWindow::default()),
            bound: OnceLock::new(),
            silence: Silence::new(epoch),
        }
    }

    /// Seconds since the sensor was set up.
    pub fn uptime_s(&self) -> f64 {
        self.epoch.elapsed().as_secs_f64()
    }

    /// Its last-packet clock: whether it went silent.
    pub fn silence(&self) -> &Silence {
        &self.silence
    }

    /// What `/v1/sensors/{name}/detections` answers before the first answered rotation:
    /// a frame marked [`FrameStatus::Waiting`], its zones at 0.
    pub fn waiting_frame(&self) -> SensorFrame {
        SensorFrame {
            version: SENSOR_FRAME_VERSION,
            status: FrameStatus::Waiting,
            sensor: self.name().to_string(),
            sequence: 0,
            received_unix_ms: 0,
            points: 0,
            points_in_region: 0,
            packets: 0,
            gaps: 0,
            detections: Vec::new(),
            tracks: Vec::new(),
            ended: Vec::new(),
            zones: self.zone_statuses(),
            zone_events: Vec::new(),
            timings_ms: crate::pipeline::Timings::default().ms(),
            cloud: cloud_subset(&[], 0),
        }
    }

    /// The sensor's configuration.
    pub fn spec(&self) -> &SensorSpec {
        &self.spec
    }

    /// Records the address its socket was bound to (port 0 resolved).
    pub fn set_bound(&self, addr: SocketAddr) {
        let _ = self.bound.set(addr);
    }

    /// The address its socket is bound to, once it is.
    pub fn bound(&self) -> Option<SocketAddr> {
        self.bound.get().copied()
    }

    /// The sensor's name.
    pub fn name(&self) -> &str {
        &self.spec.name
    }

    /// Puts a rotation in the slot; whether it replaced one the detector had not taken.
    pub fn offer(&self, frame: PendingFrame) -> bool {
        self.counters.frames.fetch_add(1, Ordering::Relaxed);
        lock(&self.fps).push(frame.arrived);
        let replaced = lock(&self.pending).replace(frame).is_some();
        if replaced {
            self.counters.superseded.fetch_add(1, Ordering::Relaxed);
        }
        self.wake.notify_one();
        replaced
    }

    /// Waits for the newest pending rotation and takes it; `None` once the sensor is
    /// closed and nothing is pending.
    pub async fn next_frame(&self) -> Option<PendingFrame> {
        loop {
            let notified = self.wake.notified();
            if let Some(f) = lock(&self.pending).take() {
                return Some(f);
            }
            if self.closed.load(Ordering::Acquire) {
                return None;
            }
            notified.await;
        }
    }

    /// No more rotations will come (the receive side stopped): wakes the detect side.
    pub fn close(&self) {
        self.closed.store(true, Ordering::Release);
        self.wake.notify_one();
    }

    /// Takes the pending rotation, if any, without waiting.
    pub fn try_take(&self) -> Option<PendingFrame> {
        lock(&self.pending).take()
    }

    /// Runs the sensor's tracker on a rotation's detections, then its zones on the
    /// tracks; `arrived` (when its last packet came) is the frame's time.
    pub fn track(&self, detections: &[Detection3d], arrived: Instant) -> Tracked {
        let t = arrived.saturating_duration_since(self.epoch).as_secs_f64();
        let TrackFrame { tracks, ended, .. } = lock(&self.tracker).update(detections, t);
        let mut counter = lock(&self.zones);
        counter.configure(&self.zone_config.current());
        let (zone_events, zones) = counter.update(&tracks, &ended, t);
        Tracked {
            tracks,
            ended,
            zones,
            zone_events,
        }
    }

    /// The zones in force (shared by every sensor).
    pub fn zone_config(&self) -> &Arc<ZoneConfig> {
        &self.zone_config
    }

    /// Every zone's status now (for scrapes), the zones in force taken first: a zone's
    /// series exist before the sensor's first rotation.
    pub fn zone_statuses(&self) -> Vec<ZoneStatus> {
        let mut counter = lock(&self.zones);
        counter.configure(&self.zone_config.current());
        counter.statuses()
    }

    /// The tracker's low score: detections from it may extend a track.
    pub fn track_low_score(&self) -> f32 {
        lock(&self.tracker).config().low_score
    }

    /// The detect side answered its last rotation: subscribers end their streams.
    pub fn finish(&self) {
        self.finished.send_replace(true);
    }

    /// Turns true once the sensor answered its last rotation (see [`finish`](Self::finish)).
    pub fn finished(&self) -> watch::Receiver<bool> {
        self.finished.subscribe()
    }

    /// Stores a frame's answer as the latest and sends it to subscribers.
    pub fn publish(&self, frame: SensorFrame) {
        self.counters.detected.fetch_add(1, Ordering::Relaxed);
        let frame = Arc::new(frame);
        *lock(&self.latest) = Some(frame.clone());
        // No subscriber is not an error.
        let _ = self.updates.send(frame);
    }

    /// The latest answered frame.
    pub fn latest(&self) -> Option<Arc<SensorFrame>> {
        lock(&self.latest).clone()
    }

    /// A receiver of every answered frame from now on (a slow one skips frames).
    pub fn subscribe(&self) -> broadcast::Receiver<Arc<SensorFrame>> {
        self.updates.subscribe()
    }

    /// One subscriber's stream of this sensor's answers from now on (see
    /// [`Subscription`]).
    pub fn subscription(self: &Arc<Self>) -> Subscription {
        Subscription {
            rx: self.subscribe(),
            finished: self.finished(),
            sensor: self.clone(),
            skipped: 0,
        }
    }

    /// Rotations assembled per second over the last few seconds.
    pub fn frames_per_second(&self) -> f64 {
        lock(&self.fps).rate(Instant::now())
    }

    /// The sensor's status for `GET /v1/sensors`.
    /// Live subscribers (WebSocket and gRPC streams).
    pub fn subscriber_count(&self) -> usize {
        self.updates.receiver_count()
    }

    /// The regions its detector covers, one a view of its cover, in the detector frame,
    /// for a model whose BEV region is `region` ([`Cover::regions`]).
    pub fn covered(&self, region: &Region) -> Vec<CoveredRegion> {
        let cover = self.spec.cover;
        cover
            .views()
            .iter()
            .zip(cover.regions(region))
            .map(|(&view, region)| CoveredRegion { view, region })
            .collect()
    }

    /// Its configuration and counters (`GET /v1/sensors` adds [`SensorState::covered`]).
    pub fn status(&self) -> SensorStatus {
        let c = &self.counters;
        let get = |a: &AtomicU64| a.load(Ordering::Relaxed);
        let latest = self.latest();
        let now = Instant::now();
        SensorStatus {
            name: self.spec.name.clone(),
            reception: self.silence.reception(now),
            since_last_packet_s: self.silence.since_last(now).map(|d| d.as_secs_f64()),
            silent_after_s: self.silence.after().as_secs_f64(),
            url: format!("udp://{}", self.bound().unwrap_or(self.spec.url)),
            sensor_type: self.spec.sensor_type.name(),
            pose: self.spec.pose.to_string(),
            cut_azimuth: self.spec.cut_azimuth,
            cover: self.spec.cover,
            packets: get(&c.packets),
            bad_packets: get(&c.bad_packets),
            lost_packets: get(&c.lost_packets),
            frames: get(&c.frames),
            detected: get(&c.detected),
            superseded: get(&c.superseded),
            refused: get(&c.refused),
            frames_per_second: self.frames_per_second(),
            last_sequence: latest.as_ref().map(|f| f.sequence),
            last_received_unix_ms: latest.as_ref().map(|f| f.received_unix_ms),
            last_detections: latest.as_ref().map(|f| f.detections.len()),
            last_tracks: latest.as_ref().map(|f| f.tracks.len()),
            subscribers: self.subscriber_count(),
        }
    }
}

/// What a [`Subscription`] yields next.
#[derive(Debug)]
pub enum Next {
    /// An answer, and how many this subscriber skipped before it (it read too slowly).
    Frame(Arc<SensorFrame>, u64),
    /// The sensor answered its last rotation.
    SensorStopped,
    /// The stop signal turned true.
    Stopped,
}

/// One subscriber (WebSocket, gRPC `Subscribe`) of a sensor's answers: it reads the
/// sensor's broadcast on its own, and one that falls behind skips the oldest answers
/// (counted in [`SensorCounters::subscriber_skips`]) instead of holding the sensor back.
#[derive(Debug)]
pub struct Subscription {
    rx: broadcast::Receiver<Arc<SensorFrame>>,
    finished: watch::Receiver<bool>,
    sensor: Arc<SensorState>,
    skipped: u64,
}

impl Subscription {
    /// The next answer, or why there is none. Cancel-safe: a call dropped before it
    /// returns loses nothing (skips stay counted for the next answer).
    pub async fn next(&mut self, stop: &mut watch::Receiver<bool>) -> Next {
        loop {
            tokio::select! {
                biased;
                r = self.rx.recv() => match r {
                    Ok(frame) => return Next::Frame(frame, std::mem::take(&mut self.skipped)),
                    Err(broadcast::error::RecvError::Lagged(n)) => {
                        self.skipped += n;
                        self.sensor
                            .counters
                            .subscriber_skips
                            .fetch_add(n, Ordering::Relaxed);
                    }
                    Err(broadcast::error::RecvError::Closed) => return Next::SensorStopped,
                },
                _ = stop.wait_for(|s| *s) => return Next::Stopped,
                _ = self.finished.wait_for(|s| *s) => return Next::SensorStopped,
            }
        }
    }
}

/// One view of a sensor's cover and the ground it shows the network.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, utoipa::ToSchema)]
pub struct CoveredRegion {
    /// `ahead` (the points as they are) or `behind` (turned by 180°).
    pub view: View,
    /// The region it covers, in the detector frame, metres.
    pub region: Region,
}

/// What `GET /v1/sensors` says of one sensor.
#[derive(Debug, Clone, Serialize, utoipa::ToSchema)]
pub struct SensorStatus {
    /// Name.
    pub name: String,
    /// `receiving`; `silent` when no packet came for longer than `silent_after_s`
    /// (logged once, and once more when packets come again); `waiting` before the first
    /// packet, within that time of the start.
    pub reception: Reception,
    /// Seconds since the last packet (null before the first).
    pub since_last_packet_s: Option<f64>,
    /// Seconds without a packet after which it is `silent` (`--sensor-silent-after-s`).
    pub silent_after_s: f64,
    /// The UDP address it listens on.
    pub url: String,
    /// Model, e.g. `hdl-32e`.
    #[serde(rename = "type")]
    pub sensor_type: &'static str,
    /// Pose, `x,y,z,roll,pitch,yaw` (m, degrees).
    pub pose: String,
    /// Cut azimuth, degrees.
    pub cut_azimuth: f32,
    /// Which views of a rotation the detector runs (`front` or `surround`).
    pub cover: Cover,
    /// Datagrams received.
    pub packets: u64,
    /// Datagrams that were not data packets of this model.
    pub bad_packets: u64,
    /// Packets lost in gaps (estimated).
    pub lost_packets: u64,
    /// Rotations assembled.
    pub frames: u64,
    /// Rotations answered.
    pub detected: u64,
    /// Rotations dropped for a newer one.
    pub superseded: u64,
    /// Rotations the pipeline refused.
    pub refused: u64,
    /// Rotations per second, last 5 s.
    pub frames_per_second: f64,
    /// Sequence number of the latest answered rotation.
    pub last_sequence: Option<u64>,
    /// When it arrived, ms since the Unix epoch.
    pub last_received_unix_ms: Option<u64>,
    /// Its number of detections.
    pub last_detections: Option<usize>,
    /// Its number of confirmed tracks.
    pub last_tracks: Option<usize>,
    /// Live subscribers (WebSocket and gRPC streams).
    pub subscribers: usize,
}

/// Every configured sensor, by name.
#[derive(Debug, Default, Clone)]
pub struct SensorHub {
    sensors: Vec<Arc<SensorState>>,
}

impl SensorHub {
    /// A hub of `specs` (names checked unique by the caller), each with a tracker and
    /// counting the zones of `zones`.
    pub fn new(specs: Vec<SensorSpec>, tracker: &TrackerConfig, zones: Arc<ZoneConfig>) -> Self {
        SensorHub {
            sensors: specs
                .into_iter()
                .map(|s| {
                    Arc::new(SensorState::with_tracking(
                        s,
                        tracker.clone(),
                        zones.clone(),
                    ))
                })
                .collect(),
        }
    }

    /// Every sensor counts as silent after `after` without a packet.
    pub fn with_silent_after(self, after: Duration) -> Self {
        for s in &self.sensors {
            s.silence.set_after(after);
        }
        self
    }

    /// The sensors, in configuration order.
    pub fn sensors(&self) -> &[Arc<SensorState>] {
        &self.sensors
    }

    /// The sensor called `name`.
    pub fn get(&self, name: &str) -> Option<&Arc<SensorState>> {
        self.sensors.iter().find(|s| s.name() == name)
    }

    /// Whether no sensor is configured.
    pub fn is_empty(&self) -> bool {
        self.sensors.is_empty()
    }
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

#[cfg(test)]
mod tests {
    use super::*;

    fn spec() -> SensorSpec {
        "s=udp://127.0.0.1:1,type=vlp-16".parse().unwrap()
    }

    fn frame(sequence: u64) -> PendingFrame {
        PendingFrame {
            sequence,
            arrived: Instant::now(),
            arrived_wall: SystemTime::now(),
            points: Vec::new(),
            packets: 1,
            gaps: 0,
        }
    }

    #[tokio::test]
    async fn the_newest_rotation_wins_and_the_drop_is_counted() {
        let s = SensorState::new(spec());
        assert!(!s.offer(frame(0)));
        assert!(s.offer(frame(1)));
        assert!(s.offer(frame(2)));
        assert_eq!(s.next_frame().await.unwrap().sequence, 2);
        assert!(s.try_take().is_none());
        assert_eq!(s.counters.superseded.load(Ordering::Relaxed), 2);
        assert_eq!(s.counters.frames.load(Ordering::Relaxed), 3);
        // A waiter wakes for a frame offered after it started waiting.
        let s = Arc::new(s);
        let waiter = {
            let s = s.clone();
            tokio::spawn(async move { s.next_frame().await.map(|f| f.sequence) })
        };
        tokio::task::yield_now().await;
        s.offer(frame(7));
        assert_eq!(waiter.await.unwrap(), Some(7));
        // Closing answers what is pending, then ends.
        s.offer(frame(8));
        s.close();
        assert_eq!(s.next_frame().await.map(|f| f.sequence), Some(8));
        assert!(s.next_frame().await.is_none());
    }

    fn answer(sequence: u64) -> SensorFrame {
        SensorFrame {
            version: SENSOR_FRAME_VERSION,
            status: FrameStatus::Answered,
            sensor: "s".into(),
            sequence,
            received_unix_ms: 0,
            points: 0,
            points_in_region: 0,
            packets: 1,
            gaps: 0,
            detections: Vec::new(),
            tracks: Vec::new(),
            ended: Vec::new(),
            zones: Vec::new(),
            zone_events: Vec::new(),
            timings_ms: crate::pipeline::Timings::default().ms(),
            cloud: cloud_subset(&[], 0),
        }
    }

    #[tokio::test]
    async fn a_subscriber_that_does_not_read_skips_and_never_blocks_publishing() {
        let s = SensorState::new(spec());
        let mut slow = s.subscribe();
        let mut fast = s.subscribe();
        for k in 0..40 {
            s.publish(answer(k));
            assert_eq!(fast.recv().await.unwrap().sequence, k);
        }
        assert_eq!(s.status().subscribers, 2);
        // The slow one lost the oldest answers and then reads the newest backlog in order.
        match slow.recv().await {
            Err(broadcast::error::RecvError::Lagged(n)) => {
                assert_eq!(n, 40 - SUBSCRIBER_BACKLOG as u64)
            }
            other => panic!("expected a lag, got {other:?}"),
        }
        let rest: Vec<u64> =
            std::iter::from_fn(|| slow.try_recv().ok().map(|f| f.sequence)).collect();
        assert_eq!(
            rest,
            (40 - SUBSCRIBER_BACKLOG as u64..40).collect::<Vec<_>>()
        );
        assert_eq!(s.latest().unwrap().sequence, 39);
        // The stream's end is announced once the detect side finishes.
        let mut finished = s.finished();
        assert!(!*finished.borrow());
        s.finish();
        finished.changed().await.unwrap();
        assert!(*finished.borrow());
    }

    #[test]
    fn the_cloud_keeps_at_most_its_limit_evenly() {
        let points: Vec<Point> = (0..1000)
            .map(|i| Point {
                x: i as f32,
                y: 0.0,
                z: 0.0,
                r: 0.0,
            })
            .collect();
        let c = cloud_subset(&points, 300);
        assert!(c.len() <= 300 && c.len() >= 250, "{}", c.len());
        assert_eq!(c[1][0] - c[0][0], 4.0);
        assert_eq!(cloud_subset(&points, 5000).len(), 1000);
        assert!(cloud_subset(&points, 0).is_empty());
        let json = serde_json::to_value(answer(3)).unwrap();
        assert_eq!(json["version"], 1);
        assert_eq!(json["status"], "answered");
        assert!(
            json.get("cloud").is_none(),
            "only subscribers that ask get points"
        );
    }
}
