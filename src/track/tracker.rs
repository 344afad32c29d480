//! The track life cycle: per-class two-stage association, confirmation, ending.

use super::assign::assign;
use super::kalman::{CvKalman, smooth, smooth_yaw, wrap_angle};
use super::{BlindZone, TrackEndReason, TrackEvent, TrackFrame, TrackedObject, TrackerConfig};
use crate::erpn::Detection3d;

#[derive(Debug, Clone)]
struct Track {
    id: u64,
    class: String,
    kf: CvKalman,
    score: f32,
    z: f64,
    l: f64,
    w: f64,
    h: f64,
    yaw: f64,
    age: u32,
    hits: u32,
    misses: u32,
    confirmed: bool,
    /// The detection (index into the latest update's) it was matched to or born of.
    matched: Option<usize>,
    /// Where it was born (its first detection's BEV centre).
    origin: [f64; 2],
    /// The timestamp of its birth (the tracker's latest at the time).
    born_s: f64,
    /// The farthest its filtered centre has been from `origin` after a match, metres.
    spread_m: f64,
    /// The timestamp of its latest match (or birth).
    seen_s: f64,
    /// Its filtered BEV centre after its latest match (or birth).
    seen_xy: [f64; 2],
    /// Unmatched in the latest update inside the blind disc ([`Track::unseen_in`]):
    /// kept, its misses not counted, not reported.
    hidden: bool,
    /// Unmatched since it was last hidden: its gate grows with its prediction's
    /// uncertainty ([`Track::gate_m`]).
    blind_coasted: bool,
}

/// How far a track has moved since its birth ([`Tracker::stillness`]).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Stillness {
    /// Seconds from its birth to the latest update.
    pub age_s: f64,
    /// The farthest its filtered BEV centre has been from its first detection's after a
    /// match (metres): coasting on a prediction moves nothing.
    pub spread_m: f32,
}

/// An unmatched confirmed track that a caller of [`Tracker::update_holding`] may hold:
/// keep and report where it stands, its misses not counted.
#[derive(Debug, Clone, Copy)]
pub struct HoldCandidate<'a> {
    /// The track's class.
    pub class: &'a str,
    /// Its box at its predicted position.
    pub box3d: crate::geometry::Box3d,
    /// How far it has moved since its birth.
    pub stillness: Stillness,
    /// Seconds since its latest match.
    pub unseen_s: f64,
}

impl Stillness {
    /// True when the track has stood within `radius_m` of where it was born for at least
    /// `min_s` seconds: it has never moved (a parked car seen since it was first seen, a
    /// sign post, a flickering façade edge). A car that drove up and waits at a red light
    /// has moved and is never still.
    pub fn is_still(&self, radius_m: f32, min_s: f64) -> bool {
        self.spread_m <= radius_m && self.age_s >= min_s
    }
}

impl Track {
    /// Takes detection `d` as this track's: its position always; its box's size and
    /// yaw only when `its_size` (a detection of another class has another size).
    fn absorb(&mut self, d: &Detection3d, cfg: &TrackerConfig, its_size: bool) {
        self.kf.update(d.box3d.x as f64, d.box3d.y as f64);
        let [x, y] = self.kf.position();
        self.seen_xy = [x, y];
        let moved = (x - self.origin[0]).hypot(y - self.origin[1]);
        if moved.is_finite() {
            self.spread_m = self.spread_m.max(moved);
        }
        if its_size {
            let a = cfg.size_alpha;
            self.z = smooth(self.z, d.box3d.z as f64, a);
            self.l = smooth(self.l, d.box3d.l as f64, a);
            self.w = smooth(self.w, d.box3d.w as f64, a);
            self.h = smooth(self.h, d.box3d.h as f64, a);
            self.yaw = smooth_yaw(self.yaw, d.box3d.yaw as f64, cfg.yaw_alpha);
        }
        self.score = d.score;
        self.hits = self.hits.saturating_add(1);
        self.misses = 0;
        if self.hits >= cfg.min_hits {
            self.confirmed = true;
        }
    }

    /// How far it has moved since its birth, and how long before `now` that was.
    fn stillness(&self, now: f64) -> Stillness {
        Stillness {
            age_s: (now - self.born_s).max(0.0),
            spread_m: self.spread_m as f32,
        }
    }

    /// True when this track is confirmed, its predicted box lies in `blind`'s disc and
    /// its velocity takes it out within [`BlindZone::max_s`] of its latest match
    /// ([`BlindZone::exit_s`]): it is out of the sensor's sight, not gone.
    fn unseen_in(&self, blind: Option<&BlindZone>, now: f64) -> bool {
        let Some(b) = blind else {
            return false;
        };
        let [x, y] = self.kf.position();
        let [vx, vy] = self.kf.velocity();
        let top = self.z + self.h / 2.0;
        let exit = b.exit_s(
            x as f32,
            y as f32,
            [vx as f32, vy as f32],
            top as f32,
            self.l as f32,
        );
        self.confirmed && exit.is_some_and(|t| now - self.seen_s + t <= b.max_s)
    }

    /// The association gate of this track (m): `gate`, or for a track coasting out of
    /// the blind disc three standard deviations of its predicted position if that is
    /// more (after 1.7 s unseen, about 5 m): its speed was measured on the part of it
    /// that was still in view.
    fn gate_m(&self, gate: f64) -> f64 {
        if !self.blind_coasted {
            return gate;
        }
        let p = self.kf.covariance();
        let sd = p[(0, 0)].max(p[(1, 1)]).max(0.0).sqrt();
        if sd.is_finite() {
            gate.max(3.0 * sd)
        } else {
            gate
        }
    }

    fn report(&self) -> TrackedObject {
        let [x, y] = self.kf.position();
        let [vx, vy] = self.kf.velocity();
        TrackedObject {
            track_id: self.id,
            object: Detection3d {
                class: self.class.clone(),
                score: self.score,
                box3d: crate::geometry::Box3d {
                    x: x as f32,
                    y: y as f32,
                    z: self.z as f32,
                    l: self.l as f32,
                    w: self.w as f32,
                    h: self.h as f32,
                    yaw: self.yaw as f32,
                },
            },
            velocity: [vx as f32, vy as f32],
            age: self.age,
            hits: self.hits,
            source: None,
            is_static: None,
        }
    }
}

/// A multi-object tracker of 3D detections: constant-velocity Kalman filters, optimal
/// per-class assignment in two stages (high-score detections, then low-score ones for
/// the tracks left over), and the track life cycle of [`TrackerConfig`].
#[derive(Debug, Clone)]
pub struct Tracker {
    config: TrackerConfig,
    tracks: Vec<Track>,
    next_id: u64,
    last_timestamp_s: Option<f64>,
}

impl Default for Tracker {
    fn default() -> Self {
        Tracker::new(TrackerConfig::default())
    }
}

impl Tracker {
    /// A tracker with no tracks; the first ID it gives is 1.
    pub fn new(config: TrackerConfig) -> Self {
        Tracker {
            config,
            tracks: Vec::new(),
            next_id: 1,
            last_timestamp_s: None,
        }
    }

    /// The settings.
    pub fn config(&self) -> &TrackerConfig {
        &self.config
    }

    /// The index (into the detections of the latest [`Tracker::update`]) of the
    /// detection track `track_id` was matched to or born of in that update; `None` when it
    /// coasted or is no live track.
    pub fn matched(&self, track_id: u64) -> Option<usize> {
        self.tracks
            .iter()
            .find(|t| t.id == track_id)
            .and_then(|t| t.matched)
    }

    /// How far live track `track_id` has moved since its birth, and how long ago that
    /// was (`None` for no live track).
    pub fn stillness(&self, track_id: u64) -> Option<Stillness> {
        let now = self.last_timestamp_s.unwrap_or(0.0);
        self.tracks
            .iter()
            .find(|t| t.id == track_id)
            .map(|t| t.stillness(now))
    }

    /// The latest (finite) timestamp an update advanced to, if any.
    pub fn last_timestamp_s(&self) -> Option<f64> {
        self.last_timestamp_s
    }

    /// Live tracks, tentative and confirmed.
    pub fn num_tracks(&self) -> usize {
        self.tracks.len()
    }

    /// Advances all tracks to `timestamp_s`, associates `detections` and returns the
    /// confirmed tracks and those that ended. A timestamp that is not later than the
    /// previous one predicts nothing (`dt = 0`). Detections with a non-finite field or a
    /// score below [`TrackerConfig::low_score`] are ignored.
    pub fn update(&mut self, detections: &[Detection3d], timestamp_s: f64) -> TrackFrame {
        self.update_any_class(detections, &[], timestamp_s)
    }

    /// [`Tracker::update`] where `any_class[i]` marks detection `i` as one whose class is
    /// a guess (a cluster's, by its size): left over by its own class's stages, it may
    /// continue a track of a larger class ([`size_rank`]: a pedestrian-sized one a cyclist
    /// or a car, an unknown one any) that is left over too, within [`CROSS_CLASS_GATE`]
    /// of that track's gate;
    /// the track keeps its class, size and yaw. A car seen in part is a
    /// pedestrian-sized cluster in one rotation and a cyclist-sized one in the next.
    /// Missing entries are `false`.
    pub fn update_any_class(
        &mut self,
        detections: &[Detection3d],
        any_class: &[bool],
        timestamp_s: f64,
    ) -> TrackFrame {
        self.update_holding(detections, any_class, timestamp_s, |_| false)
    }

    /// [`Tracker::update_any_class`] where a confirmed track left unmatched (and not
    /// hidden in the blind disc) for which `holds` says yes is **held**: kept and reported
    /// where it was last seen (its filter updated with that position), its misses reset,
    /// its hits not counted (a parked car whose points are still there while the network
    /// misses it for a few rotations). A track is not offered while a track matched in
    /// this update stands within half its length of where it was last seen: two tracks on
    /// one car, the other taking its detections.
    pub fn update_holding(
        &mut self,
        detections: &[Detection3d],
        any_class: &[bool],
        timestamp_s: f64,
        holds: impl Fn(&HoldCandidate) -> bool,
    ) -> TrackFrame {
        let dt = match self.last_timestamp_s {
            Some(t) if timestamp_s.is_finite() && timestamp_s > t => timestamp_s - t,
            _ => 0.0,
        };
        if timestamp_s.is_finite() && self.last_timestamp_s.is_none_or(|t| timestamp_s > t) {
            self.last_timestamp_s = Some(timestamp_s);
        }
        for t in &mut self.tracks {
            t.kf.predict(dt);
            t.age = t.age.saturating_add(1);
            t.matched = None;
        }

        let cfg = &self.config;
        let valid: Vec<usize> = (0..detections.len())
            .filter(|&i| {
                let d = &detections[i];
                [
                    d.score,
                    d.box3d.x,
                    d.box3d.y,
                    d.box3d.z,
                    d.box3d.l,
                    d.box3d.w,
                    d.box3d.h,
                    d.box3d.yaw,
                ]
                .iter()
                .all(|v| v.is_finite())
                    && d.score >= cfg.low_score
            })
            .collect();
        let mut classes: Vec<&str> = self
            .tracks
            .iter()
            .map(|t| t.class.as_str())
            .chain(valid.iter().map(|&i| detections[i].class.as_str()))
            .collect();
        classes.sort_unstable();
        classes.dedup();

        let mut track_matched = vec![false; self.tracks.len()];
        let mut births: Vec<usize> = Vec::new();
        let mut matches: Vec<(usize, usize)> = Vec::new();
        for class in classes {
            let gate = cfg.gate_m(class) as f64;
            let tracks: Vec<usize> = (0..self.tracks.len())
                .filter(|&t| self.tracks[t].class == class)
                .collect();
            let (high, low): (Vec<usize>, Vec<usize>) = valid
                .iter()
                .copied()
                .filter(|&i| detections[i].class == class)
                .partition(|&i| detections[i].score >= cfg.high_score_for(class));

            let first = self.match_stage(&tracks, &high, detections, |t| t.gate_m(gate));
            let mut high_used = vec![false; high.len()];
            for &(ti, di) in &first {
                track_matched[tracks[ti]] = true;
                high_used[di] = true;
                matches.push((tracks[ti], high[di]));
            }
            births.extend((0..high.len()).filter(|&k| !high_used[k]).map(|k| high[k]));

            let rest: Vec<usize> = tracks
                .iter()
                .copied()
                .filter(|&t| !track_matched[t])
                .collect();
            for (ti, di) in self.match_stage(&rest, &low, detections, |t| t.gate_m(gate)) {
                track_matched[rest[ti]] = true;
                matches.push((rest[ti], low[di]));
            }
        }

        // Guessed classes left over: the tracks of larger classes left over.
        let (loose, mut births): (Vec<usize>, Vec<usize>) = births
            .into_iter()
            .partition(|&i| any_class.get(i).copied().unwrap_or(false));
        let cfg = self.config.clone();
        let mut loose_classes: Vec<&str> = loose
            .iter()
            .map(|&i| detections[i].class.as_str())
            .collect();
        loose_classes.sort_unstable_by_key(|c| (size_rank(c), *c));
        loose_classes.dedup();
        for class in loose_classes {
            let rank = size_rank(class);
            let rest: Vec<usize> = (0..self.tracks.len())
                .filter(|&t| !track_matched[t] && size_rank(&self.tracks[t].class) > rank)
                .collect();
            let dets: Vec<usize> = loose
                .iter()
                .copied()
                .filter(|&i| detections[i].class == class)
                .collect();
            let mut used = vec![false; dets.len()];
            let gate = |t: &Track| CROSS_CLASS_GATE * t.gate_m(cfg.gate_m(&t.class) as f64);
            for (ti, di) in self.match_stage(&rest, &dets, detections, gate) {
                track_matched[rest[ti]] = true;
                used[di] = true;
                matches.push((rest[ti], dets[di]));
            }
            births.extend((0..dets.len()).filter(|&k| !used[k]).map(|k| dets[k]));
        }

        let now = self.last_timestamp_s.unwrap_or(0.0);
        for (t, d) in matches {
            let same = self.tracks[t].class == detections[d].class;
            self.tracks[t].absorb(&detections[d], &cfg, same);
            self.tracks[t].matched = Some(d);
            self.tracks[t].seen_s = now;
            self.tracks[t].blind_coasted = false;
        }
        // Where the tracks matched in this update stand: a track is never held on top of
        // one (two tracks on one car, the other taking its detections).
        let taken: Vec<[f64; 2]> = self
            .tracks
            .iter()
            .zip(&track_matched)
            .filter(|(_, m)| **m)
            .map(|(t, _)| t.kf.position())
            .collect();
        let mut ended = Vec::new();
        for (mut t, matched) in std::mem::take(&mut self.tracks)
            .into_iter()
            .zip(track_matched)
        {
            t.hidden = !matched && t.unseen_in(cfg.blind.as_ref(), now);
            t.blind_coasted |= t.hidden;
            if !matched && !t.hidden {
                let [x, y] = t.seen_xy;
                let free = taken
                    .iter()
                    .all(|p| (p[0] - x).hypot(p[1] - y) >= 0.5 * t.l);
                let held = t.confirmed
                    && free
                    && holds(&HoldCandidate {
                        class: &t.class,
                        box3d: t.report().object.box3d,
                        stillness: t.stillness(now),
                        unseen_s: (now - t.seen_s).max(0.0),
                    });
                if held {
                    // It is where it was last seen: the filter is told so, and its
                    // velocity decays instead of carrying it off.
                    t.kf.update(t.seen_xy[0], t.seen_xy[1]);
                    t.misses = 0;
                } else {
                    t.misses = t.misses.saturating_add(1);
                }
            }
            if matched || t.hidden || t.misses < cfg.max_misses {
                self.tracks.push(t);
                continue;
            }
            let reason = if t.confirmed {
                TrackEndReason::Missed
            } else {
                TrackEndReason::Unconfirmed
            };
            let (track_id, class, age) = (t.id, t.class, t.age);
            ended.push(TrackEvent {
                track_id,
                class,
                age,
                reason,
            });
        }
        births.sort_unstable();
        for i in births {
            let d = &detections[i];
            let id = self.next_id;
            self.next_id += 1;
            self.tracks.push(Track {
                id,
                class: d.class.clone(),
                kf: CvKalman::new(d.box3d.x as f64, d.box3d.y as f64, cfg.motion),
                score: d.score,
                z: d.box3d.z as f64,
                l: d.box3d.l as f64,
                w: d.box3d.w as f64,
                h: d.box3d.h as f64,
                yaw: wrap_angle(d.box3d.yaw as f64),
                age: 0,
                hits: 1,
                misses: 0,
                confirmed: cfg.min_hits <= 1,
                matched: Some(i),
                origin: [d.box3d.x as f64, d.box3d.y as f64],
                born_s: now,
                spread_m: 0.0,
                seen_s: now,
                seen_xy: [d.box3d.x as f64, d.box3d.y as f64],
                hidden: false,
                blind_coasted: false,
            });
        }

        let tracks = self
            .tracks
            .iter()
            .filter(|t| t.confirmed && ((t.misses == 0 && !t.hidden) || cfg.report_coasting))
            .map(Track::report)
            .collect();
        TrackFrame {
            timestamp_s,
            tracks,
            ended,
        }
    }

    /// Optimal assignment of `tracks` (indices into `self.tracks`) to `dets` (indices
    /// into `detections`) by predicted centre distance, gated; returns local index pairs.
    fn match_stage(
        &self,
        tracks: &[usize],
        dets: &[usize],
        detections: &[Detection3d],
        gate: impl Fn(&Track) -> f64,
    ) -> Vec<(usize, usize)> {
        if tracks.is_empty() || dets.is_empty() {
            return Vec::new();
        }
        let mut costs = Vec::with_capacity(tracks.len() * dets.len());
        let mut widest = 0.0f64;
        for &t in tracks {
            let [px, py] = self.tracks[t].kf.position();
            let own = gate(&self.tracks[t]);
            widest = widest.max(own);
            for &d in dets {
                let d = &detections[d];
                let cost = (d.box3d.x as f64 - px).hypot(d.box3d.y as f64 - py);
                costs.push(if cost <= own { cost } else { f64::INFINITY });
            }
        }
        assign(&costs, tracks.len(), dets.len(), widest)
    }
}

/// The fraction of a track's gate within which [`Tracker::update_any_class`] lets a
/// detection of a guessed, smaller class continue it (a car's gate of 3 m: 1.5 m; half
/// the gate cost fewer false tracks than all of it on the development sequences).
pub const CROSS_CLASS_GATE: f64 = 0.5;

/// The order of classes by size that [`Tracker::update_any_class`] follows: a class
/// that is no evaluated one (`Unknown`) 0, `Pedestrian` (`Person_sitting`) 1, `Cyclist`
/// 2, the rest (`Car`, `Van`, …) 3.
pub fn size_rank(class: &str) -> u8 {
    match class {
        crate::cluster::UNKNOWN => 0,
        "Pedestrian" | "Person_sitting" => 1,
        "Cyclist" => 2,
        _ => 3,
    }
}

#[cfg(test)]
#[path = "tracker_tests.rs"]
mod tests;
