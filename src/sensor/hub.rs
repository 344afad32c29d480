//! The live state of every configured sensor: counters, the newest pending frame (one
//! slot: a newer rotation replaces an older one that has not started, the drop is
//! counted), its tracker (and with `background=learn` its tracks' source and static flags
//! and its background figures), and the latest answer with a broadcast to subscribers.
//!
//! The frame types are in [`super::frame`] and `/v1/sensors`' entry in [`super::status`]
//! (both re-exported here); a subscriber's stream, which reads a sensor's state, is in
//! [`super::subscription`]; the tracking step of a rotation is in `hub/tracking.rs`.

pub use super::frame::{
    CLOUD_MAX_POINTS, FrameDetection, FrameStatus, PendingFrame, SENSOR_FRAME_VERSION, SensorFrame,
    Tracked, cloud_subset,
};
pub use super::status::{BackgroundState, BackgroundStatus, CoveredRegion, SensorStatus};

use super::learn::{ModelFigures, StateFile};
use super::roadside::{BackgroundMode, Flags, RoadsideConfig};
use super::shard::ServedElsewhere;
use super::silence::Silence;
use super::spec::SensorSpec;
use crate::model::Region;
use crate::track::{Tracker, TrackerConfig};
use crate::zone::{ZoneConfig, ZoneCounter, ZoneStatus};
use std::collections::{BTreeMap, HashMap};
use std::net::SocketAddr;
use std::sync::atomic::{AtomicBool, AtomicU64, Ordering};
use std::sync::{Arc, Mutex, OnceLock};
use std::time::{Duration, Instant, SystemTime};
use tokio::sync::{Notify, broadcast, watch};

/// Counters of one sensor (also exported as Prometheus series).
#[derive(Debug, Default)]
pub struct SensorCounters {
    /// UDP datagrams received.
    pub packets: AtomicU64,
    /// Datagrams that were not a data packet of the configured model.
    pub bad_packets: AtomicU64,
    /// Packets missing in azimuth gaps (estimated).
    pub lost_packets: AtomicU64,
    /// Rotations assembled, and frames pushed for it over HTTP and gRPC.
    pub frames: AtomicU64,
    /// Rotations (and pushed frames) answered by the detector and tracked.
    pub detected: AtomicU64,
    /// Rotations replaced in the slot by a newer one before the detector took them.
    pub superseded: AtomicU64,
    /// Frames the pipeline refused (queue full, too many points, ...) or the tracker (not
    /// captured after its last frame, [`super::answer`]).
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
    /// [`Self::epoch`] on the Unix clock, seconds: the tracker's time base.
    epoch_unix_s: f64,
    /// The next frame's sequence number, whatever carried it.
    sequence: AtomicU64,
    /// Held by the one frame going through the pipeline to the tracker
    /// ([`super::answer`]): a sensor's frames are detected and tracked one at a time.
    turn: tokio::sync::Mutex<()>,
    fps: Mutex<FpsWindow>,
    bound: OnceLock<SocketAddr>,
    silence: Silence,
    roadside: Option<RoadsideConfig>,
    state_file: OnceLock<StateFile>,
    background: Mutex<BackgroundFigures>,
    /// Per live track (`background=learn`): what the tracking step knows of it.
    track_flags: Mutex<HashMap<u64, KnownTrack>>,
    /// Cluster objects answered, by class.
    cluster_counts: Mutex<BTreeMap<String, u64>>,
}

/// A live track's flags between rotations (`background=learn`).
#[derive(Debug, Clone, Copy)]
struct KnownTrack {
    /// Its flags as last reported (or, while hidden, as they would be).
    flags: Flags,
    /// Whether its latest matched detection was static by its points.
    points_static: bool,
    /// Whether it has been reported in any rotation (a cluster's track is held until it
    /// moves): one that never was ends as unconfirmed.
    reported: bool,
}

/// The background figures of `/v1/sensors` and the metrics, kept up to date by the
/// receive side (the model) and the detect side (the latest rotation's objects).
#[derive(Debug, Default, Clone, Copy)]
struct BackgroundFigures {
    model: ModelFigures,
    points: usize,
    foreground_points: usize,
    clusters: usize,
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

    /// Fresh state for `spec`, tracking with `tracker`, counting the zones of `zones`;
    /// with `background=learn` the tracker also keeps tracks through the sensor's blind
    /// disc ([`RoadsideConfig::blind_coast_s`]); the spec's `track_min_hits` and
    /// `track_max_misses` keys replace `tracker`'s, its `track_high_score_CLASS` keys set
    /// that class's birth score ([`TrackerConfig::class_high_score`]).
    pub fn with_tracking(spec: SensorSpec, tracker: TrackerConfig, zones: Arc<ZoneConfig>) -> Self {
        let epoch = Instant::now();
        // The spec was checked when it was parsed.
        let roadside = spec_roadside(&spec);
        let mut tracker = tracker;
        if let Some(r) = &roadside {
            tracker.blind = super::roadside::blind_zone(spec.sensor_type, &spec.pose, r);
        }
        tracker.min_hits = spec.track_min_hits.unwrap_or(tracker.min_hits);
        tracker.max_misses = spec.track_max_misses.unwrap_or(tracker.max_misses);
        for (_, class, score) in spec.class_high_scores() {
            tracker.class_high_score.insert(class.to_string(), score);
        }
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
            epoch_unix_s: SystemTime::now()
                .duration_since(SystemTime::UNIX_EPOCH)
                .map_or(0.0, |d| d.as_secs_f64()),
            sequence: AtomicU64::new(0),
            turn: tokio::sync::Mutex::new(()),
            fps: Mutex::new(FpsWindow::default()),
            bound: OnceLock::new(),
            silence: Silence::new(epoch),
            roadside,
            state_file: OnceLock::new(),
            background: Mutex::default(),
            track_flags: Mutex::default(),
            cluster_counts: Mutex::default(),
        }
    }

    /// The background learning settings (`background=learn`; `None` with `off`).
    pub fn roadside(&self) -> Option<&RoadsideConfig> {
        self.roadside.as_ref()
    }

    /// Where its background state is kept (`--background-state-dir`), if anywhere.
    pub fn state_file(&self) -> Option<&StateFile> {
        self.state_file.get()
    }

    /// Records the background model's figures (the receive side, after each rotation).
    pub fn set_model_figures(&self, figures: ModelFigures) {
        lock(&self.background).model = figures;
    }

    /// Records what the latest answered rotation (of `points` points) had in foreground
    /// and gave as cluster objects, and counts those by class.
    pub fn record_objects<'a>(
        &self,
        points: usize,
        foreground_points: usize,
        clusters: impl Iterator<Item = &'a str>,
    ) {
        let mut counts = lock(&self.cluster_counts);
        let mut n = 0;
        for class in clusters {
            *counts.entry(class.to_string()).or_default() += 1;
            n += 1;
        }
        let mut b = lock(&self.background);
        b.points = points;
        b.foreground_points = foreground_points;
        b.clusters = n;
    }

    /// Cluster objects answered since the start, by class.
    pub fn cluster_counts(&self) -> BTreeMap<String, u64> {
        lock(&self.cluster_counts).clone()
    }

    /// The background's status (`background=learn` only).
    pub fn background_status(&self) -> Option<BackgroundStatus> {
        self.roadside.as_ref()?;
        let b = *lock(&self.background);
        Some(BackgroundStatus {
            mode: BackgroundMode::Learn,
            state: BackgroundState::of(b.model.learned_fraction),
            learned_fraction: b.model.learned_fraction,
            foreground_points: b.foreground_points,
            foreground_fraction: if b.points == 0 {
                0.0
            } else {
                b.foreground_points as f64 / b.points as f64
            },
            clusters: b.clusters,
            age_s: b.model.age_s,
            rotations: b.model.rotations,
        })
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
            instance_epoch_unix_ms: super::shard::instance_epoch(),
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
            cloud_foreground: None,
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

    /// A sequence number for the next frame (from 0; UDP rotations and pushed frames
    /// share the count).
    pub fn next_sequence(&self) -> u64 {
        self.sequence.fetch_add(1, Ordering::Relaxed)
    }

    /// Counts a pushed frame (HTTP, gRPC) in `frames` and the frame rate; like a packet,
    /// it shows the sensor is not silent (a sensor fed only by pushed frames reads
    /// `receiving` while they come).
    pub fn count_pushed(&self, arrived: Instant) {
        self.counters.frames.fetch_add(1, Ordering::Relaxed);
        lock(&self.fps).push(arrived);
        if let Some(change) = self.silence.packet(arrived) {
            Silence::log(self.name(), change);
        }
    }

    /// `at` on the Unix clock, seconds, as the tracker counts a UDP rotation's capture
    /// time: the wall clock when the sensor was set up plus the monotonic time since, so
    /// that a wall-clock step never moves the tracker back.
    pub fn unix_s(&self, at: Instant) -> f64 {
        self.epoch_unix_s + at.saturating_duration_since(self.epoch).as_secs_f64()
    }

    /// The settings this sensor's tracker runs with.
    pub fn tracker_config(&self) -> TrackerConfig {
        lock(&self.tracker).config().clone()
    }

    /// The capture time (Unix seconds) of the last frame the tracker took, if any.
    pub fn last_tracked_s(&self) -> Option<f64> {
        lock(&self.tracker).last_timestamp_s()
    }

    /// The lock a frame holds from the pipeline to the tracker ([`super::answer`]).
    pub(super) fn turn(&self) -> &tokio::sync::Mutex<()> {
        &self.turn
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
        self.publish_shared(Arc::new(frame));
    }

    /// [`SensorState::publish`] of a frame already shared.
    pub fn publish_shared(&self, frame: Arc<SensorFrame>) {
        self.counters.detected.fetch_add(1, Ordering::Relaxed);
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
            background: self.background_status(),
        }
    }
}

/// Every configured sensor, by name, and the site's sensors other instances serve.
#[derive(Debug, Default, Clone)]
pub struct SensorHub {
    sensors: Vec<Arc<SensorState>>,
    elsewhere: Arc<[ServedElsewhere]>,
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
            elsewhere: Arc::new([]),
        }
    }

    /// The site's sensors that other instances serve (`--shard`), so that a frame for one
    /// of them is refused saying where it is served.
    pub fn with_served_elsewhere(mut self, elsewhere: Vec<ServedElsewhere>) -> Self {
        self.elsewhere = elsewhere.into();
        self
    }

    /// Where the sensor called `name` is served, if another instance serves it.
    pub fn served_elsewhere(&self, name: &str) -> Option<&ServedElsewhere> {
        self.elsewhere.iter().find(|s| s.name == name)
    }

    /// Every sensor with `background=learn` keeps its background state in `file`'s
    /// directory ([`super::learn`]).
    pub fn with_state_file(self, file: Option<StateFile>) -> Self {
        if let Some(file) = file {
            for s in &self.sensors {
                let _ = s.state_file.set(file.clone());
            }
        }
        self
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

/// The roadside settings of a checked spec (a spec that fails them has none).
fn spec_roadside(spec: &SensorSpec) -> Option<RoadsideConfig> {
    spec.roadside().ok().flatten()
}

fn lock<T>(m: &Mutex<T>) -> std::sync::MutexGuard<'_, T> {
    m.lock().unwrap_or_else(|e| e.into_inner())
}

mod tracking;

#[cfg(test)]
#[path = "hub_tests.rs"]
mod tests;
