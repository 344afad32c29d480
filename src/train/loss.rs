//! The Complex-YOLOv1 training loss (thesis §3.2.3): `L = L_YOLO + L_Euler`.
//!
//! For every head, with the raw output `[B, A·(7+C), h, w]` viewed as `[B, A, 7+C, h, w]`
//! (channel layout of [`crate::model`]) and dense targets from [`super::data`]:
//!
//! ```text
//! L_YOLO  = λ_coord·Σ_obj [(σ(t_x)−x̂)² + (σ(t_y)−ŷ)² + (t_w−ŵ)² + (t_l−l̂)²]
//!         + Σ_obj BCE(conf, 1) + λ_noobj·Σ_noobj BCE(conf, 0) + Σ_obj CE(classes)
//! L_Euler = λ_coord·Σ_obj [(t_im − sin ψ)² + (t_re − cos ψ)²]   (eq. 3.13)
//!         + λ_mag·Σ_obj (1 − |t_re + i·t_im|)²                  (optional regulariser)
//! ```
//!
//! `Σ_obj` runs over the responsible anchor of each ground-truth box, `Σ_noobj` over every
//! other anchor cell except the ignored ones (non-best anchors overlapping a box well).
//! BCE and CE are computed from logits with `log σ` / `log softmax` so they stay finite.
//! The sum over both heads is divided by the batch size. With per-class weights
//! ([`LossConfig::class_weights`]) each object's own terms (every `Σ_obj`) count its
//! class's weight times; the no-object term does not.

use burn::prelude::*;
use burn::tensor::activation::{log_sigmoid, log_softmax, sigmoid};

use super::data::HeadBatch;
use crate::model::BOX_FIELDS;

/// Loss weights.
#[derive(Config, Debug)]
pub struct LossConfig {
    /// Weight of the box-coordinate and Euler (angle) terms, λ_coord.
    #[config(default = 5.0)]
    pub lambda_coord: f32,
    /// Weight of the no-object confidence term, λ_noobj.
    #[config(default = 0.5)]
    pub lambda_noobj: f32,
    /// Weight of the `(1 − |z|)²` magnitude regulariser on the complex angle (0 = off).
    #[config(default = 0.0)]
    pub lambda_magnitude: f32,
    /// Per model class (logit order): the weight of an object's own terms (box, angle,
    /// confidence, class) in the total; none, or a class left out, weighs 1. The no-object
    /// term is not weighted. The logged parts stay unweighted. (An `Option` so that run
    /// configs written before it read as they are.)
    pub class_weights: Option<Vec<f32>>,
}

impl LossConfig {
    /// The weight of class `c` (1 where none is given).
    pub fn class_weight(&self, c: usize) -> f32 {
        self.class_weights
            .as_ref()
            .and_then(|w| w.get(c).copied())
            .unwrap_or(1.0)
    }

    /// Whether any class weighs other than 1.
    fn weighs_classes(&self) -> bool {
        self.class_weights
            .as_ref()
            .is_some_and(|w| w.iter().any(|&w| w != 1.0))
    }
}

/// Dense targets of one head for a batch, as tensors on the training device.
#[derive(Debug, Clone)]
pub struct HeadTargets {
    /// `[B, A, h, w]`: 1 at the responsible anchor cell of each box.
    pub obj: Tensor<4>,
    /// `[B, A, h, w]`: 1 where the no-object confidence term applies.
    pub noobj: Tensor<4>,
    /// `[B, A, 6, h, w]`: `t_x, t_y` (σ-space, in [0, 1)), `t_w, t_l`, `sin ψ`, `cos ψ`.
    pub boxes: Tensor<5>,
    /// `[B, A, C, h, w]`: one-hot class (all zero where there is no object).
    pub classes: Tensor<5>,
}

impl HeadTargets {
    /// Uploads a host-side head batch to `device`.
    pub fn from_batch(b: &HeadBatch, device: &Device) -> Self {
        let (n, a, h, w, c) = (b.batch, b.anchors, b.h, b.w, b.classes);
        let t4 =
            |v: &[f32]| Tensor::<4>::from_data(TensorData::new(v.to_vec(), [n, a, h, w]), device);
        let t5 = |v: &[f32], k: usize| {
            Tensor::<5>::from_data(TensorData::new(v.to_vec(), [n, a, k, h, w]), device)
        };
        Self {
            obj: t4(&b.obj),
            noobj: t4(&b.noobj),
            boxes: t5(&b.boxes, 6),
            classes: t5(&b.class_onehot, c),
        }
    }
}

/// The unweighted loss parts (already divided by the batch size) and the weighted total.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct LossParts {
    /// The weighted total that is minimised.
    pub total: f32,
    /// Σ_obj of squared errors of `σ(t_x), σ(t_y), t_w, t_l`.
    pub coord: f32,
    /// Σ_obj BCE(conf, 1).
    pub conf_obj: f32,
    /// Σ_noobj BCE(conf, 0).
    pub conf_noobj: f32,
    /// Σ_obj cross-entropy of the class logits.
    pub class: f32,
    /// Σ_obj squared errors of `t_im, t_re` against `sin ψ, cos ψ`.
    pub euler: f32,
    /// Σ_obj `(1 − |z|)²`.
    pub magnitude: f32,
}

impl LossParts {
    /// Field names in CSV order (matching [`Self::values`]).
    pub const NAMES: [&'static str; 7] = [
        "loss",
        "coord",
        "conf_obj",
        "conf_noobj",
        "class",
        "euler",
        "magnitude",
    ];

    /// Values in [`Self::NAMES`] order.
    pub fn values(&self) -> [f32; 7] {
        [
            self.total,
            self.coord,
            self.conf_obj,
            self.conf_noobj,
            self.class,
            self.euler,
            self.magnitude,
        ]
    }
}

/// The loss of one forward pass.
#[derive(Debug, Clone)]
pub struct LossOutput {
    /// Scalar `[1]` to call `backward` on.
    pub total: Tensor<1>,
    /// `[7]`, detached: the values of [`LossParts`] in [`LossParts::NAMES`] order.
    pub parts: Tensor<1>,
}

impl LossOutput {
    /// Reads the parts back to the host (one synchronisation).
    pub fn parts(&self) -> LossParts {
        let v: Vec<f32> = self
            .parts
            .to_data()
            .convert::<f32>()
            .try_to_vec::<f32>()
            .unwrap_or_default();
        let g = |i: usize| v.get(i).copied().unwrap_or(f32::NAN);
        LossParts {
            total: g(0),
            coord: g(1),
            conf_obj: g(2),
            conf_noobj: g(3),
            class: g(4),
            euler: g(5),
            magnitude: g(6),
        }
    }
}

/// Errors of [`yolo_euler_loss`]: the outputs do not fit the targets.
#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LossError {
    /// A different number of head outputs than head targets.
    #[error("{outputs} head outputs but {targets} head targets")]
    HeadCount {
        /// Outputs given.
        outputs: usize,
        /// Targets given.
        targets: usize,
    },
    /// A head output's shape does not match its targets.
    #[error(
        "head {head}: output shape {output:?} does not match targets (B={batch}, A={anchors}, C={classes}, {h}x{w})"
    )]
    Shape {
        /// Head index.
        head: usize,
        /// Output dims.
        output: [usize; 4],
        /// Target batch size.
        batch: usize,
        /// Target anchors.
        anchors: usize,
        /// Target classes.
        classes: usize,
        /// Target grid rows.
        h: usize,
        /// Target grid columns.
        w: usize,
    },
}

/// Computes `L_YOLO + L_Euler` over all heads (outputs and targets in `meta.heads` order),
/// normalised by the batch size.
pub fn yolo_euler_loss(
    outputs: &[Tensor<4>],
    targets: &[HeadTargets],
    cfg: &LossConfig,
) -> Result<LossOutput, LossError> {
    if outputs.len() != targets.len() || outputs.is_empty() {
        return Err(LossError::HeadCount {
            outputs: outputs.len(),
            targets: targets.len(),
        });
    }
    let mut total: Option<Tensor<1>> = None;
    let mut parts: Option<Tensor<1>> = None;
    let batch = outputs[0].dims()[0].max(1) as f32;
    for (head, (out, t)) in outputs.iter().zip(targets).enumerate() {
        let (p, t_parts) = head_loss(head, out.clone(), t, cfg)?;
        total = Some(match total {
            Some(acc) => acc + p,
            None => p,
        });
        parts = Some(match parts {
            Some(acc) => acc + t_parts,
            None => t_parts,
        });
    }
    // Both are Some: outputs is not empty.
    let total = total
        .map(|t| t.div_scalar(batch))
        .ok_or(LossError::HeadCount {
            outputs: 0,
            targets: 0,
        })?;
    let parts = parts
        .map(|p| p.div_scalar(batch).detach())
        .ok_or(LossError::HeadCount {
            outputs: 0,
            targets: 0,
        })?;
    // Replace slot 0 (the unweighted placeholder) with the weighted total.
    let parts = Tensor::cat(vec![total.clone().detach(), parts.narrow(0, 1, 6)], 0);
    Ok(LossOutput { total, parts })
}

/// One head: the weighted sum and the `[7]` parts (slot 0 unused), both un-normalised.
fn head_loss(
    head: usize,
    out: Tensor<4>,
    t: &HeadTargets,
    cfg: &LossConfig,
) -> Result<(Tensor<1>, Tensor<1>), LossError> {
    let [b, ch, h, w] = out.dims();
    let [tb, a, c, th, tw] = t.classes.dims();
    let f = BOX_FIELDS + c;
    if b != tb || ch != a * f || h != th || w != tw {
        return Err(LossError::Shape {
            head,
            output: [b, ch, h, w],
            batch: tb,
            anchors: a,
            classes: c,
            h: th,
            w: tw,
        });
    }
    let device = out.device();
    let p: Tensor<5> = out.reshape([b, a, f, h, w]);
    let obj4 = t.obj.clone();
    // The weight of each responsible anchor cell: its class's weight (1 without weights).
    let weight4 = if cfg.weighs_classes() {
        let wc: Vec<f32> = (0..c).map(|k| cfg.class_weight(k)).collect();
        let wc = Tensor::<5>::from_data(TensorData::new(wc, [1, 1, c, 1, 1]), &device);
        (t.classes.clone() * wc).sum_dim(2).squeeze_dim::<4>(2) * obj4.clone()
    } else {
        obj4.clone()
    };
    let obj: Tensor<5> = obj4.clone().unsqueeze_dim(2);
    let weight: Tensor<5> = weight4.clone().unsqueeze_dim(2);

    let xy = sigmoid(p.clone().narrow(2, 0, 2));
    let wl = p.clone().narrow(2, 2, 2);
    let ang = p.clone().narrow(2, 4, 2);
    let conf: Tensor<4> = p.clone().narrow(2, 6, 1).squeeze_dim(2);
    let cls = p.narrow(2, BOX_FIELDS, c);

    let coord_e = (xy - t.boxes.clone().narrow(2, 0, 2)).square()
        + (wl - t.boxes.clone().narrow(2, 2, 2)).square();
    let euler_e = (ang.clone() - t.boxes.clone().narrow(2, 4, 2)).square();
    let magnitude_e = (ang
        .square()
        .sum_dim(2)
        .add_scalar(1e-9)
        .sqrt()
        .sub_scalar(1.0))
    .square()
    .squeeze_dim::<4>(2);
    let conf_obj_e = log_sigmoid(conf.clone()).neg();
    let class_e = (log_softmax(cls, 2) * t.classes.clone()).neg();
    let conf_noobj = (log_sigmoid(conf.neg()) * t.noobj.clone()).sum().neg();

    // Unweighted sums (the logged parts) and the sums weighted by class (the total).
    let coord = (coord_e.clone() * obj.clone()).sum();
    let euler = (euler_e.clone() * obj).sum();
    let magnitude = (magnitude_e.clone() * obj4.clone()).sum();
    let conf_obj = (conf_obj_e.clone() * obj4).sum();
    let class = class_e.clone().sum();
    let weighted = if cfg.weighs_classes() {
        (
            (coord_e * weight.clone()).sum(),
            (euler_e * weight.clone()).sum(),
            (magnitude_e * weight4.clone()).sum(),
            (conf_obj_e * weight4).sum(),
            (class_e * weight).sum(),
        )
    } else {
        (
            coord.clone(),
            euler.clone(),
            magnitude.clone(),
            conf_obj.clone(),
            class.clone(),
        )
    };
    let (w_coord, w_euler, w_magnitude, w_conf_obj, w_class) = weighted;

    let total = (w_coord + w_euler).mul_scalar(cfg.lambda_coord)
        + w_conf_obj
        + conf_noobj.clone().mul_scalar(cfg.lambda_noobj)
        + w_class
        + w_magnitude.mul_scalar(cfg.lambda_magnitude);
    let parts = Tensor::cat(
        vec![
            coord.zeros_like().detach(),
            coord.detach(),
            conf_obj.detach(),
            conf_noobj.detach(),
            class.detach(),
            euler.detach(),
            magnitude.detach(),
        ],
        0,
    );
    Ok((total, parts))
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::module::Module;
    use burn::nn::conv::{Conv2d, Conv2dConfig};
    use burn::optim::{AdamConfig, GradientsParams};

    const A: usize = 2;
    const C: usize = 3;
    const H: usize = 4;
    const W: usize = 6;
    const B: usize = 2;

    /// A batch with two objects in item 0 and one in item 1 (plus one ignored cell).
    fn targets() -> HeadBatch {
        let mut t = HeadBatch::zeros(B, A, H, W, C);
        t.noobj.fill(1.0);
        let objs = [
            (
                0usize,
                0usize,
                1usize,
                2usize,
                [0.3, 0.7, 0.1, -0.2, 0.6, 0.8],
                0usize,
            ),
            (0, 1, 3, 5, [0.5, 0.5, -0.3, 0.4, -1.0, 0.0], 2),
            (1, 0, 0, 0, [0.9, 0.1, 0.0, 0.0, 0.0, 1.0], 1),
        ];
        for (bi, ai, i, j, bx, cls) in objs {
            let cell = t.cell(bi, ai, i, j);
            t.obj[cell] = 1.0;
            t.noobj[cell] = 0.0;
            for (k, v) in bx.iter().enumerate() {
                let f = t.field(bi, ai, k, i, j, 6);
                t.boxes[f] = *v;
            }
            let f = t.field(bi, ai, cls, i, j, C);
            t.class_onehot[f] = 1.0;
        }
        let ignored = t.cell(1, 1, 2, 2);
        t.noobj[ignored] = 0.0;
        t
    }

    /// A head output that predicts `t` exactly, with confident logits.
    fn perfect_output(t: &HeadBatch) -> Vec<f32> {
        let f = BOX_FIELDS + C;
        let mut out = vec![0.0f32; B * A * f * H * W];
        let idx = |b: usize, a: usize, k: usize, i: usize, j: usize| {
            (((b * A + a) * f + k) * H + i) * W + j
        };
        let logit = |p: f32| {
            let p = p.clamp(1e-6, 1.0 - 1e-6);
            (p / (1.0 - p)).ln()
        };
        for b in 0..B {
            for a in 0..A {
                for i in 0..H {
                    for j in 0..W {
                        let cell = t.cell(b, a, i, j);
                        if t.obj[cell] > 0.0 {
                            for k in 0..6 {
                                let v = t.boxes[t.field(b, a, k, i, j, 6)];
                                out[idx(b, a, k, i, j)] = if k < 2 { logit(v) } else { v };
                            }
                            out[idx(b, a, 6, i, j)] = 30.0;
                            for k in 0..C {
                                let on = t.class_onehot[t.field(b, a, k, i, j, C)] > 0.0;
                                out[idx(b, a, BOX_FIELDS + k, i, j)] =
                                    if on { 30.0 } else { -30.0 };
                            }
                        } else {
                            out[idx(b, a, 6, i, j)] = -30.0;
                        }
                    }
                }
            }
        }
        out
    }

    #[test]
    fn perfect_prediction_has_near_zero_loss() {
        let device = Device::flex();
        let t = targets();
        let out = Tensor::<4>::from_data(
            TensorData::new(perfect_output(&t), [B, A * (BOX_FIELDS + C), H, W]),
            &device,
        );
        let cfg = LossConfig::new().with_lambda_magnitude(1.0);
        let loss = yolo_euler_loss(&[out], &[HeadTargets::from_batch(&t, &device)], &cfg).unwrap();
        let p = loss.parts();
        assert!(p.total.abs() < 1e-3, "{p:?}");
        assert!(
            p.coord < 1e-6 && p.euler < 1e-6 && p.magnitude < 1e-6,
            "{p:?}"
        );
        assert!(
            p.conf_obj < 1e-6 && p.conf_noobj < 1e-6 && p.class < 1e-6,
            "{p:?}"
        );
    }

    #[test]
    fn wrong_predictions_cost_what_the_formula_says() {
        let device = Device::flex();
        let t = targets();
        let out = Tensor::<4>::zeros([B, A * (BOX_FIELDS + C), H, W], &device);
        let cfg = LossConfig::new();
        let loss = yolo_euler_loss(&[out], &[HeadTargets::from_batch(&t, &device)], &cfg).unwrap();
        let p = loss.parts();
        let ln2 = std::f32::consts::LN_2;
        // All logits zero: σ = 0.5, BCE = ln 2, CE = ln C.
        assert!((p.conf_obj - 3.0 * ln2 / B as f32).abs() < 1e-4, "{p:?}");
        let noobj_cells = (B * A * H * W - 3 - 1) as f32;
        assert!(
            (p.conf_noobj - noobj_cells * ln2 / B as f32).abs() < 1e-3,
            "{p:?}"
        );
        assert!(
            (p.class - 3.0 * (C as f32).ln() / B as f32).abs() < 1e-4,
            "{p:?}"
        );
        let coord = (0.2f32.powi(2) + 0.2f32.powi(2) + 0.01 + 0.04)
            + (0.09 + 0.16)
            + (0.4f32.powi(2) + 0.4f32.powi(2));
        assert!((p.coord - coord / B as f32).abs() < 1e-4, "{p:?}");
        let euler = (0.36 + 0.64) + 1.0 + 1.0;
        assert!((p.euler - euler / B as f32).abs() < 1e-4, "{p:?}");
        let want = 5.0 * (p.coord + p.euler) + p.conf_obj + 0.5 * p.conf_noobj + p.class;
        assert!((p.total - want).abs() < 1e-3, "{p:?} vs {want}");
    }

    #[test]
    fn class_weights_scale_only_their_objects_terms() {
        let device = Device::flex();
        let t = targets();
        let out = || Tensor::<4>::zeros([B, A * (BOX_FIELDS + C), H, W], &device);
        let plain = yolo_euler_loss(
            &[out()],
            &[HeadTargets::from_batch(&t, &device)],
            &LossConfig::new(),
        )
        .unwrap()
        .parts();
        // Class 1 (one object, box [0.9, 0.1, 0, 0] and angle (0, 1)) weighs 3.
        let cfg = LossConfig::new().with_class_weights(Some(vec![1.0, 3.0]));
        let weighted = yolo_euler_loss(&[out()], &[HeadTargets::from_batch(&t, &device)], &cfg)
            .unwrap()
            .parts();
        let ln2 = std::f32::consts::LN_2;
        let own = 5.0 * (0.32 + 1.0) + ln2 + (C as f32).ln();
        let want = plain.total + 2.0 * own / B as f32;
        assert!(
            (weighted.total - want).abs() < 1e-3,
            "{weighted:?} vs {want}"
        );
        // The logged parts stay unweighted.
        assert_eq!(
            (weighted.coord, weighted.conf_obj, weighted.class),
            (plain.coord, plain.conf_obj, plain.class)
        );
        assert_eq!(cfg.class_weight(2), 1.0, "a class left out weighs 1");
    }

    #[test]
    fn a_config_written_before_class_weights_still_reads() {
        let old = r#"{"lambda_coord": 5.0, "lambda_noobj": 1.0, "lambda_magnitude": 0.0}"#;
        let cfg: LossConfig = serde_json::from_str(old).unwrap();
        assert!(cfg.class_weights.is_none());
        assert_eq!(cfg.lambda_noobj, 1.0);
    }

    #[test]
    fn rejects_mismatched_shapes() {
        let device = Device::flex();
        let t = HeadTargets::from_batch(&targets(), &device);
        let out = Tensor::<4>::zeros([B, A * (BOX_FIELDS + C) + 1, H, W], &device);
        let err =
            yolo_euler_loss(&[out], std::slice::from_ref(&t), &LossConfig::new()).unwrap_err();
        assert!(matches!(err, LossError::Shape { head: 0, .. }), "{err}");
        assert!(matches!(
            yolo_euler_loss(&[], &[t], &LossConfig::new()),
            Err(LossError::HeadCount { .. })
        ));
    }

    #[test]
    fn loss_decreases_under_adam() {
        let device = Device::flex().autodiff();
        let t = targets();
        let targets = [HeadTargets::from_batch(&t, &device)];
        let input = Tensor::<4>::random(
            [B, 4, H, W],
            burn::tensor::Distribution::Normal(0.0, 1.0),
            &device,
        );
        let mut conv: Conv2d = Conv2dConfig::new([4, A * (BOX_FIELDS + C)], [3, 3])
            .with_padding(burn::nn::PaddingConfig2d::Same)
            .init(&device);
        let mut optim = AdamConfig::new().init();
        let cfg = LossConfig::new();
        let mut losses = Vec::new();
        for _ in 0..20 {
            let out = conv.forward(input.clone());
            let loss = yolo_euler_loss(&[out], &targets, &cfg).unwrap();
            losses.push(loss.parts().total);
            let grads = GradientsParams::from_grads(loss.total.backward(), &conv);
            conv = optim.step(0.05, conv, grads);
        }
        assert!(losses.iter().all(|l| l.is_finite()), "{losses:?}");
        assert!(
            losses[19] < 0.5 * losses[0],
            "loss did not fall: {losses:?}"
        );
        let _ = conv.num_params();
    }
}
