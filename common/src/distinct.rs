//! Independent per-agent choices of regions, conditioned on no two agents sharing one: the
//! normaliser (the chance that independent draws land apart), each agent's marginals and exact
//! draws, by dynamic programming over the subsets of regions; and [`categorical`], the
//! inverse-CDF draw of one key by weight that these draws and the HTP's team draws share.
//!
//! With agent i's region weights `w[i][r]`, a distinct assignment σ has probability
//! `Π_i w[i][σ(i)] / Z`, `Z = Σ_σ Π_i w[i][σ(i)]` over the injective σ. Its most likely σ is
//! the minimum-cost assignment on `−ln w` ([`crate::hungarian`]), so a policy sampled this way
//! has a Hungarian decoding as its mode.

/// Most regions a [`DistinctRegions`] takes: the tables hold `2^k` entries per agent.
pub const MAX_REGIONS: usize = 12;

/// Why weights make no distribution.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DistinctError {
    /// More agents than regions, or more regions than [`MAX_REGIONS`].
    #[error("{agents} agents in {regions} regions (at most {MAX_REGIONS} regions, at least one per agent)")]
    Shape {
        /// Rows given.
        agents: usize,
        /// Regions per row.
        regions: usize,
    },
    /// A weight is negative or not finite, or rows differ in length.
    #[error("weights must be finite, ≥ 0 and one per region in every row")]
    Weight,
    /// No distinct assignment has positive weight.
    #[error("no assignment of agents to distinct regions has positive weight")]
    Empty,
}

/// The distribution over assignments of agents to distinct regions, from per-agent weights.
#[derive(Debug, Clone)]
pub struct DistinctRegions {
    weights: Vec<Vec<f64>>,
    /// `after[i][mask]`: the total weight of assigning agents `i..` to regions outside `mask`.
    after: Vec<Vec<f64>>,
}

impl DistinctRegions {
    /// The distribution for `weights[i][r]` (agent i, region r); needs
    /// 1 ≤ regions ≤ [`MAX_REGIONS`], agents ≤ regions and a positive normaliser.
    pub fn new(weights: Vec<Vec<f64>>) -> Result<Self, DistinctError> {
        let (d, k) = (weights.len(), weights.first().map_or(0, Vec::len));
        if k == 0 || k > MAX_REGIONS || d > k {
            return Err(DistinctError::Shape { agents: d, regions: k });
        }
        if weights.iter().any(|row| row.len() != k || row.iter().any(|w| !(w.is_finite() && *w >= 0.0))) {
            return Err(DistinctError::Weight);
        }
        let full = 1usize << k;
        let mut after = vec![vec![0.0; full]; d + 1];
        after[d].fill(1.0);
        for i in (0..d).rev() {
            for mask in 0..full {
                after[i][mask] = (0..k).filter(|r| mask & (1 << r) == 0).map(|r| weights[i][r] * after[i + 1][mask | (1 << r)]).sum();
            }
        }
        let z = after[0][0];
        if !(z > 0.0 && z.is_finite()) {
            return Err(DistinctError::Empty);
        }
        Ok(Self { weights, after })
    }

    /// `Z`, the total weight of the distinct assignments; with weights that are each agent's
    /// region probabilities, the chance that independent draws land in distinct regions.
    pub fn normaliser(&self) -> f64 {
        self.after[0][0]
    }

    /// `m[i][r]`, the probability that agent i is in region r (each row sums to 1): the
    /// gradient of `ln Z` with respect to `ln w[i][r]`.
    pub fn marginals(&self) -> Vec<Vec<f64>> {
        let (d, k) = (self.weights.len(), self.weights[0].len());
        let full = 1usize << k;
        // `before[mask]`: the weight of agents `..i` taking exactly the regions of `mask`.
        let mut before = vec![0.0; full];
        before[0] = 1.0;
        let mut out = vec![vec![0.0; k]; d];
        for (i, row) in out.iter_mut().enumerate() {
            let mut next = vec![0.0; full];
            for mask in (0..full).filter(|m| before[*m] > 0.0) {
                for r in (0..k).filter(|r| mask & (1 << r) == 0) {
                    let w = before[mask] * self.weights[i][r];
                    row[r] += w * self.after[i + 1][mask | (1 << r)];
                    next[mask | (1 << r)] += w;
                }
            }
            before = next;
        }
        let z = self.normaliser();
        out.iter_mut().flatten().for_each(|m| *m /= z);
        out
    }

    /// An exact draw of the regions, one per agent, from `u(i)`, which gives agent i's uniform
    /// number in [0, 1) (agent by agent, in order, from the caller's seeded generator).
    pub fn draw(&self, mut u: impl FnMut(usize) -> f64) -> Vec<usize> {
        let k = self.weights[0].len();
        let mut mask = 0usize;
        let mut out = Vec::with_capacity(self.weights.len());
        for (i, row) in self.weights.iter().enumerate() {
            let open: Vec<(usize, f64)> = (0..k).filter(|r| mask & (1 << r) == 0).map(|r| (r, row[r] * self.after[i + 1][mask | (1 << r)])).collect();
            // Positive `after[i][mask]` on the drawn path guarantees a positive entry.
            let pick = categorical(&open, u(i)).unwrap_or(open[0].0);
            mask |= 1 << pick;
            out.push(pick);
        }
        out
    }
}

/// The key of `weighted` (key, weight ≥ 0) that a uniform `u` in [0, 1) picks with
/// probability proportional to its weight (inverse CDF); a zero weight is never picked, and
/// rounding at the top of the range falls to the last positive one. `None` when none is.
pub fn categorical(weighted: &[(usize, f64)], u: f64) -> Option<usize> {
    let total: f64 = weighted.iter().map(|(_, w)| w).sum();
    let mut left = u * total;
    for &(key, w) in weighted {
        if w > 0.0 && left < w {
            return Some(key);
        }
        left -= w;
    }
    weighted.iter().rev().find(|(_, w)| *w > 0.0).map(|(key, _)| *key)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every injective assignment of `d` agents to `k` regions, by brute force.
    fn assignments(d: usize, k: usize) -> Vec<Vec<usize>> {
        (0..k.pow(d as u32))
            .map(|mut n| (0..d).map(|_| { let r = n % k; n /= k; r }).collect::<Vec<usize>>())
            .filter(|s| (0..s.len()).all(|i| !s[..i].contains(&s[i])))
            .collect()
    }

    #[test]
    fn normaliser_and_marginals_match_brute_force() {
        let weights = vec![vec![0.5, 0.3, 0.2, 0.0], vec![0.6, 0.1, 0.1, 0.2], vec![0.7, 0.1, 0.15, 0.05]];
        let dist = DistinctRegions::new(weights.clone()).expect("distribution");
        let (mut z, mut m) = (0.0, vec![vec![0.0; 4]; 3]);
        for s in assignments(3, 4) {
            let w: f64 = s.iter().enumerate().map(|(i, &r)| weights[i][r]).product();
            z += w;
            s.iter().enumerate().for_each(|(i, &r)| m[i][r] += w);
        }
        assert!((dist.normaliser() - z).abs() < 1e-12, "{} against {z}", dist.normaliser());
        for (got, want) in dist.marginals().iter().flatten().zip(m.iter().flatten()) {
            assert!((got - want / z).abs() < 1e-12, "{got} against {}", want / z);
        }
        assert!(dist.marginals().iter().all(|row| (row.iter().sum::<f64>() - 1.0).abs() < 1e-12));
    }

    #[test]
    fn draws_follow_the_conditioned_product() {
        // Both agents prefer region 0; apart, (0, 1) has weight .9·.3 and (1, 0) .1·.7.
        let dist = DistinctRegions::new(vec![vec![0.9, 0.1], vec![0.7, 0.3]]).expect("distribution");
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut uniform = |_| {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            (state >> 11) as f64 / (1u64 << 53) as f64
        };
        let n = 20_000;
        let first = (0..n).filter(|_| dist.draw(&mut uniform) == [0, 1]).count() as f64 / n as f64;
        let want = 0.27 / (0.27 + 0.07);
        assert!((first - want).abs() < 0.015, "(0, 1) in {first} of the draws, want {want}");
        // A zero weight is never drawn, even at the top of the uniform range.
        let forced = DistinctRegions::new(vec![vec![1.0, 0.0, 0.0], vec![1.0, 1.0, 0.0]]).expect("distribution");
        assert_eq!(forced.draw(|_| 1.0 - f64::EPSILON), vec![0, 1]);
        assert_eq!(forced.draw(|_| 0.0), vec![0, 1]);
    }

    #[test]
    fn categorical_draws_by_weight_and_never_a_zero() {
        let weighted = [(4, 0.0), (7, 1.0), (9, 3.0), (2, 0.0)];
        assert_eq!(categorical(&weighted, 0.0), Some(7));
        assert_eq!(categorical(&weighted, 0.24), Some(7));
        assert_eq!(categorical(&weighted, 0.26), Some(9));
        assert_eq!(categorical(&weighted, 1.0 - f64::EPSILON), Some(9), "the top of the range skips the trailing zero");
        assert_eq!(categorical(&[(1, 0.0), (3, 0.0)], 0.5), None);
        assert_eq!(categorical(&[], 0.5), None);
    }

    #[test]
    fn bad_weights_are_refused() {
        assert!(matches!(DistinctRegions::new(vec![vec![1.0], vec![1.0]]), Err(DistinctError::Shape { agents: 2, regions: 1 })));
        assert!(matches!(DistinctRegions::new(vec![vec![1.0; MAX_REGIONS + 1]]), Err(DistinctError::Shape { .. })));
        assert_eq!(DistinctRegions::new(vec![vec![1.0, f64::NAN]]).err(), Some(DistinctError::Weight));
        assert_eq!(DistinctRegions::new(vec![vec![1.0, 0.0], vec![1.0, 0.0]]).err(), Some(DistinctError::Empty));
    }
}
