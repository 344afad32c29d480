//! `cyolo threshold`: choose each class's serving threshold on labelled frames by a
//! declared rule ([`eval::operating::choose`]: the lowest threshold of a grid whose false
//! positives a frame stay within the class's budget), print it with the rule's
//! leave-one-frame-out counts, and optionally write the thresholds into a model file's
//! metadata (`classes[].score`), which the server then uses as its default.
//!
//! `--set CLASS=SCORE,…` writes thresholds given by hand instead (no frames needed): an
//! operator's own choice, or another model's thresholds kept for a comparison.
//!
//! The detections come from a `cyolo eval --model … --out DIR` run (`DIR/pred/`, written at
//! `--min-score`, so every threshold of the grid above it is seen); the objects counted are
//! those inside the model's BEV region and, by default, the camera's view, as in
//! `cyolo eval`.

use anyhow::Context;
use complex_yolo::eval::{self, Fov, PreparedFrame, operating};
use complex_yolo::kitti::Dataset;
use complex_yolo::model::{METADATA_KEY, ModelMeta};
use std::collections::BTreeMap;
use std::path::PathBuf;

/// Arguments of `cyolo threshold`.
#[derive(clap::Args, Debug)]
pub struct Args {
    /// KITTI-layout directory with the labelled frames (not with --set).
    #[arg(long, env = "CYOLO_THRESHOLD_DATA", required_unless_present = "set")]
    pub data: Option<PathBuf>,
    /// Split: a name under ImageSets/ or a file of frame ids.
    #[arg(long, env = "CYOLO_THRESHOLD_SPLIT")]
    pub split: Option<String>,
    /// Detections as KITTI label files with scores (`cyolo eval --model … --out DIR`
    /// writes them to DIR/pred/ at its --min-score).
    #[arg(long, env = "CYOLO_THRESHOLD_PRED", required_unless_present = "set")]
    pub pred: Option<PathBuf>,
    /// The model the detections came from: its classes and BEV region.
    #[arg(long, env = "CYOLO_MODEL", default_value = super::DEFAULT_MODEL)]
    pub model: PathBuf,
    /// False positives a frame each class may give: CLASS=RATE, comma-separated (classes
    /// not named: 0.1).
    #[arg(
        long,
        env = "CYOLO_THRESHOLD_BUDGET",
        value_delimiter = ',',
        default_value = "Car=0.3,Pedestrian=0.1,Cyclist=0.1"
    )]
    pub budget: Vec<String>,
    /// Lowest threshold of the grid.
    #[arg(long, env = "CYOLO_THRESHOLD_FROM", default_value_t = 0.1)]
    pub from: f32,
    /// Highest threshold of the grid.
    #[arg(long, env = "CYOLO_THRESHOLD_TO", default_value_t = 0.9)]
    pub to: f32,
    /// Step of the grid.
    #[arg(long, env = "CYOLO_THRESHOLD_STEP", default_value_t = 0.05)]
    pub step: f32,
    /// Count only objects in the camera's view (`camera`, the default) or everywhere
    /// (`all`).
    #[arg(long, env = "CYOLO_THRESHOLD_FOV", value_enum, default_value_t = super::eval::FovChoice::Camera)]
    pub fov: super::eval::FovChoice,
    /// Write the model with the chosen thresholds in its metadata here (may be --model).
    #[arg(long, env = "CYOLO_THRESHOLD_WRITE")]
    pub write: Option<PathBuf>,
    /// Thresholds given by hand, CLASS=SCORE comma-separated (every class of the model,
    /// each in [0, 1]), instead of choosing them on frames; needs --write.
    #[arg(
        long,
        env = "CYOLO_THRESHOLD_SET",
        value_delimiter = ',',
        requires = "write",
        conflicts_with_all = ["data", "pred"]
    )]
    pub set: Vec<String>,
}

/// `CLASS=RATE` pairs of `--budget`.
fn budgets(entries: &[String]) -> anyhow::Result<BTreeMap<String, f64>> {
    class_values("--budget", "rate", entries)
}

/// `CLASS=VALUE` pairs of option `flag`, each value a number of at least 0 (`what` names
/// it in the errors: `rate`, `score`).
fn class_values(
    flag: &str,
    what: &str,
    entries: &[String],
) -> anyhow::Result<BTreeMap<String, f64>> {
    let upper = what.to_uppercase();
    entries
        .iter()
        .map(|e| {
            let (class, v) = e
                .split_once('=')
                .with_context(|| format!("{flag} {e:?}: expected CLASS={upper}"))?;
            let v: f64 = v
                .trim()
                .parse()
                .with_context(|| format!("{flag} {e:?}: {v:?} is not a number"))?;
            anyhow::ensure!(v >= 0.0, "{flag} {e:?}: a {what} cannot be negative");
            Ok((class.trim().to_string(), v))
        })
        .collect()
}

/// The ascending grid `from, from + step, …, ≤ to` (rounded to 1e-4).
fn grid(from: f32, to: f32, step: f32) -> anyhow::Result<Vec<f32>> {
    anyhow::ensure!(
        step > 0.0 && (0.0..=1.0).contains(&from) && (from..=1.0).contains(&to),
        "the grid needs 0 ≤ --from ≤ --to ≤ 1 and --step > 0"
    );
    let n = ((to - from) / step + 1e-4).floor() as usize;
    Ok((0..=n)
        .map(|i| ((from + i as f32 * step) * 1e4).round() / 1e4)
        .collect())
}

/// Sets each class's `score` from `CLASS=SCORE` pairs naming every class of `meta` once.
fn set_by_hand(meta: &mut ModelMeta, entries: &[String]) -> anyhow::Result<()> {
    let given = class_values("--set", "score", entries)?;
    anyhow::ensure!(
        given.len() == entries.len(),
        "--set names a class twice: {entries:?}"
    );
    for name in given.keys() {
        anyhow::ensure!(
            meta.classes.iter().any(|c| &c.name == name),
            "--set {name}: the model has no such class (it has {:?})",
            meta.class_names()
        );
    }
    for class in meta.classes.iter_mut() {
        let score = *given
            .get(&class.name)
            .with_context(|| format!("--set gives no threshold for class {}", class.name))?;
        anyhow::ensure!(
            score <= 1.0,
            "--set {}={score}: a threshold lies in [0, 1]",
            class.name
        );
        class.score = Some(score as f32);
    }
    Ok(())
}

/// Runs `cyolo threshold`.
pub fn run(args: Args) -> anyhow::Result<()> {
    let mut proto = complex_yolo::onnx::read_model(&args.model)
        .with_context(|| format!("reading {}", args.model.display()))?;
    let info = complex_yolo::onnx::ModelInfo::from_proto(&proto)?;
    let json = info
        .metadata
        .get(METADATA_KEY)
        .with_context(|| format!("{} has no `{METADATA_KEY}` metadata", args.model.display()))?;
    let mut meta = ModelMeta::from_json(json)?;
    if !args.set.is_empty() {
        set_by_hand(&mut meta, &args.set)?;
        for c in &meta.classes {
            outln!("{}: {}", c.name, c.score.unwrap_or_default())?;
        }
    } else {
        choose(&args, &mut meta)?;
    }
    if let Some(out) = &args.write {
        meta.validate()?;
        complex_yolo::onnx::set_metadata(&mut proto, METADATA_KEY, &meta.to_json());
        complex_yolo::onnx::write_model(&proto, out)
            .with_context(|| format!("writing {}", out.display()))?;
        eprintln!("wrote {} with the thresholds above", out.display());
    }
    Ok(())
}

/// Chooses every class's threshold of `meta` on the frames by the declared rule.
fn choose(args: &Args, meta: &mut ModelMeta) -> anyhow::Result<()> {
    let (Some(data), Some(pred)) = (&args.data, &args.pred) else {
        anyhow::bail!("--data and --pred are needed unless --set gives the thresholds");
    };
    let budget = budgets(&args.budget)?;
    let grid = grid(args.from, args.to, args.step)?;
    let ds = Dataset::open(data, args.split.as_deref())
        .with_context(|| format!("opening dataset {}", data.display()))?;
    let p = eval::data::load_prediction_dir(&ds, pred)?;
    anyhow::ensure!(
        p.missing.len() < ds.ids.len(),
        "{} has no prediction file for any frame of the split",
        pred.display()
    );
    let fov: Fov = args.fov.into();
    let frames: Vec<PreparedFrame> = p
        .frames
        .into_iter()
        .map(|f| PreparedFrame::with_filters(f, Some(&meta.bev.region), fov))
        .collect();
    outln!(
        "{} frames; rule: per class, the lowest threshold of {:?}..{:?} (step {}) whose false \
         positives a frame stay within the budget\n",
        frames.len(),
        grid.first().unwrap_or(&0.0),
        grid.last().unwrap_or(&0.0),
        args.step
    )?;
    outln!(
        "| Class | Budget FP/frame | Threshold | TP | FP | FN | FP/frame | Recall | \
         leave-one-out TP / FP / FN | leave-one-out recall, FP/frame |"
    )?;
    outln!("|---|---|---|---|---|---|---|---|---|---|")?;
    let n = frames.len().max(1) as f64;
    for class in meta.classes.iter_mut() {
        let b = budget.get(&class.name).copied().unwrap_or(0.1);
        let c = operating::choose(&frames, &class.name, b, &grid);
        let loo = operating::leave_one_out(&frames, &class.name, b, &grid);
        let r = |v: Option<f64>| v.map_or_else(|| "—".to_string(), |v| format!("{v:.2}"));
        outln!(
            "| {} | {b} | {}{} | {} | {} | {} | {:.2} | {} | {} / {} / {} | {}, {:.2} |",
            class.name,
            c.threshold,
            if c.met { "" } else { " (budget not met)" },
            c.counts[0],
            c.counts[1],
            c.counts[2],
            c.fp_per_frame,
            r(c.recall),
            loo[0],
            loo[1],
            loo[2],
            r(operating::figures(loo).1),
            loo[1] as f64 / n
        )?;
        class.score = Some(c.threshold);
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_and_budgets_parse() {
        assert_eq!(
            grid(0.1, 0.3, 0.05).unwrap(),
            vec![0.1, 0.15, 0.2, 0.25, 0.3]
        );
        assert!(grid(0.5, 0.3, 0.05).is_err());
        let b = budgets(&["Car=0.3".into(), " Cyclist = 0 ".into()]).unwrap();
        assert_eq!(b["Car"], 0.3);
        assert_eq!(b["Cyclist"], 0.0);
        assert!(budgets(&["Car".into()]).is_err());
        assert!(budgets(&["Car=-1".into()]).is_err());
    }

    #[test]
    fn thresholds_set_by_hand_name_every_class_once() {
        let model = concat!(env!("CARGO_MANIFEST_DIR"), "/models/complex-yolo-v1.onnx");
        let proto = complex_yolo::onnx::read_model(std::path::Path::new(model)).unwrap();
        let info = complex_yolo::onnx::ModelInfo::from_proto(&proto).unwrap();
        let mut meta = ModelMeta::from_json(&info.metadata[METADATA_KEY]).unwrap();
        let set = |m: &mut ModelMeta, s: &str| {
            set_by_hand(m, &s.split(',').map(String::from).collect::<Vec<_>>())
        };
        set(&mut meta, "Car=0.4,Pedestrian=0.8,Cyclist=0.4").unwrap();
        let scores: Vec<Option<f32>> = meta.classes.iter().map(|c| c.score).collect();
        assert_eq!(scores, [Some(0.4), Some(0.8), Some(0.4)]);
        for (bad, why) in [
            ("Car=0.4,Pedestrian=0.8", "no threshold for class Cyclist"),
            (
                "Car=0.4,Pedestrian=0.8,Cyclist=0.4,Truck=0.5",
                "no such class",
            ),
            ("Car=0.4,Car=0.5,Pedestrian=0.8,Cyclist=0.4", "twice"),
            ("Car=1.5,Pedestrian=0.8,Cyclist=0.4", "[0, 1]"),
            ("Car=x,Pedestrian=0.8,Cyclist=0.4", "not a number"),
        ] {
            let mut m = meta.clone();
            let e = set(&mut m, bad).unwrap_err().to_string();
            assert!(e.contains(why), "{bad}: {e}");
            assert_eq!(m.classes[0].score, Some(0.4), "{bad}: nothing changed");
        }
    }
}
