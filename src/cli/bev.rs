//! `cyolo bev`: encode frames to BEV tensors (raw little-endian f32 NCHW
//! `[frames, 3, rows, cols]`) and time the scalar and fast encoders.

use super::DEFAULT_MODEL;
use anyhow::Context;
use complex_yolo::bev::{self, BevEncoder};
use complex_yolo::pointcloud;
use std::io::Write;
use std::path::PathBuf;
use std::time::Instant;

/// Arguments of `cyolo bev`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// KITTI .bin frames.
    #[arg(required = true)]
    pub frames: Vec<PathBuf>,
    /// Model whose metadata gives the BEV region and grid (without it, and when the
    /// default model is missing: the thesis grid, 512 × 1024 over 40 m × 80 m).
    #[arg(long, env = "CYOLO_MODEL")]
    pub model: Option<PathBuf>,
    /// Write the tensors here: raw little-endian f32, NCHW `[frames, 3, rows, cols]`.
    #[arg(long, env = "CYOLO_BEV_OUT")]
    pub out: Option<PathBuf>,
    /// Encode every frame this many times with each path and print the median ms.
    #[arg(long, env = "CYOLO_BEV_REPEAT")]
    pub repeat: Option<usize>,
}

fn median_ms(mut v: Vec<f64>) -> f64 {
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}

/// Runs `cyolo bev`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let spec = match &args.model {
        Some(p) => super::read_meta(p)?.bev,
        None if std::path::Path::new(DEFAULT_MODEL).is_file() => {
            super::read_meta(std::path::Path::new(DEFAULT_MODEL))?.bev
        }
        None => {
            tracing::info!("no model: using the thesis grid");
            bev::thesis_spec()
        }
    };
    let mut out = match &args.out {
        Some(p) => Some(std::io::BufWriter::new(
            std::fs::File::create(p).with_context(|| format!("cannot create {}", p.display()))?,
        )),
        None => None,
    };
    let mut fast = BevEncoder::new(&spec);
    let mut scalar = BevEncoder::new(&spec);
    let mut buf = fast.tensor(1);
    let mut reference = scalar.tensor(1);
    println!(
        "grid {}x{} (x {}..{} m, y {}..{} m, z {}..{} m), avx2 {}",
        spec.rows,
        spec.cols,
        spec.region.x_min,
        spec.region.x_max,
        spec.region.y_min,
        spec.region.y_max,
        spec.region.z_min,
        spec.region.z_max,
        fast.uses_avx2()
    );
    for path in &args.frames {
        let points = pointcloud::read_bin(path)?;
        let stats = fast.encode(&points, &mut buf);
        let mut line = format!(
            "{}: {} points, {} in region",
            path.display(),
            points.len(),
            stats.in_region
        );
        if let Some(n) = args.repeat.filter(|&n| n > 0) {
            let mut t_scalar = Vec::with_capacity(n);
            let mut t_fast = Vec::with_capacity(n);
            for _ in 0..n {
                let t = Instant::now();
                scalar.encode_scalar(&points, &mut reference);
                t_scalar.push(t.elapsed().as_secs_f64() * 1e3);
                let t = Instant::now();
                fast.encode(&points, &mut buf);
                t_fast.push(t.elapsed().as_secs_f64() * 1e3);
            }
            let same = reference
                .as_slice()
                .iter()
                .zip(buf.as_slice())
                .all(|(a, b)| a.to_bits() == b.to_bits());
            line += &format!(
                "; median encode ms: scalar {:.3}, fast {:.3} ({} runs, identical: {same})",
                median_ms(t_scalar),
                median_ms(t_fast),
                n
            );
        }
        println!("{line}");
        if let Some(w) = out.as_mut() {
            let bytes: Vec<u8> = buf
                .as_slice()
                .iter()
                .flat_map(|v| v.to_le_bytes())
                .collect();
            w.write_all(&bytes)?;
        }
    }
    if let (Some(mut w), Some(p)) = (out, &args.out) {
        w.flush()?;
        println!(
            "wrote {} ([{}, 3, {}, {}] f32 LE)",
            p.display(),
            args.frames.len(),
            spec.rows,
            spec.cols
        );
    }
    Ok(())
}
