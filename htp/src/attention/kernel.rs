//! The fused masked attention kernels on plain `f32` slices: a forward pass that also returns
//! each query row's log-sum-exp, and the backward pass that recomputes the probabilities from
//! it (FlashAttention's recipe), so no `[queries, keys]` matrix need be stored; for small
//! graphs the forward can keep its probabilities instead ([`Kept`]), which saves the backward a
//! product and an exponential per pair.
//!
//! Layouts: queries, keys and values are each read in place from a [`Packed`] row-major
//! `[batch, rows, width]` tensor at a column offset, heads side by side (the natural output of
//! a linear projection, so a fused `W_QKV` or `W_KV` projection feeds the kernel with no head
//! transposes and no copies); key validity `[batch, keys]` (> 0.5 valid), output
//! `[batch, queries, heads · head_dim]`, log-sum-exp `[batch, heads, queries]`; gradients are
//! written into tensors laid out like the inputs ([`HeadGradients::scatter`]). Padding keys are skipped, not masked: they cost nothing
//! and get exactly zero probability and zero gradient. One task per (graph, head) runs on
//! rayon; each row's inner loops run over keys in a transposed copy of that head's keys and
//! values, so they vectorise (AVX-512 or AVX2 + FMA chosen at run time on x86-64).

use crate::threads;
use rayon::prelude::*;

/// Sizes of one attention call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dims {
    /// Graphs in the batch.
    pub batch: usize,
    /// Attention heads.
    pub heads: usize,
    /// Query rows per graph.
    pub queries: usize,
    /// Key rows per graph (padding included).
    pub keys: usize,
    /// Width of one head.
    pub head_dim: usize,
}

impl Dims {
    /// Feature width of a row, `heads · head_dim`.
    pub fn width(&self) -> usize {
        self.heads * self.head_dim
    }

    /// The softmax temperature, `1 / √head_dim` (burn's and PyTorch's default).
    fn scale(&self) -> f32 {
        1.0 / (self.head_dim as f32).sqrt()
    }

    /// Checks the inputs against the sizes (a mismatch is a caller bug).
    fn check(&self, q: &Packed, k: &Packed, v: &Packed, valid: &[f32]) {
        q.columns.check(self, q.data.len(), self.queries, "query");
        k.columns.check(self, k.data.len(), self.keys, "key");
        v.columns.check(self, v.data.len(), self.keys, "value");
        assert_eq!(valid.len(), self.batch * self.keys, "attention: key mask length");
    }

    /// Writes one head's `[queries, head_dim]` rows `head` into head `h` of graph `b` of `into`
    /// (`[batch, queries, columns.width]`).
    fn put_query_rows(&self, head: &[f32], into: &mut [f32], columns: Columns, b: usize, h: usize) {
        let dh = self.head_dim;
        for (i, row) in head.chunks_exact(dh).enumerate() {
            let at = self.at(columns, self.queries, b, i, h);
            into[at..at + dh].copy_from_slice(row);
        }
    }

    /// Offset of row `i`, head `h` of graph `b` in a `[batch, rows, width]` tensor whose heads
    /// start at `columns.offset`.
    fn at(&self, columns: Columns, rows: usize, b: usize, i: usize, h: usize) -> usize {
        (b * rows + i) * columns.width + columns.offset + h * self.head_dim
    }
}

/// Where one input (queries, keys or values: `heads · head_dim` columns) lies in each row of a
/// row-major `[batch, rows, width]` tensor.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Columns {
    /// Floats per row of the tensor.
    pub width: usize,
    /// First column of the input.
    pub offset: usize,
}

impl Columns {
    /// A tensor that holds only this input.
    pub fn dense(dims: &Dims) -> Self {
        Self { width: dims.width(), offset: 0 }
    }

    fn check(&self, dims: &Dims, len: usize, rows: usize, what: &str) {
        assert!(self.offset + dims.width() <= self.width, "attention: {what} columns {self:?} past the row");
        assert_eq!(len, dims.batch * rows * self.width, "attention: {what} length");
    }
}

/// An input read in place: a tensor's values and where the input's columns are.
#[derive(Debug, Clone, Copy)]
pub struct Packed<'a> {
    /// The tensor, row-major `[batch, rows, columns.width]`.
    pub data: &'a [f32],
    /// The input's columns.
    pub columns: Columns,
}

/// Forward results: the attended values and each row's log-sum-exp.
#[derive(Debug, Clone, PartialEq)]
pub struct Forward {
    /// `[batch, queries, heads · head_dim]`.
    pub out: Vec<f32>,
    /// `[batch, heads, queries]`: `log Σ_j exp(s_ij)` over valid keys (0 when none is valid).
    pub lse: Vec<f32>,
    /// What the backward pass can reuse, when the forward was asked to keep it.
    pub kept: Option<Kept>,
}

/// The forward pass's per-head work that its backward pass would otherwise redo: each head's
/// gathered keys and values and its softmax numerators `exp(s_ij − max_j s_ij)` with each
/// row's `1 / Σ_j`. For small graphs it saves the backward a score product and an
/// exponential per (query, key) pair (about 40 % of its work); it holds `queries × keys`
/// floats per head, which [`keep_fits`] bounds.
#[derive(Debug, Clone, PartialEq)]
pub struct Kept {
    heads: Vec<(HeadKeys, simd::Probs)>,
}

/// Largest [`Kept`] a call may hold, in floats (64 MiB): the training graphs (tens of nodes)
/// stay far below it, while the 1,200-ghost benchmark graphs recompute instead.
const KEPT_MAX_FLOATS: usize = 16 << 20;

/// Whether a call of these sizes may keep its probabilities for the backward pass.
pub fn keep_fits(dims: &Dims) -> bool {
    let stride = dims.keys.div_ceil(simd::LANES) * simd::LANES;
    dims.batch.saturating_mul(dims.heads).saturating_mul(dims.queries).saturating_mul(stride) <= KEPT_MAX_FLOATS
}

/// One of the three inputs.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Input {
    /// The queries.
    Query,
    /// The keys.
    Key,
    /// The values.
    Value,
}

/// The gradients of the three inputs, per (graph, head), until [`HeadGradients::scatter`]
/// writes each into a tensor laid out like its input (so a packed projection gets one
/// gradient tensor, with no slicing or summing).
pub struct HeadGradients {
    dims: Dims,
    heads: Vec<(HeadKeys, simd::HeadGrads)>,
}

impl HeadGradients {
    /// Writes `input`'s gradient into its columns of `into` (`[batch, rows, columns.width]`),
    /// leaving padding keys' rows and other columns as they are (zero in a fresh buffer).
    pub fn scatter(&self, input: Input, into: &mut [f32], columns: Columns) {
        let (dims, dh) = (&self.dims, self.dims.head_dim);
        let rows = if input == Input::Query { dims.queries } else { dims.keys };
        columns.check(dims, into.len(), rows, "gradient");
        for (t, (keys, head)) in self.heads.iter().enumerate() {
            let (b, h) = (t / dims.heads, t % dims.heads);
            match input {
                Input::Query => dims.put_query_rows(&head.dq, into, columns, b, h),
                Input::Key | Input::Value => {
                    let transposed = if input == Input::Key { &head.dkt } else { &head.dvt };
                    for (c, &j) in keys.index.iter().enumerate() {
                        let at = dims.at(columns, dims.keys, b, j, h);
                        for d in 0..dh {
                            into[at + d] = transposed[d * keys.stride + c];
                        }
                    }
                }
            }
        }
    }
}

/// One head of one graph: its valid keys and their keys/values transposed to
/// `[head_dim, stride]`, each row zero-padded to `stride` (a multiple of the SIMD lane count,
/// so the inner loops have no scalar tails).
#[derive(Debug, Clone, PartialEq)]
struct HeadKeys {
    index: Vec<usize>,
    stride: usize,
    kt: Vec<f32>,
    vt: Vec<f32>,
}

impl HeadKeys {
    fn gather(dims: &Dims, k: &Packed, v: &Packed, valid: &[f32], b: usize, h: usize) -> Self {
        let index: Vec<usize> = (0..dims.keys).filter(|&j| valid[b * dims.keys + j] > 0.5).collect();
        let (dh, stride) = (dims.head_dim, index.len().div_ceil(simd::LANES) * simd::LANES);
        let (mut kt, mut vt) = (vec![0.0; dh * stride], vec![0.0; dh * stride]);
        for (c, &j) in index.iter().enumerate() {
            let (at_k, at_v) = (dims.at(k.columns, dims.keys, b, j, h), dims.at(v.columns, dims.keys, b, j, h));
            for d in 0..dh {
                kt[d * stride + c] = k.data[at_k + d];
                vt[d * stride + c] = v.data[at_v + d];
            }
        }
        Self { index, stride, kt, vt }
    }

    fn len(&self) -> usize {
        self.index.len()
    }
}

/// `task(graph, head)` for every (graph, head) in that order: one rayon task each, or all on
/// the calling thread inside [`threads::on_calling_thread`].
fn per_head<R: Send>(dims: Dims, task: impl Fn(usize, usize) -> R + Sync) -> Vec<R> {
    let run = |t: usize| task(t / dims.heads, t % dims.heads);
    let tasks = 0..dims.batch * dims.heads;
    if threads::may_spread() { tasks.into_par_iter().map(run).collect() } else { tasks.map(run).collect() }
}

/// Masked scaled dot-product attention of `q` over `k`/`v`; with `keep`, also what the
/// backward pass can reuse ([`Kept`]).
pub fn forward(dims: Dims, q: Packed, k: Packed, v: Packed, valid: &[f32], keep: bool) -> Forward {
    dims.check(&q, &k, &v, valid);
    let tasks = per_head(dims, |b, h| {
        let keys = HeadKeys::gather(&dims, &k, &v, valid, b, h);
        let head = simd::forward_head(&dims, &q, &keys, keep, b, h);
        (keys, head)
    });
    let mut out = vec![0.0; dims.batch * dims.queries * dims.width()];
    let mut lse = vec![0.0; dims.batch * dims.heads * dims.queries];
    let mut kept = keep.then(|| Vec::with_capacity(tasks.len()));
    for (t, (keys, head)) in tasks.into_iter().enumerate() {
        dims.put_query_rows(&head.out, &mut out, Columns::dense(&dims), t / dims.heads, t % dims.heads);
        lse[t * dims.queries..(t + 1) * dims.queries].copy_from_slice(&head.lse);
        if let (Some(kept), Some(probs)) = (kept.as_mut(), head.probs) {
            kept.push((keys, probs));
        }
    }
    Forward { out, lse, kept: kept.map(|heads| Kept { heads }) }
}

/// Gradients of [`forward`] given the output's gradient `d_out` (`[batch, queries, width]`),
/// from the forward's `out` and `lse`, and its [`Kept`] work when it kept it (otherwise the
/// probabilities are recomputed).
#[allow(clippy::too_many_arguments)]
pub fn backward(dims: Dims, q: Packed, k: Packed, v: Packed, valid: &[f32], out: &[f32], lse: &[f32], d_out: &[f32], kept: Option<Kept>) -> HeadGradients {
    dims.check(&q, &k, &v, valid);
    let dense = dims.batch * dims.queries * dims.width();
    assert_eq!(out.len(), dense, "attention: output length");
    assert_eq!(d_out.len(), dense, "attention: output gradient length");
    assert_eq!(lse.len(), dims.batch * dims.heads * dims.queries, "attention: log-sum-exp length");
    let heads = match kept {
        Some(Kept { heads }) => {
            assert_eq!(heads.len(), dims.batch * dims.heads, "attention: kept heads");
            let grads = per_head(dims, |b, h| {
                let (keys, probs) = &heads[b * dims.heads + h];
                simd::backward_head(&dims, &q, out, &[], d_out, keys, Some(probs), b, h)
            });
            heads.into_iter().map(|(keys, _)| keys).zip(grads).collect()
        }
        None => per_head(dims, |b, h| {
            let t = b * dims.heads + h;
            let keys = HeadKeys::gather(&dims, &k, &v, valid, b, h);
            let grads = simd::backward_head(&dims, &q, out, &lse[t * dims.queries..(t + 1) * dims.queries], d_out, &keys, None, b, h);
            (keys, grads)
        }),
    };
    HeadGradients { dims, heads }
}

/// The per-head loops, written once and compiled three times: for AVX-512 (one 512-bit
/// register per [`LANES`] chunk; measured 1.1–1.6× faster than AVX2 here on 120-key heads), for
/// AVX2 + FMA, each picked at run time when the CPU has it, and for the baseline target. The
/// four calls into the AVX versions are the workspace's only `unsafe` (allowed here alone;
/// `unsafe_code` is denied elsewhere).
mod simd {
    use super::{Columns, Dims, HeadKeys, Packed};

    /// One head's forward results.
    pub(super) struct HeadForward {
        /// `[queries, head_dim]`.
        pub out: Vec<f32>,
        /// `[queries]`.
        pub lse: Vec<f32>,
        /// When asked for.
        pub probs: Option<Probs>,
    }

    /// One head's softmax numerators `[queries, stride]` (zero past the valid keys) and each
    /// row's `1 / Σ_j`, so that `p_ij = e_ij · inv_sum_i`.
    #[derive(Debug, Clone, PartialEq)]
    pub(super) struct Probs {
        e: Vec<f32>,
        inv_sum: Vec<f32>,
    }

    /// One head's gradients: queries `[queries, head_dim]`, keys and values transposed
    /// `[head_dim, stride]` like [`HeadKeys`].
    pub(super) struct HeadGrads {
        pub dq: Vec<f32>,
        pub dkt: Vec<f32>,
        pub dvt: Vec<f32>,
    }

    /// Independent accumulators per reduction (two 256-bit registers, or one 512-bit); key rows
    /// are padded to a multiple of it.
    pub(super) const LANES: usize = 16;
    /// Query rows per block: each key chunk loaded serves this many rows.
    const ROWS: usize = 4;
    /// `1.5 · 2²³`: adding and subtracting it rounds an f32 to the nearest integer.
    const ROUND: f32 = 12_582_912.0;

    #[inline(always)]
    fn madd<const FMA: bool>(a: f32, b: f32, c: f32) -> f32 {
        if FMA { a.mul_add(b, c) } else { a * b + c }
    }

    /// `eˣ` for `x ≤ 0` (clamped at −87), Cephes' degree-6 polynomial after range reduction by
    /// ln 2; relative error below 2·10⁻⁷. Branch-free and without float → int casts (2ᵏ is
    /// built from the rounded value's bits), so loops over it vectorise.
    #[inline(always)]
    fn exp<const FMA: bool>(x: f32) -> f32 {
        let x = if x < -87.0 { -87.0 } else { x };
        let rounded = madd::<FMA>(x, std::f32::consts::LOG2_E, ROUND);
        let k = rounded - ROUND;
        let r = madd::<FMA>(k, -0.693_359_4, x);
        let r = madd::<FMA>(k, 2.121_944_4e-4, r);
        let mut p = 1.987_569_1e-4;
        for c in [1.398_199_9e-3, 8.333_452e-3, 4.166_579_6e-2, 0.166_666_65, 0.5] {
            p = madd::<FMA>(p, r, c);
        }
        let e = madd::<FMA>(p, r * r, r) + 1.0;
        // `rounded`'s low mantissa bits hold k + 2²²: subtracting ROUND's bits leaves k.
        e * f32::from_bits(rounded.to_bits().wrapping_sub(ROUND.to_bits()).wrapping_add(127) << 23)
    }

    /// `Σ a·b` with [`LANES`] partial sums (lengths are multiples of [`LANES`]).
    #[inline(always)]
    fn dot<const FMA: bool>(a: &[f32], b: &[f32]) -> f32 {
        let mut acc = [0.0f32; LANES];
        for (x, y) in a.chunks_exact(LANES).zip(b.chunks_exact(LANES)) {
            for l in 0..LANES {
                acc[l] = madd::<FMA>(x[l], y[l], acc[l]);
            }
        }
        acc.iter().sum()
    }

    /// `s[r][j] = scale · Σ_d q[r][d] · kt[d][j]` for [`ROWS`] query rows `q` `[ROWS, dh]` and
    /// every key `j`, [`LANES`] keys at a time: each key chunk is loaded once for all rows and
    /// the sums over `d` stay in registers.
    #[inline(always)]
    fn scores<const FMA: bool>(q: &[f32], kt: &[f32], scale: f32, s: &mut [f32]) {
        let n = s.len() / ROWS;
        let dh = q.len() / ROWS;
        for c in 0..n / LANES {
            let mut acc = [[0.0f32; LANES]; ROWS];
            for d in 0..dh {
                let k = &kt[d * n + c * LANES..][..LANES];
                for (r, acc) in acc.iter_mut().enumerate() {
                    let qd = q[r * dh + d];
                    for l in 0..LANES {
                        acc[l] = madd::<FMA>(qd, k[l], acc[l]);
                    }
                }
            }
            for (r, acc) in acc.iter().enumerate() {
                let out = &mut s[r * n + c * LANES..][..LANES];
                for l in 0..LANES {
                    out[l] = acc[l] * scale;
                }
            }
        }
    }

    /// Copies query rows `first..first + ROWS` of head `h` of graph `b` into `block`
    /// `[ROWS, dh]` (zeros past the last row); returns how many rows are real.
    #[inline(always)]
    fn load_rows(dims: &Dims, x: &Packed, b: usize, h: usize, first: usize, block: &mut [f32]) -> usize {
        let (dh, rows) = (dims.head_dim, ROWS.min(dims.queries - first));
        block.fill(0.0);
        for r in 0..rows {
            let at = dims.at(x.columns, dims.queries, b, first + r, h);
            block[r * dh..(r + 1) * dh].copy_from_slice(&x.data[at..at + dh]);
        }
        rows
    }

    /// Largest of the first `n` entries; the padding after them is overwritten with −∞ first,
    /// so the loop runs over whole chunks without a per-lane test and vectorises.
    #[inline(always)]
    fn max(s: &mut [f32], n: usize) -> f32 {
        s[n..].fill(f32::NEG_INFINITY);
        let mut acc = [f32::NEG_INFINITY; LANES];
        for x in s.chunks_exact(LANES) {
            for l in 0..LANES {
                acc[l] = if x[l] > acc[l] { x[l] } else { acc[l] };
            }
        }
        acc.iter().copied().fold(f32::NEG_INFINITY, f32::max)
    }

    /// `s_j ← exp(s_j − shift)` for the first `n` entries and 0 for the padding after them;
    /// returns `Σ_j s_j`. The exponential runs on every entry (branch-free, so it vectorises)
    /// and the padding is zeroed after it.
    #[inline(always)]
    fn exp_shifted<const FMA: bool>(s: &mut [f32], n: usize, shift: f32) -> f32 {
        for x in s.iter_mut() {
            *x = exp::<FMA>(*x - shift);
        }
        s[n..].fill(0.0);
        let mut acc = [0.0f32; LANES];
        for x in s.chunks_exact(LANES) {
            for l in 0..LANES {
                acc[l] += x[l];
            }
        }
        acc.iter().sum()
    }

    #[inline(always)]
    fn forward_impl<const FMA: bool>(dims: &Dims, q: &Packed, keys: &HeadKeys, keep: bool, b: usize, h: usize) -> HeadForward {
        let (dh, valid, n, scale) = (dims.head_dim, keys.len(), keys.stride, dims.scale());
        let mut out = vec![0.0; dims.queries * dh];
        let mut lse = vec![0.0; dims.queries];
        // Rows are appended in query order below, each whole (its padding already zero).
        let mut probs = keep.then(|| Probs { e: Vec::with_capacity(dims.queries * n), inv_sum: Vec::with_capacity(dims.queries) });
        if valid == 0 {
            if let Some(kept) = probs.as_mut() {
                kept.inv_sum.resize(dims.queries, 0.0);
            }
            return HeadForward { out, lse, probs };
        }
        let (mut s, mut qb, mut sums) = (vec![0.0; ROWS * n], vec![0.0; ROWS * dh], [0.0f32; ROWS]);
        for first in (0..dims.queries).step_by(ROWS) {
            let rows = load_rows(dims, q, b, h, first, &mut qb);
            scores::<FMA>(&qb, &keys.kt, scale, &mut s);
            for r in 0..rows {
                let sr = &mut s[r * n..(r + 1) * n];
                let m = max(sr, valid);
                sums[r] = exp_shifted::<FMA>(sr, valid, m);
                lse[first + r] = m + sums[r].ln();
                if let Some(kept) = probs.as_mut() {
                    kept.e.extend_from_slice(sr);
                    kept.inv_sum.push(1.0 / sums[r]);
                }
            }
            for d in 0..dh {
                let mut acc = [[0.0f32; LANES]; ROWS];
                for c in 0..n / LANES {
                    let v = &keys.vt[d * n + c * LANES..][..LANES];
                    for (r, acc) in acc.iter_mut().enumerate() {
                        let pr = &s[r * n + c * LANES..][..LANES];
                        for l in 0..LANES {
                            acc[l] = madd::<FMA>(pr[l], v[l], acc[l]);
                        }
                    }
                }
                for r in 0..rows {
                    out[(first + r) * dh + d] = acc[r].iter().sum::<f32>() / sums[r];
                }
            }
        }
        HeadForward { out, lse, probs }
    }

    #[inline(always)]
    #[allow(clippy::too_many_arguments)]
    fn backward_impl<const FMA: bool>(dims: &Dims, q: &Packed, out: &[f32], lse: &[f32], d_out: &[f32], keys: &HeadKeys, probs: Option<&Probs>, b: usize, h: usize) -> HeadGrads {
        let (dh, valid, n, scale) = (dims.head_dim, keys.len(), keys.stride, dims.scale());
        let mut grads = HeadGrads { dq: vec![0.0; dims.queries * dh], dkt: vec![0.0; dh * n], dvt: vec![0.0; dh * n] };
        if valid == 0 {
            return grads;
        }
        // Rows in blocks of ROWS: each load and store of a key, dK or dV chunk serves ROWS
        // queries.
        let (mut p, mut ds) = (vec![0.0; ROWS * n], vec![0.0; ROWS * n]);
        let (mut qb, mut gb) = (vec![0.0; ROWS * dh], vec![0.0; ROWS * dh]);
        let (mut gq, mut gv) = ([0.0f32; ROWS], [0.0f32; ROWS]);
        for first in (0..dims.queries).step_by(ROWS) {
            let rows = load_rows(dims, q, b, h, first, &mut qb);
            load_rows(dims, &Packed { data: d_out, columns: Columns::dense(dims) }, b, h, first, &mut gb);
            match probs {
                // Rows past the last query are zero, as the recomputed ones are below.
                Some(kept) => {
                    p[rows * n..].fill(0.0);
                    for r in 0..rows {
                        let (e, inv) = (&kept.e[(first + r) * n..(first + r + 1) * n], kept.inv_sum[first + r]);
                        for (pj, ej) in p[r * n..(r + 1) * n].iter_mut().zip(e) {
                            *pj = ej * inv;
                        }
                    }
                }
                None => scores::<FMA>(&qb, &keys.kt, scale, &mut p),
            }
            scores::<FMA>(&gb, &keys.vt, 1.0, &mut ds);
            for r in 0..rows {
                let at = dims.at(Columns::dense(dims), dims.queries, b, first + r, h);
                let delta: f32 = out[at..at + dh].iter().zip(&gb[r * dh..(r + 1) * dh]).map(|(o, g)| o * g).sum();
                let (pr, dsr) = (&mut p[r * n..(r + 1) * n], &mut ds[r * n..(r + 1) * n]);
                if probs.is_none() {
                    exp_shifted::<FMA>(pr, valid, lse[first + r]);
                }
                for (g, &pj) in dsr.iter_mut().zip(pr.iter()) {
                    *g = pj * (*g - delta);
                }
            }
            // Past the last query the block's rows of q and dO are zero (load_rows), so their
            // terms below add exactly zero: the dK/dV loop runs all ROWS rows unconditionally.
            for d in 0..dh {
                for r in 0..ROWS {
                    gv[r] = gb[r * dh + d];
                    gq[r] = scale * qb[r * dh + d];
                }
                for r in 0..rows {
                    grads.dq[(first + r) * dh + d] = scale * dot::<FMA>(&ds[r * n..(r + 1) * n], &keys.kt[d * n..(d + 1) * n]);
                }
                let dvt = &mut grads.dvt[d * n..(d + 1) * n];
                let dkt = &mut grads.dkt[d * n..(d + 1) * n];
                for (c, (dv, dk)) in dvt.chunks_exact_mut(LANES).zip(dkt.chunks_exact_mut(LANES)).enumerate() {
                    let (mut av, mut ak) = ([0.0f32; LANES], [0.0f32; LANES]);
                    av.copy_from_slice(dv);
                    ak.copy_from_slice(dk);
                    for r in 0..ROWS {
                        let (pr, dsr) = (&p[r * n + c * LANES..][..LANES], &ds[r * n + c * LANES..][..LANES]);
                        for l in 0..LANES {
                            av[l] = madd::<FMA>(gv[r], pr[l], av[l]);
                            ak[l] = madd::<FMA>(gq[r], dsr[l], ak[l]);
                        }
                    }
                    dv.copy_from_slice(&av);
                    dk.copy_from_slice(&ak);
                }
            }
        }
        grads
    }

    /// The forward and backward loops compiled with the given target features (calling them
    /// is `unsafe`: the CPU must have the features).
    macro_rules! compiled_with {
        ($features:literal, $forward:ident, $backward:ident) => {
            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = $features)]
            fn $forward(dims: &Dims, q: &Packed, keys: &HeadKeys, keep: bool, b: usize, h: usize) -> HeadForward {
                forward_impl::<true>(dims, q, keys, keep, b, h)
            }

            #[cfg(target_arch = "x86_64")]
            #[target_feature(enable = $features)]
            #[allow(clippy::too_many_arguments)]
            fn $backward(dims: &Dims, q: &Packed, out: &[f32], lse: &[f32], d_out: &[f32], keys: &HeadKeys, probs: Option<&Probs>, b: usize, h: usize) -> HeadGrads {
                backward_impl::<true>(dims, q, out, lse, d_out, keys, probs, b, h)
            }
        };
    }

    compiled_with!("avx2,fma", forward_avx2, backward_avx2);
    compiled_with!("avx512f,avx512vl,avx2,fma", forward_avx512, backward_avx512);

    fn has_avx512() -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            std::is_x86_feature_detected!("avx512f") && std::is_x86_feature_detected!("avx512vl") && has_avx2_fma()
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            false
        }
    }

    fn has_avx2_fma() -> bool {
        #[cfg(target_arch = "x86_64")]
        {
            std::is_x86_feature_detected!("avx2") && std::is_x86_feature_detected!("fma")
        }
        #[cfg(not(target_arch = "x86_64"))]
        {
            false
        }
    }

    /// One head's output `[queries, head_dim]` and log-sum-exp `[queries]`, and its
    /// probabilities when `keep`.
    #[allow(unsafe_code)]
    pub(super) fn forward_head(dims: &Dims, q: &Packed, keys: &HeadKeys, keep: bool, b: usize, h: usize) -> HeadForward {
        #[cfg(target_arch = "x86_64")]
        if has_avx512() {
            // SAFETY: the CPU was just checked for AVX-512 (F, VL), AVX2 and FMA.
            return unsafe { forward_avx512(dims, q, keys, keep, b, h) };
        }
        #[cfg(target_arch = "x86_64")]
        if has_avx2_fma() {
            // SAFETY: the CPU was just checked for AVX2 and FMA.
            return unsafe { forward_avx2(dims, q, keys, keep, b, h) };
        }
        forward_impl::<false>(dims, q, keys, keep, b, h)
    }

    /// One head's gradients, from its kept probabilities when given (then `lse` is unused).
    #[allow(clippy::too_many_arguments, unsafe_code)]
    pub(super) fn backward_head(dims: &Dims, q: &Packed, out: &[f32], lse: &[f32], d_out: &[f32], keys: &HeadKeys, probs: Option<&Probs>, b: usize, h: usize) -> HeadGrads {
        #[cfg(target_arch = "x86_64")]
        if has_avx512() {
            // SAFETY: the CPU was just checked for AVX-512 (F, VL), AVX2 and FMA.
            return unsafe { backward_avx512(dims, q, out, lse, d_out, keys, probs, b, h) };
        }
        #[cfg(target_arch = "x86_64")]
        if has_avx2_fma() {
            // SAFETY: the CPU was just checked for AVX2 and FMA.
            return unsafe { backward_avx2(dims, q, out, lse, d_out, keys, probs, b, h) };
        }
        backward_impl::<false>(dims, q, out, lse, d_out, keys, probs, b, h)
    }

    #[cfg(test)]
    mod tests {
        #[test]
        fn exp_matches_std_over_the_softmax_range() {
            let mut worst = 0.0f32;
            for i in 0..=80_000 {
                let x = -80.0 * i as f32 / 80_000.0;
                for fast in [super::exp::<false>(x), super::exp::<true>(x)] {
                    worst = worst.max((fast - x.exp()).abs() / x.exp());
                }
            }
            assert!(worst < 5e-7, "worst relative error {worst}");
            assert_eq!(super::exp::<false>(-1e9), super::exp::<false>(-87.0));
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(dims: &Dims, rows: usize, b: usize, i: usize, h: usize) -> usize {
        dims.at(Columns::dense(dims), rows, b, i, h)
    }

    fn dense<'a>(dims: &Dims, data: &'a [f32]) -> Packed<'a> {
        Packed { data, columns: Columns::dense(dims) }
    }

    /// Forward and input gradients `[out, dq, dk, dv]` with dense inputs, or with keys and
    /// values read from one `[batch, keys, 2 · width]` tensor (as a fused `W_KV` projection
    /// makes them) and their gradients written into one such tensor; the backward pass reuses
    /// the forward's [`Kept`] work when `keep`, and recomputes it otherwise.
    #[allow(clippy::too_many_arguments)]
    fn run(dims: Dims, q: &[f32], k: &[f32], v: &[f32], valid: &[f32], d_out: &[f32], packed: bool, keep: bool) -> [Vec<f32>; 4] {
        let w = dims.width();
        let fresh = || vec![0.0; k.len()];
        if !packed {
            let fwd = forward(dims, dense(&dims, q), dense(&dims, k), dense(&dims, v), valid, keep);
            assert_eq!(fwd.kept.is_some(), keep);
            let grads = backward(dims, dense(&dims, q), dense(&dims, k), dense(&dims, v), valid, &fwd.out, &fwd.lse, d_out, fwd.kept.clone());
            let (mut dq, mut dk, mut dv) = (vec![0.0; q.len()], fresh(), fresh());
            grads.scatter(Input::Query, &mut dq, Columns::dense(&dims));
            grads.scatter(Input::Key, &mut dk, Columns::dense(&dims));
            grads.scatter(Input::Value, &mut dv, Columns::dense(&dims));
            return [fwd.out, dq, dk, dv];
        }
        let kv: Vec<f32> = k.chunks(w).zip(v.chunks(w)).flat_map(|(k, v)| k.iter().chain(v).copied()).collect();
        let (kc, vc) = (Columns { width: 2 * w, offset: 0 }, Columns { width: 2 * w, offset: w });
        let (pk, pv) = (Packed { data: &kv, columns: kc }, Packed { data: &kv, columns: vc });
        let fwd = forward(dims, dense(&dims, q), pk, pv, valid, keep);
        let grads = backward(dims, dense(&dims, q), pk, pv, valid, &fwd.out, &fwd.lse, d_out, fwd.kept.clone());
        let (mut dq, mut dkv) = (vec![0.0; q.len()], vec![0.0; kv.len()]);
        grads.scatter(Input::Query, &mut dq, Columns::dense(&dims));
        grads.scatter(Input::Key, &mut dkv, kc);
        grads.scatter(Input::Value, &mut dkv, vc);
        let dk = dkv.chunks(2 * w).flat_map(|r| r[..w].to_vec()).collect();
        let dv = dkv.chunks(2 * w).flat_map(|r| r[w..].to_vec()).collect();
        [fwd.out, dq, dk, dv]
    }

    /// Plain softmax attention with the full score matrix, in f64.
    fn reference(dims: Dims, q: &[f32], k: &[f32], v: &[f32], valid: &[f32]) -> Vec<f64> {
        let mut out = vec![0.0; q.len()];
        let scale = 1.0 / (dims.head_dim as f64).sqrt();
        for b in 0..dims.batch {
            for h in 0..dims.heads {
                for i in 0..dims.queries {
                    let qi = row(&dims, dims.queries, b, i, h);
                    let mut w = vec![0.0f64; dims.keys];
                    for (j, wj) in w.iter_mut().enumerate() {
                        let kj = row(&dims, dims.keys, b, j, h);
                        let s: f64 = (0..dims.head_dim).map(|d| q[qi + d] as f64 * k[kj + d] as f64).sum();
                        *wj = if valid[b * dims.keys + j] > 0.5 { s * scale } else { f64::NEG_INFINITY };
                    }
                    let m = w.iter().copied().fold(f64::NEG_INFINITY, f64::max);
                    let total: f64 = w.iter().map(|x| (x - m).exp()).sum();
                    for (j, wj) in w.iter().enumerate() {
                        let p = (wj - m).exp() / total;
                        let vj = row(&dims, dims.keys, b, j, h);
                        for d in 0..dims.head_dim {
                            out[qi + d] += p * v[vj + d] as f64;
                        }
                    }
                }
            }
        }
        out
    }

    fn random(n: usize, seed: u64) -> Vec<f32> {
        let mut state = seed.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1);
        (0..n)
            .map(|_| {
                state = state.wrapping_mul(6_364_136_223_846_793_005).wrapping_add(1_442_695_040_888_963_407);
                ((state >> 40) as f32 / (1u64 << 24) as f32) * 4.0 - 2.0
            })
            .collect()
    }

    fn case() -> (Dims, Vec<f32>, Vec<f32>, Vec<f32>, Vec<f32>) {
        let dims = Dims { batch: 2, heads: 3, queries: 5, keys: 37, head_dim: 4 };
        let q = random(dims.batch * dims.queries * dims.width(), 1);
        let k = random(dims.batch * dims.keys * dims.width(), 2);
        let v = random(dims.batch * dims.keys * dims.width(), 3);
        let valid: Vec<f32> = (0..dims.batch * dims.keys).map(|i| if i % 37 < 30 - 7 * (i / 37) && i % 5 != 3 { 1.0 } else { 0.0 }).collect();
        (dims, q, k, v, valid)
    }

    #[test]
    fn forward_matches_the_full_softmax() {
        let (dims, q, k, v, valid) = case();
        for keep in [false, true] {
            let got = forward(dims, dense(&dims, &q), dense(&dims, &k), dense(&dims, &v), &valid, keep);
            for (g, r) in got.out.iter().zip(reference(dims, &q, &k, &v, &valid)) {
                assert!((*g as f64 - r).abs() < 1e-5, "{g} vs {r}");
            }
        }
    }

    /// `L = Σ out ⊙ w` for fixed weights `w`, so `∂L/∂out = w`; each input's gradient is checked
    /// against central differences of the f64 reference, with the probabilities recomputed and
    /// kept.
    #[test]
    fn backward_matches_finite_differences() {
        for keep in [false, true] {
            backward_matches_finite_differences_with(keep);
        }
    }

    fn backward_matches_finite_differences_with(keep: bool) {
        let (dims, q, k, v, valid) = case();
        let w = random(q.len(), 9);
        let [_, dq, dk, dv] = run(dims, &q, &k, &v, &valid, &w, false, keep);
        let loss = |q: &[f32], k: &[f32], v: &[f32]| -> f64 { reference(dims, q, k, v, &valid).iter().zip(&w).map(|(o, w)| o * *w as f64).sum() };
        let eps = 1e-3f32;
        for (which, grad) in [(0, &dq), (1, &dk), (2, &dv)] {
            for idx in (0..grad.len()).step_by(7) {
                let mut inputs = [q.clone(), k.clone(), v.clone()];
                inputs[which][idx] += eps;
                let up = loss(&inputs[0], &inputs[1], &inputs[2]);
                inputs[which][idx] -= 2.0 * eps;
                let down = loss(&inputs[0], &inputs[1], &inputs[2]);
                let numeric = (up - down) / (2.0 * eps as f64);
                assert!((grad[idx] as f64 - numeric).abs() < 2e-3 * (1.0 + numeric.abs()), "keep {keep}, input {which}[{idx}]: {} vs {numeric}", grad[idx]);
            }
        }
        for (j, _) in valid.iter().enumerate().filter(|(_, m)| **m < 0.5) {
            let (b, key) = (j / dims.keys, j % dims.keys);
            for h in 0..dims.heads {
                let at = row(&dims, dims.keys, b, key, h);
                assert!(dk[at..at + dims.head_dim].iter().chain(&dv[at..at + dims.head_dim]).all(|g| *g == 0.0));
            }
        }
    }

    #[test]
    fn no_valid_key_gives_zero_output_and_gradients() {
        let (dims, q, k, v, _) = case();
        let valid = vec![0.0; dims.batch * dims.keys];
        for keep in [false, true] {
            let [out, dq, dk, dv] = run(dims, &q, &k, &v, &valid, &q, true, keep);
            assert!(out.iter().all(|x| *x == 0.0));
            assert!(dq.iter().chain(&dk).chain(&dv).all(|g| *g == 0.0));
        }
    }

    /// Inputs read in place from a packed projection, and gradients written into one, give
    /// exactly the dense results.
    #[test]
    fn packed_inputs_and_gradients_equal_dense_ones() {
        let (dims, q, k, v, valid) = case();
        let w = random(q.len(), 9);
        for keep in [false, true] {
            assert_eq!(run(dims, &q, &k, &v, &valid, &w, true, keep), run(dims, &q, &k, &v, &valid, &w, false, keep));
        }
    }

    /// Kept probabilities give the recomputing backward pass's gradients up to float rounding.
    #[test]
    fn kept_and_recomputed_probabilities_give_the_same_gradients() {
        let (dims, q, k, v, valid) = case();
        let w = random(q.len(), 9);
        let (kept, recomputed) = (run(dims, &q, &k, &v, &valid, &w, true, true), run(dims, &q, &k, &v, &valid, &w, true, false));
        assert_eq!(kept[0], recomputed[0], "the forward output does not depend on keeping");
        for (i, (a, b)) in kept.iter().zip(&recomputed).enumerate().skip(1) {
            let worst = a.iter().zip(b).fold(0.0f32, |m, (x, y)| m.max((x - y).abs() / (1.0 + y.abs())));
            assert!(worst < 1e-5, "gradient {i} differs by {worst}");
        }
        assert!(keep_fits(&dims));
        assert!(!keep_fits(&Dims { batch: 16, heads: 4, queries: 1200, keys: 1200, head_dim: 8 }), "the 1,200-ghost benchmark graphs recompute");
    }
}
