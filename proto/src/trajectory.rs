//! Trajectory chunks: a finished [`Rollout`] as a `v1::TrajectoryChunk` and back. Decoding checks
//! everything the trainer relies on (shapes, finite numbers, action ranges, each agent's samples
//! in time order on decisions where it acted), so an accepted chunk can never fail an update.

use crate::{ConversionError, EpisodeRecord, v1};
use mantm_htp::observation::{GLOBAL_FEATURES, NODE_FEATURES, NodeFeatures};
use mantm_htp::{Decision, HtpObservation};
use mantm_htp::rl::reward::{RewardConfig, RewardTerms};
use mantm_htp::rl::rollout::{Rollout, RolloutError, Sample};

pub use mantm_htp::rl::rollout::MAX_DECISIONS;

/// Where a chunk comes from: identity, ordering and the acting policy.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ChunkHeader {
    /// Actor name.
    pub actor_id: String,
    /// Session the learner gave at registration.
    pub session: u64,
    /// Per-actor sequence number.
    pub sequence: u64,
    /// Policy version that acted.
    pub policy_version: u64,
    /// Learner incarnation that published that version.
    pub policy_incarnation: u64,
}

/// Node sets of an observation in wire order.
fn node_sets(o: &HtpObservation) -> [&Vec<NodeFeatures>; 6] {
    [&o.agents, &o.main, &o.ghosts, &o.agent_history, &o.main_history, &o.ghost_history]
}

impl From<&HtpObservation> for v1::Observation {
    fn from(o: &HtpObservation) -> Self {
        let sets = node_sets(o);
        Self {
            agents: o.agents.len() as u32,
            main: o.main.len() as u32,
            ghosts: o.ghosts.len() as u32,
            agent_history: o.agent_history.len() as u32,
            main_history: o.main_history.len() as u32,
            ghost_history: o.ghost_history.len() as u32,
            nodes: sets.iter().flat_map(|s| s.iter().flatten().copied()).collect(),
            ghost_parent: o.ghost_parent.clone(),
            agent_main_distance: o.agent_main_distance.clone(),
            agent_ghost_distance: o.agent_ghost_distance.clone(),
            globals: o.globals.to_vec(),
            maps: o.maps.clone(),
        }
    }
}

fn err(message: &'static str, field: &'static str, reason: impl Into<String>) -> ConversionError {
    ConversionError { message, field, reason: reason.into() }
}

impl TryFrom<&v1::Observation> for HtpObservation {
    type Error = ConversionError;

    fn try_from(o: &v1::Observation) -> Result<Self, Self::Error> {
        let counts = [o.agents, o.main, o.ghosts, o.agent_history, o.main_history, o.ghost_history].map(|c| c as usize);
        let nodes: usize = counts.iter().try_fold(0usize, |acc, &c| acc.checked_add(c)).ok_or_else(|| err("Observation", "nodes", "node counts overflow"))?;
        if Some(o.nodes.len()) != nodes.checked_mul(NODE_FEATURES) {
            return Err(err("Observation", "nodes", format!("{} numbers for {nodes} nodes of {NODE_FEATURES} features", o.nodes.len())));
        }
        let globals: [f32; GLOBAL_FEATURES] = o
            .globals
            .as_slice()
            .try_into()
            .map_err(|_| err("Observation", "globals", format!("{} numbers, expected {GLOBAL_FEATURES}", o.globals.len())))?;
        let mut rows = o.nodes.chunks_exact(NODE_FEATURES).map(|c| {
            let mut f = [0.0f32; NODE_FEATURES];
            f.copy_from_slice(c);
            f
        });
        let mut take = |n: usize| -> Vec<NodeFeatures> { rows.by_ref().take(n).collect() };
        let obs = HtpObservation {
            agents: take(counts[0]),
            main: take(counts[1]),
            ghosts: take(counts[2]),
            agent_history: take(counts[3]),
            main_history: take(counts[4]),
            ghost_history: take(counts[5]),
            ghost_parent: o.ghost_parent.clone(),
            agent_main_distance: o.agent_main_distance.clone(),
            agent_ghost_distance: o.agent_ghost_distance.clone(),
            globals,
            maps: o.maps.clone(),
        };
        obs.validate().map_err(|e| err("Observation", "shape", e.to_string()))?;
        Ok(obs)
    }
}

impl From<&Decision> for v1::Decision {
    fn from(d: &Decision) -> Self {
        Self {
            step: d.step,
            observation: Some((&d.observation).into()),
            acting: d.acting.clone(),
            actions: d.actions.clone(),
            log_probs: d.log_probs.clone(),
            regions: d.regions.clone(),
        }
    }
}

impl TryFrom<&v1::Decision> for Decision {
    type Error = ConversionError;

    fn try_from(d: &v1::Decision) -> Result<Self, Self::Error> {
        let observation = HtpObservation::try_from(d.observation.as_ref().ok_or_else(|| err("Decision", "observation", "missing"))?)?;
        // Checked with the rest of its rollout, in `Rollout::try_new`.
        Ok(Decision { step: d.step, observation, acting: d.acting.clone(), actions: d.actions.clone(), log_probs: d.log_probs.clone(), regions: d.regions.clone() })
    }
}

impl From<&RewardConfig> for v1::RewardConfig {
    fn from(c: &RewardConfig) -> Self {
        let RewardConfig { coverage_per_m2, individual_weight, bonus_90, bonus_95, time_below_90, time_below_95, time_below_97, goal_proximity, overlap_per_m2 } = *c;
        Self { coverage_per_m2, individual_weight, bonus_90, bonus_95, time_below_90, time_below_95, time_below_97, goal_proximity, overlap_per_m2 }
    }
}

impl TryFrom<&v1::RewardConfig> for RewardConfig {
    type Error = ConversionError;

    fn try_from(c: &v1::RewardConfig) -> Result<Self, Self::Error> {
        let v1::RewardConfig { coverage_per_m2, individual_weight, bonus_90, bonus_95, time_below_90, time_below_95, time_below_97, goal_proximity, overlap_per_m2 } = *c;
        let config = RewardConfig { coverage_per_m2, individual_weight, bonus_90, bonus_95, time_below_90, time_below_95, time_below_97, goal_proximity, overlap_per_m2 };
        config.validate(MAX_REWARD).map_err(|(field, reason)| err("RewardConfig", field, reason))?;
        Ok(config)
    }
}

impl From<&RewardTerms> for v1::RewardTerms {
    fn from(t: &RewardTerms) -> Self {
        Self { individual: t.individual, team: t.team, bonus: t.bonus, time: t.time, proximity: t.proximity, overlap: t.overlap }
    }
}

impl TryFrom<&v1::RewardTerms> for RewardTerms {
    type Error = ConversionError;

    fn try_from(t: &v1::RewardTerms) -> Result<Self, Self::Error> {
        let terms = RewardTerms { individual: t.individual, team: t.team, bonus: t.bonus, time: t.time, proximity: t.proximity, overlap: t.overlap };
        if let Some((field, v)) = terms.out_of_bounds(MAX_REWARD) {
            return Err(err("RewardTerms", field, format!("{v} is not a finite reward of at most {MAX_REWARD} in size")));
        }
        Ok(terms)
    }
}

/// Largest size of one reward term between two decisions (the official terms stay far below).
pub const MAX_REWARD: f64 = 1.0e4;

/// The chunk of one finished episode.
pub fn chunk_from_rollout(rollout: &Rollout, header: &ChunkHeader, map: &str, seed: u64) -> v1::TrajectoryChunk {
    v1::TrajectoryChunk {
        actor_id: header.actor_id.clone(),
        session: header.session,
        sequence: header.sequence,
        policy_version: header.policy_version,
        policy_incarnation: header.policy_incarnation,
        decisions: rollout.decisions().iter().map(Into::into).collect(),
        samples: rollout
            .samples()
            .iter()
            .map(|s| v1::Sample {
                decision: s.decision as u32,
                agent: s.agent as u32,
                action: s.action,
                log_prob: s.log_prob,
                terms: Some((&s.terms).into()),
                done: s.done,
            })
            .collect(),
        metrics: Some((&EpisodeRecord { map: map.to_string(), seed, metrics: rollout.metrics() }).into()),
        env_steps: rollout.env_steps(),
        tail: rollout.tail().map(Into::into),
    }
}

/// Longest actor id the learner takes, bytes (in `Register` and in every chunk).
pub const MAX_ACTOR_ID_BYTES: usize = 128;

/// A chunk's header and the episode it carries, after every check: the wire conversions here
/// (identity, reward terms' bounds, metrics), then [`Rollout::try_new`]'s.
pub fn rollout_from_chunk(chunk: &v1::TrajectoryChunk) -> Result<(ChunkHeader, EpisodeRecord, Rollout), ConversionError> {
    const M: &str = "TrajectoryChunk";
    if chunk.actor_id.is_empty() || chunk.actor_id.len() > MAX_ACTOR_ID_BYTES {
        return Err(err(M, "actor_id", format!("must be 1 to {MAX_ACTOR_ID_BYTES} bytes")));
    }
    if chunk.decisions.is_empty() || chunk.decisions.len() > MAX_DECISIONS {
        return Err(err(M, "decisions", format!("{} decisions (1..={MAX_DECISIONS} allowed)", chunk.decisions.len())));
    }
    let decisions: Vec<Decision> = chunk.decisions.iter().map(Decision::try_from).collect::<Result<_, _>>()?;
    let samples = chunk
        .samples
        .iter()
        .enumerate()
        .map(|(i, s)| {
            let terms = RewardTerms::try_from(s.terms.as_ref().ok_or_else(|| err("Sample", "terms", format!("sample {i}: missing")))?)?;
            Ok(Sample { decision: s.decision as usize, agent: s.agent as usize, action: s.action, log_prob: s.log_prob, terms, done: s.done })
        })
        .collect::<Result<Vec<_>, ConversionError>>()?;
    let record = EpisodeRecord::try_from(chunk.metrics.as_ref().ok_or_else(|| err(M, "metrics", "missing"))?)?;
    let header = ChunkHeader {
        actor_id: chunk.actor_id.clone(),
        session: chunk.session,
        sequence: chunk.sequence,
        policy_version: chunk.policy_version,
        policy_incarnation: chunk.policy_incarnation,
    };
    let rollout = Rollout::try_new(decisions, samples, record.metrics, chunk.env_steps).map_err(rollout_error)?;
    let rollout = match &chunk.tail {
        Some(tail) => {
            let tail = HtpObservation::try_from(tail).map_err(|e| err(M, "tail", e.to_string()))?;
            rollout.with_tail(tail).map_err(rollout_error)?
        }
        None => rollout,
    };
    Ok((header, record, rollout))
}

/// A rollout's fault as a conversion error of the message that carried it.
fn rollout_error(e: RolloutError) -> ConversionError {
    let message = match e.item {
        "Rollout" => "TrajectoryChunk",
        other => other,
    };
    ConversionError { message, field: e.field, reason: e.reason }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mantm_htp::observation::{MAP_VALUES, SyntheticSizes};
    use mantm_common::metrics::EpisodeMetrics;
    use prost::Message;

    fn rollout() -> Rollout {
        let sizes = SyntheticSizes { agents: 2, main: 4, ghosts_per_main: 3, history_steps: 2 };
        let decisions: Vec<Decision> = (0..3)
            .map(|k| Decision {
                step: k * 15,
                // ANS-Merge's map images on one decision, so they cross the wire too.
                observation: HtpObservation {
                    maps: if k == 0 { (0..2 * MAP_VALUES).map(|i| (i % 251) as u8).collect() } else { Vec::new() },
                    ..HtpObservation::synthetic(sizes, u64::from(k))
                },
                acting: vec![true, k != 1],
                actions: vec![k, 2 * k],
                // A team draw in distinct regions on the last decision: ghosts 0–2 are region 1,
                // 3–5 region 2 and the rest closed; one joint log-probability.
                log_probs: if k == 2 { vec![-1.75, -1.75] } else { vec![-1.5, -0.25] },
                regions: if k == 2 { (0..12).map(|g| [1, 2, 0, 0][g / 3]).collect() } else { Vec::new() },
            })
            .collect();
        let mut samples = Vec::new();
        for agent in 0..2 {
            for (i, d) in decisions.iter().enumerate().filter(|(_, d)| d.acting[agent]) {
                let terms = RewardTerms { individual: 0.1 * i as f64, team: 0.2, bonus: 0.0, time: -0.01, proximity: 0.0, overlap: 0.0 };
                samples.push(Sample { decision: i, agent, action: d.actions[agent], log_prob: d.log_probs[agent], terms, done: i == 2 });
            }
        }
        let metrics = EpisodeMetrics { steps: 40, coverage: 0.5, mutual_overlap: 0.1, reached_target: false };
        let tail = HtpObservation::synthetic(sizes, 9);
        Rollout::try_new(decisions, samples, metrics, 40).and_then(|r| r.with_tail(tail)).expect("a valid rollout")
    }

    fn header() -> ChunkHeader {
        ChunkHeader { actor_id: "a-1".into(), session: 7, sequence: 3, policy_version: 2, policy_incarnation: 11 }
    }

    #[test]
    fn a_rollout_round_trips_through_bytes() {
        let r = rollout();
        let wire = chunk_from_rollout(&r, &header(), "06bc4317", 5);
        let decoded = v1::TrajectoryChunk::decode(wire.encode_to_vec().as_slice()).expect("decode");
        let (h, record, back) = rollout_from_chunk(&decoded).expect("valid");
        assert_eq!(h, header());
        assert_eq!((record.map.as_str(), record.seed), ("06bc4317", 5));
        assert_eq!(back.decisions(), r.decisions());
        assert_eq!(back.decisions()[0].observation.maps.len(), 2 * MAP_VALUES);
        assert_eq!(back.samples(), r.samples());
        assert_eq!(back.env_steps(), 40);
        assert_eq!(back.tail(), r.tail(), "the tail observation too");
        assert!(back.tail().is_some());
    }

    #[test]
    fn the_reward_config_round_trips_and_bad_settings_are_refused() {
        let config = RewardConfig { goal_proximity: 0.25, overlap_per_m2: 0.02, ..RewardConfig::default() };
        let wire = v1::RewardConfig::from(&config);
        assert_eq!(RewardConfig::try_from(&wire).expect("valid"), config);
        let e = RewardConfig::try_from(&v1::RewardConfig { bonus_95: f64::NAN, ..wire }).expect_err("NaN");
        assert_eq!(e.field, "bonus_95");
        let e = RewardConfig::try_from(&v1::RewardConfig { individual_weight: 1.5, ..wire }).expect_err("weight");
        assert_eq!(e.field, "individual_weight");
    }

    #[test]
    fn every_kind_of_damage_is_refused_with_its_field() {
        let good = chunk_from_rollout(&rollout(), &header(), "m", 0);
        type Damage = (&'static str, fn(&mut v1::TrajectoryChunk));
        let cases: [Damage; 16] = [
            ("regions", |c| c.decisions[2].regions.truncate(5)),
            ("regions", |c| c.decisions[2].regions[4] = 1),
            ("regions", |c| c.decisions[2].regions[7] = 5),
            ("log_probs", |c| c.decisions[2].log_probs[1] = -1.0),
            ("shape", |c| c.decisions[0].observation.as_mut().expect("obs").maps.truncate(100)),
            ("done", |c| c.samples[0].done = true),
            ("tail", |c| c.tail.as_mut().expect("tail").agents = 3),
            ("shape", |c| c.decisions[0].observation.as_mut().expect("obs").nodes[3] = f32::NAN),
            ("nodes", |c| c.decisions[1].observation.as_mut().expect("obs").nodes.truncate(3)),
            ("actions", |c| c.decisions[0].actions[0] = 999),
            ("log_probs", |c| c.decisions[0].log_probs[1] = 0.5),
            ("agent", |c| c.samples[0].agent = 5),
            ("decision", |c| c.samples.swap(0, 1)),
            ("team", |c| c.samples[0].terms.as_mut().expect("terms").team = f64::INFINITY),
            ("decisions", |c| c.decisions.clear()),
            ("coverage", |c| c.metrics.as_mut().expect("metrics").coverage = 2.0),
        ];
        for (field, damage) in cases {
            let mut chunk = good.clone();
            damage(&mut chunk);
            let e = rollout_from_chunk(&chunk).expect_err(field);
            assert_eq!(e.field, field, "{e}");
        }
    }
}

#[cfg(test)]
mod properties {
    use super::*;
    use mantm_htp::observation::SyntheticSizes;
    use prost::Message;
    use proptest::prelude::*;

    fn good() -> v1::TrajectoryChunk {
        let sizes = SyntheticSizes { agents: 2, main: 3, ghosts_per_main: 2, history_steps: 1 };
        let header = ChunkHeader { actor_id: "p".into(), session: 1, sequence: 0, policy_version: 0, policy_incarnation: 1 };
        chunk_from_rollout(&Rollout::synthetic(sizes, 3, 1).expect("synthetic"), &header, "m", 0)
    }

    /// One edit of a chunk: which field, and the number written there.
    fn edit(chunk: &mut v1::TrajectoryChunk, field: u8, index: usize, value: f64) {
        let n = chunk.decisions.len();
        let d = &mut chunk.decisions[index % n];
        let o = d.observation.get_or_insert_with(Default::default);
        let samples = chunk.samples.len();
        match field % 12 {
            0 => o.agents = value as u32,
            1 => o.ghosts = value as u32,
            2 => {
                let k = o.nodes.len();
                o.nodes[index % k] = value as f32;
            }
            3 => o.ghost_parent.push(value as u32),
            4 => o.agent_ghost_distance.truncate(index % 4),
            5 => o.globals.push(value as f32),
            6 => d.actions[index % 2] = value as u32,
            7 => d.log_probs[index % 2] = value as f32,
            8 => d.acting.truncate(index % 2),
            9 => chunk.samples[index % samples].decision = value as u32,
            10 => chunk.samples[index % samples].terms.get_or_insert_with(Default::default).bonus = value,
            _ => chunk.env_steps = value as u64,
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig { cases: 256, failure_persistence: None, ..ProptestConfig::default() })]

        #[test]
        fn mutated_chunks_never_panic_and_name_their_reason(
            edits in proptest::collection::vec((any::<u8>(), any::<usize>(), prop_oneof![any::<f64>(), -3.0f64..1e6]), 1..5)
        ) {
            let mut chunk = good();
            for (field, index, value) in edits {
                edit(&mut chunk, field, index, value);
            }
            if let Err(e) = rollout_from_chunk(&chunk) {
                prop_assert!(!e.field.is_empty() && !e.reason.is_empty(), "{e:?}");
            }
        }

        #[test]
        fn random_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..2048)) {
            if let Ok(chunk) = v1::TrajectoryChunk::decode(bytes.as_slice()) {
                if let Err(e) = rollout_from_chunk(&chunk) {
                    prop_assert!(!e.reason.is_empty());
                }
            }
        }
    }
}
