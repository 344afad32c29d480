//! Pasting on a hand-built scene: flat ground in rings like a spinning LiDAR's, a wall.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use super::*;
use crate::kitti::CameraFov;
use crate::train::data::View;
use crate::train::net::NetConfig;

const GROUND: f32 = -1.73;

fn meta() -> crate::model::ModelMeta {
    NetConfig::new(256, 512).meta(Default::default())
}

fn pt(x: f32, y: f32, z: f32) -> Point {
    Point { x, y, z, r: 0.3 }
}

/// Ground rings every 0.5 m out to 45 m (0.2° apart), and a wall 2 m high along
/// x = 25 m for |y| < 8 m.
fn scene() -> Vec<Point> {
    let mut pts = Vec::new();
    for ring in 4..90 {
        let r = ring as f32 * 0.5;
        for k in 0..1800 {
            let a = (k as f32 * 0.2).to_radians() - std::f32::consts::PI;
            pts.push(pt(r * a.cos(), r * a.sin(), GROUND));
        }
    }
    for i in 0..160 {
        for k in 0..20 {
            pts.push(pt(25.0, -8.0 + i as f32 * 0.1, GROUND + k as f32 * 0.1));
        }
    }
    pts
}

/// A car 15 m ahead: its box and points on its near faces.
fn car() -> DbObject {
    let b = Box3d {
        x: 15.0,
        y: 0.0,
        z: GROUND + 0.75,
        l: 4.0,
        w: 1.7,
        h: 1.5,
        yaw: 0.0,
    };
    let mut points = Vec::new();
    for i in 0..40 {
        for k in 0..15 {
            let z = GROUND + 0.1 + k as f32 * 0.09;
            // The rear face (towards the sensor) and the left side.
            points.push(pt(13.0, -0.85 + i as f32 * 0.0425, z));
            points.push(pt(13.0 + i as f32 * 0.1, 0.85, z));
        }
    }
    DbObject {
        class: 0,
        real: true,
        box3d: b,
        points,
    }
}

fn sample(points: Vec<Point>) -> Sample {
    Sample {
        id: "test".into(),
        points,
        boxes: Vec::new(),
        ignore: Vec::new(),
        dontcare_px: Vec::new(),
        fov: None,
        view: View::IDENTITY,
    }
}

fn db() -> GtDatabase {
    GtDatabase {
        by_class: vec![vec![car()], Vec::new(), Vec::new()],
    }
}

fn cfg() -> PasteConfig {
    PasteConfig::new()
        .with_enabled(true)
        .with_max_per_class(vec![6, 0, 0])
        .with_tries(20)
}

#[test]
fn pasted_objects_stand_free_on_the_ground_and_cast_shadows() {
    let m = meta();
    let (db, cfg) = (db(), cfg());
    let mut total = 0;
    for seed in 0..10 {
        let mut s = sample(scene());
        let before = s.points.len();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let n = db.paste(&mut s, &m, &cfg, &mut rng);
        total += n;
        assert_eq!(s.boxes.len(), n);
        for (k, b) in s.boxes.iter().enumerate() {
            let r = b.rect;
            assert!(m.bev.region.contains_xy(r.x, r.y), "{r:?}");
            // Same range from the sensor as in its own frame.
            assert!(
                ((r.x * r.x + r.y * r.y).sqrt() - 15.0).abs() < 1e-3,
                "{r:?}"
            );
            // Not through the wall, not on another pasted box.
            assert!(
                !(r.x - r.l > 20.0 && r.y.abs() < 9.0 && r.x < 30.0),
                "{r:?}"
            );
            for other in &s.boxes[k + 1..] {
                assert_eq!(intersection_area(&r, &other.rect), 0.0);
            }
            // Its points are there, above the ground.
            let inside = s
                .points
                .iter()
                .filter(|p| p.z > GROUND + 0.05 && r.contains(p.x, p.y, 0.1))
                .count();
            assert!(inside >= 15, "{inside} points in {r:?}");
        }
        if n > 0 {
            // Ground behind each object is gone: the scene lost more points than the
            // objects' hidden ground accounts for in front of them (none there).
            let ground = s.points.iter().filter(|p| p.z == GROUND).count();
            let ground_before = before - 160 * 20;
            assert!(
                ground < ground_before,
                "no shadow: {ground} of {ground_before}"
            );
        }
    }
    assert!(total >= 10, "only {total} pasted in 10 frames");
}

#[test]
fn a_paste_behind_the_wall_loses_its_hidden_points() {
    let m = meta();
    let mut db = db();
    // The same car 35 m ahead: straight behind the wall it is hidden.
    let mut far = car();
    far.box3d.x = 35.0;
    for p in &mut far.points {
        p.x += 20.0;
    }
    let mut s = sample(scene());
    assert!(
        try_place(&mut s, &m, &far, 0.0, &[], 15).is_none(),
        "pasted behind the wall"
    );
    assert_eq!(
        s.points.len(),
        scene().len(),
        "a refused paste changed the frame"
    );
    // Turned 60° it is in the open.
    assert!(try_place(&mut s, &m, &far, 60f32.to_radians(), &[], 15).is_some());
    db.by_class[0] = vec![far];
}

#[test]
fn pasting_is_seeded_and_stays_in_the_camera_view() {
    let m = meta();
    let (db, cfg) = (db(), cfg());
    let run = |seed| {
        let mut s = sample(scene());
        s.fov = Some(CameraFov::new(&crate::kitti::Calib::typical(), (1242, 375)));
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        db.paste(&mut s, &m, &cfg, &mut rng);
        s
    };
    let (a, b) = (run(3), run(3));
    assert_eq!(a.boxes, b.boxes);
    assert_eq!(a.points.len(), b.points.len());
    for seed in 0..10 {
        let s = run(seed);
        for g in &s.boxes {
            assert!(
                s.labelled_at(g.rect.x, g.rect.y),
                "{:?} outside the view",
                g.rect
            );
        }
    }
    // An empty database pastes nothing.
    let mut s = sample(scene());
    let empty = GtDatabase::default();
    assert_eq!(
        empty.paste(&mut s, &m, &cfg, &mut ChaCha8Rng::seed_from_u64(1)),
        0
    );
}
