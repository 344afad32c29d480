//! The numpy lexsort BEV encoder as the baseline of step 1 of `cyolo bench`, timed in the
//! same run on the same frames: `scripts/bev_numpy.py` (built into the binary) runs in
//! the Python interpreter `--numpy` names and answers its p50 and a checksum of each
//! frame's tensor, which is compared with the fast encoder's.

use super::BenchFrame;
use complex_yolo::bev::{BevEncoder, BevTensor};
use complex_yolo::model::BevSpec;
use serde::{Deserialize, Serialize};
use std::path::Path;
use std::process::Command;

/// The baseline's source, run with `python -c`.
const SCRIPT: &str = include_str!("../../../scripts/bev_numpy.py");

/// The numpy encoder's figures at one grid.
#[derive(Debug, Clone, Serialize)]
pub(super) struct NumpyFigures {
    /// p50 ms a frame.
    pub(super) p50_ms: f64,
    /// Frames whose numpy tensor has the fast encoder's checksum.
    pub(super) frames_identical: usize,
    pub(super) frames: usize,
}

/// What the script answers on stdout.
#[derive(Deserialize)]
struct Answer {
    p50_ms: f64,
    checksums: Vec<u64>,
}

/// The checksum the script computes: Σ (index + 1) · bits, modulo 2⁶⁴.
pub(super) fn checksum(t: &BevTensor) -> u64 {
    t.as_slice().iter().zip(1u64..).fold(0u64, |s, (v, i)| {
        s.wrapping_add(i.wrapping_mul(u64::from(v.to_bits())))
    })
}

/// Times the numpy encoder at `spec` on `paths` (the files `frames` were read from),
/// `repeat` rounds; `Err` says why it did not run (no interpreter, no numpy).
pub(super) fn bench_numpy(
    python: &str,
    spec: &BevSpec,
    paths: &[&Path],
    frames: &[BenchFrame],
    repeat: usize,
) -> Result<NumpyFigures, String> {
    let r = &spec.region;
    let job = serde_json::json!({
        "frames": paths,
        "rows": spec.rows,
        "cols": spec.cols,
        "region": {
            "x_min": r.x_min, "x_max": r.x_max,
            "y_min": r.y_min, "y_max": r.y_max,
            "z_min": r.z_min, "z_max": r.z_max,
        },
        "repeat": repeat,
    });
    let out = Command::new(python)
        .arg("-c")
        .arg(SCRIPT)
        .arg(job.to_string())
        .output()
        .map_err(|e| format!("cannot run {python}: {e}"))?;
    if !out.status.success() {
        let err = String::from_utf8_lossy(&out.stderr);
        let last = err.lines().last().unwrap_or("").trim();
        return Err(format!("{python} failed ({}): {last}", out.status));
    }
    let answer: Answer = serde_json::from_slice(&out.stdout)
        .map_err(|e| format!("unreadable answer from {python}: {e}"))?;
    let mut enc = BevEncoder::new(spec);
    let mut buf = enc.tensor(1);
    let mut frames_identical = 0;
    for (f, &sum) in frames.iter().zip(&answer.checksums) {
        enc.encode(&f.points, &mut buf);
        frames_identical += usize::from(checksum(&buf) == sum);
    }
    Ok(NumpyFigures {
        p50_ms: answer.p50_ms,
        frames_identical,
        frames: frames.len(),
    })
}
