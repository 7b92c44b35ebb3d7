//! `mantm`: the user CLI and the learner server. Subcommands: `train` (a learner and actor
//! processes, or `--local`), `serve` (the learner server), `health`, `loadtest`, `eval`, `report`, `render`,
//! `plans`, `fmm`, `export`, `bench`.

use clap::{Parser, Subcommand};
use mantm_learner::{cmd, serve};

/// Multi-agent exploration with topological maps (MANTM), on a laptop-class machine.
#[derive(Debug, Parser)]
#[command(name = "mantm", version, about)]
struct Cli {
    /// Log filter, e.g. `info`, `debug`, `mantm=trace` (overrides RUST_LOG).
    #[arg(long, global = true, env = "MANTM_LOG", default_value = "info")]
    log: String,
    /// Emit logs as JSON lines.
    #[arg(long, global = true, env = "MANTM_LOG_JSON")]
    log_json: bool,
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Run every policy on the bundled plans (or `--maps`) and write a report with pictures.
    Report(cmd::report::ReportArgs),
    /// Evaluate planners on the same seeded episodes: the paper's table, JSON and a chart.
    Eval(cmd::eval::EvalArgs),
    /// Run one seeded episode and write a PNG of maps, trajectories and coverage.
    Render(cmd::render::RenderArgs),
    /// List floor plans (bundled, or from files and folders) with their sizes.
    Plans(cmd::plans::PlansArgs),
    /// Solve one Fast Marching distance field on a PGM map and write it as `.npy`.
    Fmm(cmd::fmm::FmmArgs),
    /// Write a plan as a ROS map_server map (`.yaml` + `.pgm`).
    Export(cmd::export::ExportArgs),
    /// Train the HTP with MAPPO (`--local`: in this process) and write a run report.
    Train(cmd::train_args::TrainArgs),
    /// Run the learner server: trajectory ingest, MAPPO updates, weights, evaluations, metrics.
    Serve(serve::ServeArgs),
    /// Ask a learner's gRPC health service whether it serves (exit status 0 if so).
    Health(cmd::health::HealthArgs),
    /// Load-test a running learner: simulated actors, evaluation clients, weight watchers.
    Loadtest(cmd::loadtest::LoadtestArgs),
    /// Measure speed on this machine: simulator, HTP network (optionally against PyTorch), mapper.
    Bench(cmd::bench::BenchArgs),
}

fn init_tracing(filter: &str, json: bool) {
    let filter = tracing_subscriber::EnvFilter::try_new(filter).unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let builder = tracing_subscriber::fmt().with_env_filter(filter).with_writer(std::io::stderr).with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()));
    if json {
        builder.json().init();
    } else {
        builder.init();
    }
}

fn main() -> anyhow::Result<()> {
    let cli = Cli::parse();
    init_tracing(&cli.log, cli.log_json);
    match cli.command {
        Command::Report(args) => cmd::report::run(args),
        Command::Eval(args) => cmd::eval::run(args),
        Command::Render(args) => cmd::render::run(args),
        Command::Plans(args) => cmd::plans::run(args),
        Command::Bench(args) => cmd::bench::run(args),
        Command::Train(args) => cmd::train::run(args),
        Command::Serve(args) => serve::run(args),
        Command::Health(args) => cmd::health::run(args),
        Command::Loadtest(args) => cmd::loadtest::run(args),
        Command::Fmm(args) => cmd::fmm::run(args),
        Command::Export(args) => cmd::export::run(args),
    }
}
