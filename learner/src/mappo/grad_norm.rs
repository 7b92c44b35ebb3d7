//! Gradient clipping by the global norm over all of a module's parameters, as PyTorch's
//! `clip_grad_norm_` does in the official code (actor and critic each on their own). burn's
//! `GradientClippingConfig::Norm` clips every parameter tensor separately, which lets the total
//! step grow with the number of tensors and changes the gradient's direction.

use burn::module::{Module, ModuleVisitor, Param};
use burn::optim::GradientsParams;
use burn::tensor::Tensor;

/// Scales `grads` (of `module`'s parameters) so that their global L2 norm is at most
/// `max_norm`; returns them with the norm they had.
pub fn clip_global_norm<M: Module>(module: &M, grads: GradientsParams, max_norm: f64) -> (GradientsParams, f64) {
    let mut squares = SumSquares { grads: &grads, total: None };
    module.visit(&mut squares);
    let total = squares.total.map_or(Ok(0.0), |t| t.into_data().try_to_vec::<f32>().map(|v| f64::from(v[0])));
    let norm = total.unwrap_or(f64::NAN).sqrt();
    if norm.is_nan() || norm <= max_norm {
        return (grads, norm);
    }
    let mut scale = Scale { grads, factor: max_norm / (norm + 1e-6) };
    module.visit(&mut scale);
    (scale.grads, norm)
}

/// Sums the squared entries of every parameter's gradient, as one tensor (read back once).
struct SumSquares<'a> {
    grads: &'a GradientsParams,
    total: Option<Tensor<1>>,
}

impl ModuleVisitor for SumSquares<'_> {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.get::<D>(param.id) {
            let sum = g.powi_scalar(2).sum();
            self.total = Some(match self.total.take() {
                Some(t) => t + sum,
                None => sum,
            });
        }
    }
}

/// Multiplies every parameter's gradient by `factor`.
struct Scale {
    grads: GradientsParams,
    factor: f64,
}

impl ModuleVisitor for Scale {
    fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
        if let Some(g) = self.grads.remove::<D>(param.id) {
            self.grads.register(param.id, g.mul_scalar(self.factor));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::LinearConfig;
    use burn::tensor::{Device, TensorData};

    fn grads_of(linear: &burn::nn::Linear, weight: f32, bias: f32) -> GradientsParams {
        let device = Device::flex();
        let mut grads = GradientsParams::new();
        grads.register(linear.weight.id, Tensor::<2>::from_data(TensorData::new(vec![weight], [1, 1]), &device));
        let bias_id = linear.bias.as_ref().expect("bias").id;
        grads.register(bias_id, Tensor::<1>::from_data(TensorData::new(vec![bias], [1]), &device));
        grads
    }

    fn values(linear: &burn::nn::Linear, grads: &GradientsParams) -> (f32, f32) {
        let w = grads.get::<2>(linear.weight.id).expect("weight grad").into_data().try_to_vec::<f32>().expect("f32")[0];
        let b = grads.get::<1>(linear.bias.as_ref().expect("bias").id).expect("bias grad").into_data().try_to_vec::<f32>().expect("f32")[0];
        (w, b)
    }

    #[test]
    fn the_global_norm_is_clipped_and_the_direction_kept() {
        let linear = LinearConfig::new(1, 1).init(&Device::flex());
        // Gradients (3, 4): norm 5. Clipped to 1 → (0.6, 0.8); per-tensor clipping would leave
        // (1, 1), norm √2 and another direction.
        let (clipped, norm) = clip_global_norm(&linear, grads_of(&linear, 3.0, 4.0), 1.0);
        assert!((norm - 5.0).abs() < 1e-6);
        let (w, b) = values(&linear, &clipped);
        assert!((w - 0.6).abs() < 1e-5 && (b - 0.8).abs() < 1e-5, "({w}, {b})");
        // Below the limit nothing changes.
        let (kept, norm) = clip_global_norm(&linear, grads_of(&linear, 0.3, 0.4), 1.0);
        assert!((norm - 0.5).abs() < 1e-6);
        assert_eq!(values(&linear, &kept), (0.3, 0.4));
    }
}
