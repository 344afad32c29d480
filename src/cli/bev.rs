//! `cyolo bev`: encode frames to BEV tensors (raw little-endian f32 NCHW
//! `[frames, 3, rows, cols]`) and say how many points fell in the region. Encoding is
//! timed by `cyolo bench`.

use anyhow::Context;
use complex_yolo::bev::{self, BevEncoder};
use complex_yolo::pointcloud;
use std::io::Write;
use std::path::PathBuf;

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
}

/// Runs `cyolo bev`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let spec = match &args.model {
        Some(p) => super::read_meta(p)?.bev,
        None if super::default_model().is_file() => super::read_meta(&super::default_model())?.bev,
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
    let mut buf = fast.tensor(1);
    outln!(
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
    )?;
    for path in &args.frames {
        let points = pointcloud::read_bin(path)?;
        let stats = fast.encode(&points, &mut buf);
        outln!(
            "{}: {} points, {} in region",
            path.display(),
            points.len(),
            stats.in_region
        )?;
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
        outln!(
            "wrote {} ([{}, 3, {}, {}] f32 LE)",
            p.display(),
            args.frames.len(),
            spec.rows,
            spec.cols
        )?;
    }
    Ok(())
}
