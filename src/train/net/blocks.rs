//! Basic blocks: [`ConvBnMish`] (Conv → BatchNorm → Mish) and the [`Csp`] block.

use burn::module::Module;
use burn::nn::conv::{Conv2d, Conv2dConfig};
use burn::nn::{BatchNorm, BatchNormConfig, PaddingConfig2d};
use burn::tensor::activation::softplus;
use burn::tensor::{Device, Tensor};

/// Mish written out as `x · tanh(softplus(x))` (the ONNX `Mish` definition).
pub fn mish(x: Tensor<4>) -> Tensor<4> {
    x.clone() * softplus(x, 1.0).tanh()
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

/// Conv2d (no bias, `k / 2` padding) → BatchNorm → Mish.
#[derive(Module, Debug)]
pub struct ConvBnMish {
    /// The convolution, `[cout, cin, k, k]`, no bias.
    pub conv: Conv2d,
    /// Batch norm over `cout` channels.
    pub bn: BatchNorm,
}

impl ConvBnMish {
    /// A `k × k` block `cin → cout` with the given stride.
    pub fn new(cin: usize, cout: usize, k: usize, stride: usize, device: &Device) -> Self {
        ConvBnMish {
            conv: conv(cin, cout, k, stride, false, device),
            bn: BatchNormConfig::new(cout).init(device),
        }
    }

    /// `[B, cin, H, W]` → `[B, cout, H / stride, W / stride]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        mish(self.bn.forward(self.conv.forward(x)))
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
/// `b1 = CBM3×3(b)`, `b2 = CBM3×3(b1)`, `t = CBM1×1(concat(b2, b1))`, out `concat(a, t)`.
/// `C` channels in, `3C/2` out.
#[derive(Module, Debug)]
pub struct Csp {
    /// `C/2 → C/2`, 3×3.
    pub conv1: ConvBnMish,
    /// `C/2 → C/2`, 3×3.
    pub conv2: ConvBnMish,
    /// `C → C`, 1×1 over `concat(b2, b1)`.
    pub fuse: ConvBnMish,
}

impl Csp {
    /// A block for `c` (even) input channels.
    pub fn new(c: usize, device: &Device) -> Self {
        let h = c / 2;
        Csp {
            conv1: ConvBnMish::new(h, h, 3, 1, device),
            conv2: ConvBnMish::new(h, h, 3, 1, device),
            fuse: ConvBnMish::new(c, c, 1, 1, device),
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
    fn conv_bn_mish_shape() {
        let d = Device::flex();
        let m = ConvBnMish::new(3, 16, 3, 2, &d);
        let y = m.forward(Tensor::zeros([2, 3, 32, 64], &d));
        assert_eq!(y.dims(), [2, 16, 16, 32]);
        let m = ConvBnMish::new(16, 8, 1, 1, &d);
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
    fn csp_shape_and_passthrough_half() {
        let d = Device::flex();
        let m = Csp::new(32, &d);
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
