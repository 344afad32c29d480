//! Tests of [`super`]: the one-rotation slot, subscribers, tracking with roadside flags.

use super::*;
use crate::erpn::Detection3d;
use crate::sensor::frame::answer;

fn spec() -> SensorSpec {
    "s=udp://127.0.0.1:1,type=vlp-16".parse().unwrap()
}

fn frame(sequence: u64) -> PendingFrame {
    PendingFrame {
        sequence,
        arrived: Instant::now(),
        socket_wait: Duration::ZERO,
        points: Vec::new(),
        packets: 1,
        gaps: 0,
        labels: None,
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

/// A sensor fed only by pushed frames is not silent while they come, and is once they stop.
#[test]
fn pushed_frames_keep_a_sensor_from_reading_silent() {
    use crate::sensor::Reception;
    use std::time::Duration;
    let s = SensorState::new(spec());
    let at = |secs: u64| Instant::now() + Duration::from_secs(secs);
    // Silent after 3 s (the default) with nothing received.
    assert_eq!(s.silence().reception(at(5)), Reception::Silent);
    s.count_pushed(at(5));
    assert_eq!(s.silence().reception(at(6)), Reception::Receiving);
    assert_eq!(s.silence().reception(at(10)), Reception::Silent);
}

/// With flags (`background=learn`) every track takes its matched detection's source
/// and static mark, and the zones stop counting a track once it is static.
#[test]
fn static_tracks_leave_their_zones_and_tracks_keep_their_source() {
    use crate::cluster::Source;
    use crate::zone::check::{Coverage, SensorCoverage, ZoneContext};
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("zones.yaml");
    std::fs::write(
        &path,
        "zones:\n  - name: lot\n    polygon: [[5, -5], [15, -5], [15, 5], [5, 5]]\n",
    )
    .unwrap();
    let context: crate::zone::ContextFn = Arc::new(|| ZoneContext {
        classes: vec!["Car".into()],
        sensors: vec![SensorCoverage {
            name: "s".into(),
            regions: vec![Coverage {
                label: "ahead".into(),
                polygon: vec![[0.0, -40.0], [40.0, -40.0], [40.0, 40.0], [0.0, 40.0]],
            }],
        }],
    });
    let zones = Arc::new(ZoneConfig::load(&path, context).unwrap());
    let tracker = TrackerConfig {
        min_hits: 1,
        ..TrackerConfig::default()
    };
    let s = SensorState::with_tracking(spec(), tracker, zones);
    let b = |x: f32, y: f32| crate::geometry::Box3d {
        x,
        y,
        z: -1.0,
        l: 4.0,
        w: 1.8,
        h: 1.5,
        yaw: 0.0,
    };
    let dets = [
        Detection3d::from_box3d("Car".into(), 0.9, &b(10.0, 0.0)),
        Detection3d::from_box3d("Car".into(), 0.5, &b(25.0, 10.0)),
    ];
    let flags = |parked: bool| {
        [
            Flags {
                source: Source::Network,
                is_static: parked,
            },
            Flags {
                source: Source::Cluster,
                is_static: false,
            },
        ]
    };
    let t0 = Instant::now();
    let occupancy = |t: &Tracked| t.zones[0].occupancy.get("Car").copied().unwrap_or(0);
    let first = s.track_flagged(&dets, Some(&flags(false)), t0);
    assert_eq!(first.tracks.len(), 2);
    let by_x = |t: &Tracked, x: f32| {
        t.tracks
            .iter()
            .find(|o| (o.object.box3d.x - x).abs() < 1.0)
            .cloned()
            .unwrap()
    };
    assert_eq!(by_x(&first, 10.0).source, Some(Source::Network));
    assert_eq!(by_x(&first, 25.0).source, Some(Source::Cluster));
    assert_eq!(by_x(&first, 10.0).is_static, Some(false));
    assert_eq!(occupancy(&first), 1);
    // The car in the lot turns static: still tracked, no longer counted.
    let later = s.track_flagged(&dets, Some(&flags(true)), t0 + Duration::from_millis(100));
    assert_eq!(later.tracks.len(), 2);
    assert_eq!(by_x(&later, 10.0).is_static, Some(true));
    assert_eq!(occupancy(&later), 0, "{:?}", later.zones);
    let exits = later.zones[0].counts.get("Car").map_or(0, |c| c.outward);
    assert_eq!(exits, 1, "{:?}", later.zones);
    // Without flags (`background=off`) tracks carry neither field.
    let plain = SensorState::new(spec());
    let t = plain.track(&dets, t0);
    assert!(
        t.tracks
            .iter()
            .all(|o| o.source.is_none() && o.is_static.is_none())
    );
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
    let rest: Vec<u64> = std::iter::from_fn(|| slow.try_recv().ok().map(|f| f.sequence)).collect();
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

/// With `background=learn` a track that has not moved since its birth for
/// `static_still_s` turns static, one that moves does not, and one that stood still from
/// its birth and then drives away is traffic again.
#[test]
fn tracks_that_never_move_turn_static_and_back_once_they_move() {
    use crate::cluster::Source;
    let spec: SensorSpec =
        "s=udp://127.0.0.1:1,type=vlp-16,background=learn,static_still_s=1,static_still_m=0.5"
            .parse()
            .unwrap();
    let s = SensorState::with_tracking(spec, TrackerConfig::default(), Arc::default());
    let car = |x: f32, y: f32| {
        let b = crate::geometry::Box3d {
            x,
            y,
            z: -1.0,
            l: 4.0,
            w: 1.8,
            h: 1.5,
            yaw: 0.0,
        };
        Detection3d::from_box3d("Car".into(), 0.9, &b)
    };
    let flags = [Flags {
        source: Source::Network,
        is_static: false,
    }; 2];
    let statics = |t: &Tracked| {
        let mut v: Vec<(bool, Option<bool>)> = t
            .tracks
            .iter()
            .map(|o| (o.object.box3d.x > 0.0, o.is_static))
            .collect();
        v.sort_by_key(|p| p.0);
        v
    };
    // 0.1 s apart: a sign post read as a car at x = 10, a car passing at 10 m/s at x < 0.
    for k in 0..30u32 {
        let t = f64::from(k) * 0.1;
        let jitter = if k % 2 == 0 { 0.05 } else { -0.05 };
        let dets = [car(10.0 + jitter, 3.0), car(-30.0 + k as f32, 0.0)];
        let out = s.track_at(&dets, Some(&flags), t);
        if k < 2 {
            continue;
        }
        let want_still = t >= 1.0 - 1e-9;
        assert_eq!(
            statics(&out),
            vec![(false, Some(false)), (true, Some(want_still))],
            "frame {k}"
        );
    }
    // The one that stood still drives away at 5 m/s: traffic again within 0.2 s.
    let mut back = None;
    for k in 30..40u32 {
        let t = f64::from(k) * 0.1;
        let x = 10.0 + 0.5 * (k - 29) as f32;
        let out = s.track_at(&[car(x, 3.0)], Some(&flags[..1]), t);
        if back.is_none() && out.tracks.iter().all(|o| o.is_static == Some(false)) {
            back = Some(k);
        }
    }
    assert!(matches!(back, Some(30..=32)), "{back:?}");
}

/// A foreground cluster's track is reported only once it has moved `cluster_move_m`:
/// one on a flickering lamp post never is, a walker's is from its first steps on.
#[test]
fn cluster_tracks_are_reported_once_they_move() {
    use crate::cluster::Source;
    let spec: SensorSpec = "s=udp://127.0.0.1:1,type=vlp-16,background=learn,cluster_move_m=0.5"
        .parse()
        .unwrap();
    let s = SensorState::with_tracking(spec, TrackerConfig::default(), Arc::default());
    let ped = |x: f32, y: f32| {
        let b = crate::geometry::Box3d {
            x,
            y,
            z: -1.0,
            l: 0.6,
            w: 0.5,
            h: 1.7,
            yaw: 0.0,
        };
        Detection3d::from_box3d("Pedestrian".into(), 0.5, &b)
    };
    let flags = [Flags {
        source: Source::Cluster,
        is_static: false,
    }; 2];
    let mut first_walker = None;
    for k in 0..40u32 {
        let t = f64::from(k) * 0.1;
        let jitter = if k % 2 == 0 { 0.1 } else { -0.1 };
        // A lamp post's flicker at (8, 4); a walker at 1.5 m/s from (-5, -3).
        let dets = [ped(8.0 + jitter, 4.0), ped(-5.0 + 0.15 * k as f32, -3.0)];
        let out = s.track_at(&dets, Some(&flags), t);
        assert!(
            out.tracks.iter().all(|o| o.object.box3d.x < 4.0),
            "the lamp post is reported at frame {k}: {:?}",
            out.tracks
        );
        if first_walker.is_none() && !out.tracks.is_empty() {
            first_walker = Some((k, out.tracks[0].track_id));
            assert_eq!(out.tracks[0].source, Some(Source::Cluster));
        }
    }
    // Confirmed at frame 2; 0.5 m from its birth (filtered) a few frames later.
    let (k, walker) = first_walker.expect("the walker is reported");
    assert!((3..=12).contains(&k), "{k}");
    // Both go: the walker's track ends as missed, the lamp post's, never reported, as
    // unconfirmed (a subscriber can tell it was never a track).
    use crate::track::TrackEndReason;
    let mut ended = Vec::new();
    for k in 40..80u32 {
        ended.extend(s.track_at(&[], Some(&flags), f64::from(k) * 0.1).ended);
    }
    assert_eq!(ended.len(), 2, "{ended:?}");
    for e in &ended {
        let want = if e.track_id == walker {
            TrackEndReason::Missed
        } else {
            TrackEndReason::Unconfirmed
        };
        assert_eq!(e.reason, want, "{e:?}");
    }
}

/// The network's pedestrian track that moves at 5 m/s is reported as a cyclist
/// (`speed_classes=all`, the default); with `speed_classes=cluster` only clusters' are.
/// A walker's stays a pedestrian either way.
#[test]
fn a_network_pedestrian_at_cycling_speed_is_reported_as_a_cyclist() {
    use crate::cluster::Source;
    let ped = |x: f32, y: f32| {
        let b = crate::geometry::Box3d {
            x,
            y,
            z: -1.0,
            l: 0.7,
            w: 0.6,
            h: 1.7,
            yaw: 0.0,
        };
        Detection3d::from_box3d("Pedestrian".into(), 0.8, &b)
    };
    let flags = [Flags {
        source: Source::Network,
        is_static: false,
    }; 2];
    let classes = |keys: &str| {
        let spec: SensorSpec = format!("s=udp://127.0.0.1:1,type=vlp-16,background=learn{keys}")
            .parse()
            .unwrap();
        let s = SensorState::with_tracking(spec, TrackerConfig::default(), Arc::default());
        let mut last = Vec::new();
        for k in 0..20u32 {
            let t = f64::from(k) * 0.1;
            // A rider at 5 m/s along y = 6; a walker at 1.4 m/s along y = -6.
            let dets = [
                ped(-20.0 + 0.5 * k as f32, 6.0),
                ped(3.0 + 0.14 * k as f32, -6.0),
            ];
            let out = s.track_at(&dets, Some(&flags), t);
            last = out
                .tracks
                .iter()
                .map(|o| (o.object.box3d.y > 0.0, o.object.class.clone()))
                .collect();
            last.sort();
        }
        last
    };
    let want = |rider: &str| vec![(false, "Pedestrian".to_string()), (true, rider.to_string())];
    assert_eq!(classes(""), want("Cyclist"));
    assert_eq!(classes(",speed_classes=cluster"), want("Pedestrian"));
}

#[test]
fn a_sensors_tracker_keys_replace_the_servers_settings() {
    let server = TrackerConfig::default();
    let plain = SensorState::with_tracking(spec(), server.clone(), Arc::default());
    assert_eq!(plain.tracker_config().min_hits, server.min_hits);
    assert_eq!(plain.tracker_config().max_misses, server.max_misses);
    let s: SensorSpec = "s=udp://127.0.0.1:1,type=vlp-16,track_min_hits=2,track_max_misses=5"
        .parse()
        .unwrap();
    let keyed = SensorState::with_tracking(s, server.clone(), Arc::default());
    assert_eq!(keyed.tracker_config().min_hits, 2);
    assert_eq!(keyed.tracker_config().max_misses, 5);
    assert!(plain.tracker_config().class_high_score.is_empty());
    let s: SensorSpec =
        "s=udp://127.0.0.1:1,type=vlp-16,track_high_score_car=0.4,track_high_score_cyclist=0.7"
            .parse()
            .unwrap();
    let per_class = SensorState::with_tracking(s, server, Arc::default()).tracker_config();
    let scores: Vec<f32> = ["Car", "Pedestrian", "Cyclist"]
        .iter()
        .map(|c| per_class.high_score_for(c))
        .collect();
    assert_eq!(scores, [0.4, 0.5, 0.7]);
    for (bad, needle) in [
        ("track_min_hits=0", "track_min_hits must be at least 1"),
        ("track_max_misses=0", "track_max_misses must be at least 1"),
        ("track_min_hits=two", "track_min_hits \"two\""),
        (
            "track_high_score_car=0",
            "track_high_score_car must be a score in (0, 1]",
        ),
        (
            "track_high_score_cyclist=1.5",
            "track_high_score_cyclist must be a score in (0, 1]",
        ),
        (
            "track_high_score_pedestrian=NaN",
            "track_high_score_pedestrian must be a score",
        ),
        (
            "track_high_score_car=high",
            "track_high_score_car \"high\" is not a score",
        ),
    ] {
        let e = format!("s=udp://127.0.0.1:1,type=vlp-16,{bad}")
            .parse::<SensorSpec>()
            .unwrap_err()
            .to_string();
        assert!(e.contains(needle), "{e}");
    }
}
