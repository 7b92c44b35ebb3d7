//! Helpers for the workspace integration tests: locate the real binaries cargo built and run them.

use std::path::PathBuf;
use std::process::{Command, Output};

/// Path of a workspace binary (`mantm`, `mantm-actor`) in the target folder this test runs from.
/// `cargo test --workspace` builds them first, since their packages have integration tests.
pub fn binary(name: &str) -> PathBuf {
    let exe = std::env::current_exe().unwrap_or_else(|e| panic!("current_exe: {e}"));
    // target/<profile>/deps/<test> → target/<profile>/<name>
    let dir = exe
        .parent()
        .and_then(|deps| deps.parent())
        .unwrap_or_else(|| panic!("unexpected test path {}", exe.display()));
    let path = dir.join(name);
    assert!(path.is_file(), "{} not built; run `cargo test --workspace`", path.display());
    path
}

/// Runs a workspace binary with arguments and returns its output.
pub fn run(name: &str, args: &[&str]) -> Output {
    Command::new(binary(name))
        .args(args)
        .env_remove("RUST_BACKTRACE")
        .output()
        .unwrap_or_else(|e| panic!("running {name}: {e}"))
}

/// Polls `f` every half second until it gives a value, and returns it; fails the test naming
/// `what` once `timeout` has passed.
pub fn wait_for<T>(what: &str, timeout: std::time::Duration, mut f: impl FnMut() -> Option<T>) -> T {
    let start = std::time::Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(std::time::Duration::from_millis(500));
    }
}

/// `../shared/floorplans` next to the repository, when present.
pub fn shared_floorplans() -> Option<PathBuf> {
    let p = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../shared/floorplans");
    p.is_dir().then_some(p)
}

/// A process's standard error as text.
pub fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// How long `mantm serve` may take to bind its ports.
const BIND_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(120);

/// A real `mantm serve` process on loopback, killed when dropped.
pub struct Learner {
    child: std::process::Child,
    /// gRPC port.
    pub port: u16,
    /// Prometheus port.
    pub metrics_port: u16,
    /// Its log (stdout and stderr).
    pub log: PathBuf,
}

impl Learner {
    /// Starts `mantm serve` with checkpoints in `dir/checkpoints` (unless `extra` names a
    /// `--checkpoint-dir`), ports the OS picks and `extra` flags.
    pub fn start(dir: &std::path::Path, extra: &[&str]) -> Self {
        Self::start_on(dir, 0, 0, extra)
    }

    /// [`Learner::start`] on given ports (to restart a learner where actors look for it); 0
    /// lets the OS pick.
    pub fn start_on(dir: &std::path::Path, port: u16, metrics_port: u16, extra: &[&str]) -> Self {
        Self::start_with_env(dir, port, metrics_port, extra, &[])
    }

    /// [`Learner::start_on`] with extra environment variables (test-only fault switches). Returns
    /// once the learner has bound its ports (it writes them to an address file); panics with its
    /// log when it exits first.
    pub fn start_with_env(dir: &std::path::Path, port: u16, metrics_port: u16, extra: &[&str], env: &[(&str, &str)]) -> Self {
        static STARTS: std::sync::atomic::AtomicU32 = std::sync::atomic::AtomicU32::new(0);
        let n = STARTS.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
        let log = dir.join(format!("learner-{n}.log"));
        let address_file = dir.join(format!("learner-{n}.addr"));
        let _ = std::fs::remove_file(&address_file);
        let file = std::fs::OpenOptions::new().create(true).append(true).open(&log).unwrap_or_else(|e| panic!("{}: {e}", log.display()));
        let err = file.try_clone().unwrap_or_else(|e| panic!("log: {e}"));
        let mut cmd = Command::new(binary("mantm"));
        cmd.arg("serve").args(["--listen", &format!("127.0.0.1:{port}"), "--metrics-listen", &format!("127.0.0.1:{metrics_port}")]);
        cmd.arg("--address-file").arg(&address_file);
        if !extra.contains(&"--checkpoint-dir") {
            cmd.arg("--checkpoint-dir").arg(dir.join("checkpoints"));
        }
        let mut child = cmd
            .args(extra)
            .envs(env.iter().copied())
            .stdout(file)
            .stderr(err)
            .spawn()
            .unwrap_or_else(|e| panic!("starting mantm serve: {e}"));
        let (port, metrics_port) = wait_bound(&mut child, &address_file, &log);
        Self { child, port, metrics_port, log }
    }

    /// `http://127.0.0.1:<port>`.
    pub fn url(&self) -> String {
        format!("http://127.0.0.1:{}", self.port)
    }

    /// Its log so far.
    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// The process id.
    pub fn pid(&self) -> i32 {
        self.child.id() as i32
    }

    /// Waits until gRPC health says SERVING (panics with the log after `timeout`).
    pub async fn wait_healthy(&mut self, timeout: std::time::Duration) -> tonic::transport::Channel {
        let start = std::time::Instant::now();
        loop {
            if let Ok(Some(status)) = self.child.try_wait() {
                panic!("mantm serve exited with {status}:\n{}", self.log_text());
            }
            if let Ok(channel) = tonic::transport::Endpoint::from_shared(self.url()).expect("url").connect().await {
                let mut health = tonic_health::pb::health_client::HealthClient::new(channel.clone());
                let ok = health
                    .check(tonic_health::pb::HealthCheckRequest { service: String::new() })
                    .await
                    .is_ok_and(|r| r.into_inner().status == tonic_health::pb::health_check_response::ServingStatus::Serving as i32);
                if ok {
                    return channel;
                }
            }
            assert!(start.elapsed() < timeout, "learner not healthy after {timeout:?}:\n{}", self.log_text());
            tokio::time::sleep(std::time::Duration::from_millis(200)).await;
        }
    }

    /// Sends a signal (SIGTERM, SIGKILL, SIGSTOP, SIGCONT).
    pub fn signal(&self, signal: nix::sys::signal::Signal) {
        nix::sys::signal::kill(nix::unistd::Pid::from_raw(self.pid()), signal).unwrap_or_else(|e| panic!("kill: {e}"));
    }

    /// Waits for the process to exit, up to `timeout`.
    pub fn wait_exit(&mut self, timeout: std::time::Duration) -> Option<std::process::ExitStatus> {
        let start = std::time::Instant::now();
        while start.elapsed() < timeout {
            if let Ok(Some(s)) = self.child.try_wait() {
                return Some(s);
            }
            std::thread::sleep(std::time::Duration::from_millis(100));
        }
        None
    }

    /// Its resident memory now and its peak so far (`VmRSS`, `VmHWM` in `/proc`), bytes.
    pub fn rss_and_peak_bytes(&self) -> (u64, u64) {
        let status = std::fs::read_to_string(format!("/proc/{}/status", self.pid())).unwrap_or_else(|e| panic!("/proc status: {e}"));
        let field = |name: &str| -> u64 {
            let line = status.lines().find(|l| l.starts_with(name)).unwrap_or_else(|| panic!("no {name} in /proc status"));
            line.split_whitespace().nth(1).and_then(|kb| kb.parse::<u64>().ok()).unwrap_or_else(|| panic!("{line}")) * 1024
        };
        (field("VmRSS:"), field("VmHWM:"))
    }

    /// The text of its Prometheus endpoint.
    pub fn metrics(&self) -> String {
        http_get(&format!("127.0.0.1:{}", self.metrics_port), "/metrics", &[]).1
    }
}

impl Drop for Learner {
    fn drop(&mut self) {
        let _ = self.child.kill();
        let _ = self.child.wait();
    }
}

/// `GET path` on `addr` over HTTP/1.0 with extra `headers`: the status code and the body.
pub fn http_get(addr: &str, path: &str, headers: &[(&str, &str)]) -> (u16, String) {
    use std::io::{Read, Write};
    let mut s = std::net::TcpStream::connect(addr).unwrap_or_else(|e| panic!("{addr}: {e}"));
    let extra: String = headers.iter().map(|(k, v)| format!("{k}: {v}\r\n")).collect();
    s.write_all(format!("GET {path} HTTP/1.0\r\nHost: localhost\r\n{extra}\r\n").as_bytes()).expect("request");
    let mut bytes = Vec::new();
    s.read_to_end(&mut bytes).expect("response");
    let text = String::from_utf8_lossy(&bytes).into_owned();
    let status = text.split_whitespace().nth(1).and_then(|c| c.parse().ok()).unwrap_or_else(|| panic!("no status line in {text:.200}"));
    let body = text.split_once("\r\n\r\n").map_or(String::new(), |(_, b)| b.to_string());
    (status, body)
}

/// A client interceptor for `token`.
pub fn bearer(token: Option<&str>) -> mantm_proto::auth::BearerToken {
    mantm_proto::auth::BearerToken::new(token).unwrap_or_else(|e| panic!("token: {e}"))
}

/// A small synthetic episode of `agents` agents as the chunk of sequence `sequence` of actor
/// `actor_id`, acted by the registered policy (for ingest tests that need no simulator).
pub fn synthetic_chunk(reg: &mantm_proto::v1::RegisterResponse, actor_id: &str, sequence: u64, agents: usize) -> mantm_proto::v1::TrajectoryChunk {
    let sizes = mantm_htp::observation::SyntheticSizes { agents, main: 6, ghosts_per_main: 2, history_steps: 20 };
    let rollout = mantm_htp::rl::rollout::Rollout::synthetic(sizes, 3, sequence).unwrap_or_else(|e| panic!("synthetic episode: {e}"));
    let header = mantm_proto::trajectory::ChunkHeader {
        actor_id: actor_id.into(),
        session: reg.session,
        sequence,
        policy_version: reg.policy_version,
        policy_incarnation: reg.incarnation,
    };
    mantm_proto::trajectory::chunk_from_rollout(&rollout, &header, "synthetic", sequence)
}

/// Waits for the address file of a `mantm serve` started with `--address-file` and returns its
/// gRPC and metrics ports (panics with `log` when `child`, that server or the launcher that
/// started it, exits first).
pub fn wait_bound(child: &mut std::process::Child, address_file: &std::path::Path, log: &std::path::Path) -> (u16, u16) {
    let start = std::time::Instant::now();
    loop {
        if let Ok(text) = std::fs::read_to_string(address_file) {
            let v: serde_json::Value = serde_json::from_str(&text).unwrap_or_else(|e| panic!("address file {text:?}: {e}"));
            let port = |key: &str| -> u16 {
                let addr: std::net::SocketAddr = v[key].as_str().and_then(|a| a.parse().ok()).unwrap_or_else(|| panic!("no {key} in {text}"));
                addr.port()
            };
            return (port("grpc"), port("metrics"));
        }
        if let Ok(Some(status)) = child.try_wait() {
            panic!("mantm serve exited with {status}:\n{}", std::fs::read_to_string(log).unwrap_or_default());
        }
        assert!(start.elapsed() < BIND_TIMEOUT, "mantm serve did not bind in {BIND_TIMEOUT:?}:\n{}", std::fs::read_to_string(log).unwrap_or_default());
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
}
