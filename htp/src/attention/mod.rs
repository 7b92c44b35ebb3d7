//! Masked multi-head attention as one fused operation with its own backward pass, for the
//! burn flex backend (CPU): [`self_attention`] on a fused `W_QKV` projection and
//! [`cross_attention`] on a query projection and a fused `W_KV` one.
//!
//! Why: burn's autodiff differentiates attention by decomposing it (matmul, softmax, matmul),
//! storing every `[keys, queries]` probability matrix for the backward; with 1,200 ghosts
//! and head width 8 that is most of a training step's time and memory, and its softmax runs a
//! scalar `exp`. Here the forward keeps the output and one log-sum-exp per row, and the
//! backward recomputes the probabilities ([`kernel`]), one rayon task per (graph, head), with
//! vectorised loops; only for graphs small enough ([`kernel::keep_fits`], which training's are)
//! does the forward keep its probabilities for the backward to reuse. It reads queries, keys
//! and values in place from the fused projections and writes one gradient per projection, so
//! no slice is copied out and no slice's gradient is materialised and summed. The operation is
//! a burn backend extension: [`FusedAttention`] implemented for `Flex` (the kernel) and for
//! `Autodiff<Flex>` (which records [`kernel::backward`] as the node's backward step). Other backends (cargo features `ndarray`, `wgpu`, `cuda`) take burn's
//! own attention op, with the same result.

pub mod kernel;

use burn::backend::autodiff::checkpoint::base::Checkpointer;
use burn::backend::autodiff::checkpoint::strategy::CheckpointStrategy;
use burn::backend::autodiff::grads::Gradients;
use burn::backend::autodiff::ops::{Backward, NodeGuard, Ops, OpsKind};
use burn::backend::flex::FlexTensor;
use burn::backend::tensor::FloatTensor;
use burn::backend::{Autodiff, Backend, Dispatch, Flex, TensorMetadata, backend_extension};
use burn::tensor::module::attention;
use burn::tensor::ops::AttentionModuleOptions;
use burn::tensor::Tensor;
use crate::flex_tensor::{flex, is_flex, slice, values};
use kernel::{Columns, Dims, Input, Packed};

/// Self-attention within each graph: `qkv` `[b, n, 3d]` holds queries, keys and values side by
/// side (a fused projection's output), `heads` heads of width `d / heads`, keys valid where
/// `valid` `[b, n]` is 1 (padding keys get probability exactly 0); output `[b, n, d]`, heads
/// side by side as a linear layer expects them.
pub fn self_attention(qkv: Tensor<3>, valid: Tensor<2>, heads: usize) -> Tensor<3> {
    if is_flex(&qkv) {
        return Tensor::from_dispatch(<Dispatch as FusedAttention>::self_attention(qkv.into_dispatch(), valid.into_dispatch(), heads));
    }
    let d = qkv.dims()[2] / 3;
    burn_attention(qkv.clone().narrow(2, 0, d), qkv.clone().narrow(2, d, d), qkv.narrow(2, 2 * d, d), valid, heads)
}

/// Attention of `q` `[b, nq, d]` over keys and values side by side in `kv` `[b, nk, 2d]`, keys
/// valid where `key_valid` `[b, nk]` is 1; as [`self_attention`] otherwise.
pub fn cross_attention(q: Tensor<3>, kv: Tensor<3>, key_valid: Tensor<2>, heads: usize) -> Tensor<3> {
    if is_flex(&q) {
        return Tensor::from_dispatch(<Dispatch as FusedAttention>::cross_attention(q.into_dispatch(), kv.into_dispatch(), key_valid.into_dispatch(), heads));
    }
    let d = q.dims()[2];
    burn_attention(q, kv.clone().narrow(2, 0, d), kv.narrow(2, d, d), key_valid, heads)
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
    /// See [`self_attention`]: the same on backend primitives.
    fn self_attention(qkv: FloatTensor<Self>, valid: FloatTensor<Self>, heads: usize) -> FloatTensor<Self>;
    /// See [`cross_attention`]: the same on backend primitives.
    fn cross_attention(q: FloatTensor<Self>, kv: FloatTensor<Self>, key_valid: FloatTensor<Self>, heads: usize) -> FloatTensor<Self>;
}

/// One call's inputs, all contiguous f32: the query tensor, the key/value tensor (the same
/// tensor for self-attention) and the key mask, with where each input's columns are. The
/// backward step keeps it.
#[derive(Debug, Clone)]
struct Call {
    q: FlexTensor,
    kv: Option<FlexTensor>,
    valid: FlexTensor,
    dims: Dims,
    columns: [Columns; 3],
}

impl Call {
    fn new(q: &FlexTensor, kv: Option<&FlexTensor>, valid: &FlexTensor, heads: usize) -> Self {
        let (q, kv, valid) = (values(q), kv.map(values), values(valid));
        let (qs, ks) = (q.shape(), kv.as_ref().unwrap_or(&q).shape());
        assert!(qs.num_dims() == 3 && ks.num_dims() == 3 && qs[0] == ks[0], "fused attention: shapes {qs:?} and {ks:?}");
        let (d, columns) = match &kv {
            None => {
                assert!(qs[2] % 3 == 0, "fused self-attention: width {} is not 3d", qs[2]);
                let (w, d) = (qs[2], qs[2] / 3);
                (d, [0, d, 2 * d].map(|offset| Columns { width: w, offset }))
            }
            Some(_) => {
                assert_eq!(ks[2], 2 * qs[2], "fused cross-attention: key/value width {} is not 2d", ks[2]);
                let d = qs[2];
                (d, [Columns { width: d, offset: 0 }, Columns { width: 2 * d, offset: 0 }, Columns { width: 2 * d, offset: d }])
            }
        };
        assert!(heads > 0 && d % heads == 0, "fused attention: width {d} over {heads} heads");
        let dims = Dims { batch: qs[0], heads, queries: qs[1], keys: ks[1], head_dim: d / heads };
        Self { q, kv, valid, dims, columns }
    }

    /// Queries, keys and values as the kernel reads them.
    fn inputs(&self) -> [Packed<'_>; 3] {
        let kv = slice(self.kv.as_ref().unwrap_or(&self.q));
        [Packed { data: slice(&self.q), columns: self.columns[0] }, Packed { data: kv, columns: self.columns[1] }, Packed { data: kv, columns: self.columns[2] }]
    }

    /// The output, the log-sum-exp, and with `keep` the work the backward pass can reuse (when
    /// it fits, [`kernel::keep_fits`]).
    fn forward(&self, keep: bool) -> (FlexTensor, FlexTensor, Option<kernel::Kept>) {
        let [q, k, v] = self.inputs();
        let fwd = kernel::forward(self.dims, q, k, v, slice(&self.valid), keep && kernel::keep_fits(&self.dims));
        let d = self.dims;
        (flex(fwd.out, vec![d.batch, d.queries, d.width()]), flex(fwd.lse, vec![d.batch, d.heads, d.queries]), fwd.kept)
    }

    /// Gradients of the call's input tensors, in order: the query tensor, then the key/value
    /// tensor for cross-attention (self-attention's one tensor gets all three inputs').
    fn backward(&self, out: &FlexTensor, lse: &FlexTensor, kept: Option<kernel::Kept>, d_out: &FlexTensor) -> Vec<FlexTensor> {
        let [q, k, v] = self.inputs();
        let grads = kernel::backward(self.dims, q, k, v, slice(&self.valid), slice(out), slice(lse), slice(d_out), kept);
        let zeros = |t: &FlexTensor| vec![0.0f32; t.shape().num_elements()];
        let mut dq = zeros(&self.q);
        grads.scatter(Input::Query, &mut dq, self.columns[0]);
        let mut dkv = self.kv.as_ref().map(zeros);
        let into = dkv.as_mut().unwrap_or(&mut dq);
        grads.scatter(Input::Key, into, self.columns[1]);
        grads.scatter(Input::Value, into, self.columns[2]);
        let shape = |t: &FlexTensor| t.shape().to_vec();
        let mut all = vec![flex(dq, shape(&self.q))];
        all.extend(self.kv.as_ref().zip(dkv).map(|(kv, g)| flex(g, shape(kv))));
        all
    }
}

impl FusedAttention for Flex {
    fn self_attention(qkv: FlexTensor, valid: FlexTensor, heads: usize) -> FlexTensor {
        Call::new(&qkv, None, &valid, heads).forward(false).0
    }

    fn cross_attention(q: FlexTensor, kv: FlexTensor, key_valid: FlexTensor, heads: usize) -> FlexTensor {
        Call::new(&q, Some(&kv), &key_valid, heads).forward(false).0
    }
}

/// What the backward step keeps: the call, its output and log-sum-exp, and for small graphs
/// the forward's probabilities ([`kernel::Kept`]).
#[derive(Debug, Clone)]
struct Saved {
    call: Call,
    out: FlexTensor,
    lse: FlexTensor,
    kept: Option<kernel::Kept>,
}

/// The autodiff node of one fused attention call with `N` parents: the `qkv` projection for
/// self-attention, `q` and `kv` for cross-attention.
#[derive(Debug)]
struct AttentionBackward<const N: usize>;

impl<const N: usize> Backward<Flex, N> for AttentionBackward<N> {
    type State = Saved;

    fn backward(self, ops: Ops<Saved, N>, grads: &mut Gradients, _checkpointer: &mut Checkpointer) {
        let s = ops.state;
        let d_out = values(&grads.consume::<Flex>(&ops.node));
        for (parent, grad) in ops.parents.into_iter().zip(s.call.backward(&s.out, &s.lse, s.kept, &d_out)) {
            if let Some(node) = parent {
                grads.register::<Flex>(node.id, grad);
            }
        }
    }
}

/// Runs `call` and records it on the autodiff graph with the guards of its `N` input tensors.
fn record<C: CheckpointStrategy, const N: usize>(guards: [NodeGuard; N], call: Call) -> FloatTensor<Autodiff<Flex, C>> {
    match AttentionBackward::<N>.prepare::<C>(guards).compute_bound().stateful() {
        OpsKind::Tracked(prep) => {
            let (out, lse, kept) = call.forward(true);
            prep.finish(Saved { call, out: out.clone(), lse, kept }, out)
        }
        OpsKind::UnTracked(prep) => prep.finish(call.forward(false).0),
    }
}

impl<C: CheckpointStrategy> FusedAttention for Autodiff<Flex, C> {
    fn self_attention(qkv: FloatTensor<Self>, valid: FloatTensor<Self>, heads: usize) -> FloatTensor<Self> {
        let guards = [qkv.node()];
        // Contiguous once: the forward reads these and the backward step keeps them.
        record::<C, 1>(guards, Call::new(&qkv.into_primitive(), None, &valid.into_primitive(), heads))
    }

    fn cross_attention(q: FloatTensor<Self>, kv: FloatTensor<Self>, key_valid: FloatTensor<Self>, heads: usize) -> FloatTensor<Self> {
        let guards = [q.node(), kv.node()];
        record::<C, 2>(guards, Call::new(&q.into_primitive(), Some(&kv.into_primitive()), &key_valid.into_primitive(), heads))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::tensor::{Device, Distribution, TensorData};

    /// Largest absolute difference between two tensors' values.
    fn worst(a: Tensor<3>, b: Tensor<3>) -> f32 {
        let (a, b) = (a.into_data().try_to_vec::<f32>().expect("f32"), b.into_data().try_to_vec::<f32>().expect("f32"));
        assert_eq!(a.len(), b.len());
        a.iter().zip(&b).fold(0.0f32, |m, (x, y)| m.max((x - y).abs()))
    }

    /// Outputs and input gradients of both fused ops equal those of burn's decomposed attention
    /// on slices of the same packed projections, on the same autodiff device, padding included.
    #[test]
    fn fused_attention_matches_burns_in_value_and_gradient() {
        let device = Device::flex().autodiff();
        device.seed(11);
        let (b, nq, nk, d, heads) = (3, 9, 21, 16, 4);
        let leaf = |n: usize, w: usize| Tensor::<3>::random([b, n, w], Distribution::Normal(0.0, 1.0), &device).require_grad();
        let (q, kv, qkv) = (leaf(nq, d), leaf(nk, 2 * d), leaf(nk, 3 * d));
        let valid: Vec<f32> = (0..b * nk).map(|i| if i % nk < nk - 4 * (i / nk) && i % 7 != 2 { 1.0 } else { 0.0 }).collect();
        let valid = Tensor::<2>::from_data(TensorData::new(valid, [b, nk]), &device);
        let part = |x: &Tensor<3>, i: usize| x.clone().narrow(2, i * d, d);
        let weights = |n: usize| Tensor::<3>::random([b, n, d], Distribution::Normal(0.0, 1.0), &device);
        let (cross_weights, self_weights) = (weights(nq), weights(nk));
        let grads_of = |out: Tensor<3>, w: &Tensor<3>, leaves: &[&Tensor<3>]| {
            let grads = (out.clone() * w.clone()).sum().backward();
            let mut all = vec![out.inner()];
            all.extend(leaves.iter().map(|l| l.grad(&grads).expect("gradient")));
            all
        };
        let cases = [
            ("cross", grads_of(cross_attention(q.clone(), kv.clone(), valid.clone(), heads), &cross_weights, &[&q, &kv]), grads_of(burn_attention(q.clone(), part(&kv, 0), part(&kv, 1), valid.clone(), heads), &cross_weights, &[&q, &kv])),
            ("self", grads_of(self_attention(qkv.clone(), valid.clone(), heads), &self_weights, &[&qkv]), grads_of(burn_attention(part(&qkv, 0), part(&qkv, 1), part(&qkv, 2), valid, heads), &self_weights, &[&qkv])),
        ];
        for (what, fused, reference) in cases {
            for (i, (f, r)) in fused.into_iter().zip(reference).enumerate() {
                let diff = worst(f, r);
                assert!(diff < 1e-4, "{what} attention, tensor {i} (0 = output, then input gradients) differs by {diff}");
            }
        }
    }
}
