//! Trajectory ingest of a real `mantm serve`: a real episode is accepted once (a resend is a
//! duplicate), damaged, stale, unregistered and oversized chunks are refused with their status
//! and counted by reason, and none of that changes what was accepted. Weights come back as a
//! loadable file.

use burn::tensor::Device;
use mantm_common::floorplan::{LoadOptions, catalog};
use mantm_htp::rl::rollout::{EpisodeRules, Rollout, rollout};
use mantm_common::sim::{EnvConfig, PlanSpace};
use mantm_proto::trajectory::{ChunkHeader, chunk_from_rollout};
use mantm_proto::v1;
use mantm_proto::v1::learner_client::LearnerClient;
use mantm_tests::Learner;
use std::sync::Arc;
use std::time::Duration;
use tonic::Code;

fn episode(seed: u64) -> Rollout {
    let plan = catalog::resolve_one("61b1d655", &LoadOptions::default()).expect("bundled plan");
    let space = Arc::new(PlanSpace::new(plan).expect("space"));
    let cfg = EnvConfig { n_agents: 2, horizon: 40, ..EnvConfig::default() };
    let actor = mantm_htp::planner::fresh_model().actor.clone();
    rollout(space, cfg, seed, actor, Device::flex(), &EpisodeRules::default()).expect("episode")
}

#[tokio::test(flavor = "multi_thread", worker_threads = 2)]
async fn chunks_are_checked_counted_and_never_double_counted() {
    let dir = tempfile::tempdir().expect("tempdir");
    let mut learner = Learner::start(dir.path(), &["--fresh", "--eval-every", "0", "--episodes-per-update", "1000", "--max-message-mib", "1"]);
    let channel = learner.wait_healthy(Duration::from_secs(120)).await;
    let mut client = LearnerClient::new(channel);
    let reg = client
        .register(v1::RegisterRequest { actor_id: "tester".into(), envs: 1, capabilities: vec![], first_unacknowledged: 0 })
        .await
        .expect("register")
        .into_inner();
    assert_eq!((reg.policy_version, reg.next_sequence), (0, 0));
    let e = client.register(v1::RegisterRequest { actor_id: String::new(), envs: 1, capabilities: vec![], first_unacknowledged: 0 }).await.expect_err("no id");
    assert_eq!(e.code(), Code::InvalidArgument);

    let r = episode(5);
    let header = |sequence: u64| ChunkHeader { actor_id: "tester".into(), session: reg.session, sequence, policy_version: 0, policy_incarnation: reg.incarnation };
    let good = chunk_from_rollout(&r, &header(0), "61b1d6555f6ba6281deed0bd6fc33571", 5);
    let ack = client.push_chunk(good.clone()).await.expect("a real episode is accepted").into_inner();
    assert_eq!(ack.accepted_transitions, r.samples().len() as u64);
    assert!(!ack.duplicate);
    let resend = client.push_chunk(good.clone()).await.expect("resend").into_inner();
    assert!(resend.duplicate && resend.accepted_transitions == 0, "{resend:?}");
    let status = |s: v1::StatusResponse| (s.accepted_chunks, s.accepted_transitions, s.rejected_chunks, s.duplicate_chunks);
    let before = status(client.status(v1::StatusRequest {}).await.expect("status").into_inner());
    assert_eq!(before, (1, r.samples().len() as u64, 0, 1));

    let mut nan = good.clone();
    nan.sequence = 1;
    nan.decisions[0].observation.as_mut().expect("obs").nodes[0] = f32::NAN;
    let mut action = good.clone();
    action.sequence = 1;
    action.decisions[0].actions[0] = 100_000;
    let mut future = good.clone();
    future.sequence = 1;
    future.policy_version = 7;
    let mut stranger = good.clone();
    stranger.sequence = 1;
    stranger.session ^= 1;
    // Version 0 of an earlier run of the learner is not this run's version 0.
    let mut earlier_run = good.clone();
    earlier_run.sequence = 1;
    earlier_run.policy_incarnation = reg.incarnation - 1;
    let mut infinite = good.clone();
    infinite.sequence = 1;
    infinite.samples[0].terms.as_mut().expect("terms").team = f64::INFINITY;
    let mut counts = good.clone();
    counts.sequence = 1;
    counts.decisions[0].observation.as_mut().expect("obs").ghosts = u32::MAX;
    let mut huge = good.clone();
    huge.sequence = 1;
    huge.decisions[0].observation.as_mut().expect("obs").nodes = vec![0.5; 400_000];
    // ANS-Merge's map images, sent to a learner that trains the HTP.
    let mut images = good.clone();
    images.sequence = 1;
    let o = images.decisions[0].observation.as_mut().expect("obs");
    o.maps = vec![128; o.agents as usize * mantm_htp::observation::MAP_VALUES];
    let cases = [
        ("NaN in an observation", nan, Code::InvalidArgument, "non-finite"),
        ("another network's observation", images, Code::InvalidArgument, "does not fit the htp network"),
        ("action out of range", action, Code::InvalidArgument, "actions"),
        ("infinite reward", infinite, Code::InvalidArgument, "team"),
        ("huge node count", counts, Code::InvalidArgument, "nodes"),
        ("future policy version", future, Code::FailedPrecondition, "newer"),
        ("unknown session", stranger, Code::FailedPrecondition, "not registered"),
        ("another learner incarnation's policy", earlier_run, Code::FailedPrecondition, "incarnation"),
        ("oversized message", huge, Code::OutOfRange, "too large"),
    ];
    for (what, chunk, code, words) in cases {
        let e = client.push_chunk(chunk).await.expect_err(what);
        assert_eq!(e.code(), code, "{what}: {e:?}");
        assert!(e.message().contains(words), "{what}: `{}` should mention `{words}`", e.message());
    }
    let after = status(client.status(v1::StatusRequest {}).await.expect("status").into_inner());
    assert_eq!((after.0, after.1), (before.0, before.1), "refusals change nothing accepted");
    assert_eq!(after.2, 8, "eight refusals reach the service (the oversized one is refused by the transport)");

    let mut next = chunk_from_rollout(&episode(6), &header(1), "61b1d6555f6ba6281deed0bd6fc33571", 6);
    let mut bad = next.clone();
    bad.sequence = 2;
    bad.samples[0].action = 9_999;
    let e = client.stream_chunks(tokio_stream::iter([next.clone(), bad])).await.expect_err("the bad chunk ends the stream");
    assert_eq!(e.code(), Code::InvalidArgument);
    let streamed = client.status(v1::StatusRequest {}).await.expect("status").into_inner();
    assert_eq!(streamed.accepted_chunks, 2, "the chunk before the bad one stays accepted");
    next.sequence = 2;
    let summary = client.stream_chunks(tokio_stream::iter([next])).await.expect("stream").into_inner();
    assert_eq!((summary.chunks, summary.duplicates), (1, 0));

    let metrics = learner.metrics();
    for reason in ["invalid_shape", "invalid_network", "invalid_actions", "future_version", "unknown_session", "other_incarnation"] {
        assert!(metrics.contains(&format!("mantm_chunks_rejected_total{{reason=\"{reason}\"}} 1")), "{reason} not counted:\n{metrics}");
    }

    // A watcher holding this run's current version gets nothing new; one holding the same
    // number from another run gets the current weights at once.
    let watch = |have_incarnation: u64| v1::WatchWeightsRequest { have_version: Some(0), have_incarnation: Some(have_incarnation) };
    let mut same = client.watch_weights(watch(reg.incarnation)).await.expect("watch").into_inner();
    let quiet = tokio::time::timeout(std::time::Duration::from_millis(300), same.message()).await;
    assert!(quiet.is_err(), "the held version is not sent again: {quiet:?}");
    let mut other = client.watch_weights(watch(reg.incarnation - 1)).await.expect("watch").into_inner();
    let first = other.message().await.expect("piece").expect("a piece");
    assert_eq!((first.version, first.offset, first.incarnation), (0, 0, reg.incarnation));

    let mut pieces = client.get_weights(v1::GetWeightsRequest { version: None }).await.expect("weights").into_inner();
    let mut bytes = Vec::new();
    while let Some(p) = pieces.message().await.expect("piece") {
        assert_eq!(p.incarnation, reg.incarnation);
        assert_eq!(p.offset as usize, bytes.len());
        bytes.extend(p.data);
        if p.last {
            assert_eq!(p.total_bytes as usize, bytes.len());
            break;
        }
    }
    let (model, config) = mantm_htp::checkpoint::from_bytes(std::path::Path::new("wire"), bytes, &Device::flex()).expect("loadable weights");
    assert_eq!(config, mantm_htp::HtpConfig::default());
    drop(model);
    let e = client.get_weights(v1::GetWeightsRequest { version: Some(42) }).await.expect_err("not kept");
    assert_eq!(e.code(), Code::NotFound);
}
