//! The PPO losses as tensor functions (so they are tested on known numbers): the clipped
//! surrogate and the clipped Huber value loss of the official `onpolicy` code.

use burn::tensor::Tensor;

/// `−mean(min(r·A, clip(r, 1 ± ε)·A))` with `r = exp(new − old)`.
pub fn policy_loss(new_log_probs: Tensor<1>, old_log_probs: Tensor<1>, advantages: Tensor<1>, clip: f64) -> Tensor<1> {
    let ratio = (new_log_probs - old_log_probs).exp();
    let unclipped = ratio.clone() * advantages.clone();
    let clipped = ratio.clamp(1.0 - clip, 1.0 + clip) * advantages;
    unclipped.min_pair(clipped).mean().neg()
}

/// Huber loss with threshold `delta`, elementwise (symmetric; the official helper drops the
/// loss of large negative errors, a bug we do not copy: reference §11).
pub fn huber(error: Tensor<1>, delta: f64) -> Tensor<1> {
    let a = error.abs();
    let quadratic = a.clone().clamp_max(delta);
    let linear = a - quadratic.clone();
    quadratic.powi_scalar(2).mul_scalar(0.5) + linear.mul_scalar(delta)
}

/// `mean(max(huber(v − R), huber(v_clip − R)))` with `v_clip = v_old + clip(v − v_old, ±ε)`.
pub fn value_loss(values: Tensor<1>, old_values: Tensor<1>, returns: Tensor<1>, clip: f64, delta: f64) -> Tensor<1> {
    let clipped = old_values.clone() + (values.clone() - old_values).clamp(-clip, clip);
    huber(values - returns.clone(), delta).max_pair(huber(clipped - returns, delta)).mean()
}

/// Mean KL(old ‖ new) from per-sample `log_ratio` = ln π_new − ln π_old, as (r − 1) − ln r
/// (Schulman's k3 estimator): unbiased and never negative, unlike the plain mean of −ln r, so a
/// `target_kl` stop compares against a real divergence.
pub fn approx_kl(log_ratio: Tensor<1>) -> Tensor<1> {
    log_ratio.clone().exp().sub_scalar(1.0).sub(log_ratio).mean()
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, TensorData};

    fn t(v: &[f32]) -> Tensor<1> {
        Tensor::from_data(TensorData::new(v.to_vec(), [v.len()]), &Device::flex())
    }

    fn scalar(x: Tensor<1>) -> f32 {
        x.into_data().try_to_vec::<f32>().expect("f32")[0]
    }

    #[test]
    fn surrogate_clips_large_ratios_on_known_numbers() {
        let ln = |x: f32| x.ln();
        // Ratios 1.5 (A = 2: clipped to 1.2 → 2.4), 0.5 (A = −1: min(−0.5, −0.8) = −0.8), 1.0 (A = 3 → 3).
        let loss = policy_loss(t(&[ln(1.5), ln(0.5), 0.0]), t(&[0.0, 0.0, 0.0]), t(&[2.0, -1.0, 3.0]), 0.2);
        let expected = -(2.4 - 0.8 + 3.0) / 3.0;
        assert!((scalar(loss) - expected).abs() < 1e-5);
        // Inside the trust region nothing is clipped.
        let loss = policy_loss(t(&[ln(1.1)]), t(&[0.0]), t(&[1.0]), 0.2);
        assert!((scalar(loss) + 1.1).abs() < 1e-5);
    }

    #[test]
    fn huber_and_clipped_value_loss_on_known_numbers() {
        let h = huber(t(&[1.0, -3.0, 20.0, -20.0]), 10.0).into_data().try_to_vec::<f32>().expect("f32");
        assert_eq!(h, vec![0.5, 4.5, 150.0, 150.0]);
        // v = 2, old = 0, R = 1.5: unclipped huber(0.5) = 0.125; clipped v = 0.2 → huber(−1.3) = 0.845.
        let loss = value_loss(t(&[2.0]), t(&[0.0]), t(&[1.5]), 0.2, 10.0);
        assert!((scalar(loss) - 0.845).abs() < 1e-5);
    }

    #[test]
    fn approx_kl_is_k3_and_never_negative() {
        // r = 1 → 0; r = 2 → 2 − 1 − ln 2; r = ½ → ½ − 1 + ln 2.
        let ln2 = std::f32::consts::LN_2;
        let kl = scalar(approx_kl(t(&[0.0, ln2, -ln2])));
        assert!((kl - ((1.0 - ln2) + (ln2 - 0.5)) / 3.0).abs() < 1e-6, "{kl}");
        // Where the plain mean of −ln r is −0.1, k3 stays positive.
        assert!(scalar(approx_kl(t(&[0.3, -0.1]))) > 0.0);
    }
}
