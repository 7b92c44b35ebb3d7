//! A linear layer with its bias and optional ReLU in one pass, forward and backward, on plain
//! row-major `f32` slices: `y = relu?(x · W + b)` for `x` `[rows, d_in]`, `W` `[d_in, d_out]`
//! (burn's `Linear` layout), `b` `[d_out]`.
//!
//! Every product is one call of the `gemm` crate (the one burn-flex runs) on the slices in
//! place: transposes are strides, the bias is written into the output before the product
//! accumulates onto it, the ReLU and its mask run in the same buffer, and the bias gradient is
//! one pass over the rows. burn's chain (matmul, broadcast add, ReLU, and in the backward pass
//! the mask, the product gradients and a sum reduction) allocates a zero-filled, realigned
//! buffer for each of those steps.

use crate::threads;

/// Sizes of one call.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Dims {
    /// Input rows (every leading index folded together).
    pub rows: usize,
    /// Input width.
    pub d_in: usize,
    /// Output width.
    pub d_out: usize,
}

/// The gradients of one call's inputs.
#[derive(Debug, Clone, PartialEq)]
pub struct Grads {
    /// `[rows, d_in]`, when asked for (an input that is data needs none).
    pub dx: Option<Vec<f32>>,
    /// `[d_in, d_out]`.
    pub dw: Vec<f32>,
    /// `[d_out]`.
    pub db: Vec<f32>,
}

/// Products of at least this many multiply-adds split over rayon's threads (burn-flex's
/// threshold, so the fused layer parallelises where burn's matmul did), unless the caller keeps
/// the fused ops on its own thread ([`threads`]).
const PARALLEL_MIN_MADDS: usize = 192 * 192 * 192;

/// A strided matrix operand: element `(i, j)` at `data[i * row_stride + j * col_stride]`.
#[derive(Clone, Copy)]
struct Operand<'a> {
    data: &'a [f32],
    row_stride: usize,
    col_stride: usize,
}

impl<'a> Operand<'a> {
    /// A row-major `[rows, cols]` matrix.
    fn rows(data: &'a [f32], cols: usize) -> Self {
        Self { data, row_stride: cols, col_stride: 1 }
    }

    /// The transpose of a row-major matrix with `cols` columns.
    fn transposed(data: &'a [f32], cols: usize) -> Self {
        Self { data, row_stride: 1, col_stride: cols }
    }

    /// Whether every element of an `m × n` view lies inside the slice.
    fn holds(&self, m: usize, n: usize) -> bool {
        m == 0 || n == 0 || (m - 1) * self.row_stride + (n - 1) * self.col_stride < self.data.len()
    }
}

/// `dst ← a · b` (or `dst += a · b` when `accumulate`) for `a` `m × k`, `b` `k × n` and `dst`
/// row-major `m × n`.
#[allow(unsafe_code)]
fn matmul(dst: &mut [f32], (m, n, k): (usize, usize, usize), a: Operand, b: Operand, accumulate: bool) {
    assert_eq!(dst.len(), m * n, "fused linear: output length");
    assert!(a.holds(m, k) && b.holds(k, n), "fused linear: operand out of bounds");
    if m == 0 || n == 0 {
        return;
    }
    if k == 0 {
        if !accumulate {
            dst.fill(0.0);
        }
        return;
    }
    let parallelism = if m * n * k >= PARALLEL_MIN_MADDS && threads::may_spread() { gemm::Parallelism::Rayon(0) } else { gemm::Parallelism::None };
    let stride = |s: usize| s as isize;
    // SAFETY: `holds` checked that every element of the m×k and k×n views is inside `a` and
    // `b`, `dst` is exactly the contiguous m×n output, and `dst` (a unique borrow) aliases
    // neither input.
    unsafe {
        gemm::gemm(
            m,
            n,
            k,
            dst.as_mut_ptr(),
            1,
            stride(n),
            accumulate,
            a.data.as_ptr(),
            stride(a.col_stride),
            stride(a.row_stride),
            b.data.as_ptr(),
            stride(b.col_stride),
            stride(b.row_stride),
            1.0,
            1.0,
            false,
            false,
            false,
            parallelism,
        );
    }
}

/// `relu?(x · W + b)`, `[rows, d_out]`.
pub fn forward(dims: Dims, x: &[f32], w: &[f32], b: &[f32], relu: bool) -> Vec<f32> {
    let Dims { rows, d_in, d_out } = dims;
    assert_eq!(b.len(), d_out, "fused linear: bias length");
    let mut y = Vec::with_capacity(rows * d_out);
    for _ in 0..rows {
        y.extend_from_slice(b);
    }
    matmul(&mut y, (rows, d_out, d_in), Operand::rows(x, d_in), Operand::rows(w, d_out), true);
    if relu {
        for v in &mut y {
            *v = v.max(0.0);
        }
    }
    y
}

/// The gradients of [`forward`] given its output `y` and the output's gradient `dy`; `dx`
/// only when `need_dx`.
pub fn backward(dims: Dims, x: &[f32], w: &[f32], y: &[f32], dy: &[f32], relu: bool, need_dx: bool) -> Grads {
    let Dims { rows, d_in, d_out } = dims;
    assert_eq!(y.len(), rows * d_out, "fused linear: output length");
    assert_eq!(dy.len(), rows * d_out, "fused linear: output gradient length");
    // The ReLU's mask (where it clamped, the gradient stops; burn's convention too: none at
    // exactly 0), then the bias gradient row by row; zipped slices without branches, so both
    // loops vectorise.
    let mut db = vec![0.0f32; d_out];
    let mut masked = Vec::new();
    if relu {
        masked.extend(dy.iter().zip(y).map(|(&g, &v)| if v > 0.0 { g } else { 0.0 }));
    }
    let dz = if relu { &masked[..] } else { dy };
    for row in dz.chunks_exact(d_out.max(1)) {
        for (acc, &g) in db.iter_mut().zip(row) {
            *acc += g;
        }
    }
    let mut dw = vec![0.0f32; d_in * d_out];
    matmul(&mut dw, (d_in, d_out, rows), Operand::transposed(x, d_in), Operand::rows(dz, d_out), false);
    let dx = need_dx.then(|| {
        let mut dx = vec![0.0f32; rows * d_in];
        matmul(&mut dx, (rows, d_in, d_out), Operand::rows(dz, d_out), Operand::transposed(w, d_out), false);
        dx
    });
    Grads { dx, dw, db }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn random(n: usize, seed: u64) -> Vec<f32> {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
        (0..n).map(|_| rng.random_range(-1.0..1.0)).collect()
    }

    /// The layer in f64 by its definition.
    fn reference(dims: Dims, x: &[f32], w: &[f32], b: &[f32], relu: bool) -> Vec<f64> {
        let mut y = vec![0.0f64; dims.rows * dims.d_out];
        for r in 0..dims.rows {
            for j in 0..dims.d_out {
                let z = b[j] as f64 + (0..dims.d_in).map(|i| x[r * dims.d_in + i] as f64 * w[i * dims.d_out + j] as f64).sum::<f64>();
                y[r * dims.d_out + j] = if relu { z.max(0.0) } else { z };
            }
        }
        y
    }

    /// Forward values against the definition, and every gradient against central differences
    /// of `L = Σ y ⊙ g` for fixed `g` (the ReLU's mask held), with and without the ReLU.
    #[test]
    fn forward_and_gradients_match_the_definition() {
        let dims = Dims { rows: 7, d_in: 5, d_out: 6 };
        let (x, w, b, g) = (random(35, 1), random(30, 2), random(6, 3), random(42, 4));
        for relu in [false, true] {
            let y = forward(dims, &x, &w, &b, relu);
            for (got, want) in y.iter().zip(reference(dims, &x, &w, &b, relu)) {
                assert!((*got as f64 - want).abs() < 1e-5, "forward {got} vs {want}");
            }
            let grads = backward(dims, &x, &w, &y, &g, relu, true);
            // The ReLU's mask is held at the point: a difference across its kink is no derivative.
            let active: Vec<bool> = reference(dims, &x, &w, &b, false).iter().map(|z| !relu || *z > 0.0).collect();
            let loss = |x: &[f32], w: &[f32], b: &[f32]| -> f64 { reference(dims, x, w, b, false).iter().zip(&g).zip(&active).map(|((z, g), on)| if *on { z * *g as f64 } else { 0.0 }).sum() };
            let eps = 1e-3f32;
            let dx = grads.dx.clone().expect("asked for dx");
            for (which, grad) in [(0, &dx), (1, &grads.dw), (2, &grads.db)] {
                for idx in 0..grad.len() {
                    let mut inputs = [x.clone(), w.clone(), b.clone()];
                    inputs[which][idx] += eps;
                    let up = loss(&inputs[0], &inputs[1], &inputs[2]);
                    inputs[which][idx] -= 2.0 * eps;
                    let down = loss(&inputs[0], &inputs[1], &inputs[2]);
                    let numeric = (up - down) / (2.0 * eps as f64);
                    assert!((grad[idx] as f64 - numeric).abs() < 1e-3 * (1.0 + numeric.abs()), "relu {relu}, input {which}[{idx}]: {} vs {numeric}", grad[idx]);
                }
            }
            assert_eq!(backward(dims, &x, &w, &y, &g, relu, false), Grads { dx: None, ..grads });
        }
    }

    #[test]
    fn empty_batches_and_widths_give_empty_or_zero_results() {
        let dims = Dims { rows: 0, d_in: 3, d_out: 2 };
        assert!(forward(dims, &[], &random(6, 1), &[0.5, -0.5], true).is_empty());
        let grads = backward(dims, &[], &random(6, 1), &[], &[], true, true);
        assert_eq!(grads, Grads { dx: Some(vec![]), dw: vec![0.0; 6], db: vec![0.0; 2] });
        let no_input = Dims { rows: 2, d_in: 0, d_out: 2 };
        assert_eq!(forward(no_input, &[], &[], &[0.5, -0.5], false), vec![0.5, -0.5, 0.5, -0.5]);
    }
}
