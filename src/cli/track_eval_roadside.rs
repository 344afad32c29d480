//! `cyolo track-eval --cover … --background …`: a recorded sequence run through the path a
//! live sensor runs ([`complex_yolo::sensor::answer::answer_rotation`]): the network on
//! every view of the cover, and with `--background learn` the sensor's background model
//! learning from every frame ([`complex_yolo::sensor::learn::Learner`]), static marks,
//! clusters of the foreground no detection explains and their speed classes, one
//! [`SensorState`]'s tracker. Also the figure of persistent false tracks on static
//! structure ([`FalseTracks`]).
//!
//! A KITTI `.bin` frame has no laser ids or azimuths; [`as_decoded`] gives every point
//! the laser whose elevation is nearest its own (in the levelled frame, where the
//! simulator's beams are level) and its azimuth, as the decoder would.

use complex_yolo::background::Label;
use complex_yolo::cluster::{self, ClusterConfig, ClusterObject};
use complex_yolo::erpn::Detection3d;
use complex_yolo::geometry::Box3d;
use complex_yolo::kitti::{self, Calib, TrackingLabel};
use complex_yolo::mount::Cover;
use complex_yolo::pointcloud::Point;
use complex_yolo::sensor::answer::answer_rotation;
use complex_yolo::sensor::learn::Learner;
use complex_yolo::sensor::roadside::{LabelledPoints, is_static, standing};
use complex_yolo::sensor::{BackgroundMode, SensorSpec, SensorState};
use complex_yolo::track::mot::MotFrame;
use complex_yolo::track::{TrackedObject, TrackerConfig};
use complex_yolo::velodyne::{ReturnKind, SensorPoint, SensorType};
use std::collections::BTreeMap;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// The points of a recorded frame as the decoder gives them: `points` in a levelled frame
/// whose origin is the sensor (z up), each with the laser of `sensor` whose elevation is
/// nearest (lasers numbered top to bottom, [`SensorType::beam_elevations_deg`]) and its
/// azimuth (clockwise from forward, degrees in `[0, 360)`).
pub fn as_decoded(sensor: SensorType, points: &[Point], dz: f32) -> Vec<SensorPoint> {
    let elevations = sensor.beam_elevations_deg();
    points
        .iter()
        .map(|p| {
            let z = p.z - dz;
            let el = z.atan2(p.x.hypot(p.y)).to_degrees();
            let laser = elevations
                .iter()
                .enumerate()
                .min_by(|a, b| (a.1 - el).abs().total_cmp(&(b.1 - el).abs()))
                .map_or(0, |(i, _)| i as u8);
            let az = (-p.y).atan2(p.x).to_degrees().rem_euclid(360.0);
            SensorPoint {
                x: p.x,
                y: p.y,
                z,
                intensity: p.r,
                laser,
                azimuth_deg: if az >= 360.0 { 0.0 } else { az },
                time_us: 0.0,
                return_kind: ReturnKind::Strongest,
            }
        })
        .collect()
}

/// One sequence through a live sensor's path.
pub struct SensorPath {
    state: SensorState,
    learner: Option<Learner>,
    sensor: SensorType,
    zero: Instant,
    dt: f64,
    /// The last frame's labelled points, their lasers and the network's detections
    /// (`learn` only), for [`SensorPath::stages`].
    last: Option<(LabelledPoints, Vec<u8>, Vec<Detection3d>)>,
}

impl SensorPath {
    /// The settings its tracker runs with (its spec's `track_*` keys applied).
    pub fn tracker_config(&self) -> TrackerConfig {
        self.state.tracker_config()
    }

    /// A fresh sensor of type `sensor` with `cover`, `background` and the spec keys
    /// `keys` (`k=v,…`, as `--sensor`'s), tracking with `tracker`, frames `dt` seconds
    /// apart. Its pose raises it `dz` (the levelled frames' rise to the model's road): the
    /// frames come posed, and the pose tells the sensor's height (its blind disc).
    pub fn new(
        sensor: SensorType,
        cover: Cover,
        background: BackgroundMode,
        keys: &str,
        tracker: TrackerConfig,
        dt: f64,
        dz: f32,
    ) -> anyhow::Result<Self> {
        let keys = keys.trim();
        let spec: SensorSpec = format!(
            "eval=udp://127.0.0.1:0,type={sensor},pose=0,0,{dz},0,0,0,cover={},\
             background={background}{}{keys}",
            cover.as_str(),
            if keys.is_empty() { "" } else { "," }
        )
        .parse()?;
        let state = SensorState::with_tracking(spec, tracker, Arc::default());
        let learner = match state.roadside() {
            Some(cfg) => Some(Learner::start("eval", sensor, cfg.background, None)?),
            None => None,
        };
        Ok(SensorPath {
            state,
            learner,
            sensor,
            zero: Instant::now(),
            dt,
            last: None,
        })
    }

    /// Frame `n`: `points` in the detector frame (levelled, raised `dz` to the model's
    /// road), `network` its detections down to the tracker's low score, `shown` those of
    /// the answer. Returns the tracks.
    pub fn step(
        &mut self,
        n: usize,
        points: &[Point],
        dz: f32,
        network: Vec<Detection3d>,
        shown: impl Fn(&Detection3d) -> bool,
    ) -> Vec<TrackedObject> {
        let arrived = self.zero + Duration::from_secs_f64(n as f64 * self.dt);
        let mut lasers = Vec::new();
        let labelled = self.learner.as_mut().map(|l| {
            let decoded = as_decoded(self.sensor, points, dz);
            let labels = l.observe(&decoded, arrived);
            lasers = decoded.iter().map(|p| p.laser).collect();
            LabelledPoints {
                xyz: points.iter().map(|p| [p.x, p.y, p.z]).collect(),
                labels,
            }
        });
        // The tracker's clock: seconds from the sequence's first frame, so that two runs
        // on the same frames give the same tracks to the last digit (a wall-clock epoch
        // varied them in their last digits).
        let t = n as f64 * self.dt;
        let given = labelled.is_some().then(|| network.clone());
        let (tracked, _) = answer_rotation(&self.state, network, labelled.as_ref(), shown, t);
        self.last = labelled.zip(given).map(|(l, g)| (l, lasers, g));
        tracked.tracks
    }

    /// How each object of `truth` (an id and its box in the detector frame) went through
    /// the last frame's roadside stages (`learn` only; `--dump`'s `stages`): the points in
    /// its footprint grown by [`STAGE_MARGIN_M`] (`in_box`), the lasers they came from,
    /// their heights above the ground, how many were background, foreground and unknown,
    /// the foreground ones the clustering keeps (`fg_kept`, within its height band), and
    /// the nearest cluster of the foreground (any number of points) within
    /// [`FalseTracks::NEAR_M`]: its class by size, points, size, and whether a network
    /// detection explains it. Empty without `learn`.
    pub fn stages(&self, truth: &[(u64, Box3d)]) -> Vec<serde_json::Value> {
        let (Some((points, lasers, network)), Some(cfg)) = (&self.last, self.state.roadside())
        else {
            return Vec::new();
        };
        let c = &cfg.clusters;
        let foreground = points.foreground();
        let any = ClusterConfig {
            min_points: 1,
            ..*c
        };
        let clusters = cluster::extract(&foreground, &any).unwrap_or_default();
        let background =
            cluster::extract(&points.labelled(Label::Background), &any).unwrap_or_default();
        let m = cfg.explain_margin_m;
        let explaining: Vec<Detection3d> = network
            .iter()
            .filter(|d| {
                let standing = || standing::looks_standing(d, points, &c.ground);
                !(is_static(d, points, cfg) && cfg.static_vru.drops(&d.class, standing))
            })
            .map(|d| {
                let mut b = d.box3d;
                (b.l, b.w) = (b.l + 2.0 * m, b.w + 2.0 * m);
                Detection3d::from_box3d(d.class.clone(), d.score, &b)
            })
            .collect();
        truth
            .iter()
            .map(|(id, b)| {
                let mut grown = *b;
                (grown.l, grown.w) = (b.l + 2.0 * STAGE_MARGIN_M, b.w + 2.0 * STAGE_MARGIN_M);
                let (mut n, mut fg, mut bg, mut unknown, mut kept) = (0, 0, 0, 0, 0);
                let mut used = [false; 256];
                let mut bands = [0usize; HEIGHT_BANDS];
                let (mut low, mut high) = (f32::INFINITY, f32::NEG_INFINITY);
                let footprint = grown.bev();
                for ((p, l), laser) in points.xyz.iter().zip(&points.labels).zip(lasers) {
                    if !footprint.contains(p[0], p[1], 0.0) {
                        continue;
                    }
                    n += 1;
                    used[*laser as usize] = true;
                    let h = c.ground.height_of(*p);
                    (low, high) = (low.min(h), high.max(h));
                    bands[((h.max(0.0) / HEIGHT_BAND_M) as usize).min(HEIGHT_BANDS - 1)] += 1;
                    match l {
                        Label::Background => bg += 1,
                        Label::Unknown => unknown += 1,
                        Label::Foreground => {
                            fg += 1;
                            kept += usize::from(h >= c.min_height_m && h <= c.max_height_m);
                        }
                    }
                }
                let near = nearest(&clusters, b).map(|(d, o)| {
                    let ob = &o.detection.box3d;
                    let explained =
                        cluster::drop_explained(vec![o.clone()], &explaining, cfg.explain_overlap)
                            .is_empty();
                    serde_json::json!({
                        "class": o.detection.class, "points": o.points, "dist": d,
                        "l": ob.l, "w": ob.w, "h": ob.h, "explained": explained,
                    })
                });
                let parked = &cfg.parked_size;
                let near_bg = nearest(&background, b).map(|(d, o)| {
                    let ob = &o.detection.box3d;
                    serde_json::json!({
                        "class": o.detection.class, "points": o.points, "dist": d,
                        "l": ob.l, "w": ob.w, "h": ob.h,
                        "parked_size": parked.contains(ob.l.max(ob.w), ob.l.min(ob.w), ob.h),
                    })
                });
                serde_json::json!({
                    "id": id, "range": b.x.hypot(b.y), "in_box": n, "bg_cluster": near_bg,
                    "lasers": used.iter().filter(|u| **u).count(),
                    "h_min": if n > 0 { low } else { 0.0 }, "h_max": if n > 0 { high } else { 0.0 },
                    "bg": bg, "fg": fg, "unknown": unknown, "fg_kept": kept, "cluster": near,
                    "h_bands": bands,
                })
            })
            .collect()
    }

    /// Fraction of the last frame's points that were background (`learn` only).
    pub fn learned_fraction(&self) -> Option<f64> {
        self.learner.as_ref().map(|l| l.figures().learned_fraction)
    }
}

/// The cluster of `clusters` whose centre lies nearest `b`'s, within
/// [`FalseTracks::NEAR_M`], and its distance.
fn nearest<'c>(clusters: &'c [ClusterObject], b: &Box3d) -> Option<(f32, &'c ClusterObject)> {
    clusters
        .iter()
        .map(|o| {
            (
                (o.detection.box3d.x - b.x).hypot(o.detection.box3d.y - b.y),
                o,
            )
        })
        .filter(|(d, _)| *d <= FalseTracks::NEAR_M)
        .min_by(|a, b| a.0.total_cmp(&b.0))
}

/// [`SensorPath::stages`]' `h_bands` count the points by height above the ground in bands
/// this tall (m), from the ground up; the last band takes everything above.
pub const HEIGHT_BAND_M: f32 = 0.5;

/// How many `h_bands` (the last one open above).
pub const HEIGHT_BANDS: usize = 11;

/// A ground-truth box's footprint is grown by this much on every side when
/// [`SensorPath::stages`] counts its points (m): the simulator's range noise.
pub const STAGE_MARGIN_M: f32 = 0.1;

/// The boxes of a frame's ground truth (the labels with a track id of an evaluated class,
/// as [`MotFrame::from_tracking_labels`] takes them) in the detector frame: the labels'
/// boxes raised `dz`, with their track ids.
pub fn truth_boxes<'a>(
    labels: impl IntoIterator<Item = &'a TrackingLabel>,
    calib: &Calib,
    classes: &[String],
    dz: f32,
) -> Vec<(u64, Box3d)> {
    labels
        .into_iter()
        .filter(|l| l.track_id >= 0 && l.label.has_box())
        .filter(|l| kitti::class_map(&l.label.kind).is_some_and(|c| classes.iter().any(|k| k == c)))
        .map(|l| {
            let mut b = kitti::label_to_box(&l.label, calib);
            b.z += dz;
            (l.track_id as u64, b)
        })
        .filter(|(_, b)| b.x.is_finite() && b.y.is_finite())
        .collect()
}

/// One line of `cyolo track-eval --dump`: frame `n` of sequence `seq`, its ground truth
/// and ignored places (BEV, the sensor's frame), the reported tracks, and with
/// `--background learn` how the ground truth and each track's box went through the
/// roadside stages ([`SensorPath::stages`]; a track's as its `points`).
pub fn dump_line(
    seq: &str,
    n: usize,
    frame: &MotFrame,
    tracks: &[TrackedObject],
    stages: &[serde_json::Value],
    track_stages: &[serde_json::Value],
) -> String {
    let tracks: Vec<_> = tracks
        .iter()
        .enumerate()
        .map(|(i, t)| {
            let b = &t.object.box3d;
            serde_json::json!({
                "id": t.track_id, "class": t.object.class, "score": t.object.score,
                "x": b.x, "y": b.y, "l": b.l, "w": b.w, "h": b.h,
                "v": t.velocity, "age": t.age, "hits": t.hits,
                "source": t.source, "static": t.is_static, "points": track_stages.get(i),
            })
        })
        .collect();
    serde_json::json!({
        "seq": seq, "frame": n, "gt": frame.gt, "ignore": frame.ignore, "tracks": tracks,
        "stages": stages,
    })
    .to_string()
}

/// A track's record for [`FalseTracks`].
#[derive(Debug, Clone, Copy)]
struct Life {
    frames: u32,
    near_truth: u32,
    first: [f32; 2],
    spread_m: f32,
    flagged_static: bool,
}

/// Persistent false tracks on static structure: confirmed tracks of an evaluated class,
/// inside the evaluated area, reported in at least [`FalseTracks::MIN_FRAMES`] frames
/// after the first `warmup` frames of a sequence (the background's learning), none of
/// them within [`FalseTracks::NEAR_M`] of any labelled object (ground truth, `DontCare`
/// or a class not evaluated), whose centre stays within [`FalseTracks::STILL_M`] of where
/// it was first seen: a sign post, a bin or a façade that reads as a car.
#[derive(Debug, Default)]
pub struct FalseTracks {
    lives: BTreeMap<u64, Life>,
    /// Such tracks not marked `static` (they count as traffic), summed over sequences.
    pub moving: usize,
    /// Such tracks marked `static` at some point (zones ignore them then).
    pub flagged: usize,
    /// False tracks of any motion (reported ≥ MIN_FRAMES, never near a label).
    pub any: usize,
}

impl FalseTracks {
    /// Fewest reported frames of a persistent track (1 s at 10 Hz).
    pub const MIN_FRAMES: u32 = 10;
    /// A track within this of a labelled object (BEV centre, metres) is on it.
    pub const NEAR_M: f32 = 2.5;
    /// A track whose centre stays within this of its first (metres) stands still.
    pub const STILL_M: f32 = 1.0;

    /// One frame's reported tracks (those `counts` in the area) against the labelled
    /// places `labels`.
    pub fn observe(
        &mut self,
        tracks: &[TrackedObject],
        labels: &[[f32; 2]],
        counts: impl Fn(&TrackedObject) -> bool,
    ) {
        for t in tracks.iter().filter(|t| counts(t)) {
            let (x, y) = (t.object.box3d.x, t.object.box3d.y);
            let life = self.lives.entry(t.track_id).or_insert(Life {
                frames: 0,
                near_truth: 0,
                first: [x, y],
                spread_m: 0.0,
                flagged_static: false,
            });
            life.frames += 1;
            let near = labels
                .iter()
                .any(|l| (l[0] - x).hypot(l[1] - y) <= Self::NEAR_M);
            life.near_truth += u32::from(near);
            life.spread_m = life
                .spread_m
                .max((x - life.first[0]).hypot(y - life.first[1]));
            life.flagged_static |= t.is_static == Some(true);
        }
    }

    /// Ends a sequence: counts its tracks and forgets them.
    pub fn end_sequence(&mut self) {
        for life in std::mem::take(&mut self.lives).into_values() {
            if life.frames < Self::MIN_FRAMES || life.near_truth > 0 {
                continue;
            }
            self.any += 1;
            if life.spread_m <= Self::STILL_M {
                if life.flagged_static {
                    self.flagged += 1;
                } else {
                    self.moving += 1;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn track(id: u64, x: f32, y: f32, is_static: Option<bool>) -> TrackedObject {
        let b = Box3d {
            x,
            y,
            z: -1.0,
            l: 4.0,
            w: 1.8,
            h: 1.5,
            yaw: 0.0,
        };
        TrackedObject {
            track_id: id,
            object: Detection3d::from_box3d("Car".into(), 0.8, &b),
            velocity: [0.0, 0.0],
            age: 5,
            hits: 5,
            source: None,
            is_static,
        }
    }

    #[test]
    fn decoded_points_get_the_nearest_laser_and_a_clockwise_azimuth() {
        let s = SensorType::Vlp16;
        // 10 m ahead at -15° (the lowest laser), 10 m to the left level-ish (+1°).
        let low = 10.0 * (-15f32).to_radians().tan();
        let pts = [
            Point::new(10.0, 0.0, low + 2.0, 0.5),
            Point::new(0.0, 10.0, 10.0 * 1f32.to_radians().tan() + 2.0, 0.5),
        ];
        let d = as_decoded(s, &pts, 2.0);
        let e = s.beam_elevations_deg();
        assert_eq!(e[d[0].laser as usize], -15.0);
        assert_eq!(e[d[1].laser as usize], 1.0);
        assert!(d[0].azimuth_deg.abs() < 1e-3, "{}", d[0].azimuth_deg);
        // Left is 270° clockwise from forward.
        assert!(
            (d[1].azimuth_deg - 270.0).abs() < 1e-3,
            "{}",
            d[1].azimuth_deg
        );
        assert!((d[0].z - low).abs() < 1e-5);
    }

    #[test]
    fn persistent_still_tracks_on_no_label_are_false_static_tracks() {
        let mut f = FalseTracks::default();
        let truth = [[20.0, 0.0]];
        for k in 0..12 {
            let tracks = [
                // On the labelled car: not false.
                track(1, 20.0 + 0.1 * k as f32, 0.0, None),
                // A sign post read as a car, never marked static.
                track(2, -10.0, 5.0, Some(false)),
                // The same marked static.
                track(3, 5.0, -8.0, Some(k > 3)),
                // A false track that moves.
                track(4, 30.0 - k as f32, 10.0, None),
            ];
            f.observe(&tracks, &truth, |_| true);
        }
        // Reported in 5 frames only: not persistent.
        for _ in 0..5 {
            f.observe(&[track(5, 0.0, 30.0, None)], &truth, |_| true);
        }
        f.end_sequence();
        assert_eq!((f.moving, f.flagged, f.any), (1, 1, 3));
        // A track outside the evaluated area is not counted.
        let mut g = FalseTracks::default();
        for _ in 0..12 {
            g.observe(&[track(2, -10.0, 5.0, None)], &truth, |t| {
                t.object.box3d.x > 0.0
            });
        }
        g.end_sequence();
        assert_eq!(g.any, 0);
    }
}
