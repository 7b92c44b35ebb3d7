//! Place descriptors for deciding whether a spot is a new place: a rotation-invariant summary of
//! a 360° depth panorama. The paper embeds panoramic RGB-D views with a learned encoder and
//! calls a place new below a cosine similarity of 0.75; our sensor is depth only, so the
//! panorama is a ring of range readings and the embedding the magnitudes of its low-frequency
//! Fourier coefficients (a rotation of the agent only shifts the ring, which leaves them alone).

use crate::geometry::Pose2;
use crate::grid::{CELL_SIZE_M, Grid};
use crate::raycast::traverse_indexed;

/// Rays in the panorama (5° apart).
pub const PANORAMA_RAYS: usize = 72;
/// Fourier magnitudes kept in the embedding (the DC term included).
pub const EMBEDDING_COEFFICIENTS: usize = 12;
/// Longest range read by the panorama, metres (the depth sensor's 10 m).
pub const PANORAMA_RANGE_M: f64 = 10.0;

/// Turns a place into a unit-length embedding; swap in a learned encoder through this trait.
pub trait PlaceEncoder: Send + Sync {
    /// The embedding of the place seen from `pose` on the plan `free`.
    fn embed(&self, free: &Grid<bool>, pose: Pose2) -> Vec<f32>;
}

/// The default encoder: Fourier magnitudes of a 72-ray range panorama.
#[derive(Debug, Clone, Copy, Default)]
pub struct RangeRingEncoder;

/// The 72 ranges (metres) of a 360° ring of rays from `pose`, starting at its heading.
pub fn range_ring(free: &Grid<bool>, pose: Pose2) -> Vec<f32> {
    let origin = (pose.x_m / CELL_SIZE_M, pose.y_m / CELL_SIZE_M);
    let max_t = PANORAMA_RANGE_M / CELL_SIZE_M;
    let cells = free.as_slice();
    (0..PANORAMA_RAYS)
        .map(|k| {
            let a = pose.heading_rad + std::f64::consts::TAU * k as f64 / PANORAMA_RAYS as f64;
            let mut range = max_t;
            traverse_indexed(free.width(), free.height(), origin, (a.cos(), a.sin()), max_t, |i, t| {
                if cells[i] {
                    return true;
                }
                range = t;
                false
            });
            (range * CELL_SIZE_M) as f32
        })
        .collect()
}

impl PlaceEncoder for RangeRingEncoder {
    fn embed(&self, free: &Grid<bool>, pose: Pose2) -> Vec<f32> {
        let ring = range_ring(free, pose);
        let n = ring.len() as f64;
        let mut out: Vec<f32> = (0..EMBEDDING_COEFFICIENTS)
            .map(|k| {
                let (mut re, mut im) = (0.0f64, 0.0f64);
                for (j, &r) in ring.iter().enumerate() {
                    let phase = std::f64::consts::TAU * (k * j) as f64 / n;
                    re += f64::from(r) * phase.cos();
                    im -= f64::from(r) * phase.sin();
                }
                (re.hypot(im) / n) as f32
            })
            .collect();
        let norm = out.iter().map(|v| v * v).sum::<f32>().sqrt();
        if norm > 0.0 {
            out.iter_mut().for_each(|v| *v /= norm);
        }
        out
    }
}

/// Cosine similarity of two unit embeddings (their dot product); 0 for different lengths.
pub fn cosine(a: &[f32], b: &[f32]) -> f32 {
    if a.len() != b.len() {
        return 0.0;
    }
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::floorplan::FloorPlan;

    #[test]
    fn rotation_leaves_the_embedding_unchanged_and_places_differ() {
        let plan = FloorPlan::from_ascii(
            "t",
            &["##############", "#......#.....#", "#......#.....#", "#............#", "#......#.....#", "##############"],
            10,
        )
        .expect("plan");
        let enc = RangeRingEncoder;
        let here = |x: f64, y: f64, h: f64| enc.embed(plan.free(), Pose2::new(x, y, h));
        let a = here(1.5, 1.2, 0.0);
        // A rotation by a whole number of ray steps shifts the ring exactly.
        let b = here(1.5, 1.2, 10.0 * std::f64::consts::TAU / 72.0);
        assert!(cosine(&a, &b) > 0.9999, "{}", cosine(&a, &b));
        // A spot in the narrow part of the other room looks different.
        let c = here(6.2, 0.7, 0.0);
        assert!(cosine(&a, &c) < cosine(&a, &b));
        let norm: f32 = a.iter().map(|v| v * v).sum();
        assert!((norm - 1.0).abs() < 1e-5);
    }
}
