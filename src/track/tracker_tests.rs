//! Tests of the track life cycle.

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

/// A car track continued by clusters of a guessed, smaller class (a car seen in part) with
/// `update_any_class`, not with `update`; a car-sized guess does not continue a pedestrian.
#[test]
fn guessed_smaller_classes_continue_a_larger_track() {
    let run = |any: bool| {
        let mut tr = Tracker::default();
        let mut ids = Vec::new();
        for k in 0..12 {
            let x = 20.0 + k as f32 * 0.8;
            let d = if k < 4 {
                det("Car", 0.8, x, 5.0, 0.0)
            } else {
                // The car's near half, 0.6 m off its centre, sized as a cyclist.
                let mut c = det("Car", 0.5, x - 0.6, 5.0, 0.0);
                c.class = if k % 2 == 0 { "Cyclist" } else { "Unknown" }.into();
                (c.box3d.l, c.box3d.w) = (1.6, 0.4);
                c
            };
            let f = tr.update_any_class(std::slice::from_ref(&d), &[any], k as f64 * DT);
            ids.push(f.tracks.iter().filter(|t| t.object.class == "Car").count());
            if k == 11 && any {
                let car = f.tracks.iter().find(|t| t.object.class == "Car").unwrap();
                assert!(
                    (car.object.box3d.l - 3.9).abs() < 1e-3,
                    "the car keeps its size"
                );
                assert!(car.hits >= 11, "hits {}", car.hits);
            }
        }
        ids
    };
    assert!(run(true)[4..].iter().all(|&n| n == 1), "{:?}", run(true));
    // Without: the car track coasts its misses and ends.
    assert_eq!(run(false)[11], 0, "{:?}", run(false));

    let mut tr = Tracker::default();
    for k in 0..4 {
        tr.update(&[det("Pedestrian", 0.8, 10.0, 2.0, 0.0)], k as f64 * DT);
    }
    let car = det("Car", 0.5, 10.2, 2.0, 0.0);
    let f = tr.update_any_class(&[car], &[true], 4.0 * DT);
    assert!(
        f.tracks
            .iter()
            .all(|t| t.object.class != "Pedestrian" || t.hits == 4)
    );
    assert_eq!(
        tr.num_tracks(),
        2,
        "the car-sized cluster starts its own track"
    );
}

#[test]
fn a_class_high_score_moves_that_class_birth_only() {
    let mut cfg = TrackerConfig {
        min_hits: 1,
        ..TrackerConfig::default()
    };
    cfg.class_high_score.insert("Cyclist".into(), 0.7);
    cfg.class_high_score.insert("Car".into(), 0.4);
    assert_eq!(cfg.high_score_for("Pedestrian"), 0.5, "a class not named");
    let mut tr = Tracker::new(cfg);
    // Scores each just over the global 0.5 but under the cyclists' 0.7; a car at 0.45,
    // under the global score but over the cars' 0.4.
    let frame = |tr: &mut Tracker, k: u32| {
        tr.update(
            &[
                det("Cyclist", 0.6, 10.0, 5.0, 0.0),
                det("Car", 0.45, 20.0, -5.0, 0.0),
                det("Pedestrian", 0.55, 15.0, 0.0, 0.0),
            ],
            f64::from(k) * DT,
        )
    };
    let f = frame(&mut tr, 0);
    let mut born: Vec<&str> = f.tracks.iter().map(|t| t.object.class.as_str()).collect();
    born.sort_unstable();
    assert_eq!(
        born,
        ["Car", "Pedestrian"],
        "no cyclist track is born at 0.6"
    );
    let f = frame(&mut tr, 1);
    assert_eq!(f.tracks.len(), 2, "the same two tracks, still no cyclist");
    // A cyclist track, once born, is extended by boxes under its birth score.
    let mut cfg = TrackerConfig {
        min_hits: 1,
        ..TrackerConfig::default()
    };
    cfg.class_high_score.insert("Cyclist".into(), 0.7);
    let mut tr = Tracker::new(cfg);
    let id = tr
        .update(&[det("Cyclist", 0.9, 10.0, 5.0, 0.0)], 0.0)
        .tracks[0]
        .track_id;
    for k in 1..5 {
        let f = tr.update(
            &[det("Cyclist", 0.6, 10.0 + 0.4 * k as f32, 5.0, 0.0)],
            k as f64 * DT,
        );
        assert_eq!(
            f.tracks.iter().map(|t| t.track_id).collect::<Vec<_>>(),
            [id],
            "{k}"
        );
    }
}

#[test]
fn a_held_track_is_reported_through_its_misses_and_ends_once_let_go() {
    let mut tr = Tracker::default();
    let car = [det("Car", 0.9, 10.0, 2.0, 0.0)];
    for k in 0..5 {
        tr.update(&car, k as f64 * DT);
    }
    // Unmatched for 10 frames while the caller holds it: reported every frame, where it
    // stood, and told how long it has been unseen.
    let unseen = std::cell::RefCell::new(Vec::new());
    for k in 5..15 {
        let f = tr.update_holding(&[], &[], k as f64 * DT, |c| {
            unseen.borrow_mut().push((c.class.to_string(), c.unseen_s));
            c.stillness.spread_m < 1.0
        });
        let o = by_id(&f, 1).unwrap_or_else(|| panic!("frame {k}: not reported"));
        assert!((o.object.box3d.x - 10.0).abs() < 0.2, "{k}: {:?}", o.object);
        assert!(f.ended.is_empty());
    }
    let unseen = unseen.into_inner();
    assert_eq!(unseen.len(), 10);
    assert!(unseen.iter().all(|(c, _)| c == "Car"));
    assert!((unseen[9].1 - 1.0).abs() < 1e-9, "{unseen:?}");
    // Let go: unreported at once, ended after max_misses (3).
    let mut ended = Vec::new();
    for k in 15..18 {
        let f = tr.update_holding(&[], &[], k as f64 * DT, |_| false);
        assert!(f.tracks.is_empty(), "frame {k}");
        ended.extend(f.ended);
    }
    assert_eq!(ended.len(), 1);
    assert_eq!(ended[0].track_id, 1);
    // A tentative track is never offered.
    let mut tr = Tracker::default();
    tr.update(&car, 0.0);
    let f = tr.update_holding(&[], &[], DT, |_| panic!("a tentative track was offered"));
    assert!(f.tracks.is_empty());
}

#[test]
fn a_track_is_not_held_on_top_of_a_matched_one() {
    // Two cars' tracks, 1.5 m apart (two tracks on one car) or 4 m (two cars); then only
    // the second is seen. The first is held only when the second stands clear of it.
    for (gap, held) in [(1.5f32, false), (4.0, true)] {
        let mut tr = Tracker::default();
        let both = [
            det("Car", 0.9, 10.0, 2.0, 0.0),
            det("Car", 0.9, 10.0, 2.0 + gap, 0.0),
        ];
        for k in 0..5 {
            tr.update(&both, k as f64 * DT);
        }
        let f = tr.update_holding(&both[1..], &[], 5.0 * DT, |_| true);
        assert_eq!(by_id(&f, 1).is_some(), held, "gap {gap}");
        assert!(by_id(&f, 2).is_some(), "gap {gap}");
    }
}
