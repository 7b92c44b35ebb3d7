//! [`Batcher`]: one HTP forward for the decisions of many envs. Env threads send their
//! observation and wait; a serving thread gathers requests until `max_batch` are queued or
//! `max_wait` has passed since the first, runs the actor once on the padded batch, and answers
//! each with its own agents' rows. Padding gives padded ghosts zero probability and leaves each
//! graph's distribution as it is alone (up to float rounding), so batching changes speed, not
//! the policy; an episode's samples can still differ in the last bits from an unbatched run,
//! which is why evaluation and `train --local` call the actor directly.

use crate::HtpBatch;
use crate::config::Architecture;
use crate::network::Htp;
use crate::observation::HtpObservation;
use burn::tensor::Device;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::mpsc;
use std::time::{Duration, Instant};

/// One observation waiting for its log-probabilities.
struct Request {
    observation: HtpObservation,
    reply: mpsc::SyncSender<Option<Vec<f32>>>,
}

/// A handle to the serving thread; it stops when the last handle is dropped.
#[derive(Debug)]
pub struct Batcher {
    architecture: Architecture,
    requests: mpsc::Sender<Request>,
    forwards: std::sync::Arc<AtomicU64>,
}

impl Batcher {
    /// Starts the serving thread for `actor` on `device`.
    pub fn spawn(actor: Htp, device: Device, max_batch: usize, max_wait: Duration) -> std::io::Result<Self> {
        let (requests, queue) = mpsc::channel::<Request>();
        let forwards = std::sync::Arc::new(AtomicU64::new(0));
        let counter = forwards.clone();
        let architecture = actor.architecture();
        std::thread::Builder::new().name("htp-batcher".into()).spawn(move || serve(&actor, &device, &queue, max_batch.max(1), max_wait, &counter))?;
        Ok(Self { architecture, requests, forwards })
    }

    /// The network it serves (planners build that network's observations).
    pub fn architecture(&self) -> Architecture {
        self.architecture
    }

    /// Forwards run so far (fewer than the requests when batching works).
    pub fn forwards(&self) -> u64 {
        self.forwards.load(Ordering::Relaxed)
    }

    /// Log-probabilities of every ghost for every agent of `observation`, row-major agents ×
    /// ghosts; `None` when the observation is invalid or the serving thread is gone.
    pub fn log_probs(&self, observation: HtpObservation) -> Option<Vec<f32>> {
        let (reply, answer) = mpsc::sync_channel(1);
        self.requests.send(Request { observation, reply }).ok()?;
        answer.recv().ok().flatten()
    }
}

fn serve(actor: &Htp, device: &Device, queue: &mpsc::Receiver<Request>, max_batch: usize, max_wait: Duration, forwards: &AtomicU64) {
    while let Ok(first) = queue.recv() {
        let deadline = Instant::now() + max_wait;
        let mut batch = vec![first];
        while batch.len() < max_batch {
            match queue.recv_timeout(deadline.saturating_duration_since(Instant::now())) {
                Ok(r) => batch.push(r),
                Err(_) => break,
            }
        }
        let answers = forward(actor, device, &batch);
        forwards.fetch_add(1, Ordering::Relaxed);
        for (request, answer) in batch.into_iter().zip(answers) {
            let _ = request.reply.send(answer);
        }
    }
}

/// Each request's rows of one padded forward (`[b, agents_max, ghosts_max]`).
fn forward(actor: &Htp, device: &Device, batch: &[Request]) -> Vec<Option<Vec<f32>>> {
    let refs: Vec<&HtpObservation> = batch.iter().map(|r| &r.observation).collect();
    let Ok(tensors) = HtpBatch::new(&refs, device) else { return batch.iter().map(|_| None).collect() };
    let out = actor.forward(&tensors).log_probs;
    let [_, a_max, g_max] = out.dims();
    let Ok(flat) = out.into_data().try_to_vec::<f32>() else { return batch.iter().map(|_| None).collect() };
    refs.iter()
        .enumerate()
        .map(|(i, o)| {
            let (a, g) = (o.n_agents(), o.n_ghosts());
            Some((0..a).flat_map(|agent| flat[(i * a_max + agent) * g_max..][..g].iter().copied()).collect())
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::observation::SyntheticSizes;

    #[test]
    fn batched_answers_match_one_forward_per_observation() {
        let model = crate::planner::fresh_model();
        let device = Device::flex();
        let batcher = std::sync::Arc::new(Batcher::spawn(model.actor.clone(), device.clone(), 4, Duration::from_millis(500)).expect("thread"));
        let observations: Vec<HtpObservation> = [(2, 3, 2), (3, 5, 3), (1, 2, 4), (2, 4, 1)]
            .iter()
            .enumerate()
            .map(|(seed, &(agents, main, ghosts_per_main))| HtpObservation::synthetic(SyntheticSizes { agents, main, ghosts_per_main, history_steps: 2 }, seed as u64))
            .collect();
        let handles: Vec<_> = observations
            .iter()
            .cloned()
            .map(|o| {
                let b = batcher.clone();
                std::thread::spawn(move || b.log_probs(o))
            })
            .collect();
        for (o, h) in observations.iter().zip(handles) {
            let batched = h.join().expect("thread").expect("answer");
            let alone = model.actor.forward(&HtpBatch::new(&[o], &device).expect("batch")).log_probs.into_data().try_to_vec::<f32>().expect("data");
            assert_eq!(batched.len(), o.n_agents() * o.n_ghosts());
            for (x, y) in batched.iter().zip(&alone) {
                assert!((x - y).abs() < 1e-4, "{x} vs {y}");
            }
        }
        assert!(batcher.forwards() < 4, "four concurrent requests shared forwards ({} run)", batcher.forwards());
    }
}
