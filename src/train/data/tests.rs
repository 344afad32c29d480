//! Data tests on the real KITTI frames in `../shared/data/kitti`.

use std::sync::Arc;

use rand::SeedableRng;

use super::*;
use crate::erpn::{self, HeadView};
use crate::geometry::iou_bev;
use crate::model::BOX_FIELDS;
use crate::train::net::NetConfig;

const KITTI: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/kitti");

/// Velodyne frames in the real training folder (whatever it holds).
fn real_frames() -> usize {
    std::fs::read_dir(format!("{KITTI}/training/velodyne"))
        .unwrap()
        .filter(|e| {
            e.as_ref()
                .unwrap()
                .path()
                .extension()
                .is_some_and(|x| x == "bin")
        })
        .count()
}

fn meta() -> ModelMeta {
    NetConfig::new(256, 512).meta(Default::default())
}

#[test]
fn class_mapping_follows_kitti_and_model_names() {
    let m = meta();
    assert_eq!(class_index(&m, "Car"), Some(0));
    assert_eq!(class_index(&m, "Van"), Some(0));
    assert_eq!(class_index(&m, "Person_sitting"), Some(1));
    assert_eq!(class_index(&m, "Cyclist"), Some(2));
    assert_eq!(class_index(&m, "DontCare"), None);
    assert_eq!(class_index(&m, "Tram"), None);
}

#[test]
fn reads_real_frames_with_boxes_in_the_lidar_frame() {
    let m = meta();
    let src = FrameSource::open(Path::new(KITTI), None, &m).unwrap();
    assert_eq!(src.len(), real_frames());
    assert_eq!(
        src.fov(),
        FovMode::Camera,
        "real data is labelled in the camera's view"
    );
    let s = src.load(0).unwrap();
    assert_eq!(s.id, "000000");
    assert!(s.points.len() > 50_000);
    // 000000 has one pedestrian, 8.4 m ahead of the camera, ~0.3 m ahead of the LiDAR extra.
    assert_eq!(s.boxes.len(), 1);
    let b = s.boxes[0];
    assert_eq!(b.class, 1);
    assert!(
        (b.rect.x - 8.7).abs() < 0.5 && b.rect.y.abs() < 2.5,
        "{b:?}"
    );
    assert!(matches!(
        FrameSource::open(Path::new(KITTI), Some("nope"), &m),
        Err(DataError::Open { .. })
    ));
}

/// Head outputs that predict exactly the targets of `t`, item `item`.
fn perfect_head(t: &HeadBatch, item: usize) -> Vec<f32> {
    let f = BOX_FIELDS + t.classes;
    let mut out = vec![0.0f32; t.anchors * f * t.h * t.w];
    let logit = |p: f32| {
        let p = p.clamp(1e-6, 1.0 - 1e-6);
        (p / (1.0 - p)).ln()
    };
    for a in 0..t.anchors {
        for i in 0..t.h {
            for j in 0..t.w {
                let at = |k: usize| ((a * f + k) * t.h + i) * t.w + j;
                let cell = t.cell(item, a, i, j);
                if t.obj[cell] == 0.0 {
                    out[at(6)] = -20.0;
                    continue;
                }
                for k in 0..6 {
                    let v = t.boxes[t.field(item, a, k, i, j, 6)];
                    out[at(k)] = if k < 2 { logit(v) } else { v };
                }
                out[at(6)] = 20.0;
                for k in 0..t.classes {
                    let on = t.class_onehot[t.field(item, a, k, i, j, t.classes)] > 0.0;
                    out[at(BOX_FIELDS + k)] = if on { 20.0 } else { -20.0 };
                }
            }
        }
    }
    out
}

#[test]
fn targets_decode_back_to_the_ground_truth_with_the_server_decoder() {
    let m = meta();
    let src = FrameSource::open(Path::new(KITTI), None, &m).unwrap();
    let samples: Vec<Sample> = (0..src.len()).map(|i| src.load(i).unwrap()).collect();
    let mut builder = BatchBuilder::new(&m, Some(0.5));
    let batch = builder.build(&samples);
    assert_eq!(batch.input.len(), src.len() * m.bev.frame_len());
    assert!(batch.points_in_region > 100_000);
    assert!(batch.input.iter().all(|v| (0.0..=1.0).contains(v)));
    let total_gt: usize = batch.gt.iter().map(Vec::len).sum();
    assert!(total_gt >= 4, "{total_gt}");
    let objects: usize = batch.heads.iter().map(HeadBatch::objects).sum();
    assert_eq!(objects, total_gt);
    for item in 0..batch.len() {
        let outs: Vec<Vec<f32>> = batch.heads.iter().map(|t| perfect_head(t, item)).collect();
        let views: Vec<HeadView> = batch
            .heads
            .iter()
            .zip(&outs)
            .map(|(t, o)| {
                HeadView::from_shape((t.anchors * (BOX_FIELDS + t.classes), t.h, t.w), o)
                    .expect("perfect_head gives a whole head")
            })
            .collect();
        let dets = erpn::decode(&m, &views, 0.5);
        assert_eq!(
            dets.len(),
            batch.gt[item].len(),
            "frame {}",
            batch.ids[item]
        );
        for g in &batch.gt[item] {
            let best = dets
                .iter()
                .filter(|d| d.class == g.class)
                .map(|d| iou_bev(&d.rect, &g.rect))
                .fold(0.0, f32::max);
            assert!(
                best > 0.99,
                "frame {}: {g:?} best IoU {best}",
                batch.ids[item]
            );
        }
    }
}

#[test]
fn best_anchor_spans_both_heads_and_ignore_masks_others() {
    let m = meta();
    // A car-sized box: the stride-8 head's car anchor (index 2) and the stride-16 one (index 0)
    // are identical; the first wins, the other is ignored.
    let (h, a, iou) = targets::best_anchor(&m, 1.63, 3.88).unwrap();
    assert_eq!((h, a), (0, 2));
    assert!((iou - 1.0).abs() < 1e-6);
    let (h, a, _) = targets::best_anchor(&m, 1.9, 4.9).unwrap();
    assert_eq!((h, a), (1, 1));
    let mut heads: Vec<HeadBatch> = (0..2).map(|h| HeadBatch::for_head(&m, h, 1)).collect();
    let gt = GtBox {
        class: 0,
        rect: crate::geometry::RotRect {
            x: 20.0,
            y: 3.0,
            l: 3.88,
            w: 1.63,
            yaw: 0.3,
        },
    };
    assert_eq!(
        targets::write_targets(&m, &[gt], Some(0.5), &mut heads, 0),
        1
    );
    assert_eq!(heads[0].objects(), 1);
    assert_eq!(heads[1].objects(), 0);
    let ignored = heads[1].noobj.iter().filter(|&&v| v == 0.0).count();
    assert_eq!(
        ignored, 2,
        "car anchor and the big-car anchor (IoU > 0.5) at one cell"
    );
    // Outside the grid: no target.
    let far = GtBox {
        rect: crate::geometry::RotRect { x: 60.0, ..gt.rect },
        ..gt
    };
    assert_eq!(targets::write_targets(&m, &[far], None, &mut heads, 0), 0);
    // Two cars at one cell: the second takes the next best free anchor, none is lost.
    let mut heads: Vec<HeadBatch> = (0..2).map(|h| HeadBatch::for_head(&m, h, 1)).collect();
    assert_eq!(
        targets::write_targets(&m, &[gt, gt], Some(0.5), &mut heads, 0),
        2
    );
    assert_eq!((heads[0].objects(), heads[1].objects()), (1, 1));
}

#[test]
fn loader_is_deterministic_and_complete() {
    let m = NetConfig::new(128, 256).meta(Default::default());
    let src = Arc::new(FrameSource::open(Path::new(KITTI), None, &m).unwrap());
    let cfg = LoaderConfig {
        batch_size: 4,
        workers: 3,
        prefetch: 1,
        shuffle: true,
        drop_last: false,
        augment: Some(AugmentConfig::new()),
        seed: 11,
        ignore_iou: Some(0.5),
    };
    let mix = Arc::new(Mix::single(src.clone()));
    let run = || {
        Loader::new(mix.clone(), &cfg, 2)
            .map(|b| b.unwrap())
            .collect::<Vec<Batch>>()
    };
    let a = run();
    let b = run();
    assert_eq!(a.len(), src.len().div_ceil(4));
    assert_eq!(a.iter().map(Batch::len).sum::<usize>(), src.len());
    for (x, y) in a.iter().zip(&b) {
        assert_eq!(x.ids, y.ids);
        assert_eq!(x.input, y.input);
        assert_eq!(x.heads, y.heads);
    }
    let mut ids: Vec<String> = a.iter().flat_map(|b| b.ids.clone()).collect();
    ids.sort();
    assert_eq!(ids, src.ids());
    // Augmented differs from plain.
    let plain: Vec<Batch> = Loader::new(mix.clone(), &LoaderConfig::eval(src.len(), 1), 0)
        .map(|b| b.unwrap())
        .collect();
    assert_eq!(plain.len(), 1);
    assert_ne!(
        plain[0].input,
        a.iter().flat_map(|b| b.input.clone()).collect::<Vec<_>>()
    );
    // Dropping a loader mid-epoch stops its workers.
    let mut l = Loader::new(mix.clone(), &LoaderConfig::eval(1, 2), 0);
    assert!(l.next().is_some());
    drop(l);
}

#[test]
fn real_frames_leave_the_unlabelled_area_out_of_the_loss() {
    let m = meta();
    let src = FrameSource::open(Path::new(KITTI), None, &m).unwrap();
    // 000016 has 16 DontCare boxes (image boxes only, as KITTI's are) and cars in the
    // camera's view.
    let k = src.ids().iter().position(|id| id == "000016").unwrap();
    let s = src.load(k).unwrap();
    assert!(
        s.fov.is_some() && s.dontcare_px.len() >= 10,
        "{:?}",
        s.dontcare_px.len()
    );
    let mut builder = BatchBuilder::new(&m, Some(0.5));
    let batch = builder.build(std::slice::from_ref(&s));
    let t = &batch.heads[1];
    let (res_x, res_y) = (m.bev.res_x() * 16.0, m.bev.res_y() * 16.0);
    let r = &m.bev.region;
    let fov = s.fov.as_ref().unwrap();
    // Cells outside the view; inside it but behind a DontCare box; labelled.
    let mut seen = [0usize; 3];
    for i in 0..t.h {
        for j in 0..t.w {
            let x = r.x_max - (i as f32 + 0.5) * res_x;
            let y = r.y_max - (j as f32 + 0.5) * res_y;
            let inside = s.labelled_at(x, y);
            let noobj = t.noobj[t.cell(0, 0, i, j)];
            if !inside {
                assert_eq!(noobj, 0.0, "cell {i},{j} outside the labels is penalised");
                seen[usize::from(fov.contains_bev(x, y))] += 1;
            } else if !s.ignore.iter().any(|d| d.contains(x, y, res_x)) {
                seen[2] += 1;
            }
        }
    }
    // Every kind of cell exists, and every object keeps its target.
    assert!(seen[0] > 100 && seen[1] > 0 && seen[2] > 50, "{seen:?}");
    let objects: usize = batch.heads.iter().map(HeadBatch::objects).sum();
    assert_eq!(objects, batch.gt[0].len());
    // Simulator-style frames (no view) are penalised everywhere outside objects.
    let mut plain = s.clone();
    plain.fov = None;
    plain.ignore.clear();
    plain.dontcare_px.clear();
    let b = builder.build(&[plain]);
    let zeros = b.heads[1].noobj.iter().filter(|&&v| v == 0.0).count();
    assert!(zeros < 20, "{zeros}");
}

#[test]
fn the_view_mask_turns_with_the_augmentation() {
    let m = meta();
    let src = FrameSource::open(Path::new(KITTI), None, &m).unwrap();
    let mut s = src.load(0).unwrap();
    assert!(s.labelled_at(20.0, 0.0) && !s.labelled_at(5.0, 20.0));
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let cfg = AugmentConfig::new()
        .with_flip_y(false)
        .with_scale_min(1.0)
        .with_scale_max(1.0);
    augment::augment_sample(&mut s, &cfg, &mut rng);
    let t = s.view.theta;
    // The place straight ahead in the recording is now at angle theta.
    assert!(s.labelled_at(20.0 * t.cos(), 20.0 * t.sin()), "{t}");
}

#[test]
fn frames_labelled_all_round_turn_by_their_own_rotation() {
    let m = meta();
    let src = FrameSource::open(Path::new(KITTI), None, &m).unwrap();
    let camera = src.load(0).unwrap();
    let mut all_round = camera.clone();
    all_round.fov = None;
    let cfg = AugmentConfig::new()
        .with_rotation(0.1)
        .with_rotation_all_round(Some(std::f32::consts::PI));
    let turns = |s: &Sample| -> Vec<f32> {
        (0..200u64)
            .map(|k| {
                let mut s = s.clone();
                let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(k);
                augment::augment_sample(&mut s, &cfg, &mut rng);
                s.view.theta
            })
            .collect()
    };
    // The camera-view frame keeps to ±0.1; the all-round one goes every way.
    assert!(turns(&camera).iter().all(|t| t.abs() <= 0.1));
    let all = turns(&all_round);
    assert!(all.iter().all(|t| t.abs() <= std::f32::consts::PI));
    assert!(all.iter().any(|t| *t > 2.5) && all.iter().any(|t| *t < -2.5));
    // Unset, both keep to `rotation`.
    let plain = AugmentConfig::new().with_rotation(0.1);
    let mut s = all_round.clone();
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
    augment::augment_sample(&mut s, &plain, &mut rng);
    assert!(s.view.theta.abs() <= 0.1);
}

#[test]
fn a_mix_draws_sources_by_weight_and_covers_small_ones_evenly() {
    let m = meta();
    let a = Arc::new(FrameSource::open(Path::new(KITTI), None, &m).unwrap());
    let n = a.len();
    let mix = Mix::new(vec![(a.clone(), 3.0), (a.clone(), 1.0)], 4000).unwrap();
    let plan = mix.plan(7, 1);
    assert_eq!(plan.len(), 4000);
    assert_eq!(plan, mix.plan(7, 1));
    assert_ne!(plan, mix.plan(7, 2));
    let first = plan.iter().filter(|p| p.0 == 0).count();
    assert!((2800..3200).contains(&first), "{first}");
    // Each frame of source 0 comes up within one of its share's mean.
    let mut per = vec![0usize; n];
    for p in plan.iter().filter(|p| p.0 == 0) {
        per[p.1] += 1;
    }
    let mean = first / n;
    assert!(per.iter().all(|&c| c.abs_diff(mean) <= 1), "{per:?}");
    // One source without a length: its frames once, in order (the loader shuffles).
    assert_eq!(
        Mix::single(a.clone()).plan(7, 1),
        (0..n).map(|i| (0, i)).collect::<Vec<_>>()
    );
    assert!(Mix::new(vec![(a.clone(), 0.0)], 0).is_err());
    assert!(Mix::new(vec![], 0).is_err());
    assert_eq!(
        Mix::new(vec![(a.clone(), 1.0), (a, 1.0)], 0).unwrap().len(),
        2 * n
    );
}

#[test]
fn source_specs_parse_and_refuse_nonsense() {
    let s = mix::SourceConfig::parse(
        "../shared/data/kitti/training,split=configs/splits/kitti-real-train.txt,val=-,weight=2,fov=camera",
    )
    .unwrap();
    assert_eq!(s.path, "../shared/data/kitti/training");
    assert_eq!(s.train(), Some(Some("configs/splits/kitti-real-train.txt")));
    assert_eq!(s.val(), None);
    assert_eq!((s.weight, s.fov), (2.0, FovMode::Camera));
    let d = mix::SourceConfig::parse("data/synth").unwrap();
    assert_eq!(
        (d.train(), d.val(), d.fov),
        (Some(Some("train")), Some("val"), FovMode::Camera)
    );
    for bad in [
        "",
        ",weight=1",
        "x,weight=-1",
        "x,weight=abc",
        "x,fov=left",
        "x,fov=auto",
        "x,colour=red",
        "x,split",
    ] {
        assert!(mix::SourceConfig::parse(bad).is_err(), "{bad}");
    }
}

/// A KITTI tracking-layout folder in `dir`: sequences 0000 (frames 0 and 1, the official
/// calib and label files of `kitti::tracking`'s tests) and 0001 (frame 0, no labels),
/// a few points a frame.
fn tracking_folder(dir: &Path) -> std::path::PathBuf {
    use crate::kitti::tracking::tests::{CALIB, LABELS};
    let root = dir.join("training");
    for (seq, frames, labels) in [("0000", 2, LABELS), ("0001", 1, "")] {
        let velo = root.join("velodyne").join(seq);
        std::fs::create_dir_all(&velo).unwrap();
        for f in 0..frames {
            let pts: Vec<Point> = (0..10)
                .map(|k| Point {
                    x: 10.0 + k as f32,
                    y: f as f32,
                    z: -1.0,
                    r: 0.5,
                })
                .collect();
            std::fs::write(velo.join(format!("{f:06}.bin")), pointcloud::to_bytes(&pts)).unwrap();
        }
        for (sub, text) in [("label_02", labels), ("calib", CALIB)] {
            std::fs::create_dir_all(root.join(sub)).unwrap();
            std::fs::write(root.join(sub).join(format!("{seq}.txt")), text).unwrap();
        }
    }
    root
}

#[test]
fn reads_the_kitti_tracking_layout_as_it_is() {
    let dir = tempfile::tempdir().unwrap();
    tracking_folder(dir.path());
    let m = meta();
    let src = FrameSource::open_with(dir.path(), None, &m, FovMode::All).unwrap();
    assert_eq!(src.ids(), ["0000/000000", "0000/000001", "0001/000000"]);
    let classes = |s: &Sample| {
        let mut c: Vec<usize> = s.boxes.iter().map(|b| b.class).collect();
        c.sort();
        c
    };
    // Frame 0: DontCare (no 3D box: an image region), Van → Car, Cyclist, Pedestrian.
    let f0 = src.load(0).unwrap();
    assert_eq!(classes(&f0), [0, 1, 2]);
    assert_eq!(f0.dontcare_px.len(), 1);
    assert_eq!(f0.points.len(), 10);
    // Frame 1: Van and Car → Car; Person_sitting and Person → Pedestrian; Truck, Tram and
    // Misc are no class of the model.
    let f1 = src.load(1).unwrap();
    assert_eq!(classes(&f1), [0, 0, 1, 1]);
    assert!(f1.points.iter().all(|p| p.y == 1.0), "frame 1's own points");
    // The Van of frame 0 in the LiDAR frame: the label's z (13.41 m ahead) is forward.
    let van = f0.boxes.iter().find(|b| b.class == 0).unwrap();
    assert!((van.rect.x - 13.7).abs() < 0.5, "{:?}", van.rect);
    // A sequence without label lines is a frame with nothing in it.
    assert!(src.load(2).unwrap().boxes.is_empty());
}

#[test]
fn tracking_splits_name_sequences_and_frames_and_refuse_what_is_not_there() {
    let dir = tempfile::tempdir().unwrap();
    let root = tracking_folder(dir.path());
    let m = meta();
    let split = dir.path().join("split.txt");
    std::fs::write(&split, "0001\n0000/000001\n").unwrap();
    let src = FrameSource::open(dir.path(), split.to_str(), &m).unwrap();
    assert_eq!(src.ids(), ["0001/000000", "0000/000001"], "in split order");
    // ImageSets/<name>.txt beside training/, as for the object layout.
    std::fs::create_dir_all(dir.path().join("ImageSets")).unwrap();
    std::fs::write(dir.path().join("ImageSets/val.txt"), "0000\n").unwrap();
    assert_eq!(
        FrameSource::open(dir.path(), Some("val"), &m)
            .unwrap()
            .len(),
        2
    );
    for (line, what) in [
        ("0002", "no such sequence"),
        ("0000/000007", "no such frame"),
        ("0000/x", "expected SSSS or SSSS/FFFFFF"),
    ] {
        std::fs::write(&split, format!("{line}\n")).unwrap();
        let e = FrameSource::open(dir.path(), split.to_str(), &m).unwrap_err();
        assert!(e.to_string().contains(what), "{line}: {e}");
    }
    // A sequence without its calibration is refused when the source opens.
    std::fs::remove_file(root.join("calib/0001.txt")).unwrap();
    let e = FrameSource::open(dir.path(), None, &m).unwrap_err();
    assert!(e.to_string().contains("0001.txt"), "{e}");
}

#[test]
fn pole_sequences_are_levelled_by_their_sequence_pose() {
    let dir = tempfile::tempdir().unwrap();
    tracking_folder(dir.path());
    // synth.json as `cyolo synth --sequence --mount pole:5` writes it: a pose a sequence.
    std::fs::write(
        dir.path().join("synth.json"),
        r#"{"height_m": 5.0, "level_poses": ["0,0,0,0,0,0", "0,0,0,0,0,90"]}"#,
    )
    .unwrap();
    let m = meta();
    let src = FrameSource::open_with(dir.path(), None, &m, FovMode::All)
        .unwrap()
        .levelled()
        .unwrap();
    let dz = src.levelling().unwrap().dz();
    assert!((dz - (5.0 - 1.73)).abs() < 1e-6);
    // Sequence 0000: raised only; sequence 0001: also turned by its own pose (90° yaw).
    let p0 = src.load(1).unwrap().points[0];
    assert!(
        (p0.z - (-1.0 + dz)).abs() < 1e-4 && (p0.x - 10.0).abs() < 1e-4,
        "{p0:?}"
    );
    let p2 = src.load(2).unwrap().points[0];
    assert!((p2.x.abs() < 1e-3) && (p2.y - 10.0).abs() < 1e-3, "{p2:?}");
}
