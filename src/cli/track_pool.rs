//! `cyolo track-pool`: one figure from several `cyolo track-eval` runs.
//!
//! A site's figure, or a test over several sensors, is the evaluations' counts summed
//! (MOTA, IDF1 and recall of the sums, not a mean of per-set ratios: a set with more
//! ground truth weighs more). Each input is a `track_eval.json` or the `--out` folder
//! holding one. The runs must have scored the same way (the same model file, region,
//! range, camera-view filter, match distances and first counted frame, `--score-from`), or
//! the sum means nothing and the command refuses, naming the setting. Cover, background
//! and tracker settings may differ (a site's sensors may be set up differently); the
//! header lists the values seen.
//!
//! Prints per-set rows, the pooled per-class MOT table, recall by range band and motion,
//! and the persistent false tracks summed; `--out` writes `track_pool.json` and
//! `track_pool.md`.

use anyhow::{Context, bail};
use clap::Parser;
use complex_yolo::track::mot::{MotCounts, markdown_breakdown, markdown_table};
use std::collections::BTreeSet;
use std::path::{Path, PathBuf};

/// The settings that must agree for counts to be summed.
const SAME: [&str; 5] = ["model", "region", "range_m", "camera_fov", "match_m"];

/// The settings listed, when they differ, but allowed to.
const LISTED: [&str; 2] = ["cover", "background"];

/// The order classes are shown in; others follow by name.
const CLASS_ORDER: [&str; 3] = ["Car", "Pedestrian", "Cyclist"];

#[derive(Parser, Debug)]
pub struct Args {
    /// `track_eval.json` files, or `cyolo track-eval --out` folders holding one (at least
    /// one; every path once). Comma separated in the environment variable.
    #[arg(
        required = true,
        env = "CYOLO_TRACK_POOL_INPUTS",
        value_delimiter = ','
    )]
    pub inputs: Vec<PathBuf>,
    /// Output directory for track_pool.json and track_pool.md (nothing written when
    /// absent).
    #[arg(long, env = "CYOLO_TRACK_POOL_OUT")]
    pub out: Option<PathBuf>,
}

/// One input, read.
struct Set {
    path: PathBuf,
    json: serde_json::Value,
    classes: Vec<(String, MotCounts)>,
    overall: MotCounts,
}

fn counts(v: &serde_json::Value, what: &str, path: &Path) -> anyhow::Result<MotCounts> {
    serde_json::from_value(v.clone()).with_context(|| {
        format!(
            "{}: {what} is not a track-eval count object (made by an older cyolo without \
             the recall breakdown? run cyolo track-eval again)",
            path.display()
        )
    })
}

fn read(input: &Path) -> anyhow::Result<Set> {
    let path = if input.is_dir() {
        input.join("track_eval.json")
    } else {
        input.to_path_buf()
    };
    let text = std::fs::read_to_string(&path).with_context(|| {
        format!(
            "reading {} (a track_eval.json or its folder)",
            path.display()
        )
    })?;
    let json: serde_json::Value =
        serde_json::from_str(&text).with_context(|| format!("{} is not JSON", path.display()))?;
    let Some(map) = json.get("classes").and_then(|c| c.as_object()) else {
        bail!(
            "{}: no \"classes\" object; not a track_eval.json",
            path.display()
        );
    };
    let mut classes = Vec::with_capacity(map.len());
    for (name, v) in map {
        classes.push((name.clone(), counts(v, &format!("classes.{name}"), &path)?));
    }
    let overall = match json.get("overall") {
        Some(v) => counts(v, "overall", &path)?,
        None => bail!(
            "{}: no \"overall\" counts; not a track_eval.json",
            path.display()
        ),
    };
    Ok(Set {
        path,
        json,
        classes,
        overall,
    })
}

fn false_track(j: &serde_json::Value, key: &str) -> u64 {
    j["false_tracks"][key].as_u64().unwrap_or(0)
}

fn class_rank(name: &str) -> (usize, String) {
    let i = CLASS_ORDER.iter().position(|c| *c == name);
    (i.unwrap_or(CLASS_ORDER.len()), name.to_string())
}

/// The pooled report of `sets` (already checked to agree): Markdown and JSON.
fn pool(sets: &[Set]) -> (String, serde_json::Value) {
    let mut names: Vec<String> = sets
        .iter()
        .flat_map(|s| s.classes.iter().map(|(c, _)| c.clone()))
        .collect::<BTreeSet<_>>()
        .into_iter()
        .collect();
    names.sort_by_key(|n| class_rank(n));
    let mut rows: Vec<(String, MotCounts)> = names
        .iter()
        .map(|n| {
            let mut sum = MotCounts::default();
            for s in sets {
                if let Some((_, c)) = s.classes.iter().find(|(c, _)| c == n) {
                    sum.add(c);
                }
            }
            (n.clone(), sum)
        })
        .collect();
    let mut overall = MotCounts::default();
    for s in sets {
        overall.add(&s.overall);
    }
    rows.push(("overall".to_string(), overall));

    let pct = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{:.1}", 100.0 * v));
    let num = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{v:.3}"));
    let frames = |j: &serde_json::Value| j["frames"].as_u64().unwrap_or(0);
    let keys = [
        "persistent",
        "static_structure_counted",
        "static_structure_marked_static",
    ];
    let summed: Vec<u64> = keys
        .iter()
        .map(|k| sets.iter().map(|s| false_track(&s.json, k)).sum())
        .collect();

    let first = &sets[0].json;
    let total_frames: u64 = sets.iter().map(|s| frames(&s.json)).sum();
    // Each listed setting's values over the runs.
    let seen: Vec<(&str, Vec<String>)> = LISTED
        .iter()
        .map(|k| {
            let values: BTreeSet<String> = sets
                .iter()
                .map(|s| s.json[*k].as_str().unwrap_or("?").to_string())
                .collect();
            (*k, values.into_iter().collect())
        })
        .collect();
    let listed = seen
        .iter()
        .map(|(k, values)| format!("{k} {}", values.join(" / ")))
        .collect::<Vec<_>>()
        .join(", ");
    let mut md = format!(
        "Pooled over {} track-eval runs ({} frames): model {}, region {}{}{}, {listed}; \
         counts summed, ratios of the sums.\n\n| data | frames | MOTA % | IDF1 % | recall | \
         FP | FN | IDSW | static false tracks counted |\n|---|---|---|---|---|---|---|---|---|\n",
        sets.len(),
        total_frames,
        first["model"].as_str().unwrap_or("?"),
        first["region"].as_str().unwrap_or("?"),
        first["range_m"]
            .as_f64()
            .map_or(String::new(), |r| format!(" {r} m")),
        match first["score_from_frame"].as_u64() {
            Some(n) if n > 0 => format!(", counted from frame {n} of each sequence"),
            _ => String::new(),
        },
    );
    let set_row = |name: &str, n: u64, c: &MotCounts, counted: u64| {
        format!(
            "| {name} | {n} | {} | {} | {} | {} | {} | {} | {counted} |\n",
            pct(c.mota()),
            pct(c.idf1()),
            num(c.recall()),
            c.false_positives,
            c.misses,
            c.id_switches,
        )
    };
    for s in sets {
        let name = s.json["data"].as_str().unwrap_or("?");
        md.push_str(&set_row(
            name,
            frames(&s.json),
            &s.overall,
            false_track(&s.json, keys[1]),
        ));
    }
    md.push_str(&set_row("**pooled**", total_frames, &overall, summed[1]));
    let recalls = rows
        .iter()
        .map(|(c, n)| format!("{c} {}", num(n.recall())))
        .collect::<Vec<_>>()
        .join(", ");
    md.push_str(&format!(
        "\n{}\nRecall: {recalls}.\n\nPersistent false tracks, summed: {}; of them on static \
         structure: {} counted as traffic, {} marked static.\n\nRecall by the ground truth's \
         distance from the sensor and by motion, matched / boxes:\n\n{}",
        markdown_table(&rows),
        summed[0],
        summed[1],
        summed[2],
        markdown_breakdown(
            &rows
                .iter()
                .map(|(c, n)| (c.clone(), n.breakdown))
                .collect::<Vec<_>>()
        ),
    ));

    let summary = |c: &MotCounts| serde_json::to_value(c.summary()).unwrap_or_default();
    let mut json = serde_json::json!({
        "inputs": sets.iter().map(|s| s.path.display().to_string()).collect::<Vec<_>>(),
        "frames": total_frames,
        "classes": rows[..rows.len() - 1]
            .iter()
            .map(|(c, n)| (c.clone(), summary(n)))
            .collect::<serde_json::Map<_, _>>(),
        "overall": summary(&overall),
        "false_tracks": keys
            .iter()
            .zip(&summed)
            .map(|(k, v)| (k.to_string(), serde_json::json!(v)))
            .collect::<serde_json::Map<_, _>>(),
        "sets": sets
            .iter()
            .map(|s| serde_json::json!({
                "path": s.path.display().to_string(),
                "data": s.json["data"],
                "frames": frames(&s.json),
                "overall": summary(&s.overall),
            }))
            .collect::<Vec<_>>(),
    });
    for k in SAME {
        json[k] = first[k].clone();
    }
    for (k, values) in &seen {
        json[*k] = match values.len() {
            1 => first[*k].clone(),
            _ => serde_json::json!("mixed"),
        };
    }
    (md, json)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let mut seen = BTreeSet::new();
    let mut sets = Vec::with_capacity(args.inputs.len());
    for input in &args.inputs {
        let set = read(input)?;
        let key = std::fs::canonicalize(&set.path).unwrap_or(set.path.clone());
        if !seen.insert(key) {
            bail!(
                "{} is given twice: each evaluation counts once",
                set.path.display()
            );
        }
        sets.push(set);
    }
    // The same model name may be two files (a fine-tune keeps its parent's name).
    let model_file = |s: &Set| {
        let path = PathBuf::from(s.json["model_path"].as_str().unwrap_or_default());
        std::fs::canonicalize(&path).unwrap_or(path)
    };
    let first = &sets[0];
    for s in &sets[1..] {
        let differs = SAME
            .iter()
            .find(|k| s.json[**k] != first.json[**k])
            .map(|k| (*k, &s.json[*k], &first.json[*k]))
            .or_else(|| {
                (model_file(s) != model_file(first)).then(|| {
                    (
                        "model files",
                        &s.json["model_path"],
                        &first.json["model_path"],
                    )
                })
            });
        // Counted from the same frame of each sequence (a file from before the flag: 0).
        let from = |s: &Set| s.json["score_from_frame"].as_u64().unwrap_or(0);
        let differs = differs.or_else(|| {
            (from(s) != from(first)).then(|| {
                (
                    "first counted frames",
                    &s.json["score_from_frame"],
                    &first.json["score_from_frame"],
                )
            })
        });
        if let Some((what, theirs, ours)) = differs {
            bail!(
                "{} and {} were scored with different {what} ({ours} against {theirs}): their \
                 counts do not add up to one figure",
                first.path.display(),
                s.path.display(),
            );
        }
    }
    let (md, json) = pool(&sets);
    out!("{md}")?;
    if let Some(dir) = &args.out {
        super::track_eval::write_report(dir, "track_pool", &json, &md)?;
    }
    Ok(())
}
