//! The actor's connection to the learner: connect and register, with exponential backoff and
//! seeded jitter between attempts.

use mantm_proto::auth::BearerToken;
use mantm_proto::v1;
use mantm_proto::v1::learner_client::LearnerClient;
use rand::{Rng, SeedableRng};
use std::time::Duration;
use tonic::service::interceptor::InterceptedService;
use tonic::transport::{Certificate, Channel, ClientTlsConfig, Endpoint};

/// A Learner client that sends the auth token.
pub type Client = LearnerClient<InterceptedService<Channel, BearerToken>>;

/// First wait after a failure.
const FIRST_BACKOFF: Duration = Duration::from_millis(200);
/// Largest message the actor accepts (weights arrive in 1 MiB pieces).
const MAX_RECEIVE_BYTES: usize = 16 << 20;

/// Exponential backoff with "equal jitter": the k-th wait is uniform in [d/2, d] for
/// d = min(cap, first · 2^k), drawn from a seeded generator.
#[derive(Debug)]
pub struct Backoff {
    attempt: u32,
    cap: Duration,
    rng: rand_chacha::ChaCha8Rng,
}

impl Backoff {
    /// Backoff up to `cap`, jitter from `seed`.
    pub fn new(cap: Duration, seed: u64) -> Self {
        Self { attempt: 0, cap: cap.max(FIRST_BACKOFF), rng: rand_chacha::ChaCha8Rng::seed_from_u64(seed) }
    }

    /// The next wait.
    pub fn next_delay(&mut self) -> Duration {
        let d = FIRST_BACKOFF.saturating_mul(1u32 << self.attempt.min(16)).min(self.cap);
        self.attempt = self.attempt.saturating_add(1);
        d.mul_f64(self.rng.random_range(0.5..=1.0))
    }

    /// After a success.
    pub fn reset(&mut self) {
        self.attempt = 0;
    }
}

/// Where the learner is and how to talk to it.
#[derive(Debug, Clone)]
pub struct Target {
    /// `http://` or `https://` URL.
    pub url: String,
    /// Bearer token.
    pub token: Option<String>,
    /// CA certificate for `https://`.
    pub tls_ca: Option<Vec<u8>>,
}

/// Why connecting cannot succeed by retrying.
#[derive(Debug, thiserror::Error)]
pub enum LinkError {
    /// The URL or TLS settings are wrong.
    #[error("learner address `{url}`: {reason}")]
    Address {
        /// The URL.
        url: String,
        /// What is wrong.
        reason: String,
    },
    /// The learner refused the token.
    #[error("the learner refused the auth token: {0}")]
    Unauthenticated(String),
}

impl Target {
    fn endpoint(&self) -> Result<Endpoint, LinkError> {
        let bad = |reason: String| LinkError::Address { url: self.url.clone(), reason };
        let mut endpoint = Endpoint::from_shared(self.url.clone())
            .map_err(|e| bad(e.to_string()))?
            .connect_timeout(Duration::from_secs(5))
            .tcp_nodelay(true)
            .http2_keep_alive_interval(Duration::from_secs(10))
            .keep_alive_timeout(Duration::from_secs(10));
        if let Some(ca) = &self.tls_ca {
            endpoint = endpoint.tls_config(ClientTlsConfig::new().ca_certificate(Certificate::from_pem(ca))).map_err(|e| bad(e.to_string()))?;
        }
        Ok(endpoint)
    }

    /// Connects and registers, retrying with `backoff` until it works; fails only on errors
    /// that retrying cannot fix.
    pub async fn connect(&self, request: &v1::RegisterRequest, backoff: &mut Backoff) -> Result<(Client, v1::RegisterResponse), LinkError> {
        let endpoint = self.endpoint()?;
        let token = BearerToken::new(self.token.as_deref()).map_err(|e| LinkError::Address { url: self.url.clone(), reason: e.message().to_string() })?;
        loop {
            let attempt = async {
                let channel = endpoint.connect().await.map_err(|e| tonic::Status::unavailable(e.to_string()))?;
                let mut client = LearnerClient::with_interceptor(channel, token.clone()).max_decoding_message_size(MAX_RECEIVE_BYTES);
                let reg = client.register(request.clone()).await?.into_inner();
                Ok::<_, tonic::Status>((client, reg))
            };
            match attempt.await {
                Ok(ok) => {
                    backoff.reset();
                    return Ok(ok);
                }
                Err(s) if s.code() == tonic::Code::Unauthenticated => return Err(LinkError::Unauthenticated(s.message().to_string())),
                Err(s) => {
                    let wait = backoff.next_delay();
                    tracing::warn!(url = self.url, error = s.message(), retry_in_ms = wait.as_millis() as u64, "learner not reachable");
                    tokio::time::sleep(wait).await;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn backoff_grows_to_its_cap_with_jitter_and_resets() {
        let mut b = Backoff::new(Duration::from_secs(2), 7);
        let waits: Vec<Duration> = (0..8).map(|_| b.next_delay()).collect();
        assert!(waits[0] >= FIRST_BACKOFF / 2 && waits[0] <= FIRST_BACKOFF);
        assert!(waits.iter().all(|w| *w <= Duration::from_secs(2)));
        assert!(waits[7] >= Duration::from_secs(1), "capped waits stay in [cap/2, cap]: {waits:?}");
        b.reset();
        assert!(b.next_delay() <= FIRST_BACKOFF);
        let again: Vec<Duration> = {
            let mut c = Backoff::new(Duration::from_secs(2), 7);
            (0..8).map(|_| c.next_delay()).collect()
        };
        assert_eq!(waits, again, "the same seed gives the same jitter");
    }
}
