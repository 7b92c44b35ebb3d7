//! `mantm-learner`: the learner and the user CLI `mantm`, as a library so that its parts are
//! unit-tested and the binary stays a thin dispatcher.
//!
//! Layers, each module importing only from those before it (checked by
//! `tests/tests/module_layers.rs`): `chart`, `clock`, `event_log`, `greedy` → `mappo` → `runlog` → `training` →
//! `serve` → `cmd`.
//!
//! | module | holds |
//! |---|---|
//! | [`chart`] | PNG charts: the canvas and grids of line panels |
//! | [`clock`] | wall-clock time since the Unix epoch |
//! | [`event_log`] | a run's TensorBoard event file |
//! | [`greedy`] | the fixed greedy evaluation set of a training run |
//! | [`mappo`] | MAPPO: config, losses, the trainer, checkpoints, behaviour cloning and DAgger |
//! | [`runlog`] | a run's folder: config, CSV rows, weights, curves and report |
//! | [`training`] | the one training loop over a rollout source (local rollouts, or the ingest queue) |
//! | [`serve`] | the learner server: ingest, weights, evaluation, telemetry, the training thread |
//! | [`cmd`] | one module per `mantm` subcommand |

pub mod chart;
pub mod clock;
pub mod cmd;
pub mod event_log;
pub mod greedy;
pub mod mappo;
pub mod runlog;
pub mod serve;
pub mod training;
