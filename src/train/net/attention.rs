//! Attention modules: [`Dca`] (dual channel attention, middle-level features) and
//! [`Bnca`] (batch-normalisation channel attention, high-level features).

use super::blocks::{Activation, ConvBnAct, conv, conv_macs};
use burn::module::Module;
use burn::nn::conv::Conv2d;
use burn::nn::{BatchNorm, BatchNormConfig};
use burn::tensor::activation::sigmoid;
use burn::tensor::{Device, Tensor};

/// Global average pool: `[B, C, H, W]` → `[B, C, 1, 1]`.
pub fn global_avg_pool(x: Tensor<4>) -> Tensor<4> {
    let [b, c, h, w] = x.dims();
    x.reshape([b, c, h * w]).mean_dim(2).reshape([b, c, 1, 1])
}

/// Dual channel attention: channel branch `g = GAP(x)` (no FC layers), spatial branch
/// `s = Conv1×1(CBA3×3(x))` with one output channel; `out = x · σ(g + s) + x`.
#[derive(Module, Debug)]
pub struct Dca {
    /// `C → C/4`, 3×3.
    pub spatial: ConvBnAct,
    /// `C/4 → 1`, 1×1 with bias.
    pub point: Conv2d,
}

impl Dca {
    /// A module for `c` channels (a multiple of 4).
    pub fn new(c: usize, act: Activation, device: &Device) -> Self {
        Dca {
            spatial: ConvBnAct::new(c, c / 4, 3, 1, act, device),
            point: conv(c / 4, 1, 1, 1, true, device),
        }
    }

    /// `[B, C, H, W]` → `[B, C, H, W]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let dims = x.dims();
        let g = global_avg_pool(x.clone()).expand(dims); // [B, C, 1, 1] → [B, C, H, W]
        let s = self
            .point
            .forward(self.spatial.forward(x.clone()))
            .expand(dims); // [B, 1, H, W]
        let att = sigmoid(g + s);
        x.clone() * att + x
    }

    /// Multiply-adds on an `h × w` input.
    pub fn macs(&self, h: usize, w: usize) -> u64 {
        self.spatial.macs(h, w) + conv_macs(&self.point, h, w)
    }

    pub(crate) fn batch_norms<'a>(&'a mut self, out: &mut Vec<&'a mut BatchNorm>) {
        self.spatial.batch_norms(out);
    }
}

/// Batch-normalisation channel attention: `g = GAP(x)`, `s = σ(x · g)`, `out = x · BN(s)`.
#[derive(Module, Debug)]
pub struct Bnca {
    /// Batch norm over the `C` channels of `s`.
    pub bn: BatchNorm,
}

impl Bnca {
    /// A module for `c` channels.
    pub fn new(c: usize, device: &Device) -> Self {
        Bnca {
            bn: BatchNormConfig::new(c).init(device),
        }
    }

    /// `[B, C, H, W]` → `[B, C, H, W]`.
    pub fn forward(&self, x: Tensor<4>) -> Tensor<4> {
        let dims = x.dims();
        let g = global_avg_pool(x.clone()).expand(dims);
        let s = sigmoid(x.clone() * g);
        x * self.bn.forward(s)
    }

    pub(crate) fn batch_norms<'a>(&'a mut self, out: &mut Vec<&'a mut BatchNorm>) {
        out.push(&mut self.bn);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::Distribution;

    #[test]
    fn dca_shape() {
        let d = Device::flex();
        let m = Dca::new(96, Activation::Leaky, &d);
        let x = Tensor::<4>::random([2, 96, 4, 8], Distribution::Default, &d);
        assert_eq!(m.forward(x).dims(), [2, 96, 4, 8]);
    }

    #[test]
    fn bnca_shape_and_formula() {
        let d = Device::flex();
        let m = Bnca::new(8, &d);
        let x = Tensor::<4>::random([2, 8, 3, 5], Distribution::Default, &d);
        let y = m.forward(x.clone());
        assert_eq!(y.dims(), [2, 8, 3, 5]);
        // Fresh BN (mean 0, var 1, γ 1, β 0) is ~identity: y ≈ x · σ(x · mean_c(x)).
        let xv = x.clone().into_data().try_into_vec::<f32>().unwrap();
        let yv = y.into_data().try_into_vec::<f32>().unwrap();
        let (b, c) = (1, 3); // one channel of one item
        let plane = &xv[(b * 8 + c) * 15..(b * 8 + c + 1) * 15];
        let mean = plane.iter().sum::<f32>() / 15.0;
        for (k, &v) in plane.iter().enumerate() {
            let want = v * (1.0 / (1.0 + (-v * mean).exp())) / (1.0f32 + 1e-5).sqrt();
            let got = yv[(b * 8 + c) * 15 + k];
            assert!((got - want).abs() < 1e-5, "{got} vs {want}");
        }
    }

    #[test]
    fn gap_is_the_plane_mean() {
        let d = Device::flex();
        let x = Tensor::<1>::from_floats([1.0, 2.0, 3.0, 6.0], &d).reshape([1, 1, 2, 2]);
        let g = global_avg_pool(x)
            .into_data()
            .try_into_vec::<f32>()
            .unwrap();
        assert_eq!(g, vec![3.0]);
    }
}
