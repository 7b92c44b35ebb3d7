//! `mantm-actor`: steps exploration episodes on K parallel envs (rayon). With `--learner URL`
//! it trains: registers with the learner, follows its weights, streams every finished HTP
//! episode as a trajectory chunk, and reconnects with backoff when the learner goes away.
//! Without `--learner` it runs a fixed number of episodes of a named policy and prints their
//! metrics as JSON (a dry run of the env loop).

mod link;
mod local;
mod remote;
mod weights;

use clap::Parser;

/// Runs exploration episodes in parallel: for a learner (`--learner`) or locally.
#[derive(Debug, Parser)]
#[command(name = "mantm-actor", version, about)]
pub struct Args {
    /// Learner URL (`http://host:port`, or `https://` with `--tls-ca`); without it, run locally.
    #[arg(long, env = "MANTM_LEARNER")]
    pub learner: Option<String>,
    /// Bearer token the learner requires.
    #[arg(long, env = "MANTM_AUTH_TOKEN", hide_env_values = true)]
    pub auth_token: Option<String>,
    /// CA certificate (PEM) that signed the learner's TLS certificate.
    #[arg(long, env = "MANTM_TLS_CA")]
    pub tls_ca: Option<std::path::PathBuf>,
    /// Actor name, unique per process (default: `<hostname>-<pid>`).
    #[arg(long, env = "MANTM_ACTOR_ID")]
    pub actor_id: Option<String>,
    /// Plans: files, folders, bundled ids, `bundled` or `proc:<seed>` (default: all bundled).
    #[arg(long = "maps", num_args = 1.., env = "MANTM_MAPS", value_delimiter = ',')]
    pub maps: Vec<String>,
    /// Parallel envs (rayon worker threads).
    #[arg(long, default_value_t = 2, env = "MANTM_ENVS")]
    pub envs: usize,
    /// Local mode: episodes to run in total; plans are used round-robin.
    #[arg(long, default_value_t = 4)]
    pub episodes: u64,
    /// Agents per episode (1..=8); with a learner, a list cycled per batch (e.g. `2,3,4`).
    #[arg(long, value_delimiter = ',', default_values_t = [3usize], env = "MANTM_AGENTS")]
    pub agents: Vec<usize>,
    /// Local mode: the policy (`walker`, `random-actions` or a planner name).
    #[arg(long, default_value = "walker")]
    pub policy: String,
    /// Base seed of episodes (and of reconnect jitter).
    #[arg(long, default_value_t = 0, env = "MANTM_SEED")]
    pub seed: u64,
    /// Env steps per episode (default: 300, or 600 on plans ≥ 200 m²).
    #[arg(long, env = "MANTM_HORIZON")]
    pub horizon: Option<u32>,
    /// How long a decision waits for other envs' decisions to share one forward, milliseconds.
    #[arg(long, default_value_t = 5.0)]
    pub batch_wait_ms: f64,
    /// Longest wait between reconnect attempts, seconds.
    #[arg(long, default_value_t = 10.0)]
    pub max_backoff_s: f64,
    /// Log filter.
    #[arg(long, env = "MANTM_LOG", default_value = "info")]
    pub log: String,
    /// Logs as JSON lines.
    #[arg(long, env = "MANTM_LOG_JSON")]
    pub log_json: bool,
}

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
