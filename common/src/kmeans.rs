//! Lloyd's k-means with k-means++ seeding on grid cells: the neutral clustering that CoScan,
//! the oracle teacher and the HTP's evaluation regions share.

use crate::grid::Cell;
use rand::Rng;

/// k-means iterations per clustering.
const KMEANS_ITERATIONS: usize = 10;

/// Lloyd's k-means on cell positions with k-means++ seeding; returns each point's cluster.
pub fn kmeans(points: &[Cell], k: usize, rng: &mut impl Rng) -> Vec<usize> {
    if points.is_empty() || k == 0 {
        return vec![0; points.len()];
    }
    let pos: Vec<(f64, f64)> = points.iter().map(|c| (f64::from(c.row), f64::from(c.col))).collect();
    let d2 = |a: (f64, f64), b: (f64, f64)| (a.0 - b.0).powi(2) + (a.1 - b.1).powi(2);
    let mut centres = vec![pos[rng.random_range(0..pos.len())]];
    while centres.len() < k {
        let weights: Vec<f64> = pos.iter().map(|&p| centres.iter().map(|&c| d2(p, c)).fold(f64::INFINITY, f64::min)).collect();
        let total: f64 = weights.iter().sum();
        if total <= 0.0 {
            break;
        }
        let mut u = rng.random_range(0.0..total);
        let mut pick = pos.len() - 1;
        for (i, w) in weights.iter().enumerate() {
            if u < *w {
                pick = i;
                break;
            }
            u -= w;
        }
        centres.push(pos[pick]);
    }
    let mut label = vec![0usize; pos.len()];
    for _ in 0..KMEANS_ITERATIONS {
        for (i, &p) in pos.iter().enumerate() {
            label[i] = (0..centres.len())
                .min_by(|&a, &b| d2(p, centres[a]).total_cmp(&d2(p, centres[b])))
                .unwrap_or(0);
        }
        for (j, c) in centres.iter_mut().enumerate() {
            let members: Vec<(f64, f64)> = pos.iter().zip(&label).filter(|(_, l)| **l == j).map(|(p, _)| *p).collect();
            if !members.is_empty() {
                let n = members.len() as f64;
                *c = (members.iter().map(|m| m.0).sum::<f64>() / n, members.iter().map(|m| m.1).sum::<f64>() / n);
            }
        }
    }
    label
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn kmeans_separates_two_blobs() {
        let mut pts: Vec<Cell> = (0..10).map(|i| Cell::new(i, 0)).collect();
        pts.extend((0..10).map(|i| Cell::new(100 + i, 100)));
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let l = kmeans(&pts, 2, &mut rng);
        assert!(l[..10].iter().all(|&x| x == l[0]));
        assert!(l[10..].iter().all(|&x| x == l[10]));
        assert_ne!(l[0], l[10]);
    }
}
