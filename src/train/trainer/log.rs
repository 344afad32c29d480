//! Run logs: the CSV of every step and epoch, and a loss-curve PNG drawn into a plain RGB
//! buffer (no plotting dependency).

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::Path;

use crate::train::loss::LossParts;

/// One CSV row: a training step (`val_ap` empty) or an epoch's validation (`loss` parts
/// of the epoch mean).
#[derive(Debug, Clone, PartialEq)]
pub struct LogRow {
    /// Epoch, from 1.
    pub epoch: usize,
    /// Global optimiser step, from 1.
    pub step: usize,
    /// `train` for a step, `val` for an epoch's validation row.
    pub kind: &'static str,
    /// Loss parts.
    pub loss: LossParts,
    /// Learning rate of the step.
    pub lr: f64,
    /// Training throughput, frames per second.
    pub frames_per_s: f64,
    /// Mean AP over classes (validation rows).
    pub val_map: Option<f32>,
    /// AP per class in class order (validation rows).
    pub val_ap: Vec<Option<f32>>,
}

/// Appends rows to `log.csv` (header written when the file is new).
pub struct CsvLog {
    out: BufWriter<File>,
}

impl CsvLog {
    /// Opens (appending) or creates `path`; `classes` name the per-class AP columns.
    pub fn open(path: &Path, classes: &[&str]) -> std::io::Result<Self> {
        let fresh = !path.exists() || std::fs::metadata(path)?.len() == 0;
        let file = OpenOptions::new().create(true).append(true).open(path)?;
        let mut out = BufWriter::new(file);
        if fresh {
            let mut header = vec!["epoch".to_string(), "step".into(), "kind".into()];
            header.extend(LossParts::NAMES.iter().map(|s| s.to_string()));
            header.extend(["lr".into(), "frames_per_s".into(), "val_map".into()]);
            header.extend(classes.iter().map(|c| format!("ap_{c}")));
            writeln!(out, "{}", header.join(","))?;
            out.flush()?;
        }
        Ok(Self { out })
    }

    /// Writes one row (flushed, so the file is readable while training runs).
    pub fn write(&mut self, row: &LogRow) -> std::io::Result<()> {
        let opt = |v: Option<f32>| v.map(|v| format!("{v:.5}")).unwrap_or_default();
        let mut cells = vec![
            row.epoch.to_string(),
            row.step.to_string(),
            row.kind.to_string(),
        ];
        cells.extend(row.loss.values().iter().map(|v| format!("{v:.5}")));
        cells.push(format!("{:.3e}", row.lr));
        cells.push(format!("{:.2}", row.frames_per_s));
        cells.push(opt(row.val_map));
        cells.extend(row.val_ap.iter().map(|v| opt(*v)));
        writeln!(self.out, "{}", cells.join(","))?;
        self.out.flush()
    }
}

/// Draws the loss curve (per-step loss in grey, its moving average in blue, both on a log
/// scale with dotted lines at powers of ten) and the validation mAP per epoch (red, 0 at the
/// bottom axis to 1 at the top) into an 800 × 400 PNG.
pub fn plot_loss(
    path: &Path,
    steps: &[(usize, f32)],
    val: &[(usize, f32)],
) -> Result<(), png::EncodingError> {
    let mut img = vec![255u8; W * H * 3];
    // Axes.
    for x in M..W - M {
        set(&mut img, x as i64, (H - M) as i64, [0, 0, 0]);
    }
    for y in M..H - M {
        set(&mut img, M as i64, y as i64, [0, 0, 0]);
    }
    let finite: Vec<(usize, f32)> = steps
        .iter()
        .copied()
        .filter(|(_, l)| l.is_finite() && *l > 0.0)
        .collect();
    let max_step = finite
        .iter()
        .map(|s| s.0)
        .chain(val.iter().map(|v| v.0))
        .max()
        .unwrap_or(1)
        .max(1);
    let px = |step: usize| M as f64 + (W - 2 * M) as f64 * step as f64 / max_step as f64;
    if !finite.is_empty() {
        let lo = finite
            .iter()
            .map(|s| s.1)
            .fold(f32::INFINITY, f32::min)
            .ln() as f64;
        let hi = finite.iter().map(|s| s.1).fold(0.0, f32::max).ln() as f64;
        let span = (hi - lo).max(1e-6);
        let py = |l: f32| (H - M) as f64 - (H - 2 * M) as f64 * ((l.ln() as f64 - lo) / span);
        // Dotted grid lines at the powers of ten inside the range.
        let (d_lo, d_hi) = (
            (lo / std::f64::consts::LN_10).ceil(),
            (hi / std::f64::consts::LN_10).floor(),
        );
        let mut d = d_lo;
        while d <= d_hi {
            let y = py(10f64.powf(d) as f32) as i64;
            for x in (M..W - M).step_by(4) {
                set(&mut img, x as i64, y, [200, 200, 200]);
            }
            d += 1.0;
        }
        let ema_alpha = 2.0 / (1.0 + (finite.len() as f64 / 20.0).max(1.0));
        let mut ema = finite[0].1 as f64;
        let mut prev: Option<(f64, f64)> = None;
        for &(s, l) in &finite {
            set(&mut img, px(s) as i64, py(l) as i64, [170, 170, 170]);
            ema = ema_alpha * l as f64 + (1.0 - ema_alpha) * ema;
            let p = (px(s), py(ema as f32));
            if let Some(q) = prev {
                line(&mut img, q, p, [20, 60, 200]);
            }
            prev = Some(p);
        }
    }
    let mut prev: Option<(f64, f64)> = None;
    for &(s, ap) in val {
        let p = (
            px(s),
            (H - M) as f64 - (H - 2 * M) as f64 * ap.clamp(0.0, 1.0) as f64,
        );
        for dx in -2..=2 {
            for dy in -2..=2 {
                set(&mut img, p.0 as i64 + dx, p.1 as i64 + dy, [210, 30, 30]);
            }
        }
        if let Some(q) = prev {
            line(&mut img, q, p, [210, 30, 30]);
        }
        prev = Some(p);
    }
    let file = File::create(path).map_err(png::EncodingError::IoError)?;
    let mut enc = png::Encoder::new(BufWriter::new(file), W as u32, H as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header()?;
    writer.write_image_data(&img)?;
    writer.finish()
}

const W: usize = 800;
const H: usize = 400;
const M: usize = 30;

fn set(img: &mut [u8], x: i64, y: i64, c: [u8; 3]) {
    if (0..W as i64).contains(&x) && (0..H as i64).contains(&y) {
        let i = (y as usize * W + x as usize) * 3;
        img[i..i + 3].copy_from_slice(&c);
    }
}

fn line(img: &mut [u8], a: (f64, f64), b: (f64, f64), c: [u8; 3]) {
    let n = ((b.0 - a.0).abs().max((b.1 - a.1).abs()).ceil() as usize).max(1);
    for k in 0..=n {
        let t = k as f64 / n as f64;
        let (x, y) = (a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t);
        set(img, x.round() as i64, y.round() as i64, c);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_has_header_once_and_one_line_per_row() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("log.csv");
        let row = LogRow {
            epoch: 1,
            step: 3,
            kind: "train",
            loss: LossParts {
                total: 2.5,
                ..Default::default()
            },
            lr: 1e-3,
            frames_per_s: 6.5,
            val_map: None,
            val_ap: vec![None, Some(0.25)],
        };
        CsvLog::open(&path, &["Car", "Pedestrian"])
            .unwrap()
            .write(&row)
            .unwrap();
        CsvLog::open(&path, &["Car", "Pedestrian"])
            .unwrap()
            .write(&row)
            .unwrap();
        let text = std::fs::read_to_string(&path).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 3, "{text}");
        assert!(
            lines[0].starts_with("epoch,step,kind,loss,coord"),
            "{}",
            lines[0]
        );
        assert!(lines[0].ends_with("val_map,ap_Car,ap_Pedestrian"));
        assert_eq!(lines[0].split(',').count(), lines[1].split(',').count());
        assert!(lines[1].starts_with("1,3,train,2.50000,"), "{}", lines[1]);
        assert!(lines[1].ends_with(",,0.25000"), "{}", lines[1]);
    }

    #[test]
    fn plot_writes_a_png() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("loss.png");
        let steps: Vec<(usize, f32)> = (1..200).map(|s| (s, 100.0 / s as f32)).collect();
        plot_loss(&path, &steps, &[(100, 0.2), (199, 0.4)]).unwrap();
        let bytes = std::fs::read(&path).unwrap();
        assert_eq!(&bytes[1..4], b"PNG");
        plot_loss(&path, &[], &[]).unwrap();
    }
}
