//! Random goals: each agent heads for a uniformly random traversable cell within 2 m of the
//! explored area's bounding box (a floor for every other planner).

use super::nearest::fallback_goal;
use super::global::{GlobalPlanner, PlanContext};
use crate::grid::Cell;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;

/// How far past the explored box goals may fall, cells.
const MARGIN_CELLS: i32 = 40;
/// Draws per agent before keeping the previous goal.
const TRIES: usize = 100;

/// The random-goal planner.
#[derive(Debug, Clone)]
pub struct RandomGoal {
    rng: ChaCha8Rng,
}

impl RandomGoal {
    /// A random-goal planner with its own seed.
    pub fn new(seed: u64) -> Self {
        Self {
            rng: ChaCha8Rng::seed_from_u64(seed ^ 0x0AD0_6041),
        }
    }
}

impl GlobalPlanner for RandomGoal {
    fn name(&self) -> &'static str {
        "random"
    }

    fn plan(&mut self, ctx: &mut PlanContext<'_>) -> Vec<Cell> {
        let merged = ctx.maps.merged();
        let Some((lo, hi)) = merged.explored_bounds() else {
            return (0..ctx.n_agents()).map(|a| fallback_goal(ctx, a)).collect();
        };
        (0..ctx.n_agents())
            .map(|a| {
                for _ in 0..TRIES {
                    let c = Cell::new(
                        self.rng.random_range(lo.row - MARGIN_CELLS..=hi.row + MARGIN_CELLS),
                        self.rng.random_range(lo.col - MARGIN_CELLS..=hi.col + MARGIN_CELLS),
                    );
                    if merged.explored().contains(c) && merged.is_traversable(c) && !merged.explored().is_set(c) {
                        return c;
                    }
                }
                fallback_goal(ctx, a)
            })
            .collect()
    }
}
