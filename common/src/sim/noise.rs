//! ANS actuation and odometry noise: the Gaussian mixtures of Neural-SLAM's `noise_models/*.pkl`.
//!
//! Source: Chaplot et al., "Learning to Explore using Active Neural SLAM" (ICLR 2020), models
//! fitted to a real LoCoBot and shipped as scikit-learn `GaussianMixture` pickles in
//! `devendrachaplot/Neural-SLAM/noise_models/` (identical copies in MAANS and MANTM). The numbers
//! below are those pickles' weights, means and full covariances, as decoded in
//! `shared/notes/mantm-reference.md` §2. Vector order: (dx forward m, dy lateral m, dθ degrees).

use nalgebra::{Matrix3, Vector3};
use rand::Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

/// One full-covariance Gaussian component: weight, mean and the Cholesky factor of its covariance.
#[derive(Debug, Clone, PartialEq)]
struct Component {
    weight: f64,
    mean: Vector3<f64>,
    chol: Matrix3<f64>,
    covariance: Matrix3<f64>,
}

/// A 3-D Gaussian mixture over (dx m, dy m, dθ deg).
#[derive(Debug, Clone, PartialEq)]
pub struct GaussianMixture3 {
    components: Vec<Component>,
}

/// Raw parameters of one component: weight, mean, covariance diagonal (var dx, dy, dθ) and
/// off-diagonal (cov xy, xθ, yθ).
type RawComponent = (f64, [f64; 3], [f64; 3], [f64; 3]);

impl GaussianMixture3 {
    fn from_raw(raw: &[RawComponent]) -> Self {
        let total: f64 = raw.iter().map(|c| c.0).sum();
        let components = raw
            .iter()
            .map(|&(w, mean, var, cov)| {
                let covariance = Matrix3::new(
                    var[0], cov[0], cov[1], //
                    cov[0], var[1], cov[2], //
                    cov[1], cov[2], var[2],
                );
                // The pickled covariances are positive definite; the identity fallback only
                // guards against a mistyped constant and is exercised by no model here.
                let chol = covariance
                    .cholesky()
                    .map(|c| c.l())
                    .unwrap_or_else(Matrix3::identity);
                Component {
                    weight: w / total,
                    mean: Vector3::from(mean),
                    chol,
                    covariance,
                }
            })
            .collect();
        Self { components }
    }

    /// Draws one sample (dx m, dy m, dθ deg).
    pub fn sample(&self, rng: &mut impl Rng) -> Vector3<f64> {
        let u: f64 = rng.random();
        let mut acc = 0.0;
        let mut chosen = &self.components[self.components.len() - 1];
        for c in &self.components {
            acc += c.weight;
            if u < acc {
                chosen = c;
                break;
            }
        }
        let z = Vector3::new(
            StandardNormal.sample(rng),
            StandardNormal.sample(rng),
            StandardNormal.sample(rng),
        );
        chosen.mean + chosen.chol * z
    }

    /// Mixture mean.
    pub fn mean(&self) -> Vector3<f64> {
        self.components
            .iter()
            .map(|c| c.mean * c.weight)
            .fold(Vector3::zeros(), |a, b| a + b)
    }

    /// Mixture covariance (within-component plus between-component spread).
    pub fn covariance(&self) -> Matrix3<f64> {
        let mu = self.mean();
        self.components
            .iter()
            .map(|c| {
                let d = c.mean - mu;
                (c.covariance + d * d.transpose()) * c.weight
            })
            .fold(Matrix3::zeros(), |a, b| a + b)
    }
}

/// The three mixtures of one noise kind, one per action.
#[derive(Debug, Clone, PartialEq)]
pub struct ActionModels {
    /// Model for Forward.
    pub forward: GaussianMixture3,
    /// Model for Turn Left.
    pub left: GaussianMixture3,
    /// Model for Turn Right.
    pub right: GaussianMixture3,
}

/// ANS actuation noise (`actuation_noise_{fwd,left,right}.pkl`): the motion the robot really makes.
pub fn actuation_models() -> ActionModels {
    ActionModels {
        forward: GaussianMixture3::from_raw(&[
            (0.5796, [0.2450, 0.002212, 0.01246], [1.377e-5, 6.708e-6, 3.230e-5], [-1.090e-6, 3.672e-7, 6.515e-6]),
            (0.4204, [0.2465, 0.001807, 0.004723], [1.116e-5, 6.810e-6, 3.795e-5], [3.107e-7, 5.939e-6, 3.787e-6]),
        ]),
        left: GaussianMixture3::from_raw(&[
            (0.5686, [-0.001516, -0.02006, 348.48], [3.665e-6, 2.405e-6, 0.1049], [-4.137e-7, -7.042e-5, 1.588e-4]),
            (0.4315, [-0.001562, -0.01903, 349.07], [4.514e-6, 1.940e-6, 0.06998], [-2.537e-7, 6.026e-5, 8.814e-5]),
        ]),
        right: GaussianMixture3::from_raw(&[(
            1.0,
            [-0.000782, 0.01947, 11.090],
            [5.227e-6, 2.332e-6, 0.2341],
            [-1.707e-7, -8.559e-5, 3.289e-4],
        )]),
    }
}

/// ANS odometry (pose-sensor) noise (`sensor_noise_{fwd,left,right}.pkl`): added to the true
/// relative motion to give the agent's pose reading.
pub fn sensor_models() -> ActionModels {
    ActionModels {
        forward: GaussianMixture3::from_raw(&[
            (0.8448, [0.001007, -0.001083, 6.203e-5], [6.078e-6, 5.220e-6, 4.833e-6], [-5.119e-7, 6.857e-7, -1.786e-6]),
            (0.1552, [0.003777, 4.705e-5, -5.701e-4], [8.419e-6, 4.941e-6, 5.588e-6], [-2.426e-6, 6.158e-7, 5.343e-7]),
        ]),
        left: GaussianMixture3::from_raw(&[(
            1.0,
            [0.002004, 0.01957, 0.1981],
            [2.069e-6, 2.431e-6, 6.991e-3],
            [5.299e-8, -8.408e-6, -1.408e-5],
        )]),
        right: GaussianMixture3::from_raw(&[
            (0.5605, [0.001688, -0.01929, -0.03924], [2.045e-6, 2.654e-6, 4.426e-3], [-4.026e-7, -6.454e-6, 9.576e-6]),
            (0.4395, [0.002287, -0.01952, 0.06773], [2.234e-6, 1.887e-6, 3.778e-3], [-8.999e-8, 1.129e-5, 4.321e-6]),
        ]),
    }
}

/// How odometry readings are corrupted.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum OdometryNoise {
    /// Exact pose readings.
    Off,
    /// ANS sensor mixtures re-centred to zero mean (default): the paper's "Gaussian noise in the
    /// sensor readings". The raw mixtures carry a systematic bias (about 2 cm sideways per turn)
    /// that ANS and MANTM remove with a learned Neural-SLAM pose estimator, which this project
    /// does not have; the spread and the mixture shape are kept.
    Centred,
    /// ANS exactly: true motion plus a raw mixture sample, bias included (drifts metres per
    /// episode without a pose estimator).
    AnsRaw,
}

/// Which noises are on, and the odometry noise scale (ANS `noise_level`).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct NoiseConfig {
    /// Actuation noise on (default true, as in ANS `noisy_actions 1`); off = exact nominal moves.
    pub actuation: bool,
    /// Odometry noise (default centred ANS mixtures).
    pub odometry: OdometryNoise,
    /// Multiplier on the odometry noise sample (default 1.0).
    pub odometry_level: f64,
}

impl Default for NoiseConfig {
    fn default() -> Self {
        Self {
            actuation: true,
            odometry: OdometryNoise::Centred,
            odometry_level: 1.0,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn mixture_means_match_the_reference() {
        let a = actuation_models();
        assert!((a.forward.mean()[0] - 0.2456).abs() < 1e-3);
        // Left turns are applied as −dθ: 360 − 348.7 ≈ 11.3° counter-clockwise.
        assert!((360.0 - a.left.mean()[2] - 11.3).abs() < 0.1);
        assert!((a.right.mean()[2] - 11.09).abs() < 1e-9);
    }

    #[test]
    fn cholesky_reproduces_covariance() {
        for m in [actuation_models().forward, sensor_models().right] {
            for c in &m.components {
                let back = c.chol * c.chol.transpose();
                assert!((back - c.covariance).norm() < 1e-12);
            }
        }
    }
}
