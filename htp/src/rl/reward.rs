//! Rewards of the official MANTM code (reference §5), per agent and env step, each term kept
//! apart so training logs show them separately.
//!
//! `r_i = 0.5 · r_ind,i + 0.5 · (r_team + bonus + time)`, with coverage terms at 0.02 per m² of
//! newly explored explorable area, a one-off bonus at 90 % and 95 % coverage, a time penalty
//! by coverage band, and at each global decision the goal-proximity penalty `1 / (10 d)` per
//! other agent whose goal is `d` cells away. The paper's "overlap penalty" is this
//! goal-proximity penalty in the official code (the overlap term there is never filled); we
//! follow the code, which penalises crowding before it happens rather than after.
//!
//! MAANS's overlap penalty (reference §5, off by default, on in `models/maans*.yaml` as in its
//! train script) is the term the paper names: per other agent, `overlap_per_m2` × the growth of
//! the area both have seen, × 0.4 below 90 % coverage and × 0.2 below 95 % (0 above). It sits
//! in the shared half of the mix, beside the team term.

use mantm_common::grid::{CELL_SIZE_M, Cell};
use mantm_common::sim::StepReport;
use serde::{Deserialize, Serialize};

/// Reward weights, defaults from the official train script.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct RewardConfig {
    /// Reward per m² of newly explored area (team and individual terms).
    pub coverage_per_m2: f64,
    /// Weight of the individual term (the team part gets one minus it).
    pub individual_weight: f64,
    /// Bonus × coverage on first reaching 90 %.
    pub bonus_90: f64,
    /// Bonus × coverage on first reaching 95 %.
    pub bonus_95: f64,
    /// Time penalty per step below 90 % coverage.
    pub time_below_90: f64,
    /// Time penalty per step in [90 %, 95 %).
    pub time_below_95: f64,
    /// Time penalty per step in [95 %, 97 %).
    pub time_below_97: f64,
    /// Goal-proximity penalty numerator: `scale / d_cells` per other agent's goal.
    pub goal_proximity: f64,
    /// MAANS's overlap penalty per m² by which an agent's shared area with each teammate grows
    /// (0: off, as in the MANTM code; MAANS 0.02), weighted by coverage band
    /// ([`OVERLAP_BAND_WEIGHTS`]).
    pub overlap_per_m2: f64,
}

/// MAANS's weights of the overlap penalty below 90 % and below 95 % coverage (0 above).
pub const OVERLAP_BAND_WEIGHTS: [f64; 2] = [0.4, 0.2];

impl RewardConfig {
    /// Checks that every setting is a finite number of at most `max` in size and the
    /// individual weight a share in [0, 1]; the field at fault and why otherwise.
    pub fn validate(&self, max: f64) -> Result<(), (&'static str, String)> {
        let settings = [
            ("coverage_per_m2", self.coverage_per_m2),
            ("individual_weight", self.individual_weight),
            ("bonus_90", self.bonus_90),
            ("bonus_95", self.bonus_95),
            ("time_below_90", self.time_below_90),
            ("time_below_95", self.time_below_95),
            ("time_below_97", self.time_below_97),
            ("goal_proximity", self.goal_proximity),
            ("overlap_per_m2", self.overlap_per_m2),
        ];
        if let Some((field, v)) = settings.into_iter().find(|(_, v)| !v.is_finite() || v.abs() > max) {
            return Err((field, format!("{v} is not a finite setting of at most {max} in size")));
        }
        if !(0.0..=1.0).contains(&self.individual_weight) {
            return Err(("individual_weight", format!("{} is not in [0, 1]", self.individual_weight)));
        }
        Ok(())
    }
}

impl Default for RewardConfig {
    fn default() -> Self {
        Self {
            coverage_per_m2: 0.02,
            individual_weight: 0.5,
            bonus_90: 0.5,
            bonus_95: 1.0,
            time_below_90: 0.002,
            time_below_95: 0.001,
            time_below_97: 0.0002,
            goal_proximity: 0.1,
            overlap_per_m2: 0.0,
        }
    }
}

/// Reward terms of one agent, already weighted; `total` is their sum.
#[derive(Debug, Clone, Copy, Default, PartialEq, Serialize, Deserialize)]
pub struct RewardTerms {
    /// Individual coverage gain.
    pub individual: f64,
    /// Team coverage gain.
    pub team: f64,
    /// 90 % / 95 % bonuses.
    pub bonus: f64,
    /// Time penalty (negative).
    pub time: f64,
    /// Goal-proximity penalty (negative).
    pub proximity: f64,
    /// MAANS's overlap penalty (negative; 0 unless configured).
    #[serde(default)]
    pub overlap: f64,
}

impl RewardTerms {
    /// The first term that is not a finite number of at most `max` in size, with its value, if
    /// any (`f64::INFINITY` checks finiteness alone).
    pub fn out_of_bounds(&self, max: f64) -> Option<(&'static str, f64)> {
        [("individual", self.individual), ("team", self.team), ("bonus", self.bonus), ("time", self.time), ("proximity", self.proximity), ("overlap", self.overlap)]
            .into_iter()
            .find(|(_, v)| !v.is_finite() || v.abs() > max)
    }

    /// The reward.
    pub fn total(&self) -> f64 {
        self.individual + self.team + self.bonus + self.time + self.proximity + self.overlap
    }

    /// Adds another set of terms.
    pub fn add(&mut self, o: &RewardTerms) {
        self.individual += o.individual;
        self.team += o.team;
        self.bonus += o.bonus;
        self.time += o.time;
        self.proximity += o.proximity;
        self.overlap += o.overlap;
    }

    /// Every term divided by `k` (a sum of terms into their mean).
    pub fn divided_by(&self, k: f64) -> Self {
        Self {
            individual: self.individual / k,
            team: self.team / k,
            bonus: self.bonus / k,
            time: self.time / k,
            proximity: self.proximity / k,
            overlap: self.overlap / k,
        }
    }
}

/// Turns env steps into rewards; remembers which bonuses were paid.
#[derive(Debug, Clone, Default)]
pub struct RewardShaper {
    config: RewardConfig,
    paid_90: bool,
    paid_95: bool,
}

impl RewardShaper {
    /// A shaper for one episode.
    pub fn new(config: RewardConfig) -> Self {
        Self { config, paid_90: false, paid_95: false }
    }

    /// Per-agent terms for one env step: `report.new_team_cells[i]` explorable cells the team
    /// first saw thanks to agent `i`, `report.new_shared_cells[i]` the growth of its shared
    /// area, `report.coverage` after the step.
    pub fn step(&mut self, report: &StepReport) -> Vec<RewardTerms> {
        let (new_cells, coverage) = (&report.new_team_cells, report.coverage);
        let c = &self.config;
        let cell_m2 = CELL_SIZE_M * CELL_SIZE_M;
        let team_cells: u32 = new_cells.iter().sum();
        let mut bonus = 0.0;
        if !self.paid_95 && coverage >= 0.95 {
            bonus += c.bonus_95 * coverage;
            self.paid_95 = true;
            self.paid_90 = true;
        } else if !self.paid_90 && coverage >= 0.90 {
            bonus += c.bonus_90 * coverage;
            self.paid_90 = true;
        }
        let time = if coverage < 0.90 {
            -c.time_below_90
        } else if coverage < 0.95 {
            -c.time_below_95
        } else if coverage < 0.97 {
            -c.time_below_97
        } else {
            0.0
        };
        let overlap_band = match coverage {
            x if x < 0.90 => OVERLAP_BAND_WEIGHTS[0],
            x if x < 0.95 => OVERLAP_BAND_WEIGHTS[1],
            _ => 0.0,
        };
        let shared = 1.0 - c.individual_weight;
        new_cells
            .iter()
            .enumerate()
            .map(|(i, &n)| RewardTerms {
                individual: c.individual_weight * c.coverage_per_m2 * f64::from(n) * cell_m2,
                team: shared * c.coverage_per_m2 * f64::from(team_cells) * cell_m2,
                bonus: shared * bonus,
                time: shared * time,
                proximity: 0.0,
                overlap: -shared * overlap_band * c.overlap_per_m2 * f64::from(report.new_shared_cells.get(i).copied().unwrap_or(0)) * cell_m2,
            })
            .collect()
    }

    /// Goal-proximity penalty per agent for goals chosen together (while coverage < 90 %).
    pub fn proximity(&self, goals: &[Cell], coverage: f64) -> Vec<f64> {
        if coverage >= 0.90 {
            return vec![0.0; goals.len()];
        }
        goals
            .iter()
            .enumerate()
            .map(|(a, ga)| {
                -goals
                    .iter()
                    .enumerate()
                    .filter(|(b, _)| *b != a)
                    .map(|(_, gb)| ga.distance_cells(*gb))
                    .filter(|&d| d > 0.0)
                    .map(|d| self.config.goal_proximity / d)
                    .sum::<f64>()
            })
            .collect()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An env step's report with these per-agent cells and coverage.
    fn report(new_team_cells: &[u32], new_shared_cells: &[u32], coverage: f64) -> StepReport {
        StepReport { step: 1, coverage, new_team_cells: new_team_cells.to_vec(), new_shared_cells: new_shared_cells.to_vec(), truncated: false }
    }

    impl RewardShaper {
        fn step_cells(&mut self, new_cells: &[u32], coverage: f64) -> Vec<RewardTerms> {
            self.step(&report(new_cells, &[0, 0], coverage))
        }
    }

    #[test]
    fn coverage_terms_bonuses_and_time_follow_the_official_rules() {
        let mut s = RewardShaper::new(RewardConfig::default());
        // 400 cells = 1 m²: individual 0.5·0.02·1, team 0.5·0.02·(1 + 0.25 m²).
        let r = s.step_cells(&[400, 100], 0.5);
        assert!((r[0].individual - 0.01).abs() < 1e-12);
        assert!((r[1].individual - 0.0025).abs() < 1e-12);
        assert!((r[0].team - 0.0125).abs() < 1e-12 && r[0].team == r[1].team);
        assert!((r[0].time + 0.001).abs() < 1e-12, "half of −0.002");
        let r = s.step_cells(&[0, 0], 0.91);
        assert!((r[0].bonus - 0.5 * 0.5 * 0.91).abs() < 1e-12);
        assert!(s.step_cells(&[0, 0], 0.92)[0].bonus == 0.0, "paid once");
        let r = s.step_cells(&[0, 0], 0.96);
        assert!((r[0].bonus - 0.5 * 0.96).abs() < 1e-12);
        assert!((r[0].time + 0.0001).abs() < 1e-12);
        assert_eq!(s.step_cells(&[0, 0], 0.99)[0].time, 0.0);
    }

    #[test]
    fn goal_proximity_penalises_near_goals_only_before_90_percent() {
        let s = RewardShaper::new(RewardConfig::default());
        let goals = [Cell::new(0, 0), Cell::new(0, 10), Cell::new(0, 0)];
        let p = s.proximity(&goals, 0.5);
        assert!((p[0] + 0.01).abs() < 1e-12, "d = 10 → 0.1/10, and d = 0 is skipped: {p:?}");
        assert!((p[1] + 0.02).abs() < 1e-12);
        assert_eq!(s.proximity(&goals, 0.95), vec![0.0; 3]);
    }

    #[test]
    fn the_overlap_penalty_is_off_by_default_and_follows_maans_bands_when_on() {
        let shared = [400, 0];
        let mut off = RewardShaper::new(RewardConfig::default());
        assert_eq!(off.step(&report(&[0, 0], &shared, 0.5))[0].overlap, 0.0);
        let mut on = RewardShaper::new(RewardConfig { overlap_per_m2: 0.02, ..RewardConfig::default() });
        // 400 cells = 1 m² shared growth: half (the shared share) of 0.02 × 0.4 below 90 %.
        let r = on.step(&report(&[0, 0], &shared, 0.5));
        assert!((r[0].overlap + 0.5 * 0.02 * 0.4).abs() < 1e-12, "{r:?}");
        assert_eq!(r[1].overlap, 0.0, "an agent whose shared area did not grow");
        assert!((r[0].total() - r[0].time - r[0].overlap).abs() < 1e-12, "the total holds the term");
        let r = on.step(&report(&[0, 0], &shared, 0.92));
        assert!((r[0].overlap + 0.5 * 0.02 * 0.2).abs() < 1e-12, "× 0.2 in [90 %, 95 %)");
        assert_eq!(on.step(&report(&[0, 0], &shared, 0.96))[0].overlap, 0.0, "none above 95 %");
    }
}
