//! The flags of `mantm-actor` (each with an environment variable, as a pod spec sets them).

/// Runs exploration episodes in parallel: for a learner (`--learner`) or locally.
#[derive(Debug, clap::Parser)]
#[command(name = "mantm-actor", version, about)]
pub struct Args {
    /// burn backend the HTP runs on in this actor's episodes.
    #[command(flatten)]
    pub device: mantm_htp::device::DeviceArgs,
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
    /// Plans: files, folders, bundled ids, `bundled`, `proc:<seed>` or `proc-office:<seed>` (default: all bundled).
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
    /// Local mode: when agents replan between global steps.
    #[command(flatten)]
    pub replan: mantm_htp::registry::ReplanArgs,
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
