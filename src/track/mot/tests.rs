//! Hand-made tiny sequences whose metrics are worked out by hand in the comments.

use super::*;

fn obj(id: u64, class: &str, x: f32, y: f32) -> MotObject {
    MotObject {
        id,
        class: class.to_string(),
        x,
        y,
    }
}

fn car(id: u64, x: f32, y: f32) -> MotObject {
    obj(id, "Car", x, y)
}

fn everywhere(_: f32, _: f32) -> bool {
    true
}

fn eval(frames: &[MotFrame]) -> MotCounts {
    let all = evaluate_sequence(frames, &MotConfig::default(), &everywhere).unwrap();
    let mut c = MotCounts::default();
    for v in all.values() {
        c.add(v);
    }
    c
}

fn close(a: Option<f64>, b: f64) -> bool {
    a.is_some_and(|a| (a - b).abs() < 1e-6)
}

/// A car driving along x at 1 m a frame, frames `0..n`.
fn drive(n: usize, hyp_id: impl Fn(usize) -> Option<u64>, dy: f32) -> Vec<MotFrame> {
    (0..n)
        .map(|k| MotFrame {
            gt: vec![car(1, k as f32, 0.0)],
            hyp: hyp_id(k)
                .map(|h| car(h, k as f32, dy))
                .into_iter()
                .collect(),
            ignore: vec![],
        })
        .collect()
}

#[test]
fn a_perfect_tracker_scores_one() {
    let frames: Vec<MotFrame> = (0..5)
        .map(|k| MotFrame {
            gt: vec![
                car(1, k as f32, 0.0),
                obj(2, "Pedestrian", 3.0, k as f32 * 0.1),
            ],
            hyp: vec![
                car(10, k as f32, 0.0),
                obj(20, "Pedestrian", 3.0, k as f32 * 0.1),
            ],
            ignore: vec![],
        })
        .collect();
    let c = eval(&frames);
    assert_eq!(
        (c.gt, c.matches, c.false_positives, c.misses),
        (10, 10, 0, 0)
    );
    assert_eq!((c.id_switches, c.fragmentations), (0, 0));
    assert!(close(c.mota(), 1.0) && close(c.idf1(), 1.0) && close(c.motp_m(), 0.0));
    assert_eq!(
        (c.gt_tracks, c.hyp_tracks, c.mostly_tracked, c.mostly_lost),
        (2, 2, 2, 0)
    );
}

#[test]
fn one_id_switch() {
    // Hypothesis 7 follows the car for 3 frames, then hypothesis 8 for 3.
    let c = eval(&drive(6, |k| Some(if k < 3 { 7 } else { 8 }), 0.5));
    assert_eq!((c.matches, c.id_switches, c.fragmentations), (6, 1, 0));
    // MOTA = 1 − 1/6; MOTP 0.5 m.
    assert!(close(c.mota(), 5.0 / 6.0), "{:?}", c.mota());
    assert!(close(c.motp_m(), 0.5));
    // IDF1: the car ↔ 7 (3 shared frames); IDFN 3, IDFP 3 → 6 / 12.
    assert_eq!((c.idtp, c.idfn, c.idfp), (3, 3, 3));
    assert!(close(c.idf1(), 0.5) && close(c.idp(), 0.5) && close(c.idr(), 0.5));
    assert_eq!(c.mostly_tracked, 1);
}

#[test]
fn one_false_positive_and_ignored_ones() {
    let mut frames = drive(4, |_| Some(3), 0.0);
    // A phantom far away in frame 2: a false positive.
    frames[2].hyp.push(car(9, 30.0, 10.0));
    // One on a DontCare place and one outside the scored area: not counted.
    frames[1].hyp.push(car(11, 20.0, 5.0));
    frames[1].ignore.push([20.5, 5.5]);
    frames[3].hyp.push(car(12, -50.0, 0.0));
    let area = |x: f32, _: f32| x > -10.0;
    let all = evaluate_sequence(&frames, &MotConfig::default(), &area).unwrap();
    let c = all["Car"];
    assert_eq!(
        (c.matches, c.false_positives, c.misses, c.id_switches),
        (4, 1, 0, 0)
    );
    assert!(close(c.mota(), 0.75));
    // IDTP 4, IDFP 1 (the phantom), IDFN 0: IDF1 = 8/9, IDP 4/5, IDR 1.
    assert_eq!((c.idtp, c.idfp, c.idfn), (4, 1, 0));
    assert!(close(c.idf1(), 8.0 / 9.0) && close(c.idp(), 0.8) && close(c.idr(), 1.0));
    assert_eq!(c.hyp_tracks, 2);
}

#[test]
fn a_fragmentation() {
    // Tracked in frames 0-2, lost in 3-4, tracked again by the same id in 5-6.
    let c = eval(&drive(7, |k| (!(3..5).contains(&k)).then_some(4), 0.0));
    assert_eq!(
        (c.matches, c.misses, c.id_switches, c.fragmentations),
        (5, 2, 0, 1)
    );
    assert!(close(c.mota(), 5.0 / 7.0));
    assert!(close(c.idf1(), 10.0 / 12.0));
    // 5/7 matched: partly tracked.
    assert_eq!(
        (c.mostly_tracked, c.partly_tracked, c.mostly_lost),
        (0, 1, 0)
    );
    // Resumed by another id: a fragmentation and a switch.
    let c = eval(&drive(
        7,
        |k| (!(3..5).contains(&k)).then_some(if k < 3 { 4 } else { 5 }),
        0.0,
    ));
    assert_eq!((c.id_switches, c.fragmentations), (1, 1));
    // Never tracked until frame 5: no fragmentation; 2/7 matched.
    let c = eval(&drive(7, |k| (k >= 5).then_some(4), 0.0));
    assert_eq!((c.fragmentations, c.misses), (0, 5));
}

#[test]
fn a_current_match_is_kept_over_a_closer_newcomer() {
    let frames = vec![
        MotFrame {
            gt: vec![car(1, 0.0, 0.0)],
            hyp: vec![car(5, 0.5, 0.0)],
            ignore: vec![],
        },
        MotFrame {
            gt: vec![car(1, 0.0, 0.0)],
            hyp: vec![car(5, 0.9, 0.0), car(6, 0.1, 0.0)],
            ignore: vec![],
        },
    ];
    let c = eval(&frames);
    // The optimal assignment alone would take 6 and count a switch.
    assert_eq!((c.matches, c.id_switches, c.false_positives), (2, 0, 1));
    assert!(close(c.motp_m(), 0.7));
}

#[test]
fn thresholds_are_per_class_and_classes_do_not_mix() {
    let frames = vec![MotFrame {
        gt: vec![car(1, 0.0, 0.0), obj(2, "Pedestrian", 10.0, 0.0)],
        hyp: vec![
            car(5, 1.5, 0.0),
            obj(6, "Pedestrian", 11.5, 0.0),
            obj(7, "Cyclist", 0.0, 0.0),
        ],
        ignore: vec![],
    }];
    let all = evaluate_sequence(&frames, &MotConfig::default(), &everywhere).unwrap();
    assert_eq!(all["Car"].matches, 1);
    assert_eq!(
        (all["Pedestrian"].matches, all["Pedestrian"].misses),
        (0, 1)
    );
    assert_eq!(all["Pedestrian"].false_positives, 1);
    assert_eq!((all["Cyclist"].false_positives, all["Cyclist"].gt), (1, 0));
    assert_eq!(all["Cyclist"].mota(), None);
    assert_eq!(all["Pedestrian"].mostly_lost, 1);
}

#[test]
fn bad_input_is_an_error() {
    let mut frames = drive(2, |_| Some(1), 0.0);
    frames[1].hyp.push(car(1, 5.0, 5.0));
    let e = evaluate_sequence(&frames, &MotConfig::default(), &everywhere).unwrap_err();
    assert!(
        matches!(
            e,
            MotError::DuplicateId {
                frame: 1,
                id: 1,
                ..
            }
        ),
        "{e}"
    );
    frames[1].hyp.pop();
    frames[0].gt[0].x = f32::NAN;
    assert!(matches!(
        evaluate_sequence(&frames, &MotConfig::default(), &everywhere),
        Err(MotError::NonFinite { .. })
    ));
    let cfg = MotConfig {
        vru_m: 0.0,
        ..MotConfig::default()
    };
    assert!(MotEvaluator::new(cfg).is_err());
}

#[test]
fn the_evaluator_sums_sequences_and_tables_print() {
    let mut ev = MotEvaluator::new(MotConfig::default()).unwrap();
    ev.add_sequence(
        &drive(6, |k| Some(if k < 3 { 7 } else { 8 }), 0.0),
        &everywhere,
    )
    .unwrap();
    ev.add_sequence(&drive(4, |_| Some(7), 0.0), &everywhere)
        .unwrap();
    let all = ev.overall();
    assert_eq!((all.gt, all.id_switches, all.gt_tracks), (10, 1, 2));
    // Identities do not carry across sequences: IDTP 3 + 4.
    assert_eq!(all.idtp, 7);
    assert_eq!(ev.size(), (2, 10));
    let table = markdown_table(&[("Car".to_string(), all)]);
    assert!(table.contains("| Car | 90.0 | 0.000 | 70.0 |"), "{table}");
}

#[test]
fn tracking_labels_become_ground_truth_and_ignored_places() {
    let text = "\
0 3 Van 0 0 -1.5 500 150 600 250 2.2 1.9 5.1 1.0 1.6 20.0 -1.57
0 4 Pedestrian 0 0 0 600 150 620 250 1.7 0.6 0.8 -2.0 1.6 10.0 0
0 -1 DontCare -1 -1 -10 10 10 20 20 1.5 1.6 3.9 3.0 1.6 30.0 0
0 -1 DontCare -1 -1 -10 10 10 20 20 -1 -1 -1 -1000 -1000 -1000 -10
0 -1 DontCare -1 -1 -10 10 10 20 20 -1000 -1000 -1000 -10 -1 -1 -1
0 5 Tram 0 0 0 10 10 20 20 3 2.5 15 5.0 1.6 40.0 0
";
    let labels = kitti::parse_tracking_labels(text).unwrap();
    let classes = vec!["Car".to_string(), "Cyclist".to_string()];
    let f = MotFrame::from_tracking_labels(&labels, &Calib::typical(), &classes);
    // The van counts as a car; the pedestrian (not evaluated), the 3D DontCare and
    // the tram are ignored places; the DontCare lines without a 3D box (the object
    // files' and the tracking files' placeholders) are dropped.
    assert_eq!(f.gt.len(), 1);
    assert_eq!((f.gt[0].id, f.gt[0].class.as_str()), (3, "Car"));
    assert!((f.gt[0].x - 20.0).abs() < 1.0, "{:?}", f.gt[0]);
    assert_eq!(f.ignore.len(), 3);
}

#[test]
fn recall_splits_by_range_band_and_by_parked_or_moving() {
    // Car 1 is parked 5 m from the sensor (band 0–10 m) and found in 2 of its 4 frames;
    // car 2 drives from x = 18 to x = 33 at 5 m a frame (bands 10–20, 20–30, 20–30,
    // 30 m+) and is found in every frame; a pedestrian at 12 m is never found.
    let frames: Vec<MotFrame> = (0..4)
        .map(|k| {
            let x2 = 18.0 + 5.0 * k as f32;
            let mut hyp = vec![car(20, x2 + 0.3, 0.0)];
            if k % 2 == 0 {
                hyp.push(car(10, 3.0, 4.2));
            }
            MotFrame {
                gt: vec![
                    car(1, 3.0, 4.0),
                    car(2, x2, 0.0),
                    obj(3, "Pedestrian", 0.0, 12.0),
                ],
                hyp,
                ignore: vec![],
            }
        })
        .collect();
    let c = eval(&frames);
    let b = c.breakdown;
    let t = |gt, matches| Tally { gt, matches };
    assert_eq!(b.range, [t(4, 2), t(5, 1), t(2, 2), t(1, 1)]);
    // Car 1 and the pedestrian never move: parked.
    assert_eq!(b.parked, t(8, 2));
    assert_eq!(b.moving, t(4, 4));
    assert_eq!(b.parked.gt + b.moving.gt, c.gt);
    assert_eq!(b.parked.matches + b.moving.matches, c.matches);
    assert!(close(b.parked.recall(), 0.25));
    assert_eq!(Tally::default().recall(), None);
    // Band edges belong to the band above; sums over classes add up.
    assert_eq!(range_band(9.99), 0);
    assert_eq!(range_band(10.0), 1);
    assert_eq!(range_band(30.0), 3);
    assert_eq!(range_band(400.0), 3);
    let md = markdown_breakdown(&[("Car".to_string(), b)]);
    assert!(
        md.contains("| Car | 0.500 (2 / 4) | 0.200 (1 / 5) |"),
        "{md}"
    );
}
