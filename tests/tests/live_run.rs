//! Watching a live run: `mantm train` (a real learner and two real actor processes) while it
//! trains, seen through its dashboard in headless Chromium (DOM and a screenshot), its
//! `/metrics` against every metric the Grafana board queries, and after it stops, its
//! TensorBoard event file read back record by record against `metrics.csv`.
//!
//! Needs Chromium (`apt-get install chromium`; `.ci/run` installs it) or `MANTM_CHROMIUM`
//! naming a Chrome-compatible binary.

use mantm_proto::v1;
use mantm_proto::v1::evaluation_client::EvaluationClient;
use mantm_tests::{bearer, binary, http_get, wait_for};
use std::path::{Path, PathBuf};
use std::os::unix::process::CommandExt;
use std::process::{Child, Command, Stdio};
use std::time::Duration;

/// The Chromium to drive.
fn chromium() -> PathBuf {
    if let Some(p) = std::env::var_os("MANTM_CHROMIUM") {
        return PathBuf::from(p);
    }
    for name in ["chromium", "chromium-browser", "google-chrome", "google-chrome-stable"] {
        for dir in std::env::split_paths(&std::env::var_os("PATH").unwrap_or_default()) {
            if dir.join(name).is_file() {
                return dir.join(name);
            }
        }
    }
    panic!("no Chromium found: `apt-get install -y chromium` (what .ci/run does) or set MANTM_CHROMIUM");
}

/// Headless Chromium on `url` with `mode` (`--dump-dom` or `--screenshot=PATH`), after the
/// page's scripts have had `budget_ms` of virtual time; its standard output.
fn headless(url: &str, mode: &str, profile: &Path, budget_ms: u32) -> String {
    let out = Command::new(chromium())
        .args(["--headless", "--no-sandbox", "--disable-gpu", "--hide-scrollbars", "--no-first-run", "--window-size=1400,2000"])
        .arg(format!("--user-data-dir={}", profile.display()))
        .arg(format!("--virtual-time-budget={budget_ms}"))
        .arg(mode)
        .arg(url)
        .stdin(Stdio::null())
        .output()
        .unwrap_or_else(|e| panic!("running chromium: {e}"));
    assert!(out.status.success(), "chromium failed: {}", String::from_utf8_lossy(&out.stderr));
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// The text between `start` and the next `<` in `dom`.
fn element_text<'a>(dom: &'a str, start: &str) -> Option<&'a str> {
    let rest = &dom[dom.find(start)? + start.len()..];
    rest.split('<').next()
}

/// What a DOM dump shows: policy version, actor rows, JS refreshes, whether the Evaluation
/// service's coscan row is listed, and whether the evaluation episode's picture is.
fn read_dom(dom: &str) -> (u64, usize, u64, bool, bool) {
    let version = element_text(dom, r#"id="policy-version">"#).and_then(|v| v.trim().parse().ok()).unwrap_or(0);
    let actors = dom.split(r#"id="actors">"#).nth(1).map_or(0, |t| t.split("</tbody>").next().unwrap_or("").matches(r#"<tr class="actor">"#).count());
    let refreshes = element_text(dom, r#"data-refreshes=""#).and_then(|v| v.split('"').next()?.parse().ok()).unwrap_or(0);
    let coscan = dom.split(r#"id="evaluations">"#).nth(1).is_some_and(|t| t.contains("<td>coscan</td>"));
    let picture = dom.contains(r#"<img id="episode""#);
    (version, actors, refreshes, coscan, picture)
}

/// Metric names a PromQL expression reads (`mantm_…`).
fn metric_names(expr: &str) -> Vec<String> {
    let mut names = Vec::new();
    for (i, _) in expr.match_indices("mantm_") {
        let name: String = expr[i..].chars().take_while(|c| c.is_ascii_alphanumeric() || *c == '_').collect();
        names.push(name);
    }
    names
}

/// `mantm train` in a process group of its own, so that a failing test takes its learner and
/// actors down with it (a killed launcher cannot stop its children).
struct Train(Child);

impl Drop for Train {
    fn drop(&mut self) {
        if let Ok(pid) = i32::try_from(self.0.id()) {
            let _ = nix::sys::signal::killpg(nix::unistd::Pid::from_raw(pid), nix::sys::signal::Signal::SIGKILL);
        }
        let _ = self.0.wait();
    }
}


/// One coscan evaluation through the learner's Evaluation service, so the dashboard has a
/// baseline row.
fn evaluate_coscan(grpc: &str, token: &str) {
    let runtime = tokio::runtime::Builder::new_current_thread().enable_all().build().expect("runtime");
    runtime.block_on(async {
        let channel = tonic::transport::Endpoint::from_shared(format!("http://{grpc}")).expect("url").connect().await.expect("connect");
        let mut client = EvaluationClient::with_interceptor(channel, bearer(Some(token)));
        let maps = client.list_maps(v1::ListMapsRequest {}).await.expect("maps").into_inner().maps;
        let request = v1::EvaluateRequest { planner: "coscan".into(), maps: vec![maps[0].name.clone()], agents: 2, episodes: 1, seed: 3, horizon: 40, replan: String::new() };
        client.evaluate(request).await.expect("coscan evaluation");
    });
}

#[test]
fn a_live_run_shows_on_its_dashboard_in_a_browser_to_grafana_and_in_tensorboard_files() {
    let dir = tempfile::tempdir().expect("tempdir");
    let runs = dir.path().to_str().expect("utf8");
    let child = Command::new(binary("mantm"))
        .args(["train", "--actors", "2", "--name", "live", "--runs-dir", runs, "--maps", "61b1d655", "--agents", "2", "--horizon", "40"])
        .args(["--episodes-per-update", "2", "--eval-every", "2", "--eval-episodes", "1", "--minutes", "20"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .process_group(0)
        .spawn()
        .expect("mantm train");
    let mut train = Train(child);
    let run_dir = dir.path().join("live");

    // The launcher writes the dashboard's URL (with the run's token) once the learner answers.
    let url = wait_for("dashboard.url", Duration::from_secs(180), || std::fs::read_to_string(run_dir.join("dashboard.url")).ok()).trim().to_string();
    let (addr, token) = url.trim_start_matches("http://").split_once("/?token=").expect("address and token");
    assert_eq!(http_get(addr, "/live", &[]).0, 401, "the dashboard needs the credential");
    assert_eq!(http_get(addr, "/", &[("Cookie", "mantm_token=00ff")]).0, 401, "a wrong cookie is refused");
    let log = run_dir.join("learner.log");
    let grpc = wait_for("the learner's gRPC address", Duration::from_secs(60), || {
        let text = std::fs::read_to_string(&log).ok()?;
        let at = text.find("grpc=")? + 5;
        Some(text[at..].split_whitespace().next()?.to_string())
    });
    evaluate_coscan(&grpc, token);

    // The page, as a browser shows it: a trained version, the actors, and the scripts' refresh.
    let profile = dir.path().join("chromium-profile");
    let (version, actors, refreshes, coscan, _) = wait_for("a version above 0, the actors and an evaluation episode on the page", Duration::from_secs(300), || {
        let seen = read_dom(&headless(&url, "--dump-dom", &profile, 6000));
        (seen.0 > 0 && seen.1 > 0 && seen.2 > 0 && seen.4).then_some(seen)
    });
    let (status, picture) = http_get(addr, "/episode.png", &[("Authorization", &format!("Bearer {token}"))]);
    assert!(status == 200 && picture.starts_with("\u{fffd}PNG"), "the episode picture is served ({status})");
    assert!(version > 0 && actors >= 1 && refreshes >= 1, "version {version}, {actors} actors, {refreshes} refreshes");
    assert!(coscan, "the Evaluation service's coscan result is listed");
    let shot = PathBuf::from(env!("CARGO_TARGET_TMPDIR")).join("dashboard.png");
    let _ = std::fs::remove_file(&shot);
    headless(&url, &format!("--screenshot={}", shot.display()), &profile, 6000);
    let png = std::fs::read(&shot).expect("the screenshot was written");
    assert!(png.starts_with(b"\x89PNG") && png.len() > 20_000, "a real screenshot ({} bytes) at {}", png.len(), shot.display());
    eprintln!("dashboard screenshot: {}", shot.display());

    // Every metric the Grafana board queries is one the learner exports.
    let (status, metrics) = http_get(addr, "/metrics", &[]);
    assert_eq!(status, 200, "/metrics needs no credential (scrapers)");
    let board: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(Path::new(env!("CARGO_MANIFEST_DIR")).join("../deploy/grafana/mantm.json")).expect("board")).expect("JSON");
    let exported: std::collections::BTreeSet<&str> = metrics.lines().filter(|l| !l.starts_with('#')).filter_map(|l| l.split(['{', ' ']).next()).collect();
    let mut queried = 0;
    for panel in board["panels"].as_array().expect("panels") {
        for target in panel["targets"].as_array().expect("targets") {
            for name in metric_names(target["expr"].as_str().expect("expr")) {
                queried += 1;
                assert!(exported.contains(name.as_str()), "panel `{}` queries {name}, which /metrics does not have", panel["title"]);
            }
        }
    }
    assert!(queried >= 15, "{queried} metric references");

    // Ctrl-C: the run stops cleanly and its event file holds every row of metrics.csv.
    nix::sys::signal::kill(nix::unistd::Pid::from_raw(train.0.id() as i32), nix::sys::signal::Signal::SIGINT).expect("SIGINT");
    let status = wait_for("the run to stop", Duration::from_secs(240), || train.0.try_wait().ok().flatten());
    assert!(status.success(), "mantm train exited with {status}");
    let csv = std::fs::read_to_string(run_dir.join("metrics.csv")).expect("metrics.csv");
    let header: Vec<&str> = csv.lines().next().expect("header").split(',').collect();
    let rows: Vec<Vec<&str>> = csv.lines().skip(1).map(|l| l.split(',').collect()).collect();
    let event_files: Vec<PathBuf> = std::fs::read_dir(&run_dir)
        .expect("run dir")
        .filter_map(|e| Some(e.ok()?.path()))
        .filter(|p| p.file_name().and_then(|n| n.to_str()).is_some_and(|n| n.starts_with("events.out.tfevents.")))
        .collect();
    assert_eq!(event_files.len(), 1, "one event file per learner process: {event_files:?}");
    let events = mantm_proto::tfevents::read_records(&std::fs::read(&event_files[0]).expect("read")).expect("every record's CRCs check");
    assert_eq!(events[0].what, Some(mantm_proto::tfevents::What::FileVersion("brain.Event:2".into())));
    let scalars = &events[1..];
    assert_eq!(scalars.len(), rows.len(), "one event per metrics.csv row");
    assert!(rows.len() >= 2, "{} rows", rows.len());
    for (event, row) in scalars.iter().zip(&rows) {
        assert_eq!(event.step.to_string(), row[0], "the step is the row's update");
        let tags: Vec<&str> = event.scalars().iter().map(|(t, _)| *t).collect();
        for (column, value) in header.iter().zip(row).skip(1) {
            match value.parse::<f64>() {
                Ok(v) => {
                    let (_, logged) = event.scalars().into_iter().find(|(t, _)| t == column).unwrap_or_else(|| panic!("update {}: no `{column}` in {tags:?}", row[0]));
                    assert!((f64::from(logged) - v).abs() <= 1e-5 * v.abs().max(1.0), "update {} {column}: {logged} against {v}", row[0]);
                }
                Err(_) => assert!(value.is_empty() && !tags.contains(column), "update {} `{column}` is empty in the CSV and absent here", row[0]),
            }
        }
    }
    assert!(scalars.iter().any(|e| e.scalars().iter().any(|(t, _)| *t == "eval_steps")), "evaluation updates carry eval_steps");
}
