//! Optimal assignment on a rectangular, gated cost matrix.
//!
//! The shortest-augmenting-path Hungarian method with row/column potentials
//! (Jonker–Volgenant style), O(n²·m) for `n ≤ m`. A cost above the gate, or not finite,
//! is forbidden: the result is the assignment with the most allowed pairs and, among
//! those, the least total cost.

/// Assigns rows to columns of the row-major `rows × cols` matrix `costs`, returning
/// `(row, col)` pairs sorted by row. Entries with `cost > gate` or a non-finite cost are
/// never assigned. The pairs maximise the number of allowed pairs, then minimise their
/// total cost.
///
/// # Panics
///
/// If `costs.len() != rows * cols`.
pub fn assign(costs: &[f64], rows: usize, cols: usize, gate: f64) -> Vec<(usize, usize)> {
    assert_eq!(costs.len(), rows * cols, "cost matrix is not rows × cols");
    let allowed = |c: f64| c.is_finite() && c <= gate;
    if rows == 0 || cols == 0 || !costs.iter().any(|&c| allowed(c)) {
        return Vec::new();
    }
    // A forbidden pair costs more than any difference between two sets of allowed
    // pairs, so one more allowed pair always wins.
    let span: f64 = costs.iter().filter(|&&c| allowed(c)).map(|c| c.abs()).sum();
    let big = 2.0 * span + 1.0;
    let transposed = rows > cols;
    let (n, m) = if transposed {
        (cols, rows)
    } else {
        (rows, cols)
    };
    let at = |i: usize, j: usize| {
        let c = if transposed {
            costs[j * cols + i]
        } else {
            costs[i * cols + j]
        };
        if allowed(c) { c } else { big }
    };
    let mut out: Vec<(usize, usize)> = hungarian(n, m, at)
        .into_iter()
        .map(|(i, j)| if transposed { (j, i) } else { (i, j) })
        .filter(|&(r, c)| allowed(costs[r * cols + c]))
        .collect();
    out.sort_unstable();
    out
}

/// Minimum-cost assignment of every row of an `n × m` matrix (`n ≤ m`) to a distinct
/// column; `a(i, j)` is finite. Returns `(row, col)` pairs.
fn hungarian(n: usize, m: usize, a: impl Fn(usize, usize) -> f64) -> Vec<(usize, usize)> {
    debug_assert!(n <= m);
    // 1-based: index 0 is the virtual column / row of the augmenting search.
    let mut u = vec![0.0f64; n + 1];
    let mut v = vec![0.0f64; m + 1];
    let mut p = vec![0usize; m + 1]; // p[j]: row matched to column j (0: none)
    let mut way = vec![0usize; m + 1];
    for i in 1..=n {
        p[0] = i;
        let mut j0 = 0usize;
        let mut minv = vec![f64::INFINITY; m + 1];
        let mut used = vec![false; m + 1];
        loop {
            used[j0] = true;
            let i0 = p[j0];
            let mut delta = f64::INFINITY;
            let mut j1 = 0usize;
            for j in 1..=m {
                if used[j] {
                    continue;
                }
                let cur = a(i0 - 1, j - 1) - u[i0] - v[j];
                if cur < minv[j] {
                    minv[j] = cur;
                    way[j] = j0;
                }
                if minv[j] < delta {
                    delta = minv[j];
                    j1 = j;
                }
            }
            if j1 == 0 {
                // Unreachable with finite costs; stop rather than loop.
                break;
            }
            for j in 0..=m {
                if used[j] {
                    u[p[j]] += delta;
                    v[j] -= delta;
                } else {
                    minv[j] -= delta;
                }
            }
            j0 = j1;
            if p[j0] == 0 {
                break;
            }
        }
        // Augment along the path back to the virtual column.
        while j0 != 0 {
            let j1 = way[j0];
            p[j0] = p[j1];
            j0 = j1;
        }
    }
    (1..=m)
        .filter(|&j| p[j] != 0)
        .map(|j| (p[j] - 1, j - 1))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    struct Lcg(u64);
    impl Lcg {
        fn next_f64(&mut self) -> f64 {
            self.0 = self
                .0
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (self.0 >> 11) as f64 / (1u64 << 53) as f64
        }
    }

    /// (number of pairs, total cost) of the best assignment, by enumeration.
    fn brute(costs: &[f64], rows: usize, cols: usize, gate: f64) -> (usize, f64) {
        struct Search<'a> {
            costs: &'a [f64],
            rows: usize,
            cols: usize,
            gate: f64,
            used: Vec<bool>,
            best: (usize, f64),
        }
        impl Search<'_> {
            fn go(&mut self, r: usize, acc: (usize, f64)) {
                if r == self.rows {
                    if acc.0 > self.best.0 || (acc.0 == self.best.0 && acc.1 < self.best.1) {
                        self.best = acc;
                    }
                    return;
                }
                self.go(r + 1, acc);
                for c in 0..self.cols {
                    let v = self.costs[r * self.cols + c];
                    if !self.used[c] && v.is_finite() && v <= self.gate {
                        self.used[c] = true;
                        self.go(r + 1, (acc.0 + 1, acc.1 + v));
                        self.used[c] = false;
                    }
                }
            }
        }
        let mut s = Search {
            costs,
            rows,
            cols,
            gate,
            used: vec![false; cols],
            best: (0, 0.0),
        };
        s.go(0, (0, 0.0));
        s.best
    }

    fn check(pairs: &[(usize, usize)], costs: &[f64], rows: usize, cols: usize, gate: f64) {
        let mut seen_r = vec![false; rows];
        let mut seen_c = vec![false; cols];
        for &(r, c) in pairs {
            assert!(
                !seen_r[r] && !seen_c[c],
                "row or column used twice: {pairs:?}"
            );
            seen_r[r] = true;
            seen_c[c] = true;
            assert!(costs[r * cols + c] <= gate, "forbidden pair {r},{c}");
        }
    }

    #[test]
    fn matches_brute_force_on_random_matrices() {
        let mut rng = Lcg(0x5eed);
        for case in 0..600 {
            let rows = 1 + (rng.next_f64() * 5.0) as usize;
            let cols = 1 + (rng.next_f64() * 5.0) as usize;
            let gate = if case % 3 == 0 { f64::INFINITY } else { 6.0 };
            let costs: Vec<f64> = (0..rows * cols)
                .map(|_| {
                    let x = rng.next_f64();
                    if x < 0.05 {
                        f64::NAN
                    } else {
                        (rng.next_f64() * 10.0).round() / 2.0
                    }
                })
                .collect();
            let pairs = assign(&costs, rows, cols, gate);
            check(&pairs, &costs, rows, cols, gate);
            let total: f64 = pairs.iter().map(|&(r, c)| costs[r * cols + c]).sum();
            let (n, best) = brute(&costs, rows, cols, gate);
            assert_eq!(pairs.len(), n, "case {case}: {costs:?} {rows}×{cols}");
            assert!(
                (total - best).abs() < 1e-9,
                "case {case}: {total} vs {best}"
            );
        }
    }

    #[test]
    fn edge_cases() {
        assert!(assign(&[], 0, 3, 1.0).is_empty());
        assert!(assign(&[5.0, 6.0], 1, 2, 1.0).is_empty());
        assert_eq!(assign(&[0.5, 0.1], 2, 1, 1.0), vec![(1, 0)]);
        // Greedy would take (0,0) = 1 and leave row 1 unassigned.
        assert_eq!(
            assign(&[1.0, 2.0, 1.5, f64::INFINITY], 2, 2, 5.0),
            vec![(0, 1), (1, 0)]
        );
    }
}
