//! Masked multi-head attention as one fused operation with its own backward pass, for the
//! burn flex backend (CPU): [`masked_attention`].
//!
//! Why: burn's autodiff differentiates attention by decomposing it (matmul, softmax, matmul),
//! storing every `[keys, queries]` probability matrix for the backward; with 1,200 ghosts
//! and head width 8 that is most of a training step's time and memory, and its softmax runs a
//! scalar `exp`. Here the forward keeps only the output and one log-sum-exp per row, and the
//! backward recomputes the probabilities ([`kernel`]), one rayon task per (graph, head), with
//! vectorised loops. The operation is a burn backend extension: [`FusedAttention`] implemented
//! for `Flex` (the kernel) and for `Autodiff<Flex>` (which records [`kernel::backward`] as the
//! node's backward step). Other backends (cargo features `ndarray`, `wgpu`, `cuda`) take burn's
//! own attention op, with the same result.

pub mod kernel;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, DispatchDevice, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::tensor::module::attention;
use burn::tensor::ops::AttentionModuleOptions;
use burn::tensor::{DType, Tensor, TensorData};
use kernel::Dims;

/// Attention of `q` `[b, nq, d]` over `k`, `v` `[b, nk, d]` with `heads` heads of width
/// `d / heads`, keys valid where `key_valid` `[b, nk]` is 1 (padding keys get probability
/// exactly 0); output `[b, nq, d]`, heads side by side as a linear layer expects them.
pub fn masked_attention(q: Tensor<3>, k: Tensor<3>, v: Tensor<3>, key_valid: Tensor<2>, heads: usize) -> Tensor<3> {
    if matches!(q.device().as_dispatch().clone().inner(), DispatchDevice::Flex(_)) {
        let out = <Dispatch as FusedAttention>::masked_attention(q.into_dispatch(), k.into_dispatch(), v.into_dispatch(), key_valid.into_dispatch(), heads);
        return Tensor::from_dispatch(out);
    }
    burn_attention(q, k, v, key_valid, heads)
}

/// The same attention through burn's own op (heads split, padding as a boolean mask).
fn burn_attention(q: Tensor<3>, k: Tensor<3>, v: Tensor<3>, key_valid: Tensor<2>, heads: usize) -> Tensor<3> {
    let split = |x: Tensor<3>| {
        let [b, n, d] = x.dims();
        x.reshape([b, n, heads, d / heads]).swap_dims(1, 2)
    };
    let [b, nq, d] = q.dims();
    let nk = k.dims()[1];
    let padding = key_valid.lower_elem(0.5).unsqueeze_dims::<4>(&[1, 2]).expand([b, heads, nq, nk]);
    let out = attention(split(q), split(k), split(v), Some(padding), None, AttentionModuleOptions::default());
    out.swap_dims(1, 2).reshape([b, nq, d])
}

/// The fused attention as a burn backend extension.
#[backend_extension(Flex, Autodiff)]
pub trait FusedAttention: Backend {
    /// See [`masked_attention`]: the same on backend primitives.
    fn masked_attention(q: FloatTensor<Self>, k: FloatTensor<Self>, v: FloatTensor<Self>, key_valid: FloatTensor<Self>, heads: usize) -> FloatTensor<Self>;
}

/// A flex tensor's values as a contiguous f32 slice owner.
fn values(t: &FlexTensor) -> FlexTensor {
    let t = t.to_contiguous();
    assert_eq!(t.dtype(), DType::F32, "fused attention runs in f32");
    t
}

fn slice(t: &FlexTensor) -> &[f32] {
    t.as_slice::<f32>().unwrap_or_else(|| unreachable!("values() made it contiguous f32"))
}

fn flex(data: Vec<f32>, shape: Vec<usize>) -> FlexTensor {
    FlexTensor::from_data(TensorData::new(data, shape))
}

/// The sizes of a call from its tensors' shapes.
fn dims(q: &FlexTensor, k: &FlexTensor, heads: usize) -> Dims {
    let (qs, ks) = (q.shape(), k.shape());
    assert!(qs.num_dims() == 3 && ks.num_dims() == 3 && qs[0] == ks[0] && qs[2] == ks[2], "fused attention: shapes {qs:?} and {ks:?}");
    assert!(heads > 0 && qs[2] % heads == 0, "fused attention: width {} over {heads} heads", qs[2]);
    Dims { batch: qs[0], heads, queries: qs[1], keys: ks[1], head_dim: qs[2] / heads }
}

/// Forward on flex tensors: the output and the log-sum-exp.
fn flex_forward(q: &FlexTensor, k: &FlexTensor, v: &FlexTensor, valid: &FlexTensor, heads: usize) -> (FlexTensor, FlexTensor) {
    let dims = dims(q, k, heads);
    let (q, k, v, valid) = (values(q), values(k), values(v), values(valid));
    let fwd = kernel::forward(dims, slice(&q), slice(&k), slice(&v), slice(&valid));
    (flex(fwd.out, vec![dims.batch, dims.queries, dims.width()]), flex(fwd.lse, vec![dims.batch, dims.heads, dims.queries]))
}

impl FusedAttention for Flex {
    fn masked_attention(q: FlexTensor, k: FlexTensor, v: FlexTensor, key_valid: FlexTensor, heads: usize) -> FlexTensor {
        flex_forward(&q, &k, &v, &key_valid, heads).0
    }
}

/// What the backward step keeps: inputs, output and log-sum-exp (no probability matrix), all
/// contiguous f32.
#[derive(Debug, Clone)]
struct Saved {
    q: FlexTensor,
    k: FlexTensor,
    v: FlexTensor,
    valid: FlexTensor,
    out: FlexTensor,
    lse: FlexTensor,
    heads: usize,
}

/// The autodiff node of one fused attention call.
#[derive(Debug)]
struct AttentionBackward;

impl Backward<Flex, 3> for AttentionBackward {
    type State = Saved;

    fn backward(self, ops: Ops<Saved, 3>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let s = ops.state;
        let d_out = values(&grads.consume::<Flex>(&ops.node));
        let dims = dims(&s.q, &s.k, s.heads);
        let g = kernel::backward(dims, slice(&s.q), slice(&s.k), slice(&s.v), slice(&s.valid), slice(&s.out), slice(&s.lse), slice(&d_out));
        let [pq, pk, pv] = ops.parents;
        let (q_shape, k_shape) = (vec![dims.batch, dims.queries, dims.width()], vec![dims.batch, dims.keys, dims.width()]);
        for (parent, grad, shape) in [(pq, g.dq, q_shape), (pk, g.dk, k_shape.clone()), (pv, g.dv, k_shape)] {
            if let Some(node) = parent {
                grads.register::<Flex>(node.id, flex(grad, shape));
            }
        }
    }
}

impl<C: CheckpointStrategy> FusedAttention for Autodiff<Flex, C> {
    fn masked_attention(q: FloatTensor<Self>, k: FloatTensor<Self>, v: FloatTensor<Self>, key_valid: FloatTensor<Self>, heads: usize) -> FloatTensor<Self> {
        let guards = [q.node(), k.node(), v.node()];
        // Contiguous once: the forward reads these and the backward step keeps them.
        let (q, k, v, valid) = (values(&q.into_primitive()), values(&k.into_primitive()), values(&v.into_primitive()), values(&key_valid.into_primitive()));
        let (out, lse) = flex_forward(&q, &k, &v, &valid, heads);
        match AttentionBackward.prepare::<C>(guards).compute_bound().stateful() {
            OpsKind::Tracked(prep) => prep.finish(Saved { q, k, v, valid, out: out.clone(), lse, heads }, out),
            OpsKind::UnTracked(prep) => prep.finish(out),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, Distribution};

    /// Outputs and input gradients of the fused op equal those of burn's decomposed attention
    /// on the same autodiff device, padding included.
    #[test]
    fn fused_attention_matches_burns_in_value_and_gradient() {
        let device = Device::flex().autodiff();
        device.seed(11);
        let (b, nq, nk, d, heads) = (3, 9, 21, 16, 4);
        let leaf = |n: usize| Tensor::<3>::random([b, n, d], Distribution::Normal(0.0, 1.0), &device).require_grad();
        let (q, k, v) = (leaf(nq), leaf(nk), leaf(nk));
        let valid: Vec<f32> = (0..b * nk).map(|i| if i % nk < nk - 4 * (i / nk) && i % 7 != 2 { 1.0 } else { 0.0 }).collect();
        let valid = Tensor::<2>::from_data(TensorData::new(valid, [b, nk]), &device);
        let weights = Tensor::<3>::random([b, nq, d], Distribution::Normal(0.0, 1.0), &device);
        let run = |fused: bool| {
            let out = if fused {
                masked_attention(q.clone(), k.clone(), v.clone(), valid.clone(), heads)
            } else {
                burn_attention(q.clone(), k.clone(), v.clone(), valid.clone(), heads)
            };
            let grads = (out.clone() * weights.clone()).sum().backward();
            let flat = |t: Option<Tensor<3>>| t.expect("gradient").into_data().try_to_vec::<f32>().expect("f32");
            [out.into_data().try_to_vec::<f32>().expect("f32"), flat(q.grad(&grads)), flat(k.grad(&grads)), flat(v.grad(&grads))]
        };
        let (fused, reference) = (run(true), run(false));
        for (what, (f, r)) in ["output", "dq", "dk", "dv"].iter().zip(fused.iter().zip(&reference)) {
            let worst = f.iter().zip(r).fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
            assert!(worst < 1e-4, "{what} differs by {worst}");
        }
    }
}
