//! KITTI object labels (`label_2/*.txt`): one object a line, 15 fields plus an
//! optional score, and the conversion between labels and LiDAR-frame boxes.

use super::{Calib, KittiError};
use crate::geometry::{Box3d, normalize_angle};
use std::f32::consts::FRAC_PI_2;
use std::path::Path;

/// `occluded` of a `DontCare` object, stored as `-1` in the file.
pub const OCCLUSION_UNSET: u8 = u8::MAX;

/// One KITTI object: the devkit's 15 fields and, for detections, a score.
///
/// `location` is the **bottom** centre of the box in the rectified camera frame
/// (x right, y down, z forward), `rotation_y` the yaw about the camera's y axis.
#[derive(Debug, Clone, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Label {
    /// Object type (`Car`, `Van`, `Pedestrian`, …, `DontCare`).
    pub kind: String,
    /// Fraction of the object outside the image, 0..1 (-1 for DontCare).
    pub truncated: f32,
    /// 0 fully visible, 1 partly, 2 largely occluded, 3 unknown;
    /// [`OCCLUSION_UNSET`] for the file's `-1`.
    pub occluded: u8,
    /// Observation angle, radians.
    pub alpha: f32,
    /// 2D box in image_2: left, top, right, bottom pixels.
    pub bbox: [f32; 4],
    /// Height, metres.
    pub h: f32,
    /// Width, metres.
    pub w: f32,
    /// Length, metres.
    pub l: f32,
    /// Bottom centre, rectified camera frame, metres.
    pub location: [f32; 3],
    /// Yaw about the camera y axis, radians.
    pub rotation_y: f32,
    /// Detection confidence (result files only).
    pub score: Option<f32>,
}

const FIELDS: [&str; 16] = [
    "type",
    "truncated",
    "occluded",
    "alpha",
    "bbox left",
    "bbox top",
    "bbox right",
    "bbox bottom",
    "height",
    "width",
    "length",
    "location x",
    "location y",
    "location z",
    "rotation_y",
    "score",
];

impl Label {
    /// Parses one label line (15 or 16 whitespace-separated fields). Errors name the
    /// field; they say `line 1` (use [`parse_labels`] for a file's line numbers, or
    /// [`Label::parse_line_at`]).
    pub fn parse_line(line: &str) -> Result<Label, KittiError> {
        Label::parse_line_at(line, 1)
    }

    /// Parses one label line, reporting errors at line number `line_no`.
    pub fn parse_line_at(line: &str, line_no: usize) -> Result<Label, KittiError> {
        let parts: Vec<&str> = line.split_whitespace().collect();
        if parts.len() != 15 && parts.len() != 16 {
            return Err(KittiError::Label {
                line: line_no,
                field: "line",
                reason: format!(
                    "has {} fields, expected 15 (or 16 with a score)",
                    parts.len()
                ),
            });
        }
        let num = |k: usize| -> Result<f32, KittiError> {
            parts[k]
                .parse::<f32>()
                .ok()
                .filter(|v| v.is_finite())
                .ok_or_else(|| KittiError::Label {
                    line: line_no,
                    field: FIELDS[k],
                    reason: format!("{:?} is not a finite number", parts[k]),
                })
        };
        let occluded = match parts[2].parse::<i32>() {
            Ok(-1) => OCCLUSION_UNSET,
            Ok(v @ 0..=3) => v as u8,
            _ => {
                return Err(KittiError::Label {
                    line: line_no,
                    field: FIELDS[2],
                    reason: format!("{:?} is not one of -1, 0, 1, 2, 3", parts[2]),
                });
            }
        };
        Ok(Label {
            kind: parts[0].to_string(),
            truncated: num(1)?,
            occluded,
            alpha: num(3)?,
            bbox: [num(4)?, num(5)?, num(6)?, num(7)?],
            h: num(8)?,
            w: num(9)?,
            l: num(10)?,
            location: [num(11)?, num(12)?, num(13)?],
            rotation_y: num(14)?,
            score: if parts.len() == 16 {
                Some(num(15)?)
            } else {
                None
            },
        })
    }

    /// True when the label has a 3D box: positive dimensions and a location that is
    /// not KITTI's `-1000` placeholder (`DontCare` lines of the object files have
    /// `-1 -1 -1 -1000 -1000 -1000`, those of the tracking files `-1000 -1000 -1000
    /// -10 -1 -1`).
    pub fn has_box(&self) -> bool {
        self.h > 0.0 && self.w > 0.0 && self.l > 0.0 && self.location.iter().all(|&v| v > -999.0)
    }

    /// The devkit's line format: every float with 2 decimals, `occluded` as an
    /// integer; the score, when present, with 4 decimals (2 would tie detections in
    /// the AP ranking). No trailing newline.
    pub fn to_line(&self) -> String {
        let occ = if self.occluded == OCCLUSION_UNSET {
            -1
        } else {
            self.occluded as i32
        };
        let [l, t, r, b] = self.bbox;
        let [x, y, z] = self.location;
        let mut s = format!(
            "{} {:.2} {} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2} {:.2}",
            self.kind,
            self.truncated,
            occ,
            self.alpha,
            l,
            t,
            r,
            b,
            self.h,
            self.w,
            self.l,
            x,
            y,
            z,
            self.rotation_y
        );
        if let Some(score) = self.score {
            s.push_str(&format!(" {score:.4}"));
        }
        s
    }
}

/// Parses a label file's text; blank lines are skipped (and still counted for the
/// line numbers in errors).
pub fn parse_labels(text: &str) -> Result<Vec<Label>, KittiError> {
    parse_lines(text, Label::parse_line_at)
}

/// Parses every non-blank line of a label file's text with `parse(line, line_no)`
/// (1-based line numbers, blank lines counted).
pub(super) fn parse_lines<T>(
    text: &str,
    parse: impl Fn(&str, usize) -> Result<T, KittiError>,
) -> Result<Vec<T>, KittiError> {
    text.lines()
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(n, l)| parse(l, n + 1))
        .collect()
}

/// Reads and parses a label file.
pub fn load_labels(path: &Path) -> Result<Vec<Label>, KittiError> {
    let text = super::read_text(path)?;
    parse_labels(&text).map_err(|e| e.in_file(path))
}

/// The 3-class mapping of the usual KITTI setup: Car and Van → `Car`,
/// Pedestrian, Person_sitting and Person (KITTI tracking's name of a sitting person)
/// → `Pedestrian`, Cyclist → `Cyclist`; anything else (Truck, Tram, Misc, DontCare)
/// → `None`.
pub fn class_map(kind: &str) -> Option<&'static str> {
    match kind {
        "Car" | "Van" => Some("Car"),
        "Pedestrian" | "Person_sitting" | "Person" => Some("Pedestrian"),
        "Cyclist" => Some("Cyclist"),
        _ => None,
    }
}

/// A label's box in the LiDAR frame: the bottom centre moved to the Velodyne frame,
/// centre z = bottom + h/2, yaw = −rotation_y − π/2 (normalised).
pub fn label_to_box(label: &Label, calib: &Calib) -> Box3d {
    let [x, y, z] = label.location.map(f64::from);
    let bottom = calib.rect_to_velo([x, y, z]);
    Box3d {
        x: bottom[0] as f32,
        y: bottom[1] as f32,
        z: bottom[2] as f32 + label.h / 2.0,
        l: label.l,
        w: label.w,
        h: label.h,
        yaw: normalize_angle(-label.rotation_y - FRAC_PI_2),
    }
}

/// The KITTI label of a LiDAR-frame box (the inverse of [`label_to_box`]), as a
/// detector writes it: `alpha = rotation_y − atan2(x, z)` of the location; the 2D box
/// is the image-space bounds of the 8 corners (cut at a 0.1 m near plane where the box
/// reaches behind the camera), clipped to `[0, width−1] × [0, height−1]`;
/// `truncated` is the fraction of that projected box outside the image (1 when none
/// of it is in front of the camera); `occluded` 0.
pub fn box_to_label(
    b: &Box3d,
    class: &str,
    score: Option<f32>,
    calib: &Calib,
    image_size: (u32, u32),
) -> Label {
    let bottom = calib.velo_to_rect([b.x as f64, b.y as f64, (b.z - b.h / 2.0) as f64]);
    let rotation_y = normalize_angle(-b.yaw - FRAC_PI_2);
    let alpha = normalize_angle(rotation_y - (bottom[0].atan2(bottom[2]) as f32));
    let (bbox, truncated) = image_box(b, calib, image_size);
    Label {
        kind: class.to_string(),
        truncated,
        occluded: 0,
        alpha,
        bbox,
        h: b.h,
        w: b.w,
        l: b.l,
        location: bottom.map(|v| v as f32),
        rotation_y,
        score,
    }
}

/// Depth of the near plane the box is cut at before projection, metres.
const NEAR: f64 = 0.1;

/// Clipped 2D box and truncation of a LiDAR box in image_2.
fn image_box(b: &Box3d, calib: &Calib, (width, height): (u32, u32)) -> ([f32; 4], f32) {
    let corners = b
        .corners()
        .map(|c| calib.velo_to_rect([c[0] as f64, c[1] as f64, c[2] as f64]));
    // Corners in front of the near plane, plus where the 12 edges cross it.
    let mut points: Vec<[f64; 3]> = corners.iter().copied().filter(|c| c[2] >= NEAR).collect();
    const EDGES: [(usize, usize); 12] = [
        (0, 1),
        (1, 2),
        (2, 3),
        (3, 0),
        (4, 5),
        (5, 6),
        (6, 7),
        (7, 4),
        (0, 4),
        (1, 5),
        (2, 6),
        (3, 7),
    ];
    for (i, j) in EDGES {
        let (p, q) = (corners[i], corners[j]);
        if (p[2] < NEAR) != (q[2] < NEAR) {
            let t = (NEAR - p[2]) / (q[2] - p[2]);
            points.push(std::array::from_fn(|k| p[k] + t * (q[k] - p[k])));
        }
    }
    let mut lo = [f64::INFINITY; 2];
    let mut hi = [f64::NEG_INFINITY; 2];
    for p in points {
        if let Some(px) = calib.project_rect_to_image(p) {
            for k in 0..2 {
                lo[k] = lo[k].min(px[k]);
                hi[k] = hi[k].max(px[k]);
            }
        }
    }
    if !(lo[0].is_finite() && lo[1].is_finite() && hi[0].is_finite() && hi[1].is_finite()) {
        return ([0.0; 4], 1.0);
    }
    let (wmax, hmax) = ((width.max(1) - 1) as f64, (height.max(1) - 1) as f64);
    let clipped = [
        lo[0].clamp(0.0, wmax),
        lo[1].clamp(0.0, hmax),
        hi[0].clamp(0.0, wmax),
        hi[1].clamp(0.0, hmax),
    ];
    let full = (hi[0] - lo[0]) * (hi[1] - lo[1]);
    let inside = (clipped[2] - clipped[0]) * (clipped[3] - clipped[1]);
    let truncated = if full > 0.0 {
        (1.0 - inside / full).clamp(0.0, 1.0)
    } else {
        // A box seen edge-on (zero area): out if its point is out.
        if clipped == [lo[0], lo[1], hi[0], hi[1]] {
            0.0
        } else {
            1.0
        }
    };
    (clipped.map(|v| v as f32), truncated as f32)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::kitti::tests::{TRAINING, frame_ids};

    fn labels(id: &str) -> Vec<Label> {
        load_labels(Path::new(&format!("{TRAINING}/label_2/{id}.txt"))).unwrap()
    }

    fn calib(id: &str) -> Calib {
        Calib::load(Path::new(&format!("{TRAINING}/calib/{id}.txt"))).unwrap()
    }

    fn image_size(id: &str) -> (u32, u32) {
        crate::kitti::png_size(Path::new(&format!("{TRAINING}/image_2/{id}.png"))).unwrap()
    }

    #[test]
    fn parses_all_real_label_files() {
        let (mut total, mut lines) = (0, 0);
        for id in frame_ids() {
            let ls = labels(&id);
            assert!(!ls.is_empty(), "{id}");
            total += ls.len();
            let text = std::fs::read_to_string(format!("{TRAINING}/label_2/{id}.txt")).unwrap();
            lines += text.lines().filter(|l| !l.trim().is_empty()).count();
            for l in &ls {
                assert!(l.score.is_none());
                if l.kind == "DontCare" {
                    assert_eq!(l.occluded, OCCLUSION_UNSET);
                    assert_eq!(l.location, [-1000.0; 3]);
                } else {
                    assert!(l.occluded <= 3 && l.h > 0.0 && l.location[2] > 0.0, "{l:?}");
                }
            }
        }
        // One object a line, in every frame there.
        assert_eq!(total, lines);
        let first6: usize = frame_ids()[..6].iter().map(|id| labels(id).len()).sum();
        assert_eq!(first6, 25, "frames 000000-000005");
        let first = &labels("000000")[0];
        assert_eq!(first.kind, "Pedestrian");
        assert_eq!(first.bbox, [712.40, 143.00, 810.73, 307.92]);
        assert_eq!((first.h, first.w, first.l), (1.89, 0.48, 1.20));
        assert_eq!(first.location, [1.84, 1.47, 8.41]);
        assert_eq!(first.rotation_y, 0.01);
    }

    #[test]
    fn lines_round_trip_through_the_devkit_format() {
        for id in frame_ids() {
            let text = std::fs::read_to_string(format!("{TRAINING}/label_2/{id}.txt")).unwrap();
            for (line, label) in text.lines().zip(labels(&id)) {
                let written = label.to_line();
                assert_eq!(Label::parse_line(&written).unwrap(), label, "{written}");
                // Non-DontCare lines are written exactly as stored.
                if label.kind != "DontCare" {
                    assert_eq!(written, line.trim());
                }
            }
        }
        let mut l = labels("000001")[0].clone();
        l.score = Some(0.87654);
        let line = l.to_line();
        assert!(line.ends_with(" 0.8765"), "{line}");
        assert_eq!(Label::parse_line(&line).unwrap().score, Some(0.8765));
        assert!(
            labels("000000")[0]
                .to_line()
                .starts_with("Pedestrian 0.00 0 -0.20 712.40"),
            "{}",
            labels("000000")[0].to_line()
        );
        let dc = Label::parse_line(
            "DontCare -1 -1 -10 503.89 169.71 590.61 190.13 -1 -1 -1 -1000 -1000 -1000 -10",
        )
        .unwrap();
        assert!(
            dc.to_line().starts_with("DontCare -1.00 -1 -10.00"),
            "{}",
            dc.to_line()
        );
    }

    #[test]
    fn parse_errors_name_field_and_line() {
        let text = "Car 0.00 0 1.85 387.63 181.54 423.81 203.12 1.67 1.87 3.69 -16.53 2.39 58.49 1.57\n\
                    \n\
                    Car 0.00 0 1.85 387.63 181.54 423.81 203.12 1.67 wide 3.69 -16.53 2.39 58.49 1.57\n";
        let err = parse_labels(text).unwrap_err().to_string();
        assert!(
            err.contains("line 3") && err.contains("width") && err.contains("\"wide\""),
            "{err}"
        );
        let err = Label::parse_line("Car 0 0 1").unwrap_err().to_string();
        assert!(err.contains("4 fields"), "{err}");
        let err = Label::parse_line(
            "Car 0.00 7 1.85 387.63 181.54 423.81 203.12 1.67 1.87 3.69 -16.53 2.39 58.49 1.57",
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("occluded"), "{err}");
        let err = Label::parse_line(
            "Car 0.00 0 1.85 387.63 181.54 423.81 203.12 1.67 1.87 3.69 -16.53 2.39 58.49 1.57 NaN",
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("score"), "{err}");
        let err = load_labels(Path::new("/nonexistent/label.txt"))
            .unwrap_err()
            .to_string();
        assert!(err.contains("/nonexistent/label.txt"), "{err}");
    }

    #[test]
    fn class_mapping() {
        assert_eq!(class_map("Car"), Some("Car"));
        assert_eq!(class_map("Van"), Some("Car"));
        assert_eq!(class_map("Person_sitting"), Some("Pedestrian"));
        assert_eq!(class_map("Pedestrian"), Some("Pedestrian"));
        assert_eq!(class_map("Cyclist"), Some("Cyclist"));
        for other in ["Truck", "Tram", "Misc", "DontCare", "car"] {
            assert_eq!(class_map(other), None);
        }
    }

    #[test]
    fn label_box_round_trip_on_real_labels() {
        let mut cars = 0;
        for id in frame_ids() {
            let c = calib(&id);
            let size = image_size(&id);
            for l in labels(&id).into_iter().filter(|l| l.kind != "DontCare") {
                let b = label_to_box(&l, &c);
                // In front of the sensor, centre half a height above the bottom.
                assert!(b.x > 0.0, "{l:?} -> {b:?}");
                let back = box_to_label(&b, &l.kind, None, &c, size);
                for k in 0..3 {
                    assert!(
                        (back.location[k] - l.location[k]).abs() < 1e-3,
                        "{l:?} / {back:?}"
                    );
                }
                assert_eq!((back.h, back.w, back.l), (l.h, l.w, l.l));
                let dy = normalize_angle(back.rotation_y - l.rotation_y).abs();
                assert!(dy < 1e-3, "{} vs {}", back.rotation_y, l.rotation_y);
                // (projected corners match the stored 2D box to < 1 px for the real cars)
                // The stored alpha follows the same formula (to the labels' 2 decimals);
                // for truncated objects near the image edge it is up to 0.03 off
                // (000011's car, truncation 0.98, 6.6 m away to the left).
                let da = normalize_angle(back.alpha - l.alpha).abs();
                let tol = if l.truncated > 0.0 { 0.04 } else { 0.02 };
                assert!(da < tol, "{id}: alpha {} vs {}", back.alpha, l.alpha);
                if l.kind == "Car" && l.truncated == 0.0 {
                    cars += 1;
                    for k in 0..4 {
                        assert!(
                            (back.bbox[k] - l.bbox[k]).abs() < 2.0,
                            "{id}: {:?} vs stored {:?}",
                            back.bbox,
                            l.bbox
                        );
                    }
                    assert!(back.truncated < 0.05, "{back:?}");
                }
            }
        }
        assert!(cars >= 5, "{cars}");
    }

    #[test]
    fn label_box_conventions() {
        let c = Calib::typical();
        // A car 20 m ahead, heading along the camera's +x (rotation_y 0): in the LiDAR
        // frame it points to the right (yaw −π/2).
        let l = Label::parse_line("Car 0.00 0 0.00 0 0 0 0 1.50 1.60 3.90 0.00 1.65 20.00 0.00")
            .unwrap();
        let b = label_to_box(&l, &c);
        assert!((b.yaw + FRAC_PI_2).abs() < 1e-6, "{b:?}");
        assert!((b.x - 20.3).abs() < 0.2 && b.y.abs() < 0.1, "{b:?}");
        // Camera y = 1.65 is about the road (1.73 m below the LiDAR, camera 0.08 m lower).
        assert!((b.z - (-1.73 + 0.75)).abs() < 0.1, "{b:?}");
        // rotation_y = −π/2 points along the camera's forward axis = LiDAR +x.
        let mut fwd = l.clone();
        fwd.rotation_y = -FRAC_PI_2;
        assert!(label_to_box(&fwd, &c).yaw.abs() < 1e-6);
    }

    #[test]
    fn box_behind_or_beside_the_camera() {
        let c = Calib::typical();
        let size = (1242, 375);
        let mut b = Box3d {
            x: -10.0,
            y: 0.0,
            z: -0.9,
            l: 3.9,
            w: 1.6,
            h: 1.5,
            yaw: 0.0,
        };
        let l = box_to_label(&b, "Car", Some(0.5), &c, size);
        assert_eq!(l.bbox, [0.0; 4]);
        assert_eq!(l.truncated, 1.0);
        assert_eq!(l.score, Some(0.5));
        // Far to the side: projected box entirely off-image.
        b.x = 5.0;
        b.y = 30.0;
        let l = box_to_label(&b, "Car", None, &c, size);
        assert!(l.truncated > 0.99, "{l:?}");
        // Straddling the camera plane: cut at the near plane, mostly outside.
        b.x = 0.5;
        b.y = 0.0;
        let l = box_to_label(&b, "Car", None, &c, size);
        assert!(
            l.truncated > 0.5 && l.bbox.iter().all(|v| v.is_finite()),
            "{l:?}"
        );
        // Straight ahead: inside, not truncated.
        b.x = 15.0;
        let l = box_to_label(&b, "Car", None, &c, size);
        assert!(
            l.truncated == 0.0 && l.bbox[0] > 400.0 && l.bbox[2] < 800.0,
            "{l:?}"
        );
    }
}
