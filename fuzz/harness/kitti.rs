//! `kitti_label` and `kitti_calib`: the KITTI label and calibration file round trips.

use complex_yolo::kitti::{self, Calib, Label};

fn close_f32(a: f32, b: f32, abs: f32) -> bool {
    (a - b).abs() <= abs + a.abs() * 1.2e-7
}

fn label_values(l: &Label) -> Vec<f32> {
    let mut v = vec![l.truncated, l.alpha];
    v.extend(l.bbox);
    v.extend([l.h, l.w, l.l]);
    v.extend(l.location);
    v.push(l.rotation_y);
    v
}

/// `kitti::parse_labels` on the input as (lossy) UTF-8. A parsed file written back
/// with `Label::to_line` parses to the same labels up to the 2-decimal rounding (4 for the
/// score), and after that one rounding the round trip is exact.
pub fn kitti_label(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    let Ok(labels) = kitti::parse_labels(&text) else {
        return;
    };
    let written: String = labels.iter().map(|l| l.to_line() + "\n").collect();
    let again = kitti::parse_labels(&written)
        .unwrap_or_else(|e| panic!("to_line output does not parse: {e}\n{written}"));
    assert_eq!(again.len(), labels.len());
    for (a, b) in labels.iter().zip(&again) {
        assert_eq!(a.kind, b.kind);
        assert_eq!(a.occluded, b.occluded);
        for (x, y) in label_values(a).into_iter().zip(label_values(b)) {
            assert!(
                close_f32(x, y, 0.005),
                "{x} came back as {y}: {}",
                a.to_line()
            );
        }
        match (a.score, b.score) {
            (None, None) => {}
            (Some(x), Some(y)) => assert!(close_f32(x, y, 0.00005), "score {x} came back {y}"),
            _ => panic!("score lost or invented: {a:?} vs {b:?}"),
        }
        // Nothing in the library may panic on any parsed label.
        let _ = kitti::label_to_box(a, &Calib::typical());
        let _ = kitti::class_map(&a.kind);
    }
    let rewritten: String = again.iter().map(|l| l.to_line() + "\n").collect();
    let third = kitti::parse_labels(&rewritten).expect("second round trip parses");
    assert_eq!(
        third, again,
        "the round trip is not stable after one rounding"
    );
}

fn calib_values(c: &Calib) -> Vec<f64> {
    let mut v = c.p2.as_flattened().to_vec();
    v.extend(c.r0_rect.as_flattened());
    v.extend(c.tr_velo_to_cam.as_flattened());
    v
}

/// `Calib::parse` on the input as (lossy) UTF-8; `to_kitti_string` parses back to the
/// same matrices up to `%.12e` rounding, and exactly after that one rounding.
pub fn kitti_calib(data: &[u8]) {
    let text = String::from_utf8_lossy(data);
    let Ok(calib) = Calib::parse(&text) else {
        return;
    };
    let written = calib.to_kitti_string();
    let again = Calib::parse(&written)
        .unwrap_or_else(|e| panic!("to_kitti_string output does not parse: {e}\n{written}"));
    for (x, y) in calib_values(&calib).into_iter().zip(calib_values(&again)) {
        assert!(
            (x - y).abs() <= x.abs() * 1e-12 + 1e-320,
            "{x:e} came back as {y:e}"
        );
    }
    let third = Calib::parse(&again.to_kitti_string()).expect("second round trip parses");
    assert_eq!(
        third, again,
        "the round trip is not stable after one rounding"
    );
    // The transforms must not panic on any parsed calibration.
    let p = [1.0, 2.0, 3.0];
    let _ = calib.velo_to_rect(p);
    let _ = calib.rect_to_velo(p);
    let _ = calib.project_velo_to_image(p);
}
