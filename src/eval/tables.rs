//! The evaluation report as Markdown tables and JSON.
//!
//! - AP tables, one per IoU set: a row per metric and class, `AP|R40 (AP|R11)` for
//!   easy / moderate / hard, and the ground-truth count per difficulty.
//! - False positives per frame at the model's default score threshold, per class and in
//!   total, beside BEV AP at IoU 0.5, Moderate (see [`super::fp`]), with frame-bootstrap
//!   intervals when the report has them ([`super::bootstrap`]).
//! - The operating point ([`super::operating`]): precision, recall, F1 and false positives
//!   per frame at each class's serving score, overall, by distance band and by heading,
//!   with frame-bootstrap intervals when the report has them.
//! - Table 4.1 (the thesis's): precision, recall, F1 and AP at BEV IoU 0.5 per class and
//!   difficulty, at the model's default score threshold.
//! - Table 4.2 (the thesis's comparison): model, FPS over the evaluation run and BEV
//!   AP|R11 at the official IoU per class and difficulty, one row per report (this one
//!   first, then any earlier `eval.json` given for comparison). R11 is what the
//!   Complex-YOLO papers report.

use super::bootstrap::Interval;
use super::{Difficulty, EvalReport, Fov, IouSet, Metric, fp, kitti_ap};
use std::fmt::Write;

fn pct(v: Option<f64>) -> String {
    v.map_or_else(|| "—".to_string(), |v| format!("{v:.2}"))
}

fn metric_label(m: Metric) -> &'static str {
    match m {
        Metric::Image => "2D",
        Metric::Bev => "BEV",
        Metric::Box3d => "3D",
    }
}

fn iou_caption(report: &EvalReport, set: IouSet) -> String {
    let parts: Vec<String> = report
        .config
        .classes
        .iter()
        .map(|c| format!("{c} {}", set.min_overlap(c)))
        .collect();
    format!("{} IoU ({})", set.name(), parts.join(", "))
}

/// The evaluation region for the header line.
fn region_caption(region: Option<&crate::model::Region>) -> String {
    match region {
        None => "all labelled objects (official)".to_string(),
        Some(r) => format!(
            "inside x ∈ [{}, {}), y ∈ ({}, {}] m (LiDAR frame; objects outside ignored)",
            r.x_min, r.x_max, r.y_min, r.y_max
        ),
    }
}

/// The camera field-of-view filter for the header line.
fn fov_caption(fov: Fov) -> &'static str {
    match fov {
        Fov::All => "all directions",
        Fov::Camera => "camera image only (objects outside ignored)",
    }
}

/// The whole report as Markdown; `compare` adds rows to the comparison table.
pub fn markdown(report: &EvalReport, compare: &[EvalReport]) -> String {
    let mut s = String::new();
    let _ = writeln!(s, "# KITTI object evaluation\n");
    let _ = writeln!(
        s,
        "{} frames · detections: `{}` · DontCare: {} · region: {} · field of view: {} · \
         AP as R40 (R11), percent\n",
        report.frames,
        report.run.model,
        match report.config.dontcare {
            super::DontCarePolicy::Devkit => "devkit (2D metric only)",
            super::DontCarePolicy::AllMetrics => "all metrics (2D image rule)",
        },
        region_caption(report.config.region.as_ref()),
        fov_caption(report.config.fov)
    );
    let few = report
        .entries
        .iter()
        .any(|e| e.curve.n_gt > 0 && e.curve.n_gt < kitti_ap::N_SAMPLE_PTS);
    if few {
        let _ = writeln!(
            s,
            "> Some classes have fewer than {} ground-truth objects: the devkit's recall \
             thresholds (one per true positive at most) cannot reach all 41 steps, so AP \
             is understated even for perfect detections.\n",
            kitti_ap::N_SAMPLE_PTS
        );
    }
    for set in IouSet::ALL {
        let _ = writeln!(s, "## AP, {}\n", iou_caption(report, set));
        let _ = writeln!(
            s,
            "| Metric | Class | Easy | Moderate | Hard | GT (E/M/H) |"
        );
        let _ = writeln!(s, "|---|---|---|---|---|---|");
        let metrics = Metric::ALL
            .into_iter()
            .filter(|m| report.has_2d || *m != Metric::Image);
        for metric in metrics {
            for class in &report.config.classes {
                let mut cells = Vec::new();
                let mut gts = Vec::new();
                let mut aos = Vec::new();
                for d in Difficulty::ALL {
                    match report.entry(class, metric, set, d) {
                        Some(e) => {
                            cells.push(format!(
                                "{} ({})",
                                pct(e.curve.ap_r40),
                                pct(e.curve.ap_r11)
                            ));
                            gts.push(e.curve.n_gt.to_string());
                            if e.curve.aos.is_some() {
                                aos.push(format!(
                                    "{} ({})",
                                    pct(e.curve.aos_r40),
                                    pct(e.curve.aos_r11)
                                ));
                            }
                        }
                        None => {
                            cells.push("—".into());
                            gts.push("—".into());
                        }
                    }
                }
                let _ = writeln!(
                    s,
                    "| {} | {class} | {} | {} |",
                    metric_label(metric),
                    cells.join(" | "),
                    gts.join("/")
                );
                if aos.len() == 3 {
                    let _ = writeln!(
                        s,
                        "| AOS | {class} | {} | {} |",
                        aos.join(" | "),
                        gts.join("/")
                    );
                }
            }
        }
        s.push('\n');
    }
    fp_table(&mut s, report);
    operating_table(&mut s, report);
    table41(&mut s, report);
    table42(&mut s, report, compare);
    s
}

/// `[lo–hi]` of a bootstrap interval with `digits` decimals, or "—".
fn interval(i: Option<&Interval>, digits: usize) -> String {
    i.map_or_else(
        || "—".to_string(),
        |i| format!("{:.digits$}–{:.digits$}", i.lo, i.hi),
    )
}

/// False positives per frame beside BEV AP at IoU 0.5 (Moderate, R40 (R11)), and their
/// bootstrap intervals when the report has them.
fn fp_table(s: &mut String, report: &EvalReport) {
    let Some(first) = report.fp_per_frame.first() else {
        return;
    };
    let boot = report
        .fp_per_frame
        .iter()
        .find_map(|r| r.interval)
        .or_else(|| report.sampled.iter().find_map(|r| r.interval_r40));
    let (col, extra) = match &boot {
        Some(i) => (format!(" {:.0} % interval |", 100.0 * i.level), "---|---|"),
        None => (String::new(), ""),
    };
    let _ = writeln!(
        s,
        "## False positives per frame, {}\n\n\
         Detections at or above the model's default score that match no ground truth \
         (BEV IoU {}, {}; not counted: detections on ignored or neighbouring-class ground \
         truth, on DontCare regions, or lower than {} px in the image), over all {} frames.\n\n\
         | Class | FP | FP / frame |{col} BEV AP IoU 0.5, {} | recall-sampled AP |{col}\n\
         |---|---|---|---|---|{extra}",
        if report.config.class_thresholds.is_empty() {
            format!("score ≥ {}", first.score_threshold)
        } else {
            "each class at its serving score".to_string()
        },
        first.min_overlap,
        first.difficulty.name(),
        first.difficulty.min_height(),
        first.frames,
        first.difficulty.name()
    );
    for r in &report.fp_per_frame {
        let (ap, sampled, sampled_interval) = if r.class == fp::ALL_CLASSES {
            (String::new(), String::new(), String::new())
        } else {
            let row = report.sampled(&r.class, r.difficulty);
            (
                report
                    .entry(&r.class, Metric::Bev, IouSet::Iou50, r.difficulty)
                    .map_or_else(
                        || "—".to_string(),
                        |e| format!("{} ({})", pct(e.curve.ap_r40), pct(e.curve.ap_r11)),
                    ),
                row.map_or_else(
                    || "—".to_string(),
                    |e| format!("{} ({})", pct(e.ap_r40), pct(e.ap_r11)),
                ),
                interval(row.and_then(|e| e.interval_r40.as_ref()), 1),
            )
        };
        let (fp_cell, ap_cell) = if boot.is_some() {
            (
                format!(" {} |", interval(r.interval.as_ref(), 2)),
                format!(" {sampled_interval} |"),
            )
        } else {
            (String::new(), String::new())
        };
        let _ = writeln!(
            s,
            "| {} | {} | {:.2} |{fp_cell} {ap} | {sampled} |{ap_cell}",
            if report.config.class_thresholds.is_empty() || r.class == fp::ALL_CLASSES {
                r.class.clone()
            } else {
                format!("{} (score ≥ {})", r.class, r.score_threshold)
            },
            r.fp,
            r.fp_per_frame
        );
    }
    s.push('\n');
    if !report.sampled.is_empty() {
        let _ = writeln!(
            s,
            "Recall-sampled AP takes precision at every detection score and averages the \
             interpolated precision over recall i/40 (i/10): the devkit's AP samples one \
             score threshold per true positive, which caps it on sets with fewer than {} \
             objects. On large sets the two agree.\n",
            kitti_ap::N_SAMPLE_PTS
        );
    }
    if let Some(i) = boot {
        let _ = writeln!(
            s,
            "Intervals: the {:.0}th to {:.0}th percentile over {} draws of {} frames with \
             replacement from these (a frame bootstrap of the FP rate and of the \
             recall-sampled AP|R40): how far the figure could move on another set of frames \
             like these.\n",
            100.0 * (1.0 - i.level) / 2.0,
            100.0 * (1.0 + i.level) / 2.0,
            report.config.bootstrap,
            report.frames
        );
    }
}

/// `0.75` and, with an interval, ` [0.50–1.00]`; "—" when undefined.
fn ratio_cell(v: Option<f64>, i: Option<&Interval>) -> String {
    match (v, i) {
        (None, _) => "—".to_string(),
        (Some(v), None) => format!("{v:.2}"),
        (Some(v), Some(i)) => format!("{v:.2} [{}]", interval(Some(i), 2)),
    }
}

/// The operating point: a row per class and slice.
fn operating_table(s: &mut String, report: &EvalReport) {
    if report.operating.is_empty() {
        return;
    }
    let _ = writeln!(
        s,
        "## Operating point: what the model returns at its serving score\n\n\
         Each class at its own default score (the model's metadata, or \
         `--score-threshold`); BEV IoU {}, every labelled object ({} difficulty: no height, \
         occlusion or truncation limit); DontCare regions take the detections on them. \
         Distance bands by the centre's ground range from the sensor; headings by the box's \
         yaw against the sensor's forward axis (away ≤ 45°, oncoming ≥ 135°), which sort the \
         ground truth only, so they give recall only (a box's footprint is the same whichever \
         way it points).{}\n\n\
         | Class | Slice | Score ≥ | TP | FP | FN | Precision | Recall | F1 | FP / frame |\n\
         |---|---|---|---|---|---|---|---|---|---|",
        super::operating::MIN_OVERLAP,
        super::operating::DIFFICULTY.name(),
        if report.operating.iter().any(|r| r.recall_interval.is_some()) {
            format!(
                " In brackets: the frame bootstrap's {:.0} % interval.",
                100.0 * super::bootstrap::LEVEL
            )
        } else {
            String::new()
        },
    );
    for class in &report.config.classes {
        for r in report
            .operating
            .iter()
            .filter(|r| r.class.eq_ignore_ascii_case(class))
        {
            let _ = writeln!(
                s,
                "| {} | {} | {} | {} | {} | {} | {} | {} | {} | {} |",
                r.class,
                r.slice,
                r.score_threshold,
                r.tp,
                r.fp.map_or_else(|| "—".to_string(), |v| v.to_string()),
                r.fn_,
                ratio_cell(r.precision, r.precision_interval.as_ref()),
                ratio_cell(r.recall, r.recall_interval.as_ref()),
                ratio_cell(r.f1, r.f1_interval.as_ref()),
                r.fp_per_frame
                    .map_or_else(|| "—".to_string(), |v| format!("{v:.2}"))
            );
        }
    }
    s.push('\n');
}

/// One line for a terminal: BEV AP@0.5 Moderate R40 and FP / frame per class, and the
/// filters used.
pub fn summary(report: &EvalReport) -> String {
    let mut parts = Vec::new();
    for class in &report.config.classes {
        let ap = pct(report.ap_r40(class, Metric::Bev, IouSet::Iou50, Difficulty::Moderate));
        let fpf = report
            .fp_per_frame(class)
            .map_or_else(|| "—".to_string(), |r| format!("{:.2}", r.fp_per_frame));
        let row = report.sampled(class, Difficulty::Moderate);
        let mut sampled = pct(row.and_then(|r| r.ap_r40));
        if let Some(i) = row.and_then(|r| r.interval_r40.as_ref()) {
            let _ = write!(sampled, " [{}]", interval(Some(i), 1));
        }
        parts.push(format!(
            "{class} AP {ap} (recall-sampled {sampled}), FP/frame {fpf}"
        ));
    }
    if let Some(all) = report.fp_per_frame(fp::ALL_CLASSES) {
        parts.push(format!("all FP/frame {:.2}", all.fp_per_frame));
    }
    for class in &report.config.classes {
        let Some(all) = report.operating(class, "all") else {
            continue;
        };
        let bands: Vec<String> = super::operating::BANDS
            .iter()
            .map(|&(a, b)| super::operating::Slice::Band(a, b).name())
            .filter_map(|name| {
                let r = report.operating(class, &name)?;
                Some(format!("{name} {}", ratio_cell(r.recall, None)))
            })
            .collect();
        parts.push(format!(
            "{class} at score ≥ {}: P {} R {} F1 {} (recall {})",
            all.score_threshold,
            ratio_cell(all.precision, all.precision_interval.as_ref()),
            ratio_cell(all.recall, all.recall_interval.as_ref()),
            ratio_cell(all.f1, None),
            bands.join(", ")
        ));
    }
    let threshold = if report.config.class_thresholds.is_empty() {
        format!("score ≥ {}", report.config.score_threshold)
    } else {
        "each class's serving score".to_string()
    };
    format!(
        "{} frames, BEV IoU 0.5 moderate (AP R40; FP at {threshold}), region: {}, \
         field of view: {}: {}",
        report.frames,
        if report.config.region.is_some() {
            "model"
        } else {
            "all"
        },
        report.config.fov.name(),
        parts.join("; ")
    )
}

fn table41(s: &mut String, report: &EvalReport) {
    let threshold = report.table41.first().map_or(0.0, |r| r.score_threshold);
    let _ = writeln!(
        s,
        "## Table 4.1: BEV IoU 0.5, score ≥ {threshold}\n\n\
         | Class | Difficulty | TP | FP | FN | Precision | Recall | F1 | AP R40 | AP R11 |\n\
         |---|---|---|---|---|---|---|---|---|---|"
    );
    for r in &report.table41 {
        let _ = writeln!(
            s,
            "| {} | {} | {} | {} | {} | {:.4} | {:.4} | {:.4} | {} | {} |",
            r.class,
            r.difficulty.name(),
            r.tp,
            r.fp,
            r.fn_,
            r.precision,
            r.recall,
            r.f1,
            pct(r.ap_r40),
            pct(r.ap_r11)
        );
    }
    s.push('\n');
}

fn table42(s: &mut String, report: &EvalReport, compare: &[EvalReport]) {
    let classes = &report.config.classes;
    let _ = writeln!(
        s,
        "## Table 4.2: comparison, BEV AP|R11 at the official IoU (easy / moderate / hard)\n"
    );
    let mut head = "| Model | FPS |".to_string();
    let mut rule = "|---|---|".to_string();
    for c in classes {
        let _ = write!(head, " {c} |");
        rule.push_str("---|");
    }
    let _ = writeln!(s, "{head}\n{rule}");
    for r in std::iter::once(report).chain(compare) {
        let fps = r.run.fps.map_or_else(|| "—".into(), |f| format!("{f:.1}"));
        let mut row = format!("| {} | {fps} |", r.run.model);
        for c in classes {
            let v: Vec<String> = Difficulty::ALL
                .iter()
                .map(|&d| pct(r.ap_r11(c, Metric::Bev, IouSet::Official, d)))
                .collect();
            let _ = write!(row, " {} |", v.join(" / "));
        }
        let _ = writeln!(s, "{row}");
    }
}

/// The report as pretty-printed JSON (every curve included).
pub fn json(report: &EvalReport) -> String {
    serde_json::to_string_pretty(report).unwrap_or_else(|e| format!("{{\"error\":\"{e}\"}}"))
}

/// Reads a report written by [`json`].
pub fn from_json(text: &str) -> Result<EvalReport, serde_json::Error> {
    serde_json::from_str(text)
}
