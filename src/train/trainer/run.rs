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

fn data_description(cfg: &TrainConfig, frames: usize) -> String {
    if !cfg.data_description.is_empty() {
        return cfg.data_description.clone();
    }
    let synth = std::fs::read_to_string(Path::new(&cfg.data).join("synth.json"))
        .ok()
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
        "{synth}KITTI-format {} split {} ({frames} frames)",
        cfg.data, cfg.train_split
    )
}

pub(super) fn run_epochs(
    cfg: TrainConfig,
    mut state: RunState,
    run_dir: &Path,
    opts: &RunOptions,
) -> Result<TrainReport, TrainError> {
    let device = Device::flex().autodiff();
    let meta = cfg.net.meta(Provenance::default());
    let root = PathBuf::from(&cfg.data);
    let split = |name: &str| (!name.is_empty()).then(|| name.to_string());
    let train_split = split(&cfg.train_split);
    let train_src = Arc::new(FrameSource::open(&root, train_split.as_deref(), &meta)?);
    let val_src = match split(&cfg.val_split) {
        None => None,
        Some(name) => match FrameSource::open(&root, Some(&name), &meta) {
            Ok(src) => Some(Arc::new(src)),
            // A dataset without that split (or an empty one) trains without validation.
            Err(e @ (DataError::Open { .. } | DataError::Empty { .. })) => {
                if opts.progress {
                    eprintln!("warning: {e}; training without validation");
                }
                None
            }
            Err(e) => return Err(e.into()),
        },
    };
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
        crate::train::data::loader::epoch_batches(train_src.len(), &loader_cfg, 0).len();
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
    let description = data_description(&cfg, train_src.len());
    let mut bad_run = 0usize;

    for epoch in state.epochs_done + 1..=cfg.epochs {
        let t_epoch = Instant::now();
        let mut frames = 0usize;
        let mut loss_sum = 0.0f64;
        let mut loss_n = 0usize;
        let loader = Loader::new(train_src.clone(), &loader_cfg, epoch as u64);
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

        let validate_now = val_src.is_some()
            && (epoch == cfg.epochs || (cfg.val_every > 0 && epoch % cfg.val_every == 0));
        let (val_map, val_ap) = match (&val_src, validate_now) {
            (Some(src), true) => {
                let r = validate::evaluate(
                    &model.valid(),
                    &meta,
                    src.clone(),
                    &validate::EvalOptions {
                        batch_size: cfg.batch_size,
                        workers: cfg.workers.max(1),
                        max_frames: cfg.val_max_frames,
                        score: cfg.val_score,
                    },
                )?;
                (r.map, r.ap)
            }
            _ => (None, vec![None; meta.classes.len()]),
        };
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
            Some(m) => format!(
                " val mAP {m:.3} ({}; {})",
                ap_summary(&classes, &val_ap),
                validate::METRIC
            ),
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
