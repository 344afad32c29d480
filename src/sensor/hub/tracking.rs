//! A sensor's tracking step ([`SensorState::track`] and its variants): the tracker on a
//! rotation's detections, with `background=learn` the tracks' source and static flags,
//! the hold of a cluster's track until it moves and the classes refined by speed, then
//! the zones on the tracks that are not static.

use super::{KnownTrack, SensorState, Tracked, lock};
use crate::erpn::Detection3d;
use crate::sensor::roadside::Flags;
use crate::track::{HoldCandidate, TrackEndReason, TrackEvent, TrackFrame};
use std::time::Instant;

impl SensorState {
    /// Runs the sensor's tracker on a rotation's detections, then its zones on the
    /// tracks; `arrived` (when its last packet came) is the frame's time.
    pub fn track(&self, detections: &[Detection3d], arrived: Instant) -> Tracked {
        self.track_flagged(detections, None, arrived)
    }

    /// [`SensorState::track`] with one [`Flags`] a detection (`background=learn`): each
    /// track takes its latest matched detection's source and static flag (a coasting one
    /// keeps its own); a track that has not moved since its birth for
    /// [`crate::sensor::roadside::RoadsideConfig::still_s`] is static too ([`crate::track::Stillness`]), and a
    /// foreground cluster's track is reported only once it has moved
    /// [`crate::sensor::roadside::RoadsideConfig::cluster_move_m`]. The zones see only the tracks that are not
    /// static (one that turns static leaves its zones as if it had ended). A track whose
    /// latest detection is a cluster (with
    /// [`crate::sensor::roadside::RoadsideConfig::speed_network`], any track) is reported
    /// with its class refined by its speed
    /// ([`crate::cluster::SpeedRules::refine`]).
    pub fn track_flagged(
        &self,
        detections: &[Detection3d],
        flags: Option<&[Flags]>,
        arrived: Instant,
    ) -> Tracked {
        self.track_at(detections, flags, self.unix_s(arrived))
    }

    /// [`SensorState::track_flagged`] at capture time `t` (Unix seconds; a frame that is
    /// not later than the last keeps the tracks where they are, `dt = 0`).
    pub fn track_at(&self, detections: &[Detection3d], flags: Option<&[Flags]>, t: f64) -> Tracked {
        self.track_holding(detections, flags, t, |_| false)
    }

    /// [`SensorState::track_at`] where the tracker holds the unmatched tracks that `holds`
    /// says are still there ([`crate::track::Tracker::update_holding`]; the live path:
    /// [`crate::sensor::roadside::hold`]).
    pub fn track_holding(
        &self,
        detections: &[Detection3d],
        flags: Option<&[Flags]>,
        t: f64,
        holds: impl Fn(&HoldCandidate) -> bool,
    ) -> Tracked {
        let (tracks, ended, turned_static) = {
            let mut tracker = lock(&self.tracker);
            // A cluster's class is a guess (`cluster_association=any`).
            let guessed: Vec<bool> = match (flags, &self.roadside) {
                (Some(f), Some(r)) if r.cluster_any_class => f
                    .iter()
                    .map(|f| f.source == crate::cluster::Source::Cluster)
                    .collect(),
                _ => Vec::new(),
            };
            let TrackFrame {
                mut tracks,
                mut ended,
                ..
            } = tracker.update_holding(detections, &guessed, t, holds);
            let mut turned_static = Vec::new();
            if let Some(flags) = flags {
                let mut known = lock(&self.track_flags);
                for e in &mut ended {
                    // A cluster's track held until it moved was never a track to anyone.
                    if known.remove(&e.track_id).is_some_and(|k| !k.reported) {
                        e.reason = TrackEndReason::Unconfirmed;
                    }
                }
                // Clusters that have not moved yet are not reported.
                tracks.retain_mut(|tr| {
                    let now = tracker.matched(tr.track_id).and_then(|i| flags.get(i));
                    let before = known.get(&tr.track_id).copied();
                    // The latest matched detection's flags (a coasting track keeps its own).
                    let raw = now.copied().or(before.map(|b| Flags {
                        is_static: b.points_static,
                        ..b.flags
                    }));
                    let raw = raw.unwrap_or(Flags {
                        source: crate::cluster::Source::Network,
                        is_static: false,
                    });
                    let mut f = raw;
                    let mut hidden = false;
                    let still = tracker.stillness(tr.track_id);
                    if let (Some(r), Some(s)) = (&self.roadside, still) {
                        // A track that has not moved since its birth is static too.
                        f.is_static |= s.is_still(r.still_radius_m, r.still_s);
                        // A foreground cluster that has not moved yet is no track yet.
                        hidden = raw.source == crate::cluster::Source::Cluster
                            && !raw.is_static
                            && s.spread_m < r.cluster_move_m;
                    }
                    if hidden {
                        // Reported (and counted in zones) from the frame it has moved.
                        let flags = Flags {
                            is_static: false,
                            ..f
                        };
                        let reported = before.is_some_and(|b| b.reported);
                        known.insert(
                            tr.track_id,
                            KnownTrack {
                                flags,
                                points_static: false,
                                reported,
                            },
                        );
                        return false;
                    }
                    if f.is_static && !before.is_some_and(|b| b.flags.is_static) {
                        turned_static.push(TrackEvent {
                            track_id: tr.track_id,
                            class: tr.object.class.clone(),
                            age: tr.age,
                            reason: TrackEndReason::Missed,
                        });
                    }
                    known.insert(
                        tr.track_id,
                        KnownTrack {
                            flags: f,
                            points_static: raw.is_static,
                            reported: true,
                        },
                    );
                    if let Some(r) = &self.roadside
                        && (f.source == crate::cluster::Source::Cluster || r.speed_network)
                    {
                        let speeds = &r.clusters.speeds;
                        let o = &tr.object;
                        let (l, h) = (o.box3d.l, o.box3d.h);
                        let class = speeds.refine(&o.class, l, h, tr.speed(), tr.age);
                        if class != o.class {
                            tr.object.class = class.to_string();
                        }
                    }
                    tr.source = Some(f.source);
                    tr.is_static = Some(f.is_static);
                    true
                });
            }
            (tracks, ended, turned_static)
        };
        let mut counter = lock(&self.zones);
        counter.configure(&self.zone_config.current());
        let (zone_events, zones) = if flags.is_some() {
            let moving: Vec<_> = tracks
                .iter()
                .filter(|t| t.is_static != Some(true))
                .cloned()
                .collect();
            let mut gone = ended.clone();
            gone.extend(turned_static);
            counter.update(&moving, &gone, t)
        } else {
            counter.update(&tracks, &ended, t)
        };
        Tracked {
            tracks,
            ended,
            zones,
            zone_events,
        }
    }
}
