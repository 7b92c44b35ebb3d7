//! Generalised advantage estimation and the running value normaliser of MAPPO (official
//! `onpolicy` code: GAE with γ 0.99, λ 0.95; ValueNorm with β 0.99999 and debiasing).

use serde::{Deserialize, Serialize};

/// Advantages and returns of one agent's sequence of decisions, the last followed by the end
/// of the episode (its bootstrap value is `tail_value`, 0 for a terminal end).
pub fn gae(rewards: &[f64], values: &[f64], tail_value: f64, gamma: f64, lambda: f64) -> (Vec<f64>, Vec<f64>) {
    let n = rewards.len().min(values.len());
    let mut advantages = vec![0.0; n];
    let mut running = 0.0;
    for t in (0..n).rev() {
        let next = if t + 1 < n { values[t + 1] } else { tail_value };
        let delta = rewards[t] + gamma * next - values[t];
        running = delta + gamma * lambda * running;
        advantages[t] = running;
    }
    let returns = advantages.iter().zip(values).map(|(a, v)| a + v).collect();
    (advantages, returns)
}

/// Running mean and variance of value targets; the critic learns targets in normalised
/// units and its outputs are mapped back before GAE.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ValueNorm {
    beta: f64,
    mean: f64,
    mean_sq: f64,
    debias: f64,
}

/// Smallest variance used, so early targets do not blow up.
const MIN_VARIANCE: f64 = 1e-2;
/// Debiasing term under which statistics are not used yet.
const MIN_DEBIAS: f64 = 1e-5;

impl ValueNorm {
    /// An empty normaliser with decay `beta` (official 0.99999).
    pub fn new(beta: f64) -> Self {
        Self { beta, mean: 0.0, mean_sq: 0.0, debias: 0.0 }
    }

    /// Folds a batch of targets into the statistics.
    pub fn update(&mut self, targets: &[f64]) {
        if targets.is_empty() {
            return;
        }
        let n = targets.len() as f64;
        let m = targets.iter().sum::<f64>() / n;
        let sq = targets.iter().map(|x| x * x).sum::<f64>() / n;
        self.mean = self.beta * self.mean + (1.0 - self.beta) * m;
        self.mean_sq = self.beta * self.mean_sq + (1.0 - self.beta) * sq;
        self.debias = self.beta * self.debias + (1.0 - self.beta);
    }

    /// Debiased mean and variance.
    pub fn stats(&self) -> (f64, f64) {
        let d = self.debias.max(MIN_DEBIAS);
        let mean = self.mean / d;
        let var = (self.mean_sq / d - mean * mean).max(MIN_VARIANCE);
        (mean, var)
    }

    /// A target in normalised units.
    pub fn normalise(&self, x: f64) -> f64 {
        let (m, v) = self.stats();
        (x - m) / v.sqrt()
    }

    /// A normalised critic output back in reward units.
    pub fn denormalise(&self, y: f64) -> f64 {
        let (m, v) = self.stats();
        y * v.sqrt() + m
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn gae_matches_a_hand_computed_sequence() {
        // γ = 0.9, λ = 0.5; rewards 1, 0, 2; values 0.5, 1.0, 1.5; terminal end.
        // δ2 = 2 − 1.5 = 0.5;            A2 = 0.5
        // δ1 = 0 + 0.9·1.5 − 1 = 0.35;   A1 = 0.35 + 0.45·0.5 = 0.575
        // δ0 = 1 + 0.9·1 − 0.5 = 1.4;    A0 = 1.4 + 0.45·0.575 = 1.65875
        let (a, r) = gae(&[1.0, 0.0, 2.0], &[0.5, 1.0, 1.5], 0.0, 0.9, 0.5);
        for (x, y) in a.iter().zip([1.65875, 0.575, 0.5]) {
            assert!((x - y).abs() < 1e-12, "{a:?}");
        }
        for (x, y) in r.iter().zip([2.15875, 1.575, 2.0]) {
            assert!((x - y).abs() < 1e-12, "{r:?}");
        }
        let (a, _) = gae(&[0.0], &[0.0], 2.0, 0.5, 1.0);
        assert!((a[0] - 1.0).abs() < 1e-12, "a truncated end bootstraps");
    }

    #[test]
    fn value_norm_tracks_mean_and_variance_and_inverts() {
        let mut n = ValueNorm::new(0.9);
        for _ in 0..200 {
            n.update(&[1.0, 3.0, 5.0, 7.0]);
        }
        let (m, v) = n.stats();
        assert!((m - 4.0).abs() < 1e-6 && (v - 5.0).abs() < 1e-6, "{m} {v}");
        assert!((n.normalise(4.0 + 5f64.sqrt())).abs() - 1.0 < 1e-6);
        assert!((n.denormalise(n.normalise(2.5)) - 2.5).abs() < 1e-9);
        let fresh = ValueNorm::new(0.99999);
        assert!(fresh.normalise(3.0).is_finite());
    }
}
