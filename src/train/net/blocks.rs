//! Basic blocks: [`ConvBnAct`] (Conv → BatchNorm → [`Activation`], Mish by default) and
//! the [`Csp`] block.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};
use burn::tensor::activation::{leaky_relu, relu, softplus};
use burn::tensor::{Device, Tensor};
use serde::{Deserialize, Deserializer, Serialize};

/// Mish written out as `x · tanh(softplus(x))` (the ONNX `Mish` definition).
pub fn mish(x: Tensor<4>) -> Tensor<4> {
    x.clone() * softplus(x, 1.0).tanh()
}

/// The negative slope of [`Activation::Leaky`] (YOLOv4-tiny's).
pub const LEAKY_SLOPE: f32 = 0.1;

/// The activation after every Conv → BatchNorm of the network.
///
/// Mish is the thesis's; ONNX Runtime has no integer kernel for it (nor for `Softplus` or
/// `Tanh`), so an INT8 graph wants [`Activation::Leaky`] or [`Activation::Relu`], whose
/// QDQ forms run as integer kernels. The weights do not depend on it: a checkpoint
/// trained with one activation can be fine-tuned with another.
///
/// In JSON it is `"mish"`, `"leaky"` or `"relu"`; a missing field (a config written before
/// the setting existed) or `null` reads as Mish.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize)]
#[serde(rename_all = "lowercase")]
pub enum Activation {
    /// `x · tanh(softplus(x))`, exported as ONNX `Mish`.
    #[default]
    Mish,
    /// LeakyReLU with slope [`LEAKY_SLOPE`], exported as ONNX `LeakyRelu` (alpha 0.1).
    Leaky,
    /// ReLU, exported as ONNX `Relu`.
    Relu,
}

/// [`Activation`]'s JSON names, for deserialising.
#[derive(Deserialize)]
#[serde(rename_all = "lowercase")]
enum ActivationName {
    Mish,
    Leaky,
    Relu,
}

impl<'de> Deserialize<'de> for Activation {
    /// Burn's `Config` derive passes no `#[serde(default)]` through, so a missing field is
    /// handled here: serde hands a missing field to `deserialize_option` as "none".
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        Ok(match Option::<ActivationName>::deserialize(d)? {
            None | Some(ActivationName::Mish) => Activation::Mish,
            Some(ActivationName::Leaky) => Activation::Leaky,
            Some(ActivationName::Relu) => Activation::Relu,
        })
    }
}

impl Activation {
    /// Every activation, in CLI order.
    pub const ALL: [Activation; 3] = [Activation::Mish, Activation::Leaky, Activation::Relu];

    /// The name used in JSON and on the command line.
    pub fn name(self) -> &'static str {
        match self {
            Activation::Mish => "mish",
            Activation::Leaky => "leaky",
            Activation::Relu => "relu",
        }
    }

    /// The ONNX operator it is exported as.
    pub fn onnx_op(self) -> &'static str {
        match self {
            Activation::Mish => "Mish",
            Activation::Leaky => "LeakyRelu",
            Activation::Relu => "Relu",
        }
    }

    /// Applies it.
    pub fn forward(self, x: Tensor<4>) -> Tensor<4> {
        match self {
            Activation::Mish => mish(x),
            Activation::Leaky => leaky_relu(x, LEAKY_SLOPE as f64),
            Activation::Relu => relu(x),
        }
    }
}

impl std::fmt::Display for Activation {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for Activation {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, String> {
        Activation::ALL
            .into_iter()
            .find(|a| a.name() == s)
            .ok_or_else(|| format!("unknown activation {s:?} (mish, leaky or relu)"))
    }
}

/// Multiply-adds of a convolution producing an `h × w` map.
pub(crate) fn conv_macs(conv: &Conv2d, h: usize, w: usize) -> u64 {
    let [co, ci, kh, kw] = conv.weight.dims();
    (co * ci * kh * kw * h * w) as u64
}

/// A square convolution with "same" padding (`k / 2` on every side), optionally with bias.
pub fn conv(
    cin: usize,
    cout: usize,
    k: usize,
    stride: usize,
    bias: bool,
    device: &Device,
) -> Conv2d {
    let p = k / 2;
    Conv2dConfig::new([cin, cout], [k, k])
        .with_stride([stride, stride])
        .with_padding(PaddingConfig2d::Explicit(p, p, p, p))
        .with_bias(bias)
        .init(device)
}

/// Conv2d (no bias, `k / 2` padding) → BatchNorm → activation (Mish unless told).
#[derive(Module, Debug)]
pub struct ConvBnAct {
    /// The convolution, `[cout, cin, k, k]`, no bias.
    pub conv: Conv2d,
    /// Batch norm over `cout` channels.
    pub bn: BatchNorm,
    /// The activation; not a weight, so not in the record (a checkpoint loads into a
    /// block of any activation).
    #[module(skip)]
    pub act: Activation,
}

impl ConvBnAct {
    /// A `k × k` block `cin → cout` with the given stride.
    pub fn new(
        cin: usize,
        cout: usize,
        k: usize,
        stride: usize,
        act: Activation,
        device: &Device,
    ) -> Self {
        ConvBnAct {
            conv: conv(cin, cout, k, stride, false, device),
            bn: BatchNormConfig::new(cout).init(device),
            act,
        }
    }

    /// `[B, cin, H, W]` → `[B, cout, H / stride, W / stride]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        self.act.forward(self.bn.forward(self.conv.forward(x)))
    }

    /// Output channels.
    pub fn out_channels(&self) -> usize {
        self.conv.weight.dims()[0]
    }

    /// Stride of the convolution.
    pub fn stride(&self) -> usize {
        self.conv.stride[0]
    }

    /// Multiply-adds on an `h × w` input.
    pub fn macs(&self, h: usize, w: usize) -> u64 {
        let s = self.stride();
        conv_macs(&self.conv, h / s, w / s)
    }

    pub(crate) fn batch_norms<'a>(&'a mut self, out: &mut Vec<&'a mut BatchNorm>) {
        out.push(&mut self.bn);
    }
}

/// Cross-stage-partial block: split the channels into halves `a`, `b`;
/// `b1 = CBA3×3(b)`, `b2 = CBA3×3(b1)`, `t = CBA1×1(concat(b2, b1))`, out `concat(a, t)`
/// (CBA: [`ConvBnAct`]).
/// `C` channels in, `3C/2` out.
#[derive(Module, Debug)]
pub struct Csp {
    /// `C/2 → C/2`, 3×3.
    pub conv1: ConvBnAct,
    /// `C/2 → C/2`, 3×3.
    pub conv2: ConvBnAct,
    /// `C → C`, 1×1 over `concat(b2, b1)`.
    pub fuse: ConvBnAct,
}

impl Csp {
    /// A block for `c` (even) input channels.
    pub fn new(c: usize, act: Activation, device: &Device) -> Self {
        let h = c / 2;
        Csp {
            conv1: ConvBnAct::new(h, h, 3, 1, act, device),
            conv2: ConvBnAct::new(h, h, 3, 1, act, device),
            fuse: ConvBnAct::new(c, c, 1, 1, act, device),
        }
    }

    /// Input channels `C`.
    pub fn in_channels(&self) -> usize {
        self.fuse.out_channels()
    }

    /// `[B, C, H, W]` → `[B, 3C/2, H, W]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let c = self.in_channels();
        let h = c / 2;
        let a = x.clone().narrow(1, 0, h);
        let b = x.narrow(1, h, h);
        let b1 = self.conv1.forward(b);
        let b2 = self.conv2.forward(b1.clone());
        let t = self.fuse.forward(Tensor::cat(vec![b2, b1], 1));
        Tensor::cat(vec![a, t], 1)
    }

    /// Multiply-adds on an `h × w` input.
    pub fn macs(&self, h: usize, w: usize) -> u64 {
        self.conv1.macs(h, w) + self.conv2.macs(h, w) + self.fuse.macs(h, w)
    }

    pub(crate) fn batch_norms<'a>(&'a mut self, out: &mut Vec<&'a mut BatchNorm>) {
        self.conv1.batch_norms(out);
        self.conv2.batch_norms(out);
        self.fuse.batch_norms(out);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn conv_bn_act_shape() {
        let d = Device::flex();
        let m = ConvBnAct::new(3, 16, 3, 2, Activation::Mish, &d);
        let y = m.forward(Tensor::zeros([2, 3, 32, 64], &d));
        assert_eq!(y.dims(), [2, 16, 16, 32]);
        let m = ConvBnAct::new(16, 8, 1, 1, Activation::Leaky, &d);
        assert_eq!(
            m.forward(Tensor::zeros([1, 16, 5, 7], &d)).dims(),
            [1, 8, 5, 7]
        );
    }

    #[test]
    fn mish_matches_definition() {
        let d = Device::flex();
        let x = Tensor::<1>::from_floats([-30.0, -1.0, 0.0, 0.5, 3.0, 40.0], &d);
        let y = mish(x.clone().reshape([1, 1, 1, 6]))
            .reshape([6])
            .into_data()
            .try_into_vec::<f32>()
            .unwrap();
        for (x, y) in x.into_data().try_into_vec::<f32>().unwrap().iter().zip(y) {
            let want = x * (1.0 + x.exp()).ln().tanh();
            assert!((y - want).abs() < 1e-5, "mish({x}) = {y}, want {want}");
        }
    }

    #[test]
    fn leaky_and_relu_match_their_definitions() {
        let d = Device::flex();
        let xs = [-30.0f32, -1.0, -0.25, 0.0, 0.5, 3.0];
        let x = Tensor::<1>::from_floats(xs, &d).reshape([1, 1, 1, 6]);
        for (act, f) in [
            (
                Activation::Leaky,
                (|x: f32| if x < 0.0 { 0.1 * x } else { x }) as fn(f32) -> f32,
            ),
            (Activation::Relu, |x: f32| x.max(0.0)),
        ] {
            let y = act
                .forward(x.clone())
                .reshape([6])
                .into_data()
                .try_into_vec::<f32>()
                .unwrap();
            for (x, y) in xs.iter().zip(y) {
                assert!((y - f(*x)).abs() < 1e-6, "{act}({x}) = {y}");
            }
        }
    }

    #[test]
    fn activation_names_and_old_configs() {
        for a in Activation::ALL {
            assert_eq!(a.name().parse::<Activation>(), Ok(a));
            let json = serde_json::to_string(&a).unwrap();
            assert_eq!(json, format!("\"{}\"", a.name()));
            assert_eq!(serde_json::from_str::<Activation>(&json).unwrap(), a);
        }
        assert!("swish".parse::<Activation>().unwrap_err().contains("leaky"));
        assert!(serde_json::from_str::<Activation>("\"swish\"").is_err());
        // A struct written before the field existed reads it as Mish.
        #[derive(Deserialize)]
        struct Old {
            #[allow(dead_code)]
            rows: usize,
            act: Activation,
        }
        let old: Old = serde_json::from_str(r#"{"rows": 4}"#).unwrap();
        assert_eq!(old.act, Activation::Mish);
    }

    #[test]
    fn csp_shape_and_passthrough_half() {
        let d = Device::flex();
        let m = Csp::new(32, Activation::Relu, &d);
        let x = Tensor::<4>::random([2, 32, 8, 16], burn::tensor::Distribution::Default, &d);
        let y = m.forward(x.clone());
        assert_eq!(y.dims(), [2, 48, 8, 16]);
        // The first half passes through untouched.
        let a = y
            .narrow(1, 0, 16)
            .into_data()
            .try_into_vec::<f32>()
            .unwrap();
        let xa = x
            .narrow(1, 0, 16)
            .into_data()
            .try_into_vec::<f32>()
            .unwrap();
        assert_eq!(a, xa);
    }
}
