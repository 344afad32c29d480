//! Training throughput on synthetic input: forward + backward + Adam steps of the real
//! network and loss at a given grid, width and batch size, on the autodiff Flex backend.

use std::time::Instant;

use burn::tensor::{Device, Distribution, Tensor};

use super::{adam_default, train_step};
use crate::train::data::HeadBatch;
use crate::train::loss::{HeadTargets, LossConfig, LossError};
use crate::train::net::NetConfig;

/// A throughput measurement.
#[derive(Debug, Clone, PartialEq)]
pub struct BenchReport {
    /// Backend description.
    pub backend: String,
    /// Frames per step.
    pub batch: usize,
    /// Timed steps.
    pub steps: usize,
    /// Mean seconds per step.
    pub step_s: f64,
    /// Frames per second.
    pub frames_per_s: f64,
    /// Network parameters.
    pub params: usize,
}

/// Times `steps` training steps (after `warmup` untimed ones) of `net` at batch `batch` on
/// random BEV input with a few objects per head.
pub fn bench(
    net: &NetConfig,
    batch: usize,
    steps: usize,
    warmup: usize,
) -> Result<BenchReport, LossError> {
    let device = Device::flex().autodiff();
    device.seed(1);
    let mut model = net.init(&device);
    let params = burn::module::Module::num_params(&model);
    let meta = net.meta(Default::default());
    let mut optim = adam_default();
    let loss_cfg = LossConfig::new();
    let input = Tensor::<4>::random(
        [batch, 3, net.rows, net.cols],
        Distribution::Uniform(0.0, 1.0),
        &device,
    );
    let targets: Vec<HeadTargets> = (0..meta.heads.len())
        .map(|h| {
            let mut t = HeadBatch::for_head(&meta, h, batch);
            for b in 0..batch {
                for k in 0..4 {
                    let (a, i, j) = (k % t.anchors, (k * 3 + b) % t.h, (k * 5 + 2 * b) % t.w);
                    let cell = t.cell(b, a, i, j);
                    t.obj[cell] = 1.0;
                    t.noobj[cell] = 0.0;
                    let f = t.field(b, a, k % t.classes, i, j, t.classes);
                    t.class_onehot[f] = 1.0;
                    for (n, v) in [0.5, 0.5, 0.1, -0.1, 0.6, 0.8].into_iter().enumerate() {
                        let f = t.field(b, a, n, i, j, 6);
                        t.boxes[f] = v;
                    }
                }
            }
            HeadTargets::from_batch(&t, &device)
        })
        .collect();
    let mut elapsed = 0.0;
    for s in 0..warmup + steps {
        let t0 = Instant::now();
        // Reading the loss parts back synchronises, so the time covers the whole step.
        let (m, _, _) = train_step(model, &mut optim, input.clone(), &targets, &loss_cfg, 1e-4)?;
        model = m;
        if s >= warmup {
            elapsed += t0.elapsed().as_secs_f64();
        }
    }
    let step_s = elapsed / steps.max(1) as f64;
    Ok(BenchReport {
        backend: "flex (autodiff)".into(),
        batch,
        steps,
        step_s,
        frames_per_s: batch as f64 / step_s.max(1e-12),
        params,
    })
}
