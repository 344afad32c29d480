//! Activation ranges for static quantization, from the values a tensor took on the
//! calibration frames: [`Observer`] sees them (exact minimum and maximum, and a histogram
//! of each sign's magnitudes), [`Observer::range`] picks the range a [`Method`] asks for.
//!
//! - [`Method::MinMax`]: the smallest and largest value seen.
//! - [`Method::Percentile`]: each tail clipped where the share of values beyond it falls
//!   to `(100 − p) / 100` of all values (`p = 99.99` clips one value in 10⁴ per tail).
//! - [`Method::Entropy`]: each side clipped at the threshold whose quantized histogram
//!   is closest to the observed one in Kullback–Leibler divergence (the TensorRT
//!   calibrator's rule, applied to the negative and the positive side apart, each with
//!   the share of the 256 levels its min-max range would get).
//!
//! The histogram has [`BINS`] bins a side over `[0, limit]`; a value past `limit` doubles
//! it (pairs of bins merge), so bin edges stay exact and nothing needs a first pass. The
//! entropy rule tries thresholds of at least as many bins as the side has levels, so it
//! clips a side to no less than `levels / BINS` of its extreme (3 % for 255 levels).

/// Histogram bins on each side of zero.
pub const BINS: usize = 8192;
/// The default percentile of [`Method::Percentile`].
pub const DEFAULT_PERCENTILE: f64 = 99.99;
/// Quantized levels of an 8-bit type.
const LEVELS: f64 = 255.0;

/// How [`Observer::range`] turns the values seen into a range.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Method {
    /// Smallest and largest value.
    MinMax,
    /// Each tail clipped at the given percentile (in (50, 100]).
    Percentile(f64),
    /// Each side clipped at the least Kullback–Leibler divergence.
    Entropy,
}

impl std::fmt::Display for Method {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Method::MinMax => write!(f, "minmax"),
            Method::Percentile(p) => write!(f, "percentile {p}"),
            Method::Entropy => write!(f, "entropy"),
        }
    }
}

/// The values one tensor took: exact extremes and a two-sided magnitude histogram.
#[derive(Debug, Clone)]
pub struct Observer {
    min: f32,
    max: f32,
    count: u64,
    non_finite: u64,
    /// Upper edge of the last bin; 0 while only zeros were seen.
    limit: f32,
    pos: Vec<u64>,
    neg: Vec<u64>,
}

impl Default for Observer {
    fn default() -> Self {
        Observer {
            min: f32::INFINITY,
            max: f32::NEG_INFINITY,
            count: 0,
            non_finite: 0,
            limit: 0.0,
            pos: vec![0; BINS],
            neg: vec![0; BINS],
        }
    }
}

impl Observer {
    /// Adds `values` (non-finite ones are counted apart and otherwise ignored).
    pub fn observe(&mut self, values: &[f32]) {
        let mut amax = 0.0f32;
        for &v in values {
            if v.is_finite() {
                self.min = self.min.min(v);
                self.max = self.max.max(v);
                amax = amax.max(v.abs());
            } else {
                self.non_finite += 1;
            }
        }
        if self.limit == 0.0 {
            self.limit = amax;
        }
        while amax > self.limit {
            self.double();
        }
        let per_bin = if self.limit > 0.0 {
            BINS as f32 / self.limit
        } else {
            0.0
        };
        for &v in values.iter().filter(|v| v.is_finite()) {
            let bin = ((v.abs() * per_bin) as usize).min(BINS - 1);
            if v < 0.0 {
                self.neg[bin] += 1;
            } else {
                self.pos[bin] += 1;
            }
            self.count += 1;
        }
    }

    /// Doubles `limit`: bins `2i` and `2i + 1` become bin `i`.
    fn double(&mut self) {
        for h in [&mut self.pos, &mut self.neg] {
            for i in 0..BINS / 2 {
                h[i] = h[2 * i] + h[2 * i + 1];
            }
            h[BINS / 2..].fill(0);
        }
        self.limit *= 2.0;
    }

    /// Finite values seen.
    pub fn count(&self) -> u64 {
        self.count
    }

    /// Non-finite values seen (ignored by the ranges).
    pub fn non_finite(&self) -> u64 {
        self.non_finite
    }

    /// The smallest and largest finite value seen; `None` before any.
    pub fn min_max(&self) -> Option<(f32, f32)> {
        (self.count > 0).then_some((self.min, self.max))
    }

    /// The range `method` picks, `(lo, hi)` with `lo ≤ 0 ≤ hi` (zero is always
    /// representable); `None` before any finite value.
    pub fn range(&self, method: Method) -> Option<(f32, f32)> {
        let (min, max) = self.min_max()?;
        let (min, max) = (min.min(0.0), max.max(0.0));
        let width = self.limit / BINS as f32;
        let (lo, hi) = match method {
            Method::MinMax => (min, max),
            Method::Percentile(p) => {
                let tail = ((100.0 - p) / 100.0 * self.count as f64).max(0.0);
                (
                    -tail_edge(&self.neg, tail, width),
                    tail_edge(&self.pos, tail, width),
                )
            }
            Method::Entropy => {
                let span = f64::from(max - min).max(f64::MIN_POSITIVE);
                let pos_levels = (LEVELS * f64::from(max) / span).round() as usize;
                let neg_levels = (LEVELS as usize).saturating_sub(pos_levels);
                (
                    -kl_threshold(&self.neg, neg_levels, width),
                    kl_threshold(&self.pos, pos_levels, width),
                )
            }
        };
        // A clipped edge never lies past the exact extreme (bins are coarser than values).
        Some((lo.max(min), hi.min(max)))
    }
}

/// The upper edge of the first bin past which at most `tail` values of `h` lie.
fn tail_edge(h: &[u64], tail: f64, width: f32) -> f32 {
    let mut beyond = 0u64;
    for i in (0..h.len()).rev() {
        beyond += h[i];
        if beyond as f64 > tail {
            return (i + 1) as f32 * width;
        }
    }
    0.0
}

/// The threshold (a bin edge) that minimises KL(P ‖ Q), where P is `h` up to the
/// threshold with the mass beyond folded into its last bin and Q is P merged into
/// `levels` groups and spread back uniformly over each group's nonzero bins.
fn kl_threshold(h: &[u64], levels: usize, width: f32) -> f32 {
    let Some(last) = h.iter().rposition(|&c| c > 0) else {
        return 0.0;
    };
    let used = last + 1;
    if levels < 2 || used <= levels {
        return used as f32 * width;
    }
    let total_beyond: Vec<u64> = {
        let mut acc = vec![0u64; used + 1];
        for i in (0..used).rev() {
            acc[i] = acc[i + 1] + h[i];
        }
        acc
    };
    // About 256 candidates between `levels` bins and all of them.
    let step = ((used - levels) / 256).max(1);
    let mut best = (f64::INFINITY, used);
    let mut t = levels;
    while t <= used {
        let kl = divergence(&h[..t], total_beyond[t], levels);
        if kl < best.0 {
            best = (kl, t);
        }
        if t == used {
            break;
        }
        t = (t + step).min(used);
    }
    best.1 as f32 * width
}

/// KL(P ‖ Q) of one candidate threshold (see [`kl_threshold`]).
fn divergence(bins: &[u64], beyond: u64, levels: usize) -> f64 {
    let n = bins.len();
    let mut p: Vec<f64> = bins.iter().map(|&c| c as f64).collect();
    p[n - 1] += beyond as f64;
    let mut q = vec![0.0f64; n];
    for g in 0..levels {
        let (a, b) = (
            g * n / levels,
            ((g + 1) * n / levels).max(g * n / levels + 1),
        );
        let b = b.min(n);
        let mass: f64 = bins[a..b].iter().map(|&c| c as f64).sum();
        let nonzero = bins[a..b].iter().filter(|&&c| c > 0).count();
        if nonzero > 0 {
            for i in a..b {
                if bins[i] > 0 {
                    q[i] = mass / nonzero as f64;
                }
            }
        }
    }
    let (sp, sq): (f64, f64) = (p.iter().sum(), q.iter().sum());
    if sp == 0.0 || sq == 0.0 {
        return f64::INFINITY;
    }
    let eps = 1e-10;
    p.iter()
        .zip(&q)
        .filter(|(p, _)| **p > 0.0)
        .map(|(p, q)| {
            let (p, q) = (p / sp, (q / sq).max(eps));
            p * (p / q).ln()
        })
        .sum()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn observer(values: &[f32]) -> Observer {
        let mut o = Observer::default();
        o.observe(values);
        o
    }

    #[test]
    fn minmax_is_exact_and_always_holds_zero() {
        let o = observer(&[0.5, 2.0, 1.0]);
        assert_eq!(o.min_max(), Some((0.5, 2.0)));
        assert_eq!(o.range(Method::MinMax), Some((0.0, 2.0)));
        let o = observer(&[-3.0, -1.0]);
        assert_eq!(o.range(Method::MinMax), Some((-3.0, 0.0)));
        assert_eq!(Observer::default().range(Method::MinMax), None);
        let o = observer(&[f32::NAN, f32::INFINITY, 1.0]);
        assert_eq!((o.count(), o.non_finite()), (1, 2));
        assert_eq!(o.range(Method::MinMax), Some((0.0, 1.0)));
        let zeros = observer(&[0.0; 10]);
        assert_eq!(zeros.range(Method::Entropy), Some((0.0, 0.0)));
    }

    #[test]
    fn growing_the_histogram_keeps_every_value() {
        let mut o = Observer::default();
        o.observe(&[0.1; 1000]);
        o.observe(&[-50.0, 7.0]);
        assert_eq!(o.pos.iter().sum::<u64>(), 1001);
        assert_eq!(o.neg.iter().sum::<u64>(), 1);
        assert!(o.limit >= 50.0);
        // The 0.1s (the first limit, so in its last bin) sit in a bin whose edges bracket 0.1.
        let width = o.limit / BINS as f32;
        let bin = o.pos.iter().position(|&c| c == 1000).unwrap();
        assert!(bin as f32 * width <= 0.1 && 0.1 <= (bin + 1) as f32 * width);
    }

    #[test]
    fn percentile_and_entropy_clip_a_lone_outlier() {
        // 10⁵ values uniform in [0, 1) and one at 100.
        let mut v: Vec<f32> = (0..100_000).map(|i| i as f32 / 100_000.0).collect();
        v.push(100.0);
        let o = observer(&v);
        assert_eq!(o.range(Method::MinMax), Some((0.0, 100.0)));
        let (lo, hi) = o.range(Method::Percentile(99.99)).unwrap();
        assert_eq!(lo, 0.0);
        assert!((0.99..1.2).contains(&hi), "percentile hi {hi}");
        // Exponential values (mean 1, as after a ReLU) and one at 100: entropy clips
        // into the tail, far below the outlier.
        let mut v: Vec<f32> = (0..100_000)
            .map(|i| -((i as f32 + 0.5) / 100_000.0).ln())
            .collect();
        v.push(100.0);
        let o = observer(&v);
        let (lo, hi) = o.range(Method::Entropy).unwrap();
        assert_eq!(lo, 0.0);
        assert!((2.0..20.0).contains(&hi), "entropy hi {hi}");
    }

    #[test]
    fn entropy_keeps_a_range_without_outliers() {
        // A Gaussian-like bump: entropy keeps most of it and both sides.
        let v: Vec<f32> = (0..20_000)
            .map(|i| {
                let u = (i as f32 + 0.5) / 20_000.0;
                // Inverse of a logistic CDF: symmetric, light tails.
                (u / (1.0 - u)).ln()
            })
            .collect();
        let o = observer(&v);
        let (min, max) = o.min_max().unwrap();
        let (lo, hi) = o.range(Method::Entropy).unwrap();
        assert!(lo < 0.0 && hi > 0.0);
        assert!(hi <= max && lo >= min);
        assert!(
            hi > 0.3 * max && -lo > 0.3 * -min,
            "({lo}, {hi}) of ({min}, {max})"
        );
    }
}
