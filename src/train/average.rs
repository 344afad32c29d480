//! Weight averaging: the uniform mean of several checkpoints of one network (a "model
//! soup", or stochastic weight averaging over a run's epochs without re-estimating the
//! batch norms).
//!
//! Every float tensor the module visits is averaged element by element, trainable
//! weights and the batch norms' running statistics alike. The checkpoints must share a
//! [`NetConfig`]; averaging only makes sense for fine-tunes of one start at a small
//! learning rate, which stay in one basin of the loss.

use super::export::{ExportError, load_checkpoint, tensor_values};
use super::net::{ComplexYolo, NetConfig};
use crate::model::Provenance;
use burn::module::{Module, ModuleMapper, ModuleVisitor, Param};
use burn::tensor::{Device, Tensor, TensorData};
use std::path::{Path, PathBuf};

/// Why checkpoints could not be averaged.
#[derive(Debug, thiserror::Error)]
pub enum AverageError {
    /// A checkpoint could not be loaded.
    #[error(transparent)]
    Load(#[from] ExportError),
    /// Fewer than two checkpoints were given.
    #[error("averaging needs at least two checkpoints, got {0}")]
    TooFew(usize),
    /// A checkpoint's network config differs from the first one's.
    #[error("{path}: network config differs from {first}'s")]
    ConfigMismatch {
        /// The differing checkpoint.
        path: PathBuf,
        /// The first checkpoint.
        first: PathBuf,
    },
    /// A weight could not be read or is not finite.
    #[error("{path}: weight {index}: {message}")]
    Weight {
        /// The checkpoint.
        path: PathBuf,
        /// Visit order of the weight.
        index: usize,
        /// What is wrong.
        message: String,
    },
}

/// The averaged network, its config and the provenance of the first checkpoint (if any).
pub struct Averaged {
    /// The network with the mean weights.
    pub model: ComplexYolo,
    /// The shared config.
    pub config: NetConfig,
    /// The first checkpoint's provenance.
    pub provenance: Option<Provenance>,
}

/// Collects every visited float tensor as flat `f32` values, in visit order.
struct Collect {
    values: Vec<Vec<f32>>,
    error: Option<String>,
}

impl ModuleVisitor for Collect {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        match tensor_values(param.val(), "") {
            Ok(v) => self.values.push(v),
            Err(e) => {
                self.error.get_or_insert(e.to_string());
            }
        }
    }
}

/// Replaces every visited float tensor, in visit order, by the given values.
struct Replace {
    values: std::vec::IntoIter<Vec<f32>>,
}

impl ModuleMapper for Replace {
    fn map_float<const D: usize>(&mut self, param: Param<Tensor<D>>) -> Param<Tensor<D>> {
        let (id, tensor, mapper) = param.consume();
        let values = self
            .values
            .next()
            .expect("the sums were collected from a module of the same config");
        let shape = tensor.shape();
        let device = tensor.device();
        let mean = Tensor::<D>::from_data(TensorData::new(values, shape), &device);
        Param::from_mapped_value(id, mean, mapper)
    }
}

fn weights(model: &ComplexYolo, path: &Path) -> Result<Vec<Vec<f32>>, AverageError> {
    let mut collect = Collect {
        values: Vec::new(),
        error: None,
    };
    model.visit(&mut collect);
    if let Some(message) = collect.error {
        return Err(AverageError::Weight {
            path: path.to_path_buf(),
            index: collect.values.len(),
            message,
        });
    }
    for (index, v) in collect.values.iter().enumerate() {
        if v.iter().any(|x| !x.is_finite()) {
            return Err(AverageError::Weight {
                path: path.to_path_buf(),
                index,
                message: "not finite".into(),
            });
        }
    }
    Ok(collect.values)
}

fn same_config(a: &NetConfig, b: &NetConfig) -> bool {
    serde_json::to_value(a).ok() == serde_json::to_value(b).ok()
}

/// Loads the checkpoint directories and returns the element-wise mean of their weights.
pub fn average_checkpoints(dirs: &[PathBuf], device: &Device) -> Result<Averaged, AverageError> {
    if dirs.len() < 2 {
        return Err(AverageError::TooFew(dirs.len()));
    }
    let (first, config, provenance) = load_checkpoint(&dirs[0], device)?;
    let mut sums: Vec<Vec<f64>> = weights(&first, &dirs[0])?
        .into_iter()
        .map(|v| v.into_iter().map(f64::from).collect())
        .collect();
    for dir in &dirs[1..] {
        let (model, cfg, _) = load_checkpoint(dir, device)?;
        if !same_config(&cfg, &config) {
            return Err(AverageError::ConfigMismatch {
                path: dir.clone(),
                first: dirs[0].clone(),
            });
        }
        let w = weights(&model, dir)?;
        // The same config gives the same modules in the same visit order; check the sizes
        // anyway, since a weights file may disagree with its config.
        if w.len() != sums.len() {
            return Err(AverageError::Weight {
                path: dir.clone(),
                index: w.len().min(sums.len()),
                message: format!(
                    "{} weights, the first checkpoint has {}",
                    w.len(),
                    sums.len()
                ),
            });
        }
        for (index, (sum, v)) in sums.iter_mut().zip(w).enumerate() {
            if v.len() != sum.len() {
                return Err(AverageError::Weight {
                    path: dir.clone(),
                    index,
                    message: format!("{} values, the first checkpoint has {}", v.len(), sum.len()),
                });
            }
            for (s, x) in sum.iter_mut().zip(v) {
                *s += f64::from(x);
            }
        }
    }
    let n = dirs.len() as f64;
    let means: Vec<Vec<f32>> = sums
        .into_iter()
        .map(|s| s.into_iter().map(|x| (x / n) as f32).collect())
        .collect();
    let mut replace = Replace {
        values: means.into_iter(),
    };
    let model = first.map(&mut replace);
    Ok(Averaged {
        model,
        config,
        provenance,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::train::export::save_checkpoint;

    fn net(seed: u64, dir: &Path) -> ComplexYolo {
        let cfg = NetConfig::new(32, 32).with_width(0.25);
        let device = Device::flex();
        device.seed(seed);
        let model = cfg.init(&device);
        let bev = Tensor::<4>::random([1, 3, 32, 32], burn::tensor::Distribution::Default, &device);
        let model = model.randomize_batch_norms(bev, seed);
        save_checkpoint(&model, &cfg, None, dir).unwrap();
        model
    }

    fn flat(model: &ComplexYolo) -> Vec<Vec<f32>> {
        weights(model, Path::new("test")).unwrap()
    }

    #[test]
    fn mean_of_two_checkpoints_is_element_wise() {
        let tmp = std::env::temp_dir().join(format!("cyolo-average-{}", std::process::id()));
        let (a, b) = (tmp.join("a"), tmp.join("b"));
        let (wa, wb) = (flat(&net(1, &a)), flat(&net(2, &b)));
        let avg = average_checkpoints(&[a.clone(), b.clone()], &Device::flex()).unwrap();
        let wm = flat(&avg.model);
        assert_eq!(wm.len(), wa.len());
        // Running statistics are visited too: more tensors than the trainable ones.
        let mut m = avg.model.clone();
        assert!(wm.len() > m.batch_norms_mut().len() * 2);
        let mut differing = 0;
        for ((m, x), y) in wm.iter().zip(&wa).zip(&wb) {
            for ((m, x), y) in m.iter().zip(x).zip(y) {
                assert!(
                    (m - (x + y) / 2.0).abs() <= 1e-6 * (1.0 + m.abs()),
                    "{m} {x} {y}"
                );
                differing += usize::from(x != y);
            }
        }
        assert!(differing > 1000, "the two nets should differ");
        // The average of a checkpoint with itself is itself.
        let same = average_checkpoints(&[a.clone(), a.clone()], &Device::flex()).unwrap();
        assert_eq!(flat(&same.model), wa);
        std::fs::remove_dir_all(&tmp).ok();
    }

    #[test]
    fn rejects_too_few_and_mismatched_checkpoints() {
        let tmp = std::env::temp_dir().join(format!("cyolo-average-bad-{}", std::process::id()));
        let a = tmp.join("a");
        net(1, &a);
        assert!(matches!(
            average_checkpoints(std::slice::from_ref(&a), &Device::flex()),
            Err(AverageError::TooFew(1))
        ));
        let other = tmp.join("other");
        let cfg = NetConfig::new(32, 64).with_width(0.25);
        let device = Device::flex();
        save_checkpoint(&cfg.init(&device), &cfg, None, &other).unwrap();
        assert!(matches!(
            average_checkpoints(&[a.clone(), other], &device),
            Err(AverageError::ConfigMismatch { .. })
        ));
        assert!(matches!(
            average_checkpoints(&[a, tmp.join("missing")], &device),
            Err(AverageError::Load(_))
        ));
        std::fs::remove_dir_all(&tmp).ok();
    }
}
