//! Linear layers as one fused operation with its own backward pass on the burn flex backend:
//! [`linear`] computes `relu?(x · W + b)` over the last dimension of `x` in one call
//! ([`kernel`]), where burn's chain runs a matmul, a broadcast bias add and a ReLU, each into a
//! fresh zero-filled and realigned buffer, and as many again in the backward pass (the ReLU
//! mask, two products, a sum reduction for the bias). The operation is a burn backend
//! extension like [`crate::attention`]: [`FusedLinear`] for `Flex` (the kernel) and for
//! `Autodiff<Flex>` (which records [`kernel::backward`]). Other backends, and layers without a
//! bias, take burn's own `Linear` (and ReLU), with the same result.

pub mod kernel;

use crate::flex_tensor::{flex, is_flex, slice, values};
use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::nn::Linear;
use burn::tensor::Tensor;
use burn::tensor::activation::relu as burn_relu;

/// `layer` on the last dimension of `x`, followed by a ReLU when `relu`: one
/// `[rows, d_in] × [d_in, d_out]` product over every leading index (given `[b, n, d_in]` with
/// `n` above `d_out`, burn's `Linear` keeps the product batched: `b` small products against a
/// broadcast weight, and `b` weight gradients materialised and summed in the backward pass).
pub fn linear<const D: usize>(layer: &Linear, x: Tensor<D>, relu: bool) -> Tensor<D> {
    let mut dims = x.dims();
    let rows = dims[..D - 1].iter().product();
    let x: Tensor<2> = x.reshape([rows, dims[D - 1]]);
    let y = match &layer.bias {
        Some(bias) if is_flex(&x) => Tensor::from_dispatch(<Dispatch as FusedLinear>::linear(x.into_dispatch(), layer.weight.val().into_dispatch(), bias.val().into_dispatch(), relu)),
        _ => {
            let y = layer.forward(x);
            if relu { burn_relu(y) } else { y }
        }
    };
    dims[D - 1] = y.dims()[1];
    y.reshape(dims)
}

/// The fused linear layer as a burn backend extension.
#[backend_extension(Flex, Autodiff)]
pub trait FusedLinear: Backend {
    /// `relu?(x · weight + bias)` for `x` `[rows, d_in]`, `weight` `[d_in, d_out]`, `bias`
    /// `[d_out]`.
    fn linear(x: FloatTensor<Self>, weight: FloatTensor<Self>, bias: FloatTensor<Self>, relu: bool) -> FloatTensor<Self>;
}

/// One call's inputs, contiguous f32; the backward step keeps them.
#[derive(Debug, Clone)]
struct Call {
    x: FlexTensor,
    weight: FlexTensor,
    bias: FlexTensor,
    dims: kernel::Dims,
    relu: bool,
}

impl Call {
    fn new(x: &FlexTensor, weight: &FlexTensor, bias: &FlexTensor, relu: bool) -> Self {
        let (x, weight, bias) = (values(x), values(weight), values(bias));
        let (xs, ws, bs) = (x.shape(), weight.shape(), bias.shape());
        assert!(xs.num_dims() == 2 && ws.num_dims() == 2 && bs.num_dims() == 1 && xs[1] == ws[0] && ws[1] == bs[0], "fused linear: shapes {xs:?}, {ws:?}, {bs:?}");
        let dims = kernel::Dims { rows: xs[0], d_in: xs[1], d_out: ws[1] };
        Self { x, weight, bias, dims, relu }
    }

    fn forward(&self) -> FlexTensor {
        let y = kernel::forward(self.dims, slice(&self.x), slice(&self.weight), slice(&self.bias), self.relu);
        flex(y, vec![self.dims.rows, self.dims.d_out])
    }
}

impl FusedLinear for Flex {
    fn linear(x: FlexTensor, weight: FlexTensor, bias: FlexTensor, relu: bool) -> FlexTensor {
        Call::new(&x, &weight, &bias, relu).forward()
    }
}

/// What the backward step keeps: the call and its output (the ReLU's mask).
#[derive(Debug, Clone)]
struct Saved {
    call: Call,
    y: FlexTensor,
}

/// The autodiff node of one fused linear call; parents `x`, `weight`, `bias`.
#[derive(Debug)]
struct LinearBackward;

impl Backward<Flex, 3> for LinearBackward {
    type State = Saved;

    fn backward(self, ops: Ops<Saved, 3>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let Saved { call, y } = ops.state;
        let dy = values(&grads.consume::<Flex>(&ops.node));
        let [x_node, weight_node, bias_node] = ops.parents;
        let kernel::Dims { rows, d_in, d_out } = call.dims;
        let g = kernel::backward(call.dims, slice(&call.x), slice(&call.weight), slice(&y), slice(&dy), call.relu, x_node.is_some());
        if let (Some(node), Some(dx)) = (x_node, g.dx) {
            grads.register::<Flex>(node.id, flex(dx, vec![rows, d_in]));
        }
        if let Some(node) = weight_node {
            grads.register::<Flex>(node.id, flex(g.dw, vec![d_in, d_out]));
        }
        if let Some(node) = bias_node {
            grads.register::<Flex>(node.id, flex(g.db, vec![d_out]));
        }
    }
}

impl<C: CheckpointStrategy> FusedLinear for Autodiff<Flex, C> {
    fn linear(x: FloatTensor<Self>, weight: FloatTensor<Self>, bias: FloatTensor<Self>, relu: bool) -> FloatTensor<Self> {
        let guards = [x.node(), weight.node(), bias.node()];
        let call = Call::new(&x.into_primitive(), &weight.into_primitive(), &bias.into_primitive(), relu);
        let y = call.forward();
        match LinearBackward.prepare::<C>(guards).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish(Saved { call, y: y.clone() }, y),
            OpsKind::UnTracked(prep) => prep.finish(y),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::nn::LinearConfig;
    use burn::tensor::{Device, Distribution};

    fn worst<const D: usize>(a: Tensor<D>, b: Tensor<D>) -> f32 {
        let (a, b) = (a.into_data().try_to_vec::<f32>().expect("f32"), b.into_data().try_to_vec::<f32>().expect("f32"));
        assert_eq!(a.len(), b.len());
        a.iter().zip(&b).fold(0.0f32, |m, (x, y)| m.max((x - y).abs()))
    }

    /// On the autodiff flex device, the fused layer's output and the gradients of its input,
    /// weight and bias equal burn's `Linear` + ReLU chain on a 3-D input, with and without
    /// the ReLU; an input that is data (no gradient) still gives the parameters theirs.
    #[test]
    fn fused_linear_matches_burns_in_value_and_gradient() {
        let device = Device::flex().autodiff();
        device.seed(5);
        let layer = LinearConfig::new(12, 20).init(&device);
        let x = Tensor::<3>::random([3, 7, 12], Distribution::Normal(0.0, 1.0), &device).require_grad();
        let w = Tensor::<3>::random([3, 7, 20], Distribution::Normal(0.0, 1.0), &device);
        for relu in [false, true] {
            let run = |fused: bool, x: &Tensor<3>| {
                let y = if fused { linear(&layer, x.clone(), relu) } else if relu { burn_relu(layer.forward(x.clone())) } else { layer.forward(x.clone()) };
                let grads = (y.clone() * w.clone()).sum().backward();
                let bias = layer.bias.as_ref().expect("bias").val();
                (y.inner(), x.grad(&grads), layer.weight.val().grad(&grads).expect("weight gradient"), bias.grad(&grads).expect("bias gradient"))
            };
            let (fused, reference) = (run(true, &x), run(false, &x));
            assert!(worst(fused.0, reference.0) < 1e-5, "relu {relu}: outputs differ");
            assert!(worst(fused.1.expect("fused dx"), reference.1.expect("burn dx")) < 1e-5, "relu {relu}: input gradients differ");
            assert!(worst(fused.2, reference.2) < 1e-4, "relu {relu}: weight gradients differ");
            assert!(worst(fused.3, reference.3) < 1e-4, "relu {relu}: bias gradients differ");
            let data = x.clone().detach().set_require_grad(false);
            let (frozen_input, reference) = (run(true, &data), run(false, &data));
            assert!(frozen_input.1.is_none(), "data got a gradient");
            assert!(worst(frozen_input.2, reference.2) < 1e-4, "relu {relu}: weight gradients differ for a data input");
        }
    }
}
