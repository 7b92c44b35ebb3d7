//! The learner's HTTP port (`--metrics-listen`): Prometheus text at `/metrics` (open, for
//! scrapers) and the live dashboard at `/` (its fragment at `/live`, the latest evaluation
//! episode at `/episode.png`). When the learner has a token the dashboard asks for one: any of
//! the actor, evaluation or `--dashboard-token` credentials, as `Authorization: Bearer`, or
//! once as `/?token=` which sets an `HttpOnly` cookie and redirects. Connections are capped
//! ([`MAX_HTTP_CONNECTIONS`]) and closed when idle or old, and the page's policy forbids
//! loading anything from elsewhere.

pub mod page;
pub mod svg;

use super::limits::{CountedConnection, TimedConnection, limited_incoming};
use super::state::Shared;
use axum::extract::{Query, State};
use mantm_proto::auth::hex;
use axum::http::{HeaderMap, HeaderValue, StatusCode, header};
use axum::response::{IntoResponse, Response};
use axum::routing::get;
use metrics_exporter_prometheus::PrometheusHandle;
use std::net::SocketAddr;
use std::sync::Arc;
use std::sync::atomic::Ordering;
use tonic::transport::server::Connected;

/// Connections the HTTP port keeps open at once (one more is closed when accepted).
pub const MAX_HTTP_CONNECTIONS: usize = 64;
/// An HTTP connection that moves no byte for this long is closed ...
pub const HTTP_IDLE: std::time::Duration = std::time::Duration::from_secs(10);
/// ... and any after this long (browsers and scrapers reconnect).
pub const HTTP_LIFETIME: std::time::Duration = std::time::Duration::from_secs(120);
/// The cookie that carries the dashboard credential (hex of the token).
const COOKIE: &str = "mantm_token";
/// Nothing but this page's own inline script and style, its own fragment and picture.
const CSP: &str = "default-src 'none'; script-src 'unsafe-inline'; style-src 'unsafe-inline'; img-src 'self'; connect-src 'self'; form-action 'self'; base-uri 'none'; frame-ancestors 'none'";

/// Which credentials open the dashboard; none: it is open (a learner without a token).
#[derive(Debug, Clone, Default)]
pub struct DashboardAuth {
    tokens: Vec<Vec<u8>>,
    /// The same tokens as the cookie carries them (hex).
    cookies: Vec<Vec<u8>>,
}

/// Whether `candidate` is one of `known`, each compared in full.
fn one_of(known: &[Vec<u8>], candidate: &[u8]) -> bool {
    known.iter().fold(false, |ok, t| mantm_proto::auth::same(candidate, t) | ok)
}

impl DashboardAuth {
    /// Accepts any of `tokens` (empty strings are no token).
    pub fn new<'a>(tokens: impl IntoIterator<Item = Option<&'a str>>) -> Self {
        let tokens: Vec<Vec<u8>> = tokens.into_iter().flatten().filter(|t| !t.is_empty()).map(|t| t.as_bytes().to_vec()).collect();
        let cookies = tokens.iter().map(|t| hex(t).into_bytes()).collect();
        Self { tokens, cookies }
    }

    /// Whether a credential is needed.
    pub fn is_required(&self) -> bool {
        !self.tokens.is_empty()
    }

    /// Whether `candidate` is one of the tokens.
    fn accepts(&self, candidate: &[u8]) -> bool {
        one_of(&self.tokens, candidate)
    }

    /// Whether the request carries an accepted bearer header or cookie.
    fn allows(&self, headers: &HeaderMap) -> bool {
        if !self.is_required() {
            return true;
        }
        let bearer = headers.get(header::AUTHORIZATION).and_then(|v| v.to_str().ok()).and_then(|v| v.strip_prefix("Bearer "));
        if bearer.is_some_and(|t| self.accepts(t.as_bytes())) {
            return true;
        }
        headers
            .get_all(header::COOKIE)
            .iter()
            .filter_map(|v| v.to_str().ok())
            .flat_map(|v| v.split(';'))
            .filter_map(|c| c.trim().strip_prefix(COOKIE)?.strip_prefix('='))
            .any(|value| one_of(&self.cookies, value.as_bytes()))
    }
}

struct App {
    shared: Arc<Shared>,
    metrics: PrometheusHandle,
    auth: DashboardAuth,
    name: String,
}

/// The connections of the HTTP port, capped.
struct Capped {
    addr: SocketAddr,
    incoming: tokio_stream::wrappers::ReceiverStream<std::io::Result<CountedConnection>>,
}

impl axum::serve::Listener for Capped {
    type Io = TimedConnection<CountedConnection>;
    type Addr = SocketAddr;

    async fn accept(&mut self) -> (Self::Io, Self::Addr) {
        use tokio_stream::StreamExt;
        loop {
            match self.incoming.next().await {
                Some(Ok(c)) => {
                    let peer = c.connect_info().remote_addr().unwrap_or(self.addr);
                    return (TimedConnection::new(c, HTTP_IDLE, HTTP_LIFETIME), peer);
                }
                Some(Err(_)) => tokio::time::sleep(std::time::Duration::from_millis(10)).await,
                None => std::future::pending::<()>().await,
            }
        }
    }

    fn local_addr(&self) -> std::io::Result<Self::Addr> {
        Ok(self.addr)
    }
}

/// Binds `listen` and serves `/metrics` and the dashboard on it for as long as the runtime
/// runs; returns the bound address.
pub async fn start(listen: SocketAddr, shared: Arc<Shared>, metrics: PrometheusHandle, auth: DashboardAuth, name: String) -> anyhow::Result<SocketAddr> {
    let listener = tokio::net::TcpListener::bind(listen).await.map_err(|e| anyhow::anyhow!("binding the metrics and dashboard port {listen}: {e}"))?;
    let addr = listener.local_addr()?;
    let incoming = Capped { addr, incoming: limited_incoming(listener, MAX_HTTP_CONNECTIONS) };
    let app = axum::Router::new()
        .route("/", get(index))
        .route("/live", get(live))
        .route("/episode.png", get(episode))
        .route("/metrics", get(prometheus))
        .with_state(Arc::new(App { shared, metrics, auth, name }));
    tokio::spawn(async move {
        if let Err(e) = axum::serve(incoming, app).await {
            tracing::error!(error = %e, "the dashboard server stopped");
        }
    });
    Ok(addr)
}

/// `/?token=`: the one-time login.
#[derive(Debug, serde::Deserialize)]
struct Login {
    token: Option<String>,
}

fn counted(page: &'static str, mut response: Response) -> Response {
    metrics::counter!("mantm_dashboard_requests_total", "page" => page).increment(1);
    let h = response.headers_mut();
    h.insert(header::CONTENT_SECURITY_POLICY, HeaderValue::from_static(CSP));
    h.insert(header::X_CONTENT_TYPE_OPTIONS, HeaderValue::from_static("nosniff"));
    h.insert(header::REFERRER_POLICY, HeaderValue::from_static("no-referrer"));
    response
}

fn html(body: String) -> Response {
    ([(header::CONTENT_TYPE, "text/html; charset=utf-8"), (header::CACHE_CONTROL, "no-store")], body).into_response()
}

fn login_page(status: StatusCode, message: &str) -> Response {
    let body = format!(
        r#"<!doctype html><html lang="en"><head><meta charset="utf-8"><title>mantm · sign in</title></head><body style="font:14px sans-serif;margin:24px"><h1 style="font-size:18px">mantm learner</h1><p>{message}</p><form method="get" action="./"><input type="password" name="token" placeholder="token" autofocus> <button>open</button></form></body></html>"#
    );
    (status, [(header::CONTENT_TYPE, "text/html; charset=utf-8")], body).into_response()
}

async fn index(State(app): State<Arc<App>>, Query(login): Query<Login>, headers: HeaderMap) -> Response {
    if let Some(token) = login.token.filter(|_| app.auth.is_required()) {
        if !app.auth.accepts(token.as_bytes()) {
            metrics::counter!("mantm_dashboard_denied_total").increment(1);
            return counted("login", login_page(StatusCode::UNAUTHORIZED, "That token is not accepted."));
        }
        let cookie = format!("{COOKIE}={}; Path=/; HttpOnly; SameSite=Strict", hex(token.as_bytes()));
        let response = (StatusCode::SEE_OTHER, [(header::LOCATION, "./".to_string()), (header::SET_COOKIE, cookie)]).into_response();
        return counted("login", response);
    }
    if !app.auth.allows(&headers) {
        return counted("login", login_page(StatusCode::UNAUTHORIZED, "This learner needs a token: its actor, evaluation or dashboard token."));
    }
    let name = app.name.clone();
    let page = fragment(app).await.map(|f| html(page::shell(&name, &f)));
    counted("index", page.unwrap_or_else(|e| e))
}

async fn live(State(app): State<Arc<App>>, headers: HeaderMap) -> Response {
    if !app.auth.allows(&headers) {
        return counted("live", StatusCode::UNAUTHORIZED.into_response());
    }
    counted("live", fragment(app).await.map(html).unwrap_or_else(|e| e))
}

/// The live fragment, built off the async threads (it reads the checkpoint folder).
async fn fragment(app: Arc<App>) -> Result<String, Response> {
    tokio::task::spawn_blocking(move || {
        let s = &app.shared;
        let c = &s.counters;
        let load = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed);
        let view = page::View {
            board: s.board.snapshot(),
            version: s.weights().version,
            incarnation: s.incarnation(),
            checkpoints: crate::mappo::checkpoint::kept_versions(&s.checkpoint_dir, s.run),
            actors: s.actor_rows(page::ACTORS_LISTED),
            counters: [load(&c.accepted_chunks), load(&c.accepted_transitions), load(&c.env_steps), load(&c.rejected_chunks), load(&c.duplicate_chunks), load(&c.trained_transitions)],
            queue_depth: s.queue_depth(),
            connected: s.connected_actors(),
            max_policy_lag: s.ingest.max_policy_lag,
            stopping: s.is_stopping(),
        };
        page::fragment(&view)
    })
    .await
    .map_err(|e| (StatusCode::INTERNAL_SERVER_ERROR, format!("dashboard: {e}")).into_response())
}

async fn episode(State(app): State<Arc<App>>, headers: HeaderMap) -> Response {
    if !app.auth.allows(&headers) {
        return counted("episode", StatusCode::UNAUTHORIZED.into_response());
    }
    let response = match app.shared.board.picture() {
        // The page names the picture by its update, so a cached copy is never stale.
        Some(png) => ([(header::CONTENT_TYPE, "image/png"), (header::CACHE_CONTROL, "private, max-age=86400")], png.as_ref().clone()).into_response(),
        None => (StatusCode::NOT_FOUND, "no evaluation episode yet").into_response(),
    };
    counted("episode", response)
}

async fn prometheus(State(app): State<Arc<App>>) -> Response {
    ([(header::CONTENT_TYPE, "text/plain; version=0.0.4")], app.metrics.render()).into_response()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn headers(pairs: &[(header::HeaderName, &str)]) -> HeaderMap {
        let mut h = HeaderMap::new();
        for (k, v) in pairs {
            h.append(k.clone(), HeaderValue::from_str(v).expect("header"));
        }
        h
    }

    #[test]
    fn a_credential_opens_the_dashboard_by_header_or_cookie_and_nothing_else_does() {
        let auth = DashboardAuth::new([Some("actor-token-0123456789"), None, Some("dash-token-0123456789")]);
        assert!(auth.is_required());
        assert!(auth.allows(&headers(&[(header::AUTHORIZATION, "Bearer dash-token-0123456789")])));
        let cookie = format!("theme=dark; {COOKIE}={}", hex(b"actor-token-0123456789"));
        assert!(auth.allows(&headers(&[(header::COOKIE, &cookie)])));
        assert!(!auth.allows(&headers(&[])));
        assert!(!auth.allows(&headers(&[(header::AUTHORIZATION, "Bearer dash-token-012345678")])));
        assert!(!auth.allows(&headers(&[(header::COOKIE, "mantm_token=dash-token-0123456789")])), "the cookie holds the hex form");
        assert!(DashboardAuth::new([None, Some("")]).allows(&headers(&[])), "no token: open");
    }
}
