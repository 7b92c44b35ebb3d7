//! Data-parallel gradients on the CPU: [`sharded_gradients`] splits one minibatch into shards,
//! runs each shard's forward and backward on its own thread against its own fork of the model
//! (so each has its own autodiff graph: burn merges graphs that share nodes under one lock,
//! which would serialise the backward passes), and sums the gradients.
//!
//! Why: burn-flex runs most small ops on one thread, so a training step used about one of the
//! cores while PyTorch uses all of them. With each shard's loss weighted by its share of the
//! minibatch, the summed gradient equals the whole minibatch's (up to float rounding).

use burn::optim::{GradientsAccumulator, GradientsParams};
use burn::module::Module;
use burn::tensor::{Device, Tensor};
use mantm_htp::batch::set_sizes;
use mantm_htp::{HtpModel, HtpObservation};

/// The summed gradients of one step, per optimiser (`None` for a module that did not train).
pub struct StepGradients {
    /// Actor gradients.
    pub actor: Option<GradientsParams>,
    /// Critic gradients.
    pub critic: Option<GradientsParams>,
}

/// Which modules a step trains: only they are forked per shard and get gradients.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Training {
    /// The actor trains.
    pub actor: bool,
    /// The critic trains.
    pub critic: bool,
}

impl Training {
    /// Actor and critic.
    pub const BOTH: Self = Self { actor: true, critic: true };
}

/// One shard's loss (already weighted by its share of the minibatch) and its statistics.
pub type ShardLoss<S> = anyhow::Result<(Tensor<1>, S)>;

/// Forks the modules that train (each shard gets its own autodiff graph) and shares the
/// others. A frozen module is never forked: forking a parameter records a device-copy node on
/// it, and those nodes stay in burn's graph registry until the parameter is replaced by an
/// optimiser step, so forks of a parameter that never steps pile up and every later backward
/// pass sweeps them all.
fn fork(model: &HtpModel, device: &Device, training: Training) -> HtpModel {
    let actor = if training.actor { model.actor.clone().fork(device) } else { model.actor.clone() };
    let critic = if training.critic { model.critic.clone().fork(device) } else { model.critic.clone() };
    HtpModel { actor, critic }
}

/// Runs `loss` on each shard, each on its own thread with a fork of `model` on `device`, and
/// returns the summed gradients of the modules in `training` and each shard's statistics in
/// shard order. One shard runs on the calling thread. `loss` must use only modules that train.
pub fn sharded_gradients<T, S>(model: &HtpModel, device: &Device, shards: Vec<T>, training: Training, loss: impl Fn(&HtpModel, T) -> ShardLoss<S> + Sync) -> anyhow::Result<(StepGradients, Vec<S>)>
where
    T: Send,
    S: Send,
{
    let run = |shard: T, fork: &HtpModel| -> anyhow::Result<(Option<GradientsParams>, Option<GradientsParams>, S)> {
        let (value, stats) = loss(fork, shard)?;
        let mut grads = value.backward();
        let actor = training.actor.then(|| GradientsParams::from_module(&mut grads, &fork.actor));
        let critic = training.critic.then(|| GradientsParams::from_module(&mut grads, &fork.critic));
        Ok((actor, critic, stats))
    };
    let results: Vec<anyhow::Result<_>> = if shards.len() <= 1 {
        shards.into_iter().map(|shard| run(shard, model)).collect()
    } else {
        // When the shards fill the cores, each keeps its fused kernels on its own thread
        // (handing them to rayon's busy pool only parks the shard's thread); on a larger
        // machine they spread over the cores the shards leave free.
        let pinned = shards.len() >= rayon::current_num_threads();
        std::thread::scope(|scope| {
            let handles: Vec<_> = shards
                .into_iter()
                .map(|shard| {
                    let fork = fork(model, device, training);
                    let run = &run;
                    scope.spawn(move || if pinned { mantm_htp::threads::on_calling_thread(|| run(shard, &fork)) } else { run(shard, &fork) })
                })
                .collect();
            handles.into_iter().map(|h| h.join().unwrap_or_else(|panic| std::panic::resume_unwind(panic))).collect()
        })
    };
    let (mut actor, mut critic) = (GradientsAccumulator::new(), GradientsAccumulator::new());
    let mut stats = Vec::with_capacity(results.len());
    for result in results {
        let (a, c, s) = result?;
        if let Some(a) = a {
            actor.accumulate(&model.actor, a);
        }
        if let Some(c) = c {
            critic.accumulate(&model.critic, c);
        }
        stats.push(s);
    }
    Ok((StepGradients { actor: training.actor.then(|| actor.grads()), critic: training.critic.then(|| critic.grads()) }, stats))
}

/// Deals observation indices `local` (indices into `observations`) into at most `shards`
/// non-empty shards of similar work: largest first, round-robin, so each shard gets graphs of
/// every size (and its size buckets stay full) and the threads finish together. Each shard's
/// indices are ascending.
pub fn deal_by_size(local: &[usize], observations: &[&HtpObservation], shards: usize) -> Vec<Vec<usize>> {
    let work = |i: usize| set_sizes(observations[i]).iter().sum::<usize>();
    let mut order = local.to_vec();
    order.sort_by_key(|&i| (std::cmp::Reverse(work(i)), i));
    let n = shards.clamp(1, order.len().max(1));
    let mut out: Vec<Vec<usize>> = vec![Vec::new(); n];
    for (k, i) in order.into_iter().enumerate() {
        out[k % n].push(i);
    }
    out.retain(|s| !s.is_empty());
    for shard in &mut out {
        shard.sort_unstable();
    }
    out
}

/// Splits `items` into at most `shards` contiguous, nearly equal parts (none empty).
pub fn split<T: Clone>(items: &[T], shards: usize) -> Vec<Vec<T>> {
    let size = items.len().div_ceil(shards.max(1)).max(1);
    items.chunks(size).map(<[T]>::to_vec).collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use burn::module::{ModuleVisitor, Param};
    use burn::tensor::{Int, TensorData};
    use mantm_htp::observation::SyntheticSizes;
    use mantm_htp::{HtpBatch, HtpConfig};

    /// Every parameter's gradient, flattened, in module order.
    struct Collect<'a>(&'a GradientsParams, Vec<Vec<f32>>);

    impl ModuleVisitor for Collect<'_> {
        fn visit_float<const D: usize>(&mut self, param: &Param<Tensor<D>>) {
            let grad = self.0.get::<D>(param.id).map(|g| g.into_data().try_to_vec::<f32>().expect("f32"));
            self.1.push(grad.unwrap_or_default());
        }
    }

    fn gradients(model: &HtpModel, device: &Device, observations: &[HtpObservation], shards: usize) -> (Vec<Vec<f32>>, Vec<Vec<f32>>, f64) {
        let refs: Vec<&HtpObservation> = observations.iter().collect();
        let total = refs.len();
        let (grads, stats) = sharded_gradients(model, device, split(&refs, shards), Training::BOTH, |m, part| {
            let batch = HtpBatch::new(&part, device)?;
            let (b, a) = (part.len(), batch.agents.len());
            let actions = Tensor::<3, Int>::from_data(TensorData::new((0..b * a).map(|i| (2 * (i % a)) as i64).collect::<Vec<_>>(), [b, a, 1]), device);
            let loss = m.actor.forward(&batch).log_probs.gather(2, actions).mean().neg() + m.critic.forward(&batch).powi_scalar(2).mean();
            let weight = b as f64 / total as f64;
            let value = f64::from(loss.clone().into_data().try_to_vec::<f32>().expect("f32")[0]) * weight;
            Ok((loss.mul_scalar(weight), value))
        })
        .expect("gradients");
        let mut actor = Collect(grads.actor.as_ref().expect("actor trained"), Vec::new());
        model.actor.visit(&mut actor);
        let mut critic = Collect(grads.critic.as_ref().expect("critic trained"), Vec::new());
        model.critic.visit(&mut critic);
        (actor.1, critic.1, stats.iter().sum())
    }

    #[test]
    fn sharded_gradients_equal_the_whole_batchs() {
        let device = Device::flex().autodiff();
        let model = HtpModel::seeded(&HtpConfig::default(), &device, 5).expect("model");
        let sizes = SyntheticSizes { agents: 3, main: 6, ghosts_per_main: 4, history_steps: 3 };
        let observations: Vec<HtpObservation> = (0..7).map(|seed| HtpObservation::synthetic(sizes, seed)).collect();
        let (actor_1, critic_1, loss_1) = gradients(&model, &device, &observations, 1);
        assert!(actor_1.iter().chain(&critic_1).all(|g| !g.is_empty()), "every parameter has a gradient");
        for shards in [2, 3] {
            let (actor_n, critic_n, loss_n) = gradients(&model, &device, &observations, shards);
            assert!((loss_1 - loss_n).abs() < 1e-5 * loss_1.abs().max(1.0), "{shards} shards: loss {loss_n} vs {loss_1}");
            for (one, many) in actor_1.iter().chain(&critic_1).zip(actor_n.iter().chain(&critic_n)) {
                let scale = one.iter().fold(0.0f32, |m, g| m.max(g.abs())).max(1e-6);
                let worst = one.iter().zip(many).fold(0.0f32, |m, (a, b)| m.max((a - b).abs()));
                assert!(worst <= 1e-4 * scale, "{shards} shards: gradient differs by {worst} (scale {scale})");
            }
        }
    }

    #[test]
    fn deal_by_size_spreads_large_graphs_over_the_shards() {
        let sizes = [(2, 2, 1, 1), (3, 30, 4, 6), (3, 3, 2, 1), (3, 28, 4, 5), (2, 2, 1, 0)];
        let observations: Vec<HtpObservation> = sizes
            .iter()
            .enumerate()
            .map(|(seed, &(agents, main, ghosts_per_main, history_steps))| HtpObservation::synthetic(SyntheticSizes { agents, main, ghosts_per_main, history_steps }, seed as u64))
            .collect();
        let refs: Vec<&HtpObservation> = observations.iter().collect();
        let shards = deal_by_size(&[0, 1, 2, 3, 4], &refs, 2);
        assert_eq!(shards, vec![vec![1, 2, 4], vec![0, 3]], "the two large graphs (1, 3) go to different shards");
        assert_eq!(deal_by_size(&[3], &refs, 4), vec![vec![3]]);
    }

    #[test]
    fn split_makes_nearly_equal_nonempty_parts() {
        let items: Vec<u32> = (0..7).collect();
        let parts = split(&items, 3);
        assert_eq!(parts, vec![vec![0, 1, 2], vec![3, 4, 5], vec![6]]);
        assert_eq!(split(&items, 10).len(), 7);
        assert_eq!(split(&items, 0), vec![items.clone()]);
    }
}
