//! Run logs: the CSV of every step and epoch, and a loss-curve PNG drawn with the
//! render module's canvas (no plotting dependency).

use std::fs::{File, OpenOptions};
use std::io::{BufWriter, Write};
use std::path::Path;

use crate::render::{self, Rgb, RgbImage, Stroke};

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
/// bottom axis to 1 at the top) into an 800 × 400 PNG, with [`crate::render`]'s canvas.
pub fn plot_loss(
    path: &Path,
    steps: &[(usize, f32)],
    val: &[(usize, f32)],
) -> Result<(), PlotError> {
    const GREY: Rgb = [170, 170, 170];
    const GRID: Rgb = [200, 200, 200];
    const BLUE: Rgb = [20, 60, 200];
    const RED: Rgb = [210, 30, 30];
    let (w, h, m) = (W as f32, H as f32, M as f32);
    let mut img = RgbImage::new(W, H, [255; 3]);
    let axes = Stroke::solid([0; 3], 1);
    img.line([m, h - m], [w - m, h - m], axes);
    img.line([m, m], [m, h - m], axes);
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
    let px = |step: usize| m + (w - 2.0 * m) * step as f32 / max_step as f32;
    if !finite.is_empty() {
        let lo = finite
            .iter()
            .map(|s| s.1)
            .fold(f32::INFINITY, f32::min)
            .ln();
        let hi = finite.iter().map(|s| s.1).fold(0.0, f32::max).ln();
        let span = (hi - lo).max(1e-6);
        let py = |l: f32| (h - m) - (h - 2.0 * m) * ((l.ln() - lo) / span);
        // Dotted grid lines at the powers of ten inside the range.
        let decades = (lo / std::f32::consts::LN_10).ceil() as i32
            ..=(hi / std::f32::consts::LN_10).floor() as i32;
        for d in decades {
            let y = py(10f32.powi(d));
            img.line([m, y], [w - m, y], Stroke::dashed(GRID, 1, 1, 3));
        }
        let ema_alpha = 2.0 / (1.0 + (finite.len() as f32 / 20.0).max(1.0));
        let mut ema = finite[0].1;
        let mut prev: Option<[f32; 2]> = None;
        for &(s, l) in &finite {
            img.put(px(s) as i64, py(l) as i64, GREY);
            ema = ema_alpha * l + (1.0 - ema_alpha) * ema;
            let p = [px(s), py(ema)];
            if let Some(q) = prev {
                img.line(q, p, Stroke::solid(BLUE, 1));
            }
            prev = Some(p);
        }
    }
    let mut prev: Option<[f32; 2]> = None;
    for &(s, ap) in val {
        let p = [px(s), (h - m) - (h - 2.0 * m) * ap.clamp(0.0, 1.0)];
        let (x, y) = (p[0] as i64, p[1] as i64);
        img.fill_rect(x - 2, y - 2, x + 3, y + 3, RED);
        if let Some(q) = prev {
            img.line(q, p, Stroke::solid(RED, 1));
        }
        prev = Some(p);
    }
    let png = render::canvas::try_encode_png(&img)?;
    std::fs::write(path, png).map_err(|e| PlotError::Io(e.to_string()))
}

/// Why the loss plot was not written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// The picture could not be encoded.
    #[error(transparent)]
    Image(#[from] render::ImageError),
    /// The file could not be written.
    #[error("{0}")]
    Io(String),
}

const W: u32 = 800;
const H: u32 = 400;
const M: u32 = 30;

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
        let img = render::decode_png(&std::fs::read(&path).unwrap()).unwrap();
        assert_eq!((img.width, img.height), (W, H));
        // The moving average (blue) and both validation markers (red) are drawn.
        assert!(img.count_color([20, 60, 200], 0, 0, W, H) > 100);
        assert!(img.count_color([210, 30, 30], 0, 0, W, H) >= 50);
        plot_loss(&path, &[], &[]).unwrap();
    }
}
