//! The learner over TLS (tonic + rustls): with `--tls-cert`/`--tls-key` a client that trusts the
//! certificate gets health and evaluations, a plain-text client gets nothing, and a real actor
//! trains through `--tls-ca`. The certificate is made with the `openssl` command (the test is
//! skipped, saying so, where it is missing).

use mantm_proto::v1;
use mantm_tests::{Learner, binary};
use std::process::Command;
use std::time::{Duration, Instant};
use tonic::transport::{Certificate, ClientTlsConfig, Endpoint};

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn the_learner_speaks_tls_to_clients_that_trust_it() {
    let dir = tempfile::tempdir().expect("tempdir");
    let (cert, key) = (dir.path().join("cert.pem"), dir.path().join("key.pem"));
    let made = Command::new("openssl")
        .args(["req", "-x509", "-newkey", "rsa:2048", "-nodes", "-days", "1", "-subj", "/CN=localhost", "-addext", "subjectAltName=DNS:localhost,IP:127.0.0.1"])
        // rustls refuses a CA certificate as the server's own (openssl's default for -x509).
        .args(["-addext", "basicConstraints=critical,CA:FALSE", "-addext", "extendedKeyUsage=serverAuth", "-keyout"])
        .arg(&key)
        .arg("-out")
        .arg(&cert)
        .output();
    if !made.as_ref().is_ok_and(|o| o.status.success()) {
        eprintln!("TLS test skipped: no working `openssl` command to make a certificate");
        return;
    }
    let learner = Learner::start(
        dir.path(),
        &["--fresh", "--eval-every", "0", "--episodes-per-update", "1", "--tls-cert", cert.to_str().expect("utf8"), "--tls-key", key.to_str().expect("utf8")],
    );
    let url = format!("https://localhost:{}", learner.port);
    let tls = ClientTlsConfig::new().ca_certificate(Certificate::from_pem(std::fs::read(&cert).expect("cert"))).domain_name("localhost");
    let start = Instant::now();
    let channel = loop {
        let last = match Endpoint::from_shared(url.clone()).expect("url").tls_config(tls.clone()).expect("tls").connect().await {
            Ok(c) => {
                let mut health = tonic_health::pb::health_client::HealthClient::new(c.clone());
                match health.check(tonic_health::pb::HealthCheckRequest { service: String::new() }).await {
                    Ok(_) => break c,
                    Err(e) => format!("{e:?}"),
                }
            }
            Err(e) => format!("{e:?}"),
        };
        assert!(start.elapsed() < Duration::from_secs(60), "no TLS health ({last}):\n{}", learner.log_text());
        tokio::time::sleep(Duration::from_millis(200)).await;
    };
    let mut eval = v1::evaluation_client::EvaluationClient::new(channel.clone());
    assert!(!eval.list_maps(v1::ListMapsRequest {}).await.expect("maps over TLS").into_inner().maps.is_empty());
    let plain = Endpoint::from_shared(learner.url()).expect("url").connect().await;
    if let Ok(c) = plain {
        let r = tonic_health::pb::health_client::HealthClient::new(c).check(tonic_health::pb::HealthCheckRequest { service: String::new() }).await;
        assert!(r.is_err(), "plain text must not get through a TLS port");
    }
    let log = dir.path().join("actor.log");
    let file = std::fs::File::create(&log).expect("log");
    let mut actor = Command::new(binary("mantm-actor"))
        .args(["--learner", &url, "--actor-id", "tls", "--envs", "1", "--agents", "2", "--horizon", "30", "--maps", "61b1d655", "--tls-ca"])
        .arg(&cert)
        .stdout(file.try_clone().expect("log"))
        .stderr(file)
        .spawn()
        .expect("actor");
    let mut learner_client = v1::learner_client::LearnerClient::new(channel);
    let start = Instant::now();
    while learner_client.status(v1::StatusRequest {}).await.expect("status").into_inner().accepted_chunks < 1 {
        assert!(start.elapsed() < Duration::from_secs(120), "no chunk over TLS:\n{}", std::fs::read_to_string(&log).unwrap_or_default());
        tokio::time::sleep(Duration::from_millis(200)).await;
    }
    let _ = actor.kill();
    let _ = actor.wait();
}
