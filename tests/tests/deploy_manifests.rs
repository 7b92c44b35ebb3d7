//! The deployment files agree with the binaries: every flag they pass exists in the real
//! `--help`, ports and probes match the listen flags, the names they reference (Secret, PVC,
//! ConfigMap, Service) exist, and the training config they mount loads in `mantm train`.

use mantm_tests::{run, stderr};
use serde::Deserialize;
use serde_yaml_ng::Value;
use std::path::{Path, PathBuf};

fn deploy() -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../deploy")
}

fn documents(path: &Path) -> Vec<Value> {
    let text = std::fs::read_to_string(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    serde_yaml_ng::Deserializer::from_str(&text)
        .map(|d| Value::deserialize(d).unwrap_or_else(|e| panic!("{}: {e}", path.display())))
        .collect()
}

fn kind<'a>(docs: &'a [Value], kind: &str, name: &str) -> &'a Value {
    docs.iter()
        .find(|d| d["kind"].as_str() == Some(kind) && d["metadata"]["name"].as_str() == Some(name))
        .unwrap_or_else(|| panic!("no {kind} `{name}`"))
}

fn strings(v: &Value) -> Vec<String> {
    v.as_sequence().map(|s| s.iter().filter_map(|x| x.as_str().map(String::from)).collect()).unwrap_or_default()
}

/// The value after `flag` in an argument list.
fn after<'a>(args: &'a [String], flag: &str) -> &'a str {
    let i = args.iter().position(|a| a == flag).unwrap_or_else(|| panic!("{flag} not in {args:?}"));
    &args[i + 1]
}

/// Every `--flag` in `args` appears in the binary's help.
fn flags_exist(args: &[String], binary: &str, sub: &[&str]) {
    let mut help_args: Vec<&str> = sub.to_vec();
    help_args.push("--help");
    let o = run(binary, &help_args);
    assert!(o.status.success(), "{}", stderr(&o));
    let help = String::from_utf8_lossy(&o.stdout);
    for flag in args.iter().filter(|a| a.starts_with("--")) {
        assert!(help.contains(&format!("{flag} ")) || help.contains(&format!("{flag}\n")), "{binary} {sub:?} has no {flag}");
    }
}

fn port_of(addr: &str) -> u64 {
    addr.rsplit(':').next().and_then(|p| p.parse().ok()).unwrap_or_else(|| panic!("no port in {addr}"))
}

#[test]
fn kubernetes_manifests_agree_with_the_binaries() {
    let k8s = deploy().join("k8s");
    let kustomization = &documents(&k8s.join("kustomization.yaml"))[0];
    let mut docs = Vec::new();
    let mut bases = Vec::new();
    for r in strings(&kustomization["resources"]) {
        if k8s.join(&r).is_dir() {
            bases.push(k8s.join(&r));
        } else {
            docs.extend(documents(&k8s.join(&r)));
        }
    }
    // The Grafana board is a base of its own (kustomize loads files only below a kustomization).
    let grafana = deploy().join("grafana");
    assert!(bases.iter().any(|b| b.canonicalize().ok() == grafana.canonicalize().ok()), "the kustomization includes ../grafana: {bases:?}");
    let board_kustomization = &documents(&grafana.join("kustomization.yaml"))[0];
    let board_map = &board_kustomization["configMapGenerator"][0];
    assert_eq!(strings(&board_map["files"]), ["mantm.json"]);
    assert_eq!(board_map["options"]["labels"]["grafana_dashboard"].as_str(), Some("1"), "Grafana's sidecar finds boards by this label");
    let board: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(grafana.join("mantm.json")).expect("board")).expect("the board is JSON");
    assert!(board["panels"].as_array().is_some_and(|p| p.len() >= 8), "the board has its panels");
    let generated: Vec<String> = kustomization["configMapGenerator"].as_sequence().expect("generator").iter().map(|g| g["name"].as_str().expect("name").to_string()).collect();
    for g in kustomization["configMapGenerator"].as_sequence().expect("generator") {
        for f in strings(&g["files"]) {
            assert!(k8s.join(&f).is_file(), "{f} missing");
        }
    }

    let learner = kind(&docs, "Deployment", "mantm-learner");
    let pod = &learner["spec"]["template"];
    assert_eq!(learner["spec"]["replicas"].as_u64(), Some(1), "one learner owns the weights");
    let c = &pod["spec"]["containers"][0];
    let args = strings(&c["args"]);
    assert_eq!(args[0], "serve");
    flags_exist(&args[1..], "mantm", &["serve"]);
    let grpc = port_of(after(&args, "--listen"));
    let metrics = port_of(after(&args, "--metrics-listen"));
    let ports: Vec<(String, u64)> = c["ports"].as_sequence().expect("ports").iter().map(|p| (p["name"].as_str().expect("name").into(), p["containerPort"].as_u64().expect("port"))).collect();
    assert!(ports.contains(&("grpc".into(), grpc)) && ports.contains(&("metrics".into(), metrics)), "{ports:?}");
    for probe in ["readinessProbe", "livenessProbe"] {
        assert_eq!(c[probe]["grpc"]["port"].as_u64(), Some(grpc), "{probe} must use gRPC health on the listen port");
    }
    assert_eq!(c["readinessProbe"]["grpc"]["service"].as_str(), Some("mantm.v1.Learner"), "ready = taking chunks");
    assert!(c["livenessProbe"]["grpc"]["service"].is_null(), "alive = the whole server (NOT_SERVING when training died)");
    let annotations = &pod["metadata"]["annotations"];
    assert_eq!(annotations["prometheus.io/scrape"].as_str(), Some("true"));
    assert_eq!(annotations["prometheus.io/port"].as_str().and_then(|p| p.parse().ok()), Some(metrics));
    assert!(pod["spec"]["terminationGracePeriodSeconds"].as_u64().is_some_and(|s| s >= 60), "time to checkpoint on SIGTERM");
    let mounts = c["volumeMounts"].as_sequence().expect("mounts");
    let volumes = pod["spec"]["volumes"].as_sequence().expect("volumes");
    let checkpoint_dir = after(&args, "--checkpoint-dir");
    let data = mounts.iter().find(|m| checkpoint_dir.starts_with(m["mountPath"].as_str().unwrap_or("?"))).expect("the checkpoint dir is on a volume");
    let volume = volumes.iter().find(|v| v["name"] == data["name"]).expect("volume");
    kind(&docs, "PersistentVolumeClaim", volume["persistentVolumeClaim"]["claimName"].as_str().expect("a PVC"));
    let config = after(&args, "--config");
    let config_mount = mounts.iter().find(|m| config.starts_with(m["mountPath"].as_str().unwrap_or("?"))).expect("the config is mounted");
    let config_volume = volumes.iter().find(|v| v["name"] == config_mount["name"]).expect("volume");
    assert!(generated.iter().any(|g| Some(g.as_str()) == config_volume["configMap"]["name"].as_str()), "the ConfigMap is generated");
    let token = c["env"].as_sequence().expect("env").iter().find(|e| e["name"].as_str() == Some("MANTM_AUTH_TOKEN")).expect("token from a Secret");
    kind(&docs, "Secret", token["valueFrom"]["secretKeyRef"]["name"].as_str().expect("secret name"));

    for deployment in ["mantm-learner", "mantm-actor"] {
        let spec = &kind(&docs, "Deployment", deployment)["spec"]["template"]["spec"];
        assert_eq!(spec["securityContext"]["runAsNonRoot"].as_bool(), Some(true), "{deployment}");
        assert_eq!(spec["securityContext"]["seccompProfile"]["type"].as_str(), Some("RuntimeDefault"), "{deployment}");
        for c in spec["containers"].as_sequence().expect("containers") {
            let sc = &c["securityContext"];
            assert_eq!(sc["allowPrivilegeEscalation"].as_bool(), Some(false), "{deployment}");
            assert_eq!(sc["readOnlyRootFilesystem"].as_bool(), Some(true), "{deployment}");
            assert_eq!(strings(&sc["capabilities"]["drop"]), ["ALL"], "{deployment}");
        }
    }
    let deny = kind(&docs, "NetworkPolicy", "mantm-default-deny");
    assert!(deny["spec"]["podSelector"].as_mapping().is_some_and(|m| m.is_empty()) && deny["spec"]["ingress"].is_null(), "every pod denied by default");
    let allow = kind(&docs, "NetworkPolicy", "mantm-learner");
    assert_eq!(allow["spec"]["podSelector"]["matchLabels"], pod["metadata"]["labels"], "the policy selects the learner pods");
    let allowed: Vec<&str> = allow["spec"]["ingress"].as_sequence().expect("rules").iter().flat_map(|r| r["ports"].as_sequence().expect("ports")).filter_map(|p| p["port"].as_str()).collect();
    let named: Vec<&str> = c["ports"].as_sequence().expect("ports").iter().filter_map(|p| p["name"].as_str()).collect();
    assert_eq!(allowed, named, "the policy opens exactly the learner's ports");
    // The committed Secret holds placeholders, which the learner refuses to start with.
    let secret = kind(&docs, "Secret", "mantm-auth");
    let placeholder = secret["stringData"]["token"].as_str().expect("token");
    let o = run("mantm", &["serve", "--auth-token", placeholder, "--listen", "0.0.0.0:0"]);
    assert!(!o.status.success() && stderr(&o).contains("placeholder"), "{}", stderr(&o));

    let service = kind(&docs, "Service", "mantm-learner");
    let service_ports = service["spec"]["ports"].as_sequence().expect("ports");
    let grpc_port = service_ports.iter().find(|p| p["targetPort"].as_str() == Some("grpc")).expect("grpc port")["port"].as_u64().expect("port");
    assert_eq!(service["spec"]["selector"], pod["metadata"]["labels"], "the Service selects the learner pods");

    let actor = kind(&docs, "Deployment", "mantm-actor");
    let c = &actor["spec"]["template"]["spec"]["containers"][0];
    assert_eq!(strings(&c["command"]), ["mantm-actor"]);
    let args = strings(&c["args"]);
    flags_exist(&args, "mantm-actor", &[]);
    assert_eq!(after(&args, "--learner"), format!("http://mantm-learner:{grpc_port}"), "actors find the learner's Service");
    assert!(c["env"].as_sequence().expect("env").iter().any(|e| e["name"].as_str() == Some("MANTM_ACTOR_ID")), "one actor id per pod");

    let dir = tempfile::tempdir().expect("tempdir");
    let runs = dir.path().to_str().expect("utf8");
    let config = k8s.join("train.yaml");
    let o = run("mantm", &["train", "--local", "--config", config.to_str().expect("utf8"), "--max-updates", "0", "--runs-dir", runs, "--maps", "61b1d655", "--minutes", "1"]);
    assert!(o.status.success(), "the mounted training config loads: {}", stderr(&o));
}

#[test]
fn the_compose_file_agrees_with_the_binaries() {
    let compose = &documents(&deploy().join("compose.yaml"))[0];
    let learner = &compose["services"]["learner"];
    let args = strings(&learner["command"]);
    assert_eq!(args[0], "serve");
    flags_exist(&args[1..], "mantm", &["serve"]);
    let grpc = port_of(after(&args, "--listen"));
    let published: Vec<String> = strings(&learner["ports"]);
    assert!(published.contains(&format!("{grpc}:{grpc}")), "{published:?}");
    let metrics = port_of(after(&args, "--metrics-listen"));
    assert!(published.contains(&format!("127.0.0.1:{metrics}:{metrics}")), "metrics on this host only: {published:?}");
    let health = strings(&learner["healthcheck"]["test"]);
    assert_eq!(&health[1..3], ["mantm", "health"]);
    flags_exist(&health[3..], "mantm", &["health"]);
    let actor = &compose["services"]["actor"];
    let args = strings(&actor["command"]);
    flags_exist(&args, "mantm-actor", &[]);
    assert_eq!(after(&args, "--learner"), format!("http://learner:{grpc}"));
    assert!(deploy().join("Dockerfile").is_file());
    let ignored = std::fs::read_to_string(deploy().join("../.dockerignore")).expect(".dockerignore");
    for path in ["target/", ".git/", "checkpoints/"] {
        assert!(ignored.lines().any(|l| l == path), "{path} is not sent to the image build");
    }
}
