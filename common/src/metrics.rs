//! The paper's exploration metrics, measured on ground truth (true poses, true plan).
//!
//! - Coverage ratio = |cells explored by any agent ∩ explorable| / |explorable|.
//! - Steps = first env step (1-based) at which coverage ≥ 90 %; the horizon if never. Unlike the
//!   official code, a jump from below 90 % to above 95 % in one step still records Steps
//!   (reference §11, a bug not copied).
//! - Coverage = the ratio at the horizon.
//! - Mutual Overlap = mean over agent pairs of |explored by both| / |explored by any agent|, taken
//!   at the first step with coverage ≥ 90 % (at the horizon otherwise). The denominator is the
//!   team's explored area, as in the paper ("overlapped area to the currently explored area")
//!   and the official code; cells are counted inside the explorable area.

use crate::grid::{CELL_SIZE_M, Cell, Grid};
use serde::{Deserialize, Serialize};

/// Coverage at which Steps is recorded and Mutual Overlap measured.
pub const TARGET_COVERAGE: f64 = 0.90;
/// Most agents a tracker supports (one bit per agent per cell).
pub const MAX_AGENTS: usize = 8;

/// Final metrics of one episode.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EpisodeMetrics {
    /// Env steps to 90 % coverage (the horizon if not reached).
    pub steps: u32,
    /// Coverage ratio at the horizon, in [0, 1].
    pub coverage: f64,
    /// Mutual overlap at 90 % coverage (or at the horizon), in [0, 1]; 0 for one agent.
    pub mutual_overlap: f64,
    /// Whether 90 % coverage was reached.
    pub reached_target: bool,
}

/// Incremental ground-truth coverage and overlap bookkeeping for one episode.
#[derive(Debug, Clone, PartialEq)]
pub struct CoverageTracker {
    explorable: Grid<bool>,
    explorable_count: usize,
    seen_by: Vec<u8>,
    union_count: usize,
    per_agent: Vec<usize>,
    pair_counts: [[usize; MAX_AGENTS]; MAX_AGENTS],
    n_agents: usize,
    step: u32,
    history: Vec<f64>,
    steps_to_target: Option<u32>,
    overlap_at_target: Option<f64>,
}

impl CoverageTracker {
    /// A tracker over `explorable`; `None` when the area is empty or `n_agents` is not 1..=8.
    pub fn new(explorable: Grid<bool>, n_agents: usize) -> Option<Self> {
        let explorable_count = explorable.count_true();
        if explorable_count == 0 || n_agents == 0 || n_agents > MAX_AGENTS {
            return None;
        }
        let n = explorable.len();
        Some(Self {
            explorable,
            explorable_count,
            seen_by: vec![0; n],
            union_count: 0,
            per_agent: vec![0; n_agents],
            pair_counts: [[0; MAX_AGENTS]; MAX_AGENTS],
            n_agents,
            step: 0,
            history: Vec::new(),
            steps_to_target: None,
            overlap_at_target: None,
        })
    }

    /// Records that `agent` has seen the cell at row-major `index`; returns true when the team
    /// saw an explorable cell for the first time.
    #[inline]
    pub fn mark(&mut self, agent: usize, index: usize) -> bool {
        if !self.explorable.as_slice()[index] {
            return false;
        }
        let bit = 1u8 << agent;
        let before = self.seen_by[index];
        if before & bit != 0 {
            return false;
        }
        self.seen_by[index] = before | bit;
        self.per_agent[agent] += 1;
        let mut others = before;
        while others != 0 {
            let other = others.trailing_zeros() as usize;
            self.pair_counts[agent.min(other)][agent.max(other)] += 1;
            others &= others - 1;
        }
        if before == 0 {
            self.union_count += 1;
            return true;
        }
        false
    }

    /// Closes an env step: records the coverage, Steps and overlap when 90 % is first reached.
    pub fn end_step(&mut self) {
        self.step += 1;
        let coverage = self.coverage();
        self.history.push(coverage);
        if self.steps_to_target.is_none() && coverage >= TARGET_COVERAGE {
            self.steps_to_target = Some(self.step);
            self.overlap_at_target = Some(self.mutual_overlap());
        }
    }

    /// Current coverage ratio.
    pub fn coverage(&self) -> f64 {
        self.union_count as f64 / self.explorable_count as f64
    }

    /// Current mutual overlap: mean over agent pairs of cells seen by both over cells seen by any.
    pub fn mutual_overlap(&self) -> f64 {
        if self.n_agents < 2 || self.union_count == 0 {
            return 0.0;
        }
        let mut sum = 0.0;
        let mut pairs = 0;
        for a in 0..self.n_agents {
            for b in (a + 1)..self.n_agents {
                sum += self.pair_counts[a][b] as f64 / self.union_count as f64;
                pairs += 1;
            }
        }
        sum / f64::from(pairs)
    }

    /// Explorable cells `agent` shares with its teammates, summed over them: Σ over other
    /// agents `b` of the cells both have seen (MAANS's overlap penalty grows with it).
    pub fn shared_count(&self, agent: usize) -> usize {
        (0..self.n_agents).filter(|&b| b != agent).map(|b| self.pair_counts[agent.min(b)][agent.max(b)]).sum()
    }

    /// Explorable cells seen by one agent.
    pub fn agent_count(&self, agent: usize) -> usize {
        self.per_agent[agent]
    }

    /// Explorable cells seen by the team.
    pub fn union_count(&self) -> usize {
        self.union_count
    }

    /// Size of the explorable area, cells.
    pub fn explorable_count(&self) -> usize {
        self.explorable_count
    }

    /// Explorable area the team has not seen yet, m².
    pub fn unseen_area_m2(&self) -> f64 {
        self.explorable_count.saturating_sub(self.union_count) as f64 * CELL_SIZE_M * CELL_SIZE_M
    }

    /// The explorable area.
    pub fn explorable(&self) -> &Grid<bool> {
        &self.explorable
    }

    /// Per-cell bitmask of the agents that saw each cell, row-major.
    pub fn seen_by(&self) -> &[u8] {
        &self.seen_by
    }

    /// Explorable cells nobody has seen, on a lattice of `pitch` cells starting `offset` cells
    /// from the grid's corner (what the privileged teachers plan over).
    pub fn unseen_on_lattice(&self, pitch: usize, offset: usize) -> Vec<Cell> {
        let (w, explorable) = (self.explorable.width(), self.explorable.as_slice());
        (offset..self.explorable.height())
            .step_by(pitch)
            .flat_map(|row| (offset..w).step_by(pitch).map(move |col| row * w + col))
            .filter(|&i| explorable[i] && self.seen_by[i] == 0)
            .map(|i| self.explorable.cell_at(i))
            .collect()
    }

    /// Coverage after each completed step.
    pub fn history(&self) -> &[f64] {
        &self.history
    }

    /// Steps completed.
    pub fn step(&self) -> u32 {
        self.step
    }

    /// Final metrics, with `horizon` standing in for Steps when 90 % was not reached.
    pub fn summary(&self, horizon: u32) -> EpisodeMetrics {
        EpisodeMetrics {
            steps: self.steps_to_target.unwrap_or(horizon),
            coverage: self.coverage(),
            mutual_overlap: self.overlap_at_target.unwrap_or_else(|| self.mutual_overlap()),
            reached_target: self.steps_to_target.is_some(),
        }
    }
}

/// Mean and 95 % confidence half-width (normal approximation, 1.96·s/√n) of a sample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct MeanCi {
    /// Sample mean.
    pub mean: f64,
    /// Half-width of the 95 % confidence interval; 0 for fewer than two values.
    pub ci95: f64,
}

impl MeanCi {
    /// Summarises `values`; the mean of an empty slice is NaN.
    pub fn of(values: &[f64]) -> Self {
        let n = values.len() as f64;
        let mean = values.iter().sum::<f64>() / n;
        if values.len() < 2 {
            return Self { mean, ci95: 0.0 };
        }
        let var = values.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / (n - 1.0);
        Self {
            mean,
            ci95: 1.96 * (var / n).sqrt(),
        }
    }
}
