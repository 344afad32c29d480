//! Several data sources in one epoch: real KITTI-layout folders and simulator output,
//! drawn with sampling weights, with optional ground-truth pasting ([`super::paste`]).
//!
//! An epoch is a fixed number of frames. With one source and no set length it is that
//! source's frames once each (the loader shuffles them); otherwise every frame draws its
//! source by weight (seeded by the run's seed and the epoch) and takes the next frame of
//! that source's own shuffled order, so a small source is seen evenly, many times over.

use std::sync::Arc;

use burn::config::Config;
use rand::seq::SliceRandom;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

use super::paste::{GtDatabase, PasteConfig};
use super::{DataError, FovMode, FrameSource, Sample};
use crate::model::ModelMeta;

/// One data source of a training run.
#[derive(Config, Debug, PartialEq)]
pub struct SourceConfig {
    /// KITTI-layout folder (holding `training/`, or `training/` itself).
    pub path: String,
    /// Training split: `ImageSets/<name>.txt` or a path to an ids file; empty: every
    /// velodyne frame; `-`: none (a validation-only source).
    #[config(default = "String::from(\"train\")")]
    pub train_split: String,
    /// Validation split (`ImageSets/<name>.txt` or an ids file; empty, `-` or a split
    /// the folder lacks: not validated).
    #[config(default = "String::from(\"val\")")]
    pub val_split: String,
    /// Sampling weight of the training frames.
    #[config(default = 1.0)]
    pub weight: f64,
    /// Where its labels are valid.
    #[config(default = "FovMode::Camera")]
    pub fov: FovMode,
    /// Level each frame by its `synth.json` pose and raise it to the model's sensor
    /// height, as a served pole sensor is ([`crate::synth::Levelling`]; `level=synth`).
    #[config(default = false)]
    pub level: bool,
}

impl SourceConfig {
    /// Parses `PATH[,split=S][,val=S][,weight=W][,fov=camera|all][,level=synth|off]`.
    pub fn parse(text: &str) -> Result<SourceConfig, String> {
        let mut parts = text.split(',');
        let path = parts.next().unwrap_or_default().trim();
        if path.is_empty() {
            return Err(format!("source {text:?} has no path"));
        }
        let mut cfg = SourceConfig::new(path.to_string());
        for part in parts {
            let (k, v) = part
                .split_once('=')
                .ok_or_else(|| format!("source option {part:?} is not KEY=VALUE"))?;
            match k.trim() {
                "split" | "train" => cfg.train_split = v.trim().to_string(),
                "val" => cfg.val_split = v.trim().to_string(),
                "weight" => {
                    cfg.weight = v
                        .trim()
                        .parse::<f64>()
                        .ok()
                        .filter(|w| w.is_finite() && *w > 0.0)
                        .ok_or_else(|| format!("weight {v:?} must be a positive number"))?
                }
                "fov" => {
                    cfg.fov = FovMode::parse(v.trim())
                        .ok_or_else(|| format!("fov {v:?}: expected camera or all"))?
                }
                "level" => {
                    cfg.level = match v.trim() {
                        "synth" => true,
                        "off" => false,
                        _ => return Err(format!("level {v:?}: expected synth or off")),
                    }
                }
                other => {
                    return Err(format!(
                        "unknown source option {other:?} (split, val, weight, fov, level)"
                    ));
                }
            }
        }
        Ok(cfg)
    }

    /// The training split, `None` for every frame, or nothing (`-`).
    pub fn train(&self) -> Option<Option<&str>> {
        split_of(&self.train_split)
    }

    /// The validation split, `None` for none.
    pub fn val(&self) -> Option<&str> {
        match self.val_split.as_str() {
            "" | "-" => None,
            s => Some(s),
        }
    }
}

fn split_of(s: &str) -> Option<Option<&str>> {
    match s {
        "-" => None,
        "" => Some(None),
        s => Some(Some(s)),
    }
}

/// The sources of one loader and how an epoch draws from them.
#[derive(Debug)]
pub struct Mix {
    sources: Vec<(Arc<FrameSource>, f64)>,
    frames: usize,
    paste: Option<(Arc<GtDatabase>, PasteConfig)>,
}

impl Mix {
    /// One source, each frame once an epoch.
    pub fn single(source: Arc<FrameSource>) -> Self {
        let frames = source.len();
        Mix {
            sources: vec![(source, 1.0)],
            frames,
            paste: None,
        }
    }

    /// `sources` with their weights (positive, finite); `frames` per epoch (0: the sum of
    /// the sources' sizes).
    pub fn new(sources: Vec<(Arc<FrameSource>, f64)>, frames: usize) -> Result<Self, DataError> {
        let bad = |msg: String| DataError::Open {
            root: sources
                .first()
                .map(|s| s.0.root().to_path_buf())
                .unwrap_or_default(),
            split: None,
            msg,
        };
        if sources.is_empty() {
            return Err(bad("no data source".into()));
        }
        if let Some((s, w)) = sources.iter().find(|(_, w)| !(w.is_finite() && *w > 0.0)) {
            return Err(bad(format!(
                "source {} has weight {w}; weights must be positive",
                s.root().display()
            )));
        }
        let frames = if frames == 0 {
            sources.iter().map(|(s, _)| s.len()).sum()
        } else {
            frames
        };
        Ok(Mix {
            sources,
            frames,
            paste: None,
        })
    }

    /// Pastes objects from `db` into every training frame as `cfg` says.
    pub fn with_paste(mut self, db: Arc<GtDatabase>, cfg: PasteConfig) -> Self {
        self.paste = Some((db, cfg));
        self
    }

    /// The model metadata the targets are built for (the first source's).
    pub fn meta(&self) -> &ModelMeta {
        self.sources[0].0.meta()
    }

    /// Frames an epoch.
    pub fn len(&self) -> usize {
        self.frames
    }

    /// Whether an epoch is empty (never, once built).
    pub fn is_empty(&self) -> bool {
        self.frames == 0
    }

    /// The sources and their weights.
    pub fn sources(&self) -> &[(Arc<FrameSource>, f64)] {
        &self.sources
    }

    /// `(source, frame index)` of every position of epoch `epoch` under `seed`.
    pub fn plan(&self, seed: u64, epoch: u64) -> Vec<(usize, usize)> {
        if self.sources.len() == 1 && self.frames == self.sources[0].0.len() {
            return (0..self.frames).map(|i| (0, i)).collect();
        }
        let mut rng = ChaCha8Rng::seed_from_u64(
            seed.wrapping_mul(0xA076_1D64_78BD_642F) ^ epoch.wrapping_mul(0xE703_7ED1_A0B4_28DB),
        );
        let total: f64 = self.sources.iter().map(|(_, w)| w).sum();
        let mut orders: Vec<Vec<usize>> = self
            .sources
            .iter()
            .map(|(s, _)| {
                let mut o: Vec<usize> = (0..s.len()).collect();
                o.shuffle(&mut rng);
                o
            })
            .collect();
        let mut next = vec![0usize; self.sources.len()];
        (0..self.frames)
            .map(|_| {
                let mut u = rng.random::<f64>() * total;
                let mut s = self.sources.len() - 1;
                for (k, (_, w)) in self.sources.iter().enumerate() {
                    if u < *w {
                        s = k;
                        break;
                    }
                    u -= w;
                }
                let order = &mut orders[s];
                if next[s] == order.len() {
                    order.shuffle(&mut rng);
                    next[s] = 0;
                }
                next[s] += 1;
                (s, order[next[s] - 1])
            })
            .collect()
    }

    /// Reads frame `index` of source `source`.
    pub fn load(&self, (source, index): (usize, usize)) -> Result<Sample, DataError> {
        self.sources[source].0.load(index)
    }

    /// Pastes database objects into `sample` when pasting is configured; returns how many.
    pub fn paste(&self, sample: &mut Sample, rng: &mut impl Rng) -> usize {
        match &self.paste {
            Some((db, cfg)) if cfg.enabled => db.paste(sample, self.meta(), cfg, rng),
            _ => 0,
        }
    }
}
