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
    fn absorb(&mut self, d: &Detection3d, cfg: &TrackerConfig) {
        self.kf.update(d.box3d.x as f64, d.box3d.y as f64);
        let [x, y] = self.kf.position();
        let moved = (x - self.origin[0]).hypot(y - self.origin[1]);
        if moved.is_finite() {
            self.spread_m = self.spread_m.max(moved);
        }
        let a = cfg.size_alpha;
        self.z = smooth(self.z, d.box3d.z as f64, a);
        self.l = smooth(self.l, d.box3d.l as f64, a);
        self.w = smooth(self.w, d.box3d.w as f64, a);
        self.h = smooth(self.h, d.box3d.h as f64, a);
        self.yaw = smooth_yaw(self.yaw, d.box3d.yaw as f64, cfg.yaw_alpha);
        self.score = d.score;
        self.hits = self.hits.saturating_add(1);
        self.misses = 0;
        if self.hits >= cfg.min_hits {
            self.confirmed = true;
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
            .map(|t| Stillness {
                age_s: (now - t.born_s).max(0.0),
                spread_m: t.spread_m as f32,
            })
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
                .partition(|&i| detections[i].score >= cfg.high_score);

            let first = self.match_stage(&tracks, &high, detections, gate);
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
            for (ti, di) in self.match_stage(&rest, &low, detections, gate) {
                track_matched[rest[ti]] = true;
                matches.push((rest[ti], low[di]));
            }
        }

        let cfg = self.config.clone();
        let now = self.last_timestamp_s.unwrap_or(0.0);
        for (t, d) in matches {
            self.tracks[t].absorb(&detections[d], &cfg);
            self.tracks[t].matched = Some(d);
            self.tracks[t].seen_s = now;
            self.tracks[t].blind_coasted = false;
        }
        let mut ended = Vec::new();
        for (mut t, matched) in std::mem::take(&mut self.tracks)
            .into_iter()
            .zip(track_matched)
        {
            t.hidden = !matched && t.unseen_in(cfg.blind.as_ref(), now);
            t.blind_coasted |= t.hidden;
            if !matched && !t.hidden {
                t.misses = t.misses.saturating_add(1);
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
        gate: f64,
    ) -> Vec<(usize, usize)> {
        if tracks.is_empty() || dets.is_empty() {
            return Vec::new();
        }
        let mut costs = Vec::with_capacity(tracks.len() * dets.len());
        let mut widest = gate;
        for &t in tracks {
            let [px, py] = self.tracks[t].kf.position();
            let own = self.tracks[t].gate_m(gate);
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::normalize_angle as wrap;
    use crate::track::fixtures::{Lcg, det};
    use std::f32::consts::PI;

    const DT: f64 = 0.1;

    fn by_id(frame: &TrackFrame, id: u64) -> Option<&TrackedObject> {
        frame.tracks.iter().find(|t| t.track_id == id)
    }

    #[test]
    fn car_at_50_kmh_keeps_one_id_and_its_velocity() {
        let v = 13.89f32;
        let mut rng = Lcg(7);
        let mut tr = Tracker::default();
        for k in 0..30 {
            let (x, y) = (
                5.0 + v * k as f32 * 0.1 + rng.noise(0.1),
                2.0 + rng.noise(0.1),
            );
            let f = tr.update(&[det("Car", 0.9, x, y, 0.0)], k as f64 * DT);
            assert!(f.ended.is_empty());
            if k < 2 {
                assert!(f.tracks.is_empty(), "confirmed too early at {k}");
                continue;
            }
            assert_eq!(f.tracks.len(), 1, "frame {k}");
            let o = &f.tracks[0];
            assert_eq!(
                (o.track_id, o.object.class.as_str(), o.age, o.hits),
                (1, "Car", k, k + 1)
            );
            if k >= 10 {
                let [vx, vy] = o.velocity;
                assert!((vx - v).abs() < 0.5 && vy.abs() < 0.5, "{k}: {vx} {vy}");
            }
        }
        let json = serde_json::to_string(&tr.update(&[], 3.0)).unwrap();
        assert!(json.contains("\"tracks\":[]"), "{json}");
    }

    #[test]
    fn crossing_cars_keep_their_ids() {
        // A and B cross in an X; at the closest frame their centres are 1 m apart.
        let a = |t: f32| (10.0 * t, -6.0 + 3.0 * t);
        let b = |t: f32| (1.0 + 10.0 * t, 6.0 - 3.0 * t);
        let mut tr = Tracker::default();
        let mut ids: Option<(u64, u64)> = None;
        for k in 0..40 {
            let t = k as f32 * DT as f32;
            let (ax, ay) = a(t);
            let (bx, by) = b(t);
            let yaw_a = 3.0f32.atan2(10.0);
            let f = tr.update(
                &[
                    det("Car", 0.8, bx, by, -yaw_a),
                    det("Car", 0.8, ax, ay, yaw_a),
                ],
                k as f64 * DT,
            );
            if k < 2 {
                continue;
            }
            assert_eq!(f.tracks.len(), 2, "frame {k}");
            let nearest = |x: f32, y: f32| {
                let d = |o: &TrackedObject| (o.object.box3d.x - x).hypot(o.object.box3d.y - y);
                let best = f.tracks.iter().min_by(|p, q| d(p).total_cmp(&d(q)));
                best.unwrap().track_id
            };
            let now = (nearest(ax, ay), nearest(bx, by));
            assert_ne!(now.0, now.1, "frame {k}");
            match ids {
                None => ids = Some(now),
                Some(first) => assert_eq!(first, now, "IDs swapped at frame {k}"),
            }
        }
    }

    #[test]
    fn survives_two_missed_frames_then_ends_after_max_misses() {
        let mut tr = Tracker::default();
        let pos = |k: u32| 10.0 * k as f32 * DT as f32;
        let mut id = None;
        for k in 0..25u32 {
            let seen = !(10..12).contains(&k) && k < 20;
            let dets: Vec<Detection3d> = if seen {
                vec![det("Car", 0.9, pos(k), 0.0, 0.0)]
            } else {
                Vec::new()
            };
            let f = tr.update(&dets, k as f64 * DT);
            match k {
                0..=1 => assert!(f.tracks.is_empty()),
                2..=9 | 12..=19 => {
                    assert_eq!(f.tracks.len(), 1, "frame {k}");
                    let got = f.tracks[0].track_id;
                    assert_eq!(*id.get_or_insert(got), got, "frame {k}");
                    assert!(f.ended.is_empty());
                }
                10 | 11 | 20 | 21 => {
                    assert!(f.tracks.is_empty() && f.ended.is_empty(), "frame {k}");
                    assert_eq!(tr.num_tracks(), 1);
                }
                22 => {
                    let e = &f.ended[..];
                    assert_eq!(e.len(), 1);
                    assert_eq!((e[0].track_id, e[0].age), (id.unwrap(), 22));
                    assert_eq!(
                        (e[0].class.as_str(), e[0].reason),
                        ("Car", TrackEndReason::Missed)
                    );
                    assert_eq!(tr.num_tracks(), 0);
                }
                _ => assert!(f.ended.is_empty() && f.tracks.is_empty()),
            }
        }
    }

    #[test]
    fn low_score_extends_but_never_starts() {
        let mut tr = Tracker::default();
        for k in 0..10 {
            let f = tr.update(&[det("Car", 0.3, 5.0, 5.0, 0.0)], k as f64 * DT);
            assert!(f.tracks.is_empty() && f.ended.is_empty());
            assert_eq!(tr.num_tracks(), 0);
        }
        let mut frame = 10;
        for _ in 0..5 {
            tr.update(&[det("Car", 0.9, 5.0, 5.0, 0.0)], frame as f64 * DT);
            frame += 1;
        }
        for _ in 0..10 {
            let f = tr.update(&[det("Car", 0.3, 5.0, 5.0, 0.0)], frame as f64 * DT);
            frame += 1;
            assert_eq!(f.tracks.len(), 1);
            assert_eq!(f.tracks[0].track_id, 1);
            assert_eq!(f.tracks[0].object.score, 0.3);
        }
        // Below the low threshold: ignored, so the track runs out of frames.
        let mut ended = Vec::new();
        for _ in 0..3 {
            let f = tr.update(&[det("Car", 0.1, 5.0, 5.0, 0.0)], frame as f64 * DT);
            frame += 1;
            assert!(f.tracks.is_empty());
            ended.extend(f.ended);
        }
        assert_eq!(ended.len(), 1);
        assert_eq!(ended[0].track_id, 1);
        assert_eq!(tr.num_tracks(), 0);
    }

    #[test]
    fn flipped_yaw_does_not_flip_the_track() {
        for heading in [0.0f32, PI - 0.02, -PI / 2.0] {
            let mut tr = Tracker::default();
            let (c, s) = (heading.cos(), heading.sin());
            for k in 0..30 {
                let t = k as f32 * DT as f32;
                let flipped = k % 3 == 1 || (10..14).contains(&k);
                let yaw = if flipped { wrap(heading + PI) } else { heading };
                let f = tr.update(
                    &[det("Car", 0.9, 5.0 * t * c, 5.0 * t * s, yaw)],
                    k as f64 * DT,
                );
                for o in &f.tracks {
                    let d = wrap(o.object.box3d.yaw - heading).abs();
                    assert!(
                        d < 0.01,
                        "heading {heading}, frame {k}: yaw {}",
                        o.object.box3d.yaw
                    );
                    assert!(o.object.box3d.yaw > -PI && o.object.box3d.yaw <= PI);
                }
                if k >= 2 {
                    assert_eq!(f.tracks.len(), 1);
                }
            }
        }
    }

    #[test]
    fn no_association_across_classes() {
        let mut tr = Tracker::default();
        let (mut car, mut ped) = (0, 0);
        for k in 0..8 {
            let f = tr.update(
                &[
                    det("Car", 0.9, 10.0, 0.0, 0.0),
                    det("Pedestrian", 0.9, 10.0, 1.2, 1.0),
                ],
                k as f64 * DT,
            );
            if k >= 2 {
                assert_eq!(f.tracks.len(), 2);
                for o in &f.tracks {
                    match o.object.class.as_str() {
                        "Car" => assert!(o.object.box3d.y.abs() < 0.1),
                        "Pedestrian" => assert!((o.object.box3d.y - 1.2).abs() < 0.1),
                        c => panic!("class {c}"),
                    }
                }
                car = by_class(&f, "Car");
                ped = by_class(&f, "Pedestrian");
            }
        }
        // The car vanishes; a second pedestrian appears exactly where it was.
        let mut ended = Vec::new();
        let mut newcomer = 0;
        for k in 8..12 {
            let f = tr.update(
                &[
                    det("Pedestrian", 0.9, 10.0, 0.0, 0.0),
                    det("Pedestrian", 0.9, 10.0, 1.2, 1.0),
                ],
                k as f64 * DT,
            );
            assert!(
                by_id(&f, car).is_none(),
                "car extended by a pedestrian at {k}"
            );
            assert_eq!(by_id(&f, ped).unwrap().object.class, "Pedestrian");
            ended.extend(f.ended);
            if k >= 10 {
                let o = f.tracks.iter().find(|o| o.track_id != ped).unwrap();
                assert_eq!(o.object.class, "Pedestrian");
                assert!(o.track_id > car.max(ped));
                newcomer = o.track_id;
            }
        }
        assert_ne!(newcomer, 0);
        assert_eq!(ended.len(), 1);
        assert_eq!((ended[0].track_id, ended[0].class.as_str()), (car, "Car"));
        assert_eq!(ended[0].reason, TrackEndReason::Missed);
    }

    #[test]
    fn a_track_that_never_moves_is_still_after_the_time_and_not_once_it_moves() {
        let (radius, min_s) = (1.0, 3.0);
        let mut rng = Lcg(11);
        let mut tr = Tracker::default();
        let mut still_at = None;
        // Parked (seen since its first frame) for 5 s, with 0.2 m of measurement noise.
        for k in 0..50 {
            let (x, y) = (12.0 + rng.noise(0.2), -4.0 + rng.noise(0.2));
            tr.update(&[det("Car", 0.9, x, y, 0.0)], k as f64 * DT);
            let s = tr.stillness(1).unwrap();
            assert!(s.spread_m < 0.4, "{s:?} at {k}");
            if still_at.is_none() && s.is_still(radius, min_s) {
                still_at = Some(k);
            }
        }
        // Still from 3 s on (frame 30), not before.
        assert_eq!(still_at, Some(30));
        // It pulls out at 3 m/s: no longer still once it is 1 m from where it stood.
        let mut moved_at = None;
        for k in 50..70 {
            let x = 12.0 + 3.0 * (k - 49) as f32 * 0.1;
            tr.update(&[det("Car", 0.9, x, -4.0, 0.0)], k as f64 * DT);
            let s = tr.stillness(1).unwrap();
            if moved_at.is_none() && !s.is_still(radius, min_s) {
                moved_at = Some(k);
            }
        }
        let k = moved_at.expect("a car that drives away is not still");
        assert!((52..60).contains(&k), "{k}");
        assert!(!tr.stillness(1).unwrap().is_still(radius, min_s));
        assert_eq!(tr.stillness(99), None);
    }

    #[test]
    fn a_car_that_drove_up_and_waits_is_never_still() {
        let mut tr = Tracker::default();
        // 2 s at 10 m/s, then 10 s waiting at a red light.
        for k in 0..120 {
            let x = 10.0 * (k.min(20) as f32) * 0.1;
            let f = tr.update(&[det("Car", 0.9, x, 2.0, 0.0)], k as f64 * DT);
            let s = tr.stillness(1).unwrap();
            assert!(!s.is_still(1.0, 3.0), "{s:?} at {k}");
            if k >= 2 {
                assert_eq!(f.tracks.len(), 1);
            }
        }
        let s = tr.stillness(1).unwrap();
        assert!((s.age_s - 11.9).abs() < 1e-6, "{s:?}");
        assert!(s.spread_m > 19.0, "{s:?}");
    }

    fn by_class(f: &TrackFrame, class: &str) -> u64 {
        f.tracks
            .iter()
            .find(|o| o.object.class == class)
            .unwrap()
            .track_id
    }
}
