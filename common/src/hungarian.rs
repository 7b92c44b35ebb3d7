//! Minimum-cost assignment (Kuhn 1955, Munkres 1957), O(n³) with row and column potentials.

/// For an `n × m` cost matrix (rows = agents, columns = tasks, `n ≤ m`), the column assigned to
/// each row minimising the total cost. Costs must be finite. Returns `None` when `n > m` or a
/// row has a different length.
pub fn assign(cost: &[Vec<f64>]) -> Option<Vec<usize>> {
    let n = cost.len();
    if n == 0 {
        return Some(Vec::new());
    }
    let m = cost[0].len();
    if n > m || cost.iter().any(|r| r.len() != m || r.iter().any(|v| !v.is_finite())) {
        return None;
    }
    // 1-based arrays as in the classical formulation; column 0 is a sentinel.
    let mut u = vec![0.0; n + 1];
    let mut v = vec![0.0; m + 1];
    let mut row_of_col = vec![0usize; m + 1];
    let mut way = vec![0usize; m + 1];
    for i in 1..=n {
        row_of_col[0] = i;
        let mut j0 = 0;
        let mut min_v = vec![f64::INFINITY; m + 1];
        let mut used = vec![false; m + 1];
        loop {
            used[j0] = true;
            let i0 = row_of_col[j0];
            let mut delta = f64::INFINITY;
            let mut j1 = 0;
            for j in 1..=m {
                if used[j] {
                    continue;
                }
                let cur = cost[i0 - 1][j - 1] - u[i0] - v[j];
                if cur < min_v[j] {
                    min_v[j] = cur;
                    way[j] = j0;
                }
                if min_v[j] < delta {
                    delta = min_v[j];
                    j1 = j;
                }
            }
            for j in 0..=m {
                if used[j] {
                    u[row_of_col[j]] += delta;
                    v[j] -= delta;
                } else {
                    min_v[j] -= delta;
                }
            }
            j0 = j1;
            if row_of_col[j0] == 0 {
                break;
            }
        }
        loop {
            let j1 = way[j0];
            row_of_col[j0] = row_of_col[j1];
            j0 = j1;
            if j0 == 0 {
                break;
            }
        }
    }
    let mut out = vec![0usize; n];
    for j in 1..=m {
        if row_of_col[j] != 0 {
            out[row_of_col[j] - 1] = j - 1;
        }
    }
    Some(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn total(cost: &[Vec<f64>], a: &[usize]) -> f64 {
        a.iter().enumerate().map(|(i, &j)| cost[i][j]).sum()
    }

    #[test]
    fn known_cases() {
        // Classic 3×3: optimum 0→1, 1→0, 2→2 with cost 5.
        let cost = vec![vec![4.0, 1.0, 3.0], vec![2.0, 0.0, 5.0], vec![3.0, 2.0, 2.0]];
        let a = assign(&cost).expect("square");
        assert_eq!(a, vec![1, 0, 2]);
        assert_eq!(total(&cost, &a), 5.0);
        // Greedy would give row 0 column 0 (cost 1) then row 1 column 1 (cost 100).
        let cost = vec![vec![1.0, 2.0], vec![1.5, 100.0]];
        assert_eq!(assign(&cost).expect("square"), vec![1, 0]);
        // Rectangular: 2 agents, 3 tasks.
        let cost = vec![vec![9.0, 2.0, 7.0], vec![6.0, 4.0, 3.0]];
        assert_eq!(assign(&cost).expect("rect"), vec![1, 2]);
        assert!(assign(&[vec![1.0], vec![2.0]]).is_none());
        assert!(assign(&[vec![f64::NAN]]).is_none());
    }

    #[test]
    fn matches_brute_force_on_random_matrices() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(4);
        for _ in 0..50 {
            let n = rng.random_range(1..=5);
            let cost: Vec<Vec<f64>> = (0..n).map(|_| (0..n).map(|_| rng.random_range(0.0..10.0)).collect()).collect();
            let a = assign(&cost).expect("square");
            let mut perm: Vec<usize> = (0..n).collect();
            let mut best = f64::INFINITY;
            permute(&mut perm, 0, &mut |p| best = best.min(total(&cost, p)));
            assert!((total(&cost, &a) - best).abs() < 1e-9);
        }
    }

    fn permute(p: &mut Vec<usize>, k: usize, f: &mut impl FnMut(&[usize])) {
        if k == p.len() {
            f(p);
            return;
        }
        for i in k..p.len() {
            p.swap(k, i);
            permute(p, k + 1, f);
            p.swap(k, i);
        }
    }
}
