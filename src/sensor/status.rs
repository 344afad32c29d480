//! What `GET /v1/sensors` says of one sensor ([`SensorStatus`]) and the regions its
//! detector covers ([`CoveredRegion`]).

use super::roadside::BackgroundMode;
use super::silence::Reception;
use crate::model::Region;
use crate::mount::{Cover, View};
use serde::Serialize;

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
    /// The learned background and its objects (`background=learn` only; absent with
    /// `off`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub background: Option<BackgroundStatus>,
}

/// Fraction of the background model's cells that must be learned before it is
/// [`BackgroundState::Ready`].
pub const READY_FRACTION: f64 = 0.5;

/// Whether a sensor's background model can tell foreground from background yet.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, utoipa::ToSchema)]
#[serde(rename_all = "lowercase")]
pub enum BackgroundState {
    /// Fewer than [`READY_FRACTION`] of its cells are learned (the first `bg_learn_rotations`
    /// rotations of a fresh model): most points are `unknown`, few clusters come out.
    Learning,
    /// At least [`READY_FRACTION`] of its cells are learned.
    Ready,
}

impl BackgroundState {
    /// The state of a model with `learned_fraction` of its cells learned.
    pub fn of(learned_fraction: f64) -> Self {
        if learned_fraction >= READY_FRACTION {
            BackgroundState::Ready
        } else {
            BackgroundState::Learning
        }
    }
}

/// A sensor's background model and what it found in the latest answered rotation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, utoipa::ToSchema)]
pub struct BackgroundStatus {
    /// `learn`.
    pub mode: BackgroundMode,
    /// `learning`, then `ready` once at least half of the model's cells are learned.
    pub state: BackgroundState,
    /// Fraction of the model's cells (laser × azimuth bin) learned, 0..1.
    pub learned_fraction: f64,
    /// Foreground points of the latest answered rotation.
    pub foreground_points: usize,
    /// Their fraction of the rotation's points, 0..1 (0 before the first answer).
    pub foreground_fraction: f64,
    /// Cluster objects (foreground no network box explains) in the latest answered
    /// rotation.
    pub clusters: usize,
    /// Seconds between the first and the latest rotation learned from (a loaded state's
    /// included).
    pub age_s: f64,
    /// Rotations learned from (a loaded state's included).
    pub rotations: u64,
}
