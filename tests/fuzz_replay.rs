//! The fuzz targets on stable, in the normal `cargo test`.
//!
//! `fuzz/` holds libFuzzer targets for `cargo fuzz` (nightly flags; see
//! `fuzz/README.md` and `scripts/fuzz.sh`). Their bodies live in plain files,
//! `fuzz/harness/` (one module a target), which this test includes as a module, so that
//! without a fuzzer:
//!
//! - every committed seed, `fuzz/corpus/<target>/*`, and every saved crash,
//!   `fuzz/regressions/<target>/*`, runs through its target's harness function;
//! - a few hundred inputs per target, mutated from the seeds by a fixed xorshift
//!   generator (bit flips, interesting bytes and floats, tokens, truncation,
//!   insertion, deletion, splicing), run too: the same inputs on every run.
//!
//! A harness function panics only on a real bug (an invariant it asserts, or a panic
//! in the library); bad input is answered with an error by the library. A failing
//! mutated input is written under `CARGO_TARGET_TMPDIR/fuzz_replay/` so that it can
//! be copied into `fuzz/regressions/<target>/`.
//!
//! The `grpc_detect` seeds are encoded `DetectRequest` messages: `grpc_detect_seeds`
//! checks them against the requests they are written from (`FUZZ_WRITE_SEEDS=1` rewrites
//! them).

#[path = "../fuzz/harness/mod.rs"]
mod harness;

use complex_yolo::grpc::pb;
use prost::Message;
use std::panic::{self, AssertUnwindSafe};
use std::path::{Path, PathBuf};

const FUZZ: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/fuzz");

/// The files of `fuzz/<kind>/<target>/`, sorted; none when the folder does not exist.
fn files(kind: &str, target: &str) -> Vec<PathBuf> {
    let dir = Path::new(FUZZ).join(kind).join(target);
    let Ok(entries) = std::fs::read_dir(&dir) else {
        return Vec::new();
    };
    let mut out: Vec<PathBuf> = entries
        .filter_map(|e| e.ok().map(|e| e.path()))
        .filter(|p| p.is_file())
        .collect();
    out.sort();
    out
}

/// xorshift64*: a fixed, dependency-free stream of pseudo-random numbers.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }

    /// Uniform-ish in `0..n` (`n > 0`).
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n as u64) as usize
    }
}

/// Floats that find edge cases: NaN, infinities, signed zero, extremes, subnormals.
const FLOATS: [f32; 12] = [
    f32::NAN,
    f32::INFINITY,
    f32::NEG_INFINITY,
    -0.0,
    f32::MAX,
    f32::MIN,
    f32::MIN_POSITIVE,
    1e-45,
    1e20,
    -1e20,
    88.8,
    -104.0,
];

/// Byte strings that find edge cases in the text and structured formats.
const TOKENS: [&[u8]; 20] = [
    b"nan",
    b"inf",
    b"-inf",
    b"1e39",
    b"-1",
    b"\n",
    b" ",
    b":",
    b"1e-310",
    b"\xff\xfe",
    b"{",
    b"}",
    b"\"",
    b"16777216",
    b"null",
    b"0.000",
    b"?score=0\n",
    b"!nms=1&format=kitti\n",
    b"\xff\xee",
    b"\xff\xdd",
];

/// One to four mutations of `data` (`other` is a second seed to splice from).
fn mutate(rng: &mut Rng, data: &mut Vec<u8>, other: &[u8]) {
    for _ in 0..1 + rng.below(4) {
        let len = data.len();
        match rng.below(9) {
            0 if len > 0 => {
                let i = rng.below(len);
                data[i] ^= 1 << rng.below(8);
            }
            1 if len > 0 => {
                let i = rng.below(len);
                data[i] = rng.next() as u8;
            }
            2 if len > 0 => {
                let i = rng.below(len);
                data[i] = [0, 1, 0x7f, 0x80, 0xff][rng.below(5)];
            }
            3 if len >= 4 => {
                let i = rng.below(len / 4) * 4;
                let f = FLOATS[rng.below(FLOATS.len())];
                data[i..i + 4].copy_from_slice(&f.to_le_bytes());
            }
            4 => data.truncate(rng.below(len + 1)),
            5 => {
                let at = rng.below(len + 1);
                let n = 1 + rng.below(16);
                let bytes: Vec<u8> = (0..n).map(|_| rng.next() as u8).collect();
                data.splice(at..at, bytes);
            }
            6 if len > 0 => {
                let a = rng.below(len);
                let b = (a + 1 + rng.below(64)).min(len);
                data.drain(a..b);
            }
            7 if !other.is_empty() => {
                let a = rng.below(other.len());
                let b = (a + 1 + rng.below(256)).min(other.len());
                let at = rng.below(len + 1);
                data.splice(at..at, other[a..b].iter().copied());
            }
            _ => {
                let at = rng.below(len + 1);
                let token = TOKENS[rng.below(TOKENS.len())];
                data.splice(at..at, token.iter().copied());
            }
        }
    }
}

/// The panic message of a caught panic.
fn message(e: &(dyn std::any::Any + Send)) -> String {
    e.downcast_ref::<&str>()
        .map(|s| s.to_string())
        .or_else(|| e.downcast_ref::<String>().cloned())
        .unwrap_or_else(|| "(non-string panic)".into())
}

/// Runs the seeds, the regressions and `mutations` mutated inputs through `run`;
/// fails listing every input that panicked.
fn replay(target: &str, run: fn(&[u8]), mutations: usize) {
    let seeds = files("corpus", target);
    assert!(!seeds.is_empty(), "no seed files in fuzz/corpus/{target}/");
    let seed_bytes: Vec<Vec<u8>> = seeds.iter().map(|p| std::fs::read(p).unwrap()).collect();
    let mut failures = Vec::new();
    for path in seeds.iter().chain(&files("regressions", target)) {
        let data = std::fs::read(path).unwrap();
        if let Err(e) = panic::catch_unwind(|| run(&data)) {
            failures.push(format!("{}: {}", path.display(), message(&*e)));
        }
    }
    // The same stream on every run, a different one per target.
    let mut rng = Rng(0x9e37_79b9_7f4a_7c15
        ^ target
            .bytes()
            .fold(0u64, |h, b| h.wrapping_mul(31).wrapping_add(u64::from(b))));
    let out_dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("fuzz_replay");
    for i in 0..mutations {
        let mut data = seed_bytes[rng.below(seed_bytes.len())].clone();
        let other = &seed_bytes[rng.below(seed_bytes.len())];
        mutate(&mut rng, &mut data, other);
        if let Err(e) = panic::catch_unwind(AssertUnwindSafe(|| run(&data))) {
            std::fs::create_dir_all(&out_dir).unwrap();
            let path = out_dir.join(format!("{target}-{i}"));
            std::fs::write(&path, &data).unwrap();
            failures.push(format!(
                "mutation {i} (saved as {}): {}",
                path.display(),
                message(&*e)
            ));
        }
    }
    assert!(
        failures.is_empty(),
        "{target}: {} failing inputs:\n{}",
        failures.len(),
        failures.join("\n")
    );
}

#[test]
fn pointcloud_bev() {
    replay("pointcloud_bev", harness::pointcloud_bev, 200);
}

#[test]
fn erpn_decode() {
    replay("erpn_decode", harness::erpn_decode, 400);
}

#[test]
fn kitti_label() {
    replay("kitti_label", harness::kitti_label, 500);
}

#[test]
fn kitti_calib() {
    replay("kitti_calib", harness::kitti_calib, 500);
}

#[test]
fn model_meta() {
    replay("model_meta", harness::model_meta, 500);
}

#[test]
fn velodyne_packet() {
    replay("velodyne_packet", harness::velodyne_packet, 400);
}

#[test]
fn http_detect() {
    replay("http_detect", harness::http_detect, 200);
}

#[test]
fn grpc_detect() {
    replay("grpc_detect", harness::grpc_detect, 300);
}

/// The `grpc_detect` seeds, from the KITTI cuts of the `http_detect` seeds: encoded
/// `DetectRequest`s (options and identity, defaults only, no points, a score outside
/// [0, 1], a non-finite point) and one raw input (header bytes, then points).
fn grpc_seeds() -> Vec<(&'static str, Vec<u8>)> {
    let http = |name: &str| std::fs::read(Path::new(FUZZ).join("corpus/http_detect").join(name));
    let mid500 = http("kitti_000003_mid500").expect("http_detect seed");
    let render = http("render_mid100").expect("http_detect seed");
    let mid100 = render[render.len() - 100 * 16..].to_vec();
    let encode = |r: pb::DetectRequest| r.encode_to_vec();
    let ids = |points: Vec<u8>| pb::DetectRequest {
        points: points.into(),
        frame_id: "000003".into(),
        sensor_id: "hdl64-front".into(),
        timestamp: "2011-09-26T13:02:25.964Z".into(),
        ..Default::default()
    };
    let mut nan_point = mid100[..4 * 16].to_vec();
    nan_point[16 + 8..16 + 12].copy_from_slice(&f32::NAN.to_le_bytes());
    let mut raw = vec![0x07, 60, 80]; // score 0.3, nms 0.4, identity fields
    raw.extend_from_slice(&mid100);
    vec![
        (
            "kitti_mid100_score_nms",
            encode(pb::DetectRequest {
                score: Some(0.3),
                nms: Some(0.4),
                time_s: Some(12.5),
                ..ids(mid100.clone())
            }),
        ),
        (
            "kitti_mid500_defaults",
            encode(pb::DetectRequest {
                points: mid500.into(),
                ..Default::default()
            }),
        ),
        ("no_points", encode(ids(Vec::new()))),
        (
            "score_out_of_range",
            encode(pb::DetectRequest {
                score: Some(1.5),
                ..ids(mid100[..10 * 16].to_vec())
            }),
        ),
        ("nan_point", encode(ids(nan_point))),
        ("raw_kitti_mid100", raw),
    ]
}

#[test]
fn grpc_detect_seeds() {
    let dir = Path::new(FUZZ).join("corpus/grpc_detect");
    let write = std::env::var_os("FUZZ_WRITE_SEEDS").is_some();
    for (name, bytes) in grpc_seeds() {
        let path = dir.join(name);
        if write {
            std::fs::create_dir_all(&dir).unwrap();
            std::fs::write(&path, &bytes).unwrap();
        }
        let committed = std::fs::read(&path)
            .unwrap_or_else(|e| panic!("{}: {e} (FUZZ_WRITE_SEEDS=1 writes it)", path.display()));
        assert!(
            committed == bytes,
            "{} differs from its request (FUZZ_WRITE_SEEDS=1 rewrites it)",
            path.display()
        );
    }
}

/// The limits `grpc_detect` predicts, at their edges (inputs too large for seeds): the
/// point limit, and a message of exactly the message limit and one byte over it.
#[test]
fn grpc_detect_limits() {
    let points = |n: usize| pb::DetectRequest {
        points: vec![0u8; n].into(),
        ..Default::default()
    };
    let max = harness::MAX_POINTS * 16;
    for len in [max, max + 16] {
        harness::grpc_detect(&points(len).encode_to_vec());
    }
    let limit = harness::MAX_MESSAGE_BYTES;
    let at_limit = points(limit - 4); // tag, 3 length bytes, the points
    assert_eq!(at_limit.encoded_len(), limit);
    for req in [at_limit, points(limit - 3)] {
        harness::grpc_detect(&req.encode_to_vec());
    }
}
