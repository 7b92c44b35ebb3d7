//! `mantm health`: asks a learner's gRPC health service whether it is serving; exit status 0
//! when it is. Container health checks (compose, Docker) use it, since the image carries no
//! separate gRPC probe.

use std::time::Duration;
use tonic_health::pb::health_check_response::ServingStatus;

/// Arguments of `mantm health`.
#[derive(Debug, clap::Args)]
pub struct HealthArgs {
    /// Learner URL.
    #[arg(long, env = "MANTM_TARGET", default_value = "http://127.0.0.1:50051")]
    target: String,
    /// Service to ask about (empty: the whole server).
    #[arg(long, default_value = "")]
    service: String,
    /// Give up after this many seconds.
    #[arg(long, default_value_t = 5.0)]
    timeout_s: f64,
}

/// Checks health once.
pub fn run(args: HealthArgs) -> anyhow::Result<()> {
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build()?;
    let status = runtime.block_on(async {
        let ask = async {
            let channel = tonic::transport::Endpoint::from_shared(args.target.clone())?.connect().await?;
            let mut client = tonic_health::pb::health_client::HealthClient::new(channel);
            let r = client.check(tonic_health::pb::HealthCheckRequest { service: args.service.clone() }).await?;
            anyhow::Ok(r.into_inner().status)
        };
        tokio::time::timeout(Duration::from_secs_f64(args.timeout_s), ask).await.map_err(|_| anyhow::anyhow!("no answer from {} in {} s", args.target, args.timeout_s))?
    })?;
    let name = ServingStatus::try_from(status).map_or("UNKNOWN", |s| s.as_str_name());
    println!("{name}");
    anyhow::ensure!(status == ServingStatus::Serving as i32, "{} is {name}", args.target);
    Ok(())
}
