//! The epoch loop behind [`super::train`] and [`super::resume`]: data, steps, logs,
//! validation, checkpoints and the final export.

use super::*;

struct Progress {
    enabled: bool,
    tty: bool,
    last: Instant,
}

impl Progress {
    fn line(&mut self, text: &str, force: bool) {
        if !self.enabled {
            return;
        }
        let mut err = std::io::stderr().lock();
        if self.tty {
            let _ = write!(err, "\r{text:<132}");
            if force {
                let _ = writeln!(err);
            }
        } else if force || self.last.elapsed().as_secs_f64() >= 10.0 {
            let _ = writeln!(err, "{text}");
            self.last = Instant::now();
        }
        let _ = err.flush();
    }
}

/// A 20-cell text bar for `done` of `total`, e.g. `[#####---------------]`.
fn bar(done: usize, total: usize) -> String {
    const CELLS: usize = 20;
    let filled = (done.min(total) * CELLS)
        .checked_div(total)
        .unwrap_or(CELLS);
    format!("[{}{}]", "#".repeat(filled), "-".repeat(CELLS - filled))
}

/// `path` and split of a source, for logs.
fn source_name(src: &FrameSource) -> String {
    match src.split() {
        Some(split) => format!("{}:{}", src.root().display(), split),
        None => src.root().display().to_string(),
    }
}

/// Mean mAP over the sources and, per class, the mean over the sources that have it.
fn combine(vals: &[SourceVal], classes: usize) -> (Option<f32>, Vec<Option<f32>>) {
    let mean = |v: Vec<f32>| (!v.is_empty()).then(|| v.iter().sum::<f32>() / v.len() as f32);
    let map = mean(vals.iter().filter_map(|v| v.map).collect());
    let ap = (0..classes)
        .map(|c| {
            mean(
                vals.iter()
                    .filter_map(|v| v.ap.get(c).copied().flatten())
                    .collect(),
            )
        })
        .collect();
    (map, ap)
}

/// The training mix and the validation sources of `cfg`.
fn open_sources(
    cfg: &TrainConfig,
    meta: &ModelMeta,
    progress: bool,
) -> Result<(Mix, Vec<Arc<FrameSource>>), TrainError> {
    let mut train = Vec::new();
    let mut val = Vec::new();
    for sc in cfg.data_sources() {
        let root = PathBuf::from(&sc.path);
        if let Some(split) = sc.train() {
            let mut src = FrameSource::open_with(&root, split, meta, sc.fov)?;
            if sc.level {
                src = src.levelled()?;
            }
            train.push((Arc::new(src), sc.weight));
        }
        if let Some(name) = sc.val() {
            match FrameSource::open_with(&root, Some(name), meta, sc.fov) {
                Ok(src) => val.push(Arc::new(if sc.level { src.levelled()? } else { src })),
                // A dataset without that split (or an empty one) is not validated.
                Err(e @ (DataError::Open { .. } | DataError::Empty { .. })) => {
                    if progress {
                        eprintln!("warning: {e}; not validating {}", sc.path);
                    }
                }
                Err(e) => return Err(e.into()),
            }
        }
    }
    let paste = cfg.paste.enabled.then(|| {
        let srcs: Vec<Arc<FrameSource>> = train.iter().map(|(s, _)| s.clone()).collect();
        GtDatabase::build(&srcs, &cfg.paste)
    });
    let mut mix = Mix::new(train, cfg.epoch_frames)?;
    if let Some(db) = paste {
        let db = db?;
        if progress {
            let counts: Vec<String> = meta
                .class_names()
                .iter()
                .enumerate()
                .map(|(c, name)| {
                    let (r, s) = db.counts(c);
                    format!("{name} {r} real + {s} simulated")
                })
                .collect();
            eprintln!("paste database: {}", counts.join(", "));
        }
        mix = mix.with_paste(Arc::new(db), cfg.paste.clone());
    }
    Ok((mix, val))
}

fn data_description(cfg: &TrainConfig, mix: &Mix) -> String {
    if !cfg.data_description.is_empty() {
        return cfg.data_description.clone();
    }
    let parts: Vec<String> = mix
        .sources()
        .iter()
        .map(|(src, w)| {
            let root = src.root();
            let synth = [root.join("synth.json"), root.join("../synth.json")]
                .iter()
                .find_map(|p| std::fs::read_to_string(p).ok())
                .and_then(|t| serde_json::from_str::<serde_json::Value>(&t).ok())
                .map(|v| {
                    let c = &v["config"];
                    format!(
                        "synth seed={} frames={} ",
                        c["seed"].as_u64().map_or("?".into(), |s| s.to_string()),
                        c["frames"].as_u64().map_or("?".into(), |s| s.to_string())
                    )
                })
                .unwrap_or_default();
            format!(
                "{synth}KITTI-format {} ({} frames, weight {w})",
                source_name(src),
                src.len()
            )
        })
        .collect();
    let paste = if cfg.paste.enabled {
        "; object pasting"
    } else {
        ""
    };
    format!("{}{paste}", parts.join(" + "))
}

pub(super) fn run_epochs(
    cfg: TrainConfig,
    mut state: RunState,
    run_dir: &Path,
    opts: &RunOptions,
) -> Result<TrainReport, TrainError> {
    let device = Device::flex().autodiff();
    let meta = cfg.net.meta(Provenance::default());
    let (mix, val_srcs) = open_sources(&cfg, &meta, opts.progress)?;
    let mix = Arc::new(mix);
    let loader_cfg = LoaderConfig {
        batch_size: cfg.batch_size,
        workers: cfg.workers.max(1),
        prefetch: 2 * cfg.workers.max(1),
        shuffle: true,
        drop_last: true,
        augment: cfg.augment.enabled.then(|| cfg.augment.clone()),
        seed: cfg.seed,
        ignore_iou: (cfg.ignore_iou > 0.0).then_some(cfg.ignore_iou),
    };
    let mut steps_per_epoch =
        crate::train::data::loader::epoch_batches(mix.len(), &loader_cfg, 0).len();
    if cfg.max_steps_per_epoch > 0 {
        steps_per_epoch = steps_per_epoch.min(cfg.max_steps_per_epoch);
    }
    let total_steps = steps_per_epoch * cfg.epochs;
    let warmup = (cfg.warmup_epochs * steps_per_epoch as f64).round() as usize;

    let (mut model, mut optim) = if state.epochs_done > 0 {
        let dir = checkpoint_dir(run_dir, state.epochs_done);
        let (model, _, _) = export::load_checkpoint(&dir, &device)?;
        let optim_path = dir.join(OPTIMIZER_FILE);
        let optim = adam(&cfg).load(&optim_path).map_err(|e| TrainError::File {
            path: optim_path.clone(),
            msg: e.to_string(),
        })?;
        (model.train(), optim)
    } else if !cfg.init_from.is_empty() {
        // The activation is not a weight: a Mish checkpoint fine-tunes as a LeakyReLU
        // network, so it comes from this run's config, not the checkpoint's.
        let (model, mut net, _) =
            export::load_checkpoint_as(&cfg.init_from, &device, Some(cfg.net.activation))?;
        // Nor is the grid: the network is fully convolutional, so a 256 x 512 checkpoint
        // fine-tunes at 512 x 1024 (the same region in finer cells).
        let (rows, cols) = (net.rows, net.cols);
        (net.rows, net.cols) = (cfg.net.rows, cfg.net.cols);
        let same = serde_json::to_value(&net).ok() == serde_json::to_value(&cfg.net).ok();
        (net.rows, net.cols) = (rows, cols);
        if !same {
            return Err(TrainError::Config(format!(
                "--init-from {}: its network ({}x{}, width {}) is not this run's ({}x{}, width {})",
                cfg.init_from,
                net.rows,
                net.cols,
                net.width,
                cfg.net.rows,
                cfg.net.cols,
                cfg.net.width
            )));
        }
        (model.train(), adam(&cfg))
    } else {
        device.seed(cfg.seed);
        let model = with_objectness_prior(cfg.net.init(&device), &cfg.net, cfg.conf_prior);
        (model, adam(&cfg))
    };

    let classes = meta.class_names();
    let mut csv = CsvLog::open(&run_dir.join("log.csv"), &classes).map_err(file_err(run_dir))?;
    let mut progress = Progress {
        enabled: opts.progress,
        tty: std::io::stderr().is_terminal(),
        last: Instant::now(),
    };
    let description = data_description(&cfg, &mix);
    let mut bad_run = 0usize;

    for epoch in state.epochs_done + 1..=cfg.epochs {
        let t_epoch = Instant::now();
        let mut frames = 0usize;
        let mut loss_sum = 0.0f64;
        let mut loss_n = 0usize;
        let loader = Loader::new(mix.clone(), &loader_cfg, epoch as u64);
        for (k, batch) in loader.take(steps_per_epoch).enumerate() {
            let batch = batch?;
            let t_step = Instant::now();
            let lr = lr_at(state.step, total_steps, warmup, cfg.lr, cfg.min_lr_ratio);
            let (input, targets) = batch_tensors(&batch, &meta, &device);
            let (m, parts, stepped) =
                train_step(model, &mut optim, input, &targets, &cfg.loss, lr)?;
            model = m;
            state.step += 1;
            if !stepped {
                state.skipped_steps += 1;
                bad_run += 1;
                if bad_run >= 10 {
                    return Err(TrainError::Diverged(bad_run, state.step));
                }
                continue;
            }
            bad_run = 0;
            frames += batch.len();
            loss_sum += parts.total as f64;
            loss_n += 1;
            let fps = frames as f64 / t_epoch.elapsed().as_secs_f64().max(1e-9);
            state.step_losses.push((state.step, parts.total));
            csv.write(&LogRow {
                epoch,
                step: state.step,
                kind: "train",
                loss: parts,
                lr,
                frames_per_s: batch.len() as f64 / t_step.elapsed().as_secs_f64().max(1e-9),
                val_map: None,
                val_ap: Vec::new(),
            })
            .map_err(file_err(run_dir))?;
            let remaining =
                (steps_per_epoch - k - 1) as f64 * cfg.batch_size as f64 / fps.max(1e-9);
            progress.line(
                &format!(
                    "epoch {epoch}/{} {} step {}/{steps_per_epoch} loss {:.3} (box {:.2} obj {:.2} noobj {:.2} cls {:.2} ang {:.2}) lr {lr:.2e} {fps:.1} frames/s eta {:.0}s",
                    cfg.epochs,
                    bar(k + 1, steps_per_epoch),
                    k + 1,
                    parts.total,
                    parts.coord,
                    parts.conf_obj,
                    parts.conf_noobj,
                    parts.class,
                    parts.euler,
                    remaining
                ),
                false,
            );
        }
        let fps = frames as f64 / t_epoch.elapsed().as_secs_f64().max(1e-9);
        let train_loss = if loss_n > 0 {
            (loss_sum / loss_n as f64) as f32
        } else {
            f32::NAN
        };

        let validate_now = !val_srcs.is_empty()
            && (epoch == cfg.epochs || (cfg.val_every > 0 && epoch % cfg.val_every == 0));
        let mut val_sources = Vec::new();
        if validate_now {
            let eval_model = model.valid();
            for src in &val_srcs {
                let r = validate::evaluate(
                    &eval_model,
                    &meta,
                    src.clone(),
                    &validate::EvalOptions {
                        max_frames: cfg.val_max_frames,
                        score: cfg.val_score,
                    },
                )?;
                val_sources.push(SourceVal {
                    source: source_name(src),
                    map: r.map,
                    ap: r.ap,
                    fp_per_frame: r.fp_per_frame,
                    sampled_ap: r.sampled_ap,
                });
            }
        }
        let (val_map, val_ap) = combine(&val_sources, meta.classes.len());
        csv.write(&LogRow {
            epoch,
            step: state.step,
            kind: "val",
            loss: LossParts {
                total: train_loss,
                ..Default::default()
            },
            lr: lr_at(
                state.step.saturating_sub(1),
                total_steps,
                warmup,
                cfg.lr,
                cfg.min_lr_ratio,
            ),
            frames_per_s: fps,
            val_map,
            val_ap: val_ap.clone(),
        })
        .map_err(file_err(run_dir))?;
        state.history.push(EpochSummary {
            epoch,
            step: state.step,
            train_loss,
            frames_per_s: fps,
            val_map,
            val_ap: val_ap.clone(),
            val_sources: val_sources.clone(),
        });
        state.epochs_done = epoch;
        state.best_epoch = best_epoch(&state.history);

        let provenance = provenance_for(&cfg, &meta, &description, epoch, &val_ap);
        let dir = checkpoint_dir(run_dir, epoch);
        export::save_checkpoint(&model, &cfg.net, Some(&provenance), &dir)?;
        let optim_path = dir.join(OPTIMIZER_FILE);
        optim.save(&optim_path).map_err(|e| TrainError::File {
            path: optim_path.clone(),
            msg: e.to_string(),
        })?;
        save_json(&run_dir.join("state.json"), &state)?;
        let val_points: Vec<(usize, f32)> = state
            .history
            .iter()
            .filter_map(|h| h.val_map.map(|m| (h.step, m)))
            .collect();
        let png_path = run_dir.join("loss.png");
        log::plot_loss(&png_path, &state.step_losses, &val_points).map_err(|e| {
            TrainError::File {
                path: png_path.clone(),
                msg: e.to_string(),
            }
        })?;
        let ap_text = match val_map {
            Some(m) => {
                let per: Vec<String> = val_sources
                    .iter()
                    .map(|v| {
                        let fp = v
                            .fp_per_frame
                            .map_or(String::new(), |f| format!(", {f:.2} FP/frame"));
                        format!(
                            "{}: {}{fp}, recall-sampled {}",
                            v.source,
                            ap_summary(&classes, &v.ap),
                            ap_summary(&classes, &v.sampled_ap)
                        )
                    })
                    .collect();
                format!(
                    " val mAP {m:.3} [{}] ({})",
                    per.join("; "),
                    validate::METRIC
                )
            }
            None => String::new(),
        };
        progress.line(
            &format!(
                "epoch {epoch}/{} done: loss {train_loss:.3}, {fps:.1} frames/s, {:.0}s{ap_text}",
                cfg.epochs,
                t_epoch.elapsed().as_secs_f64()
            ),
            true,
        );
    }

    let best = state.best_epoch.unwrap_or(state.epochs_done);
    let onnx = opts
        .out
        .clone()
        .unwrap_or_else(|| run_dir.join("model.onnx"));
    let summary = state.history.iter().find(|h| h.epoch == best);
    let mut overrides = ProvenanceOverrides {
        trained: Some(true),
        data: Some(description.clone()),
        epochs: Some(best as u32),
        seed: Some(cfg.seed),
        git_revision: Some(git_revision().unwrap_or_else(|| "unknown".into())),
        ap: BTreeMap::new(),
    };
    if let Some(s) = summary {
        overrides.ap = ap_map(&classes, &s.val_ap);
    }
    let meta = export::export_checkpoint(checkpoint_dir(run_dir, best), &onnx, &overrides)?;
    Ok(TrainReport { state, onnx, meta })
}

#[cfg(test)]
mod tests {
    use super::bar;

    #[test]
    fn bar_fills_in_proportion_and_never_overflows() {
        assert_eq!(bar(0, 400), format!("[{}]", "-".repeat(20)));
        assert_eq!(
            bar(200, 400),
            format!("[{}{}]", "#".repeat(10), "-".repeat(10))
        );
        assert_eq!(bar(400, 400), format!("[{}]", "#".repeat(20)));
        assert_eq!(bar(500, 400), bar(400, 400));
        assert_eq!(bar(0, 0), bar(1, 1));
    }
}
