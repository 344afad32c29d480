//! The blind disc of a fixed sensor high above the road ([`BlindZone`]).
//!
//! A spinning lidar's lowest laser points `lowest_elevation_deg` below the horizon, so
//! nothing lower than the sensor is seen near its foot: an object whose top is `top_m`
//! above the road is hit only beyond `(height_m − top_m) / tan(−lowest_elevation_deg)`
//! from the foot. A VLP-16 (lowest laser −15°) on a 6 m pole sees no part of a car 1.5 m
//! high within 16.8 m, and a car driving past the pole vanishes for 34 m of road; an
//! HDL-32E (−30.67°) on a 5 m pole loses it within 5.9 m only.
//!
//! A confirmed track that nothing matches while its predicted centre lies in its class's
//! blind disc has left the sensor's view, not the road: the tracker keeps it
//! ([`crate::track::Tracker`], [`crate::track::TrackerConfig::blind`]) on its prediction,
//! unreported, while its velocity takes it out of the disc within [`BlindZone::max_s`]
//! of its last match ([`BlindZone::exit_s`]), so that the car that comes out on the
//! other side continues its track (and is reported from its first detection there, not
//! after `min_hits` new ones). A track that does not move through the disc (a flicker on
//! a lamp post near the pole, a parked car) is not kept.

/// Where a fixed sensor cannot see (see the [module docs](self)), in the tracker's frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BlindZone {
    /// The sensor's foot: its BEV position (m).
    pub centre: [f32; 2],
    /// The sensor's height above the road (m).
    pub height_m: f32,
    /// The road's `z` in the tracker's frame (m; the detector frame's −1.73).
    pub road_z: f32,
    /// Elevation of the sensor's lowest laser (degrees, negative: below the horizon).
    pub lowest_elevation_deg: f32,
    /// Longest a track is kept unseen in the disc since its last match (s).
    pub max_s: f64,
}

impl BlindZone {
    /// The radius (m) within which no part of an object whose top is `top_m` above the
    /// road is seen; 0 for an object as high as the sensor, or a lowest laser that
    /// points at or above the horizon.
    pub fn radius_m(&self, top_m: f32) -> f32 {
        let down = (-self.lowest_elevation_deg).to_radians();
        if !(down > 0.0 && top_m.is_finite()) || top_m >= self.height_m {
            return 0.0;
        }
        (self.height_m - top_m.max(0.0)) / down.tan()
    }

    /// True when a box centred at `(x, y)`, `length_m` long, with its top at `top_z` (the
    /// tracker's frame) is mostly unseen: its centre is within the blind radius of its
    /// top plus half its length (less than half of it reaches out of the disc).
    pub fn hides(&self, x: f32, y: f32, top_z: f32, length_m: f32) -> bool {
        let r = self.radius_m(top_z - self.road_z);
        let d = (x - self.centre[0]).hypot(y - self.centre[1]);
        r > 0.0 && d <= r + 0.5 * length_m.max(0.0)
    }

    /// Seconds until a box [`BlindZone::hides`] hides at `(x, y)` moving at `v` (m/s) is
    /// out of the disc again; `None` when it is not hidden or does not move.
    pub fn exit_s(&self, x: f32, y: f32, v: [f32; 2], top_z: f32, length_m: f32) -> Option<f64> {
        if !self.hides(x, y, top_z, length_m) {
            return None;
        }
        let r = (self.radius_m(top_z - self.road_z) + 0.5 * length_m.max(0.0)) as f64;
        let (px, py) = ((x - self.centre[0]) as f64, (y - self.centre[1]) as f64);
        let (vx, vy) = (v[0] as f64, v[1] as f64);
        let a = vx * vx + vy * vy;
        if a.is_nan() || a <= 1e-6 {
            return None;
        }
        let b = 2.0 * (px * vx + py * vy);
        let c = px * px + py * py - r * r;
        let t = (-b + (b * b - 4.0 * a * c).max(0.0).sqrt()) / (2.0 * a);
        t.is_finite().then_some(t.max(0.0))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn pole(height_m: f32, lowest: f32) -> BlindZone {
        BlindZone {
            centre: [0.0, 0.0],
            height_m,
            road_z: -1.73,
            lowest_elevation_deg: lowest,
            max_s: 5.0,
        }
    }

    #[test]
    fn the_disc_grows_with_the_height_and_shrinks_with_the_object() {
        let v16 = pole(6.0, -15.0);
        // A car 1.5 m high: (6 − 1.5) / tan 15° = 16.79 m.
        assert!(
            (v16.radius_m(1.5) - 16.794).abs() < 0.01,
            "{}",
            v16.radius_m(1.5)
        );
        // A van 2.2 m high is seen sooner, the road itself from 22.4 m.
        assert!(v16.radius_m(2.2) < v16.radius_m(1.5));
        assert!((v16.radius_m(0.0) - 22.39).abs() < 0.01);
        let h32 = pole(5.0, -30.67);
        assert!(
            (h32.radius_m(1.5) - 5.90).abs() < 0.01,
            "{}",
            h32.radius_m(1.5)
        );
        // Nothing is blind for an object as high as the sensor or a level lowest laser.
        assert_eq!(v16.radius_m(6.5), 0.0);
        assert_eq!(pole(6.0, 0.0).radius_m(1.5), 0.0);
        assert_eq!(pole(6.0, 5.0).radius_m(1.5), 0.0);
        assert_eq!(v16.radius_m(f32::NAN), 0.0);
    }

    #[test]
    fn a_car_is_hidden_while_most_of_it_is_in_the_disc() {
        let v16 = pole(6.0, -15.0);
        // A car 4 m long whose top is 1.5 m above the road (z of the detector frame).
        let top = -1.73 + 1.5;
        assert!(v16.hides(10.0, 3.0, top, 4.0));
        assert!(v16.hides(0.0, -18.7, top, 4.0));
        assert!(!v16.hides(19.0, 0.0, top, 4.0));
        assert!(!v16.hides(-25.0, 4.0, top, 4.0));
        // Around a sensor whose foot is elsewhere.
        let off = BlindZone {
            centre: [30.0, 0.0],
            ..v16
        };
        assert!(!off.hides(10.0, 3.0, top, 4.0));
        assert!(off.hides(25.0, 3.0, top, 4.0));
        // The same car from an HDL-32E on a 5 m pole: seen beyond 7.9 m.
        let h32 = pole(5.0, -30.67);
        assert!(h32.hides(5.0, 0.0, top, 4.0));
        assert!(!h32.hides(10.0, 0.0, top, 4.0));
        // Out again: at 10 m/s from x = 10 (y = 3) to x = −18.55 (the radius plus 2 m).
        let t = v16.exit_s(10.0, 3.0, [-10.0, 0.0], top, 4.0).unwrap();
        assert!((t - 2.855).abs() < 0.01, "{t}");
        assert_eq!(v16.exit_s(10.0, 3.0, [0.0, 0.0], top, 4.0), None);
        assert_eq!(v16.exit_s(25.0, 3.0, [-10.0, 0.0], top, 4.0), None);
    }

    /// A car 4 m long, 1.5 m high on the detector frame's road at `(x, y)`.
    fn car(x: f32, y: f32) -> crate::erpn::Detection3d {
        let b = crate::geometry::Box3d {
            x,
            y,
            z: -1.73 + 0.75,
            l: 4.0,
            w: 1.8,
            h: 1.5,
            yaw: 0.0,
        };
        crate::erpn::Detection3d::from_box3d("Car".into(), 0.9, &b)
    }

    /// A car driving past a VLP-16 on a 6 m pole at 10 m/s, 3 m to its side, from 40 m
    /// ahead to 40 m behind, seen only out of the blind disc and not in the first `late`
    /// frames after it, and `ahead` metres further on out of it than it would be at 10
    /// m/s (it sped up unseen); returns, per frame at 10 Hz, the id of the reported
    /// track (if one is reported).
    fn drive_past(blind: Option<BlindZone>, late: usize, ahead: f32) -> Vec<Option<u64>> {
        let v16 = pole(6.0, -15.0);
        let mut tracker = crate::track::Tracker::new(crate::track::TrackerConfig {
            blind,
            ..crate::track::TrackerConfig::default()
        });
        (0..80)
            .map(|k| {
                let x = 40.0 - k as f32 - if k >= 40 { ahead } else { 0.0 };
                let seen = !v16.hides(x, 3.0, -1.73 + 1.5, 0.0) && !(57..57 + late).contains(&k);
                let dets = if seen { vec![car(x, 3.0)] } else { Vec::new() };
                let f = tracker.update(&dets, k as f64 * 0.1);
                assert!(f.tracks.len() <= 1);
                f.tracks.first().map(|t| t.track_id)
            })
            .collect()
    }

    #[test]
    fn a_car_keeps_its_track_through_the_disc_and_only_through_it() {
        let v16 = pole(6.0, -15.0);
        // Unseen from x = 16.5 to x = -16.5 (33 frames).
        let with = drive_past(Some(v16), 0, 0.0);
        let without = drive_past(None, 0, 0.0);
        let first = with[2].expect("confirmed at its third frame");
        // Out of the disc on the far side: the same track, reported from its first match.
        assert_eq!(with[57], Some(first), "{with:?}");
        assert!(with[57..].iter().all(|t| *t == Some(first)), "{with:?}");
        // Inside it is kept, not reported.
        assert!(with[25..56].iter().all(|t| t.is_none()), "{with:?}");
        // Without the disc the car is a new track, reported after min_hits again.
        assert_eq!(without[57], None, "{without:?}");
        let again = without[59].expect("a new track");
        assert_ne!(again, without[2].unwrap());
        // A disc crossed more slowly than max_s allows: the track ends inside.
        let short = drive_past(Some(BlindZone { max_s: 1.0, ..v16 }), 0, 0.0);
        assert_eq!(short[57], None, "{short:?}");
        assert_ne!(short[59], Some(first));
        // Seen again 3 frames after it left the disc (the track still in it for the first
        // 2, by its half length): its misses start counting outside, so it continues.
        let late = drive_past(Some(v16), 3, 0.0);
        assert!(late[57..60].iter().all(|t| t.is_none()), "{late:?}");
        assert_eq!(late[60], Some(first), "{late:?}");
        // 4 m ahead of its prediction (beyond the 3 m gate): the gate of a track that
        // coasted out of the disc has grown with its prediction's uncertainty.
        let fast = drive_past(Some(v16), 0, 4.0);
        let back = fast[50..].iter().flatten().next().copied();
        assert_eq!(back, Some(first), "{fast:?}");
    }
}
