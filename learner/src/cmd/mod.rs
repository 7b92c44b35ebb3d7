//! One module per `mantm` subcommand: its clap arguments and its `run`.

pub mod bench;
pub mod plans;
pub mod render;
pub mod report;
