//! `mantm-actor`: steps exploration episodes on K parallel envs (rayon). With `--learner URL`
//! it trains: registers with the learner, follows its weights, streams every finished HTP
//! episode as a trajectory chunk, and reconnects with backoff when the learner goes away.
//! Without `--learner` it runs a fixed number of episodes of a named policy and prints their
//! metrics as JSON (a dry run of the env loop).

use clap::Parser;
use mantm_actor::args::Args;
use mantm_actor::{local, remote};

fn main() -> anyhow::Result<()> {
    let args = Args::parse();
    let filter = tracing_subscriber::EnvFilter::try_new(&args.log).unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()));
    if args.log_json {
        builder.json().init();
    } else {
        builder.init();
    }
    anyhow::ensure!(args.envs >= 1, "--envs must be at least 1");
    anyhow::ensure!(!args.agents.is_empty() && args.agents.iter().all(|&n| (1..=8).contains(&n)), "--agents takes counts in 1..=8");
    match &args.learner {
        Some(url) => remote::run(&args, url),
        None => local::run(&args),
    }
}
