//! BEV encoding on the 12 real KITTI frames at the thesis's 512 × 1024 grid:
//! the scalar reference, the fast encoder, and a plain `fill(0.0)` of the output
//! tensor (the memory floor of any encoder that writes the whole tensor).
//!
//! Each iteration encodes one frame, cycling through the frames, so the reported
//! time is the mean time per frame and the throughput is in points (the mean frame
//! size). Run with `cargo bench --bench bev`.

use complex_yolo::bev::{BevEncoder, thesis_spec};
use complex_yolo::pointcloud::{Point, read_bin};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};
use std::hint::black_box;
use std::time::Duration;

const KITTI: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/data/kitti");

fn frames() -> Vec<Vec<Point>> {
    let mut frames = Vec::new();
    for split in ["training", "testing"] {
        let dir = format!("{KITTI}/{split}/velodyne");
        let mut paths: Vec<_> = std::fs::read_dir(&dir)
            .unwrap_or_else(|e| panic!("{dir}: {e}"))
            .filter_map(|e| e.ok().map(|e| e.path()))
            .filter(|p| p.extension().is_some_and(|e| e == "bin"))
            .collect();
        paths.sort();
        for p in paths {
            frames.push(read_bin(&p).unwrap_or_else(|e| panic!("{e}")));
        }
    }
    assert!(!frames.is_empty(), "no frames under {KITTI}");
    frames
}

fn bench(c: &mut Criterion) {
    let frames = frames();
    let spec = thesis_spec();
    let points: usize = frames.iter().map(Vec::len).sum();
    let mean = (points / frames.len()) as u64;

    let mut group = c.benchmark_group(format!("bev_{}x{}", spec.rows, spec.cols));
    group
        .sample_size(20)
        .warm_up_time(Duration::from_millis(500))
        .measurement_time(Duration::from_secs(3))
        .throughput(Throughput::Elements(mean));

    let mut enc = BevEncoder::new(&spec);
    let mut out = enc.tensor(1);

    let mut i = 0;
    group.bench_function("scalar", |b| {
        b.iter(|| {
            i = (i + 1) % frames.len();
            black_box(enc.encode_scalar(black_box(&frames[i]), &mut out))
        })
    });

    let mut enc = BevEncoder::new(&spec);
    enc.reserve(frames.iter().map(Vec::len).max().unwrap_or(0));
    group.bench_function(
        if enc.uses_avx2() {
            "fast_avx2"
        } else {
            "fast_portable"
        },
        |b| {
            b.iter(|| {
                i = (i + 1) % frames.len();
                black_box(enc.encode(black_box(&frames[i]), &mut out))
            })
        },
    );

    let mut floor = vec![0.0f32; spec.frame_len()];
    group.bench_function("memset", |b| {
        b.iter(|| {
            floor.fill(0.0);
            black_box(&mut floor);
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
