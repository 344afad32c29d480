//! Pictures of detections: the BEV map the network sees, with rotated boxes, and the
//! camera image with projected 3D boxes.
//!
//! - [`render_bev`]: the map built by [`crate::bev::BevEncoder`] (so it is exactly the
//!   network input), channel 0 height → red, 1 intensity → green, 2 density → blue
//!   (brightened with a square root for the eye), forward up, left to the left. Boxes
//!   are outlines with a heading mark (centre to the middle of the front edge);
//!   detections solid and two pixels wide, ground truth dashed (solid on edges under
//!   24 px) and one pixel wide, both in the class colour ([`class_color`]: Car yellow,
//!   Pedestrian red, Cyclist blue). A faint 10 m grid and the sensor's position help
//!   reading distances.
//! - [`render_camera`]: a PNG camera image with each box's 8 corners projected through
//!   the calibration (edges clipped at 0.1 m in front of the camera) and its 12 edges
//!   drawn, plus a cross on the front face.
//! - [`encode_png`], [`render_detections_png`] (the `POST /v1/render` body) and
//!   [`render_frame_png`] (camera above BEV when an image is given).
//!
//! The raster primitives live in [`canvas`] (also used by [`crate::eval::plot`]).

pub mod canvas;
mod font;

pub use canvas::{ImageError, Rgb, RgbImage, Stroke, decode_png, encode_png};

use crate::bev::BevEncoder;
use crate::erpn::Detection3d;
use crate::geometry::Box3d;
use crate::kitti::{self, Calib, Label};
use crate::model::BevSpec;
use crate::pointcloud::Point;

/// Car.
pub const CAR: Rgb = [255, 255, 0];
/// Pedestrian.
pub const PEDESTRIAN: Rgb = [255, 40, 40];
/// Cyclist.
pub const CYCLIST: Rgb = [40, 140, 255];
/// Any other class.
pub const OTHER: Rgb = [200, 200, 200];

/// Largest grid [`render_bev`] draws (cells); larger specs give a 1 × 1 image.
pub const MAX_CELLS: usize = 1 << 26;

/// The colour of a class (KITTI names; Van counts as Car, Person_sitting as Pedestrian).
pub fn class_color(class: &str) -> Rgb {
    match kitti::class_map(class).unwrap_or(class) {
        c if c.eq_ignore_ascii_case("Car") => CAR,
        c if c.eq_ignore_ascii_case("Pedestrian") => PEDESTRIAN,
        c if c.eq_ignore_ascii_case("Cyclist") => CYCLIST,
        _ => OTHER,
    }
}

/// A ground-truth box with its class.
#[derive(Debug, Clone, PartialEq)]
pub struct GtBox {
    /// KITTI type as labelled (`Car`, `Van`, …).
    pub class: String,
    /// The box in the LiDAR frame.
    pub box3d: Box3d,
}

/// The ground-truth boxes of a label file in the LiDAR frame (DontCare left out).
pub fn gt_boxes(labels: &[Label], calib: &Calib) -> Vec<GtBox> {
    labels
        .iter()
        .filter(|l| !l.kind.eq_ignore_ascii_case("DontCare"))
        .map(|l| GtBox {
            class: l.kind.clone(),
            box3d: kitti::label_to_box(l, calib),
        })
        .collect()
}

/// Drawing options.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderOptions {
    /// Output pixels per BEV cell along each axis (1 = the grid's size).
    pub scale: u32,
    /// Write each detection's score next to it.
    pub scores: bool,
    /// Draw a faint 10 m grid (under the points) and mark the sensor.
    pub grid: bool,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            scale: 1,
            scores: true,
            grid: true,
        }
    }
}

/// The BEV map of `points` as an RGB image (see the module docs), `rows × cols`
/// times `scale`.
pub fn bev_image(points: &[Point], spec: &BevSpec, scale: u32) -> RgbImage {
    bev_canvas(points, spec, scale, false)
}

/// Grid line colour.
const GRID: Rgb = [48, 48, 48];
/// Grid spacing, metres.
const GRID_STEP: f32 = 10.0;

fn draw_grid(img: &mut RgbImage, spec: &BevSpec, scale: f32) {
    let r = spec.region;
    let stroke = Stroke::solid(GRID, 1);
    let mut x = (r.x_min / GRID_STEP).ceil() * GRID_STEP;
    while x <= r.x_max {
        let (_, v) = spec.to_pixel(x, 0.0);
        img.line([0.0, v * scale], [img.width as f32, v * scale], stroke);
        img.text(2, (v * scale) as i64 - 9, &format!("{x} m"), [90; 3], 1);
        x += GRID_STEP;
    }
    let mut y = (r.y_min / GRID_STEP).ceil() * GRID_STEP;
    while y <= r.y_max {
        let (u, _) = spec.to_pixel(0.0, y);
        img.line([u * scale, 0.0], [u * scale, img.height as f32], stroke);
        y += GRID_STEP;
    }
}

fn bev_canvas(points: &[Point], spec: &BevSpec, scale: u32, grid: bool) -> RgbImage {
    let cells = spec.rows.saturating_mul(spec.cols);
    let s = scale.max(1) as usize;
    if spec.rows == 0 || spec.cols == 0 || cells.saturating_mul(s * s) > MAX_CELLS {
        return RgbImage::new(1, 1, [0; 3]);
    }
    let mut enc = BevEncoder::new(spec);
    let mut tensor = enc.tensor(1);
    enc.encode(points, &mut tensor);
    let map = tensor.as_slice();
    let (rows, cols) = (spec.rows, spec.cols);
    let mut img = RgbImage::new((cols * s) as u32, (rows * s) as u32, [0; 3]);
    if grid {
        draw_grid(&mut img, spec, s as f32);
    }
    let to_u8 = |v: f32| (v.clamp(0.0, 1.0).sqrt() * 255.0).round() as u8;
    for r in 0..rows {
        for c in 0..cols {
            let i = r * cols + c;
            let px = [
                to_u8(map[i]),
                to_u8(map[cells + i]),
                to_u8(map[2 * cells + i]),
            ];
            if px == [0; 3] {
                continue;
            }
            for dy in 0..s {
                for dx in 0..s {
                    img.put((c * s + dx) as i64, (r * s + dy) as i64, px);
                }
            }
        }
    }
    img
}

/// Edges shorter than this (pixels) are drawn solid even with a dashed stroke, so small
/// boxes stay closed outlines.
const MIN_DASHED: f32 = 24.0;

/// Draws one edge, solid when it is too short to dash.
fn edge(img: &mut RgbImage, a: [f32; 2], b: [f32; 2], stroke: Stroke) {
    let len = (b[0] - a[0]).hypot(b[1] - a[1]);
    let stroke = if len < MIN_DASHED {
        Stroke {
            dash: None,
            ..stroke
        }
    } else {
        stroke
    };
    img.line(a, b, stroke);
}

/// Draws one box's BEV outline and heading mark.
fn draw_bev_box(img: &mut RgbImage, spec: &BevSpec, scale: f32, b: &Box3d, stroke: Stroke) {
    let px = |x: f32, y: f32| {
        let (u, v) = spec.to_pixel(x, y);
        [u * scale, v * scale]
    };
    let c = b.bev().corners();
    let pts = c.map(|p| px(p[0], p[1]));
    for i in 0..4 {
        edge(img, pts[i], pts[(i + 1) % 4], stroke);
    }
    let front = px((c[0][0] + c[1][0]) / 2.0, (c[0][1] + c[1][1]) / 2.0);
    img.line(
        px(b.x, b.y),
        front,
        Stroke {
            dash: None,
            ..stroke
        },
    );
}

/// The BEV map with detections (solid) and ground truth (dashed) drawn on it.
pub fn render_bev(
    points: &[Point],
    spec: &BevSpec,
    dets: &[Detection3d],
    gt: &[GtBox],
    opts: &RenderOptions,
) -> RgbImage {
    let mut img = bev_canvas(points, spec, opts.scale, opts.grid);
    if img.width == 1 && img.height == 1 {
        return img;
    }
    let scale = opts.scale.max(1) as f32;
    if opts.grid {
        // The sensor: a small white wedge pointing forward (up).
        let (u, v) = spec.to_pixel(0.0, 0.0);
        let (u, v) = (u * scale, v * scale);
        let tri = [[u, v - 8.0], [u - 5.0, v + 4.0], [u + 5.0, v + 4.0]];
        img.polygon(&tri, Stroke::solid([255; 3], 1));
    }
    for g in gt {
        let stroke = Stroke::dashed(class_color(&g.class), 1, 4, 3);
        draw_bev_box(&mut img, spec, scale, &g.box3d, stroke);
    }
    for d in dets {
        let b = d.box3d;
        let color = class_color(&d.class);
        draw_bev_box(&mut img, spec, scale, &b, Stroke::solid(color, 2));
        if opts.scores {
            let (u, v) = spec.to_pixel(b.x, b.y);
            let text = format!("{:.2}", d.score);
            img.text(
                (u * scale) as i64 + 6,
                (v * scale) as i64 - 4,
                &text,
                color,
                1,
            );
        }
    }
    img
}

/// Nearest a projected point may be in front of the camera, metres.
const NEAR: f64 = 0.1;

/// Projects the 12 edges of `b` (LiDAR frame) into the image and draws them.
fn draw_camera_box(img: &mut RgbImage, calib: &Calib, b: &Box3d, stroke: Stroke) {
    let rect = b
        .corners()
        .map(|p| calib.velo_to_rect([p[0] as f64, p[1] as f64, p[2] as f64]));
    let mut edges: Vec<(usize, usize)> = Vec::with_capacity(14);
    for i in 0..4 {
        edges.push((i, (i + 1) % 4));
        edges.push((i + 4, (i + 1) % 4 + 4));
        edges.push((i, i + 4));
    }
    // Front face (corners 0, 1 are front-right and front-left): a cross.
    edges.push((0, 5));
    edges.push((1, 4));
    for (a, b) in edges {
        let (mut p, mut q) = (rect[a], rect[b]);
        if p[2] < NEAR && q[2] < NEAR {
            continue;
        }
        if p[2] < NEAR || q[2] < NEAR {
            let t = (NEAR - p[2]) / (q[2] - p[2]);
            let cut = [p[0] + (q[0] - p[0]) * t, p[1] + (q[1] - p[1]) * t, NEAR];
            if p[2] < NEAR {
                p = cut;
            } else {
                q = cut;
            }
        }
        if let (Some(u), Some(v)) = (
            calib.project_rect_to_image(p),
            calib.project_rect_to_image(q),
        ) {
            edge(
                img,
                [u[0] as f32, u[1] as f32],
                [v[0] as f32, v[1] as f32],
                stroke,
            );
        }
    }
}

/// The camera image (PNG bytes) with the boxes' projected edges: detections solid,
/// ground truth dashed.
pub fn render_camera(
    image_png: &[u8],
    calib: &Calib,
    dets: &[Detection3d],
    gt: &[GtBox],
) -> Result<RgbImage, ImageError> {
    let mut img = decode_png(image_png)?;
    for g in gt {
        let stroke = Stroke::dashed(class_color(&g.class), 1, 5, 3);
        draw_camera_box(&mut img, calib, &g.box3d, stroke);
    }
    for d in dets {
        draw_camera_box(
            &mut img,
            calib,
            &d.box3d,
            Stroke::solid(class_color(&d.class), 2),
        );
    }
    Ok(img)
}

/// Stacks images top to bottom, centred, on black.
pub fn stack_vertical(images: &[&RgbImage]) -> RgbImage {
    let w = images.iter().map(|i| i.width).max().unwrap_or(1).max(1);
    let h = images.iter().map(|i| i.height).sum::<u32>().max(1);
    let mut out = RgbImage::new(w, h, [0; 3]);
    let mut y = 0i64;
    for i in images {
        out.blit(i, (w - i.width) as i64 / 2, y);
        y += i.height as i64;
    }
    out
}

/// PNG of the BEV map with `dets` drawn (the `POST /v1/render` response body).
pub fn render_detections_png(points: &[Point], spec: &BevSpec, dets: &[Detection3d]) -> Vec<u8> {
    encode_png(&render_bev(
        points,
        spec,
        dets,
        &[],
        &RenderOptions::default(),
    ))
}

/// PNG of one frame: the BEV map with detections and ground truth, and, when a camera
/// image (PNG bytes) and its calibration are given, the camera view above it.
pub fn render_frame_png(
    points: &[Point],
    spec: &BevSpec,
    dets: &[Detection3d],
    gt: &[GtBox],
    camera: Option<(&[u8], &Calib)>,
    opts: &RenderOptions,
) -> Result<Vec<u8>, ImageError> {
    let bev = render_bev(points, spec, dets, gt, opts);
    let img = match camera {
        Some((png, calib)) => {
            let cam = render_camera(png, calib, dets, gt)?;
            stack_vertical(&[&cam, &bev])
        }
        None => bev,
    };
    canvas::try_encode_png(&img)
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::path::PathBuf;

    fn kitti_dir() -> PathBuf {
        PathBuf::from(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../shared/data/kitti/training"
        ))
    }

    fn frame(id: &str) -> (Vec<Point>, Vec<Label>, Calib, Vec<u8>) {
        let d = kitti_dir();
        let points = crate::pointcloud::read_bin(d.join(format!("velodyne/{id}.bin"))).unwrap();
        let text = std::fs::read_to_string(d.join(format!("label_2/{id}.txt"))).unwrap();
        let labels = kitti::parse_labels(&text).unwrap();
        let calib = Calib::load(&d.join(format!("calib/{id}.txt"))).unwrap();
        let image = std::fs::read(d.join(format!("image_2/{id}.png"))).unwrap();
        (points, labels, calib, image)
    }

    #[test]
    fn real_frame_shows_its_car_in_yellow() {
        // Frame 000003: one car 13 m ahead, slightly left of the sensor.
        let (points, labels, calib, image) = frame("000003");
        let spec = crate::bev::thesis_spec();
        let gt = gt_boxes(&labels, &calib);
        assert_eq!(gt.len(), 1);
        let opts = RenderOptions::default();
        let png =
            render_frame_png(&points, &spec, &[], &gt, Some((&image, &calib)), &opts).unwrap();
        let img = decode_png(&png).unwrap();
        let cam = decode_png(&image).unwrap();
        assert_eq!(img.width, cam.width.max(spec.cols as u32));
        assert_eq!(img.height, cam.height + spec.rows as u32);

        // BEV part: yellow pixels around the car's cell, none far from it.
        let b = gt[0].box3d;
        let (u, v) = spec.to_pixel(b.x, b.y);
        let (ox, oy) = ((img.width - spec.cols as u32) / 2, cam.height);
        let (cx, cy) = (ox + u as u32, oy + v as u32);
        let near = img.count_color(CAR, cx - 40, cy - 40, cx + 40, cy + 40);
        assert!(near > 20, "{near} yellow pixels near the car");
        let all = img.count_color(CAR, ox, oy, img.width, img.height);
        assert_eq!(all, near, "yellow only around the car");

        // Camera part: the projected edges land on the car's 2D box.
        let [l, t, r, btm] = labels[0].bbox.map(|v| v as u32);
        let on_box = img.count_color(
            CAR,
            l.saturating_sub(3),
            t.saturating_sub(3),
            r + 3,
            btm + 3,
        );
        assert!(on_box > 100, "{on_box} yellow pixels on the car's 2D box");
        assert_eq!(img.count_color(CAR, 0, 0, img.width, cam.height), on_box);
    }

    #[test]
    fn bev_image_is_the_encoder_map_and_detections_are_drawn() {
        let (points, ..) = frame("000000");
        let spec = crate::bev::thesis_spec();
        let plain = bev_image(&points, &spec, 1);
        assert_eq!(
            (plain.width, plain.height),
            (spec.cols as u32, spec.rows as u32)
        );
        let lit = plain.data.chunks(3).filter(|p| p != &[0, 0, 0]).count();
        assert!(lit > 10_000, "{lit} cells with points");
        let det = Detection3d {
            class: "Cyclist".into(),
            score: 0.87,
            box3d: crate::geometry::Box3d {
                x: 20.0,
                y: 5.0,
                z: -0.9,
                l: 1.8,
                w: 0.6,
                h: 1.7,
                yaw: 0.5,
            },
        };
        let png = render_detections_png(&points, &spec, std::slice::from_ref(&det));
        let img = decode_png(&png).unwrap();
        assert_eq!((img.width, img.height), (plain.width, plain.height));
        let (u, v) = spec.to_pixel(20.0, 5.0);
        let n = img.count_color(
            CYCLIST,
            u as u32 - 30,
            v as u32 - 30,
            u as u32 + 30,
            v as u32 + 30,
        );
        assert!(n > 30, "{n}");
        // The heading mark: the front edge's midpoint lies along +yaw from the centre.
        let (fu, fv) = spec.to_pixel(20.0 + 0.85 * 0.5f32.cos(), 5.0 + 0.85 * 0.5f32.sin());
        assert!(
            img.count_color(
                CYCLIST,
                fu as u32 - 1,
                fv as u32 - 1,
                fu as u32 + 2,
                fv as u32 + 2
            ) > 0
        );
        // A bad grid gives a tiny image, not a panic.
        let mut bad = spec.clone();
        bad.rows = 0;
        assert_eq!(bev_image(&points, &bad, 1).width, 1);
    }

    #[test]
    fn camera_render_rejects_a_bad_png() {
        let calib = Calib::load(&kitti_dir().join("calib/000000.txt")).unwrap();
        assert!(render_camera(b"nope", &calib, &[], &[]).is_err());
    }
}
