//! One module per `mantm` subcommand: its clap arguments and its `run`.

pub mod bench;
pub mod eval;
pub mod export;
pub mod fmm;
pub mod plans;
pub mod render;
pub mod report;
