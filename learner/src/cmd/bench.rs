//! `mantm bench`: speed on this machine. `sim`: simulator agent-steps/s, single-threaded and
//! across all cores. `htp`: the HTP network's forward (batch 1 and 32) and training step
//! (forward + backward + Adam, batch 32) on burn's CPU backend, then, with `--torch`, the same
//! network in PyTorch (`htp/benches/htp_torch.py`) in the same run, the two training steps
//! alternating so that both see the same machine. `mapper`: topological
//! mapper update per agent-step, replayed over recorded episodes. `update`: transitions per
//! second through one MAPPO update (all epochs) on `--episodes` synthetic episodes of
//! `--decisions` full-team decisions, the chunk shape `mantm loadtest` sends (the in-process
//! side of the ingest ratio); with `--real`, on a fixed, seeded batch of real episodes of the
//! shipped HTP, whose graphs grow over each episode as in training (so padding shows).

use crate::mappo::config::PpoConfig;
use crate::mappo::parallel;
use burn::optim::AdamConfig;
use burn::tensor::{Int, Tensor, TensorData};
use mantm_common::floorplan::{LoadOptions, bundled};
use mantm_htp::observation::SyntheticSizes;
use mantm_htp::device::DeviceArgs;
use mantm_htp::rl::rollout::{Rollout, rollout};
use mantm_htp::{HtpBatch, HtpConfig, HtpModel, HtpObservation};
use mantm_common::policy::{BounceWalker, run_to_horizon};
use mantm_htp::registry::policy_by_name as by_name;
use mantm_common::sim::{Env, EnvConfig, PlanSpace};
use mantm_common::topo::TopoMap;
use rayon::prelude::*;
use std::sync::Arc;
use std::time::{Duration, Instant};

/// What to measure.
#[derive(Debug, Clone, Copy, clap::ValueEnum)]
pub enum BenchTarget {
    /// Simulator agent-steps per second.
    Sim,
    /// HTP network forward and training step.
    Htp,
    /// Topological mapper update per agent-step.
    Mapper,
    /// MAPPO update throughput (transitions/s) on a fixed batch of synthetic episodes.
    Update,
}

/// Arguments of `mantm bench`.
#[derive(Debug, clap::Args)]
pub struct BenchArgs {
    /// What to measure.
    #[arg(value_enum, default_value = "sim")]
    target: BenchTarget,
    /// Episodes per measurement (`sim`, `mapper`).
    #[arg(long, default_value_t = 8)]
    episodes: u64,
    /// Agents per episode.
    #[arg(long, default_value_t = 3)]
    agents: usize,
    /// Env steps per episode (`sim`, `mapper`).
    #[arg(long, default_value_t = 300)]
    steps: u32,
    /// Main nodes per synthetic graph (`htp`).
    #[arg(long, default_value_t = 100)]
    main: usize,
    /// Ghosts per main node (`htp`).
    #[arg(long, default_value_t = 12)]
    ghosts_per_main: usize,
    /// Timed repetitions; the median is printed (`htp`).
    #[arg(long, default_value_t = 5)]
    reps: usize,
    /// burn backend for `htp` and `update`.
    #[command(flatten)]
    device: DeviceArgs,
    /// Also time the PyTorch reference (`python3 htp/benches/htp_torch.py`) in this run: its
    /// training steps alternate with burn's, and the median ratio of the pairs is printed.
    #[arg(long)]
    torch: bool,
    /// Decisions per synthetic episode (`update`).
    #[arg(long, default_value_t = 20)]
    decisions: usize,
    /// `update` on real episodes: `--episodes` episodes (16 is the reference batch) of the
    /// shipped HTP on the bundled plans, N = 3 and 4 in turn, 300 steps, seeded.
    #[arg(long)]
    real: bool,
    /// MAPPO config for `update` (YAML or JSON, as `mantm train --config`; default: the
    /// defaults).
    #[arg(long)]
    config: Option<std::path::PathBuf>,
}

/// First seed of the `bench update --real` episodes.
const REAL_BATCH_SEED: u64 = 0xBE_0C4;
/// Env steps of each `bench update --real` episode (the training horizon).
const REAL_BATCH_HORIZON: u32 = 300;

/// The `--real` batch: episodes of the shipped HTP, sampled as in training.
fn real_rollouts(episodes: u64) -> anyhow::Result<Vec<Rollout>> {
    let spaces = bundled_spaces()?;
    let device = burn::tensor::Device::flex();
    let (model, _) = mantm_htp::planner::shipped_model_of(mantm_htp::config::Architecture::Htp, &device)?;
    let rules = crate::mappo::config::TrainConfig::default().episode_rules();
    (0..episodes)
        .into_par_iter()
        .map(|k| {
            let space = spaces[k as usize % spaces.len()].clone();
            let cfg = crate::greedy::episode_config(&space, 3 + (k as usize % 2), REAL_BATCH_HORIZON);
            Ok(rollout(space, cfg, REAL_BATCH_SEED + k, model.actor.clone(), device.clone(), &rules)?)
        })
        .collect()
}

fn run_episodes(spaces: &[Arc<PlanSpace>], args: &BenchArgs, parallel: bool) -> anyhow::Result<f64> {
    let cfg = EnvConfig { n_agents: args.agents, horizon: args.steps, ..EnvConfig::default() };
    let one = |seed: u64| -> anyhow::Result<()> {
        let space = spaces[seed as usize % spaces.len()].clone();
        let mut env = Env::new(space, cfg, seed)?;
        run_to_horizon(&mut env, &mut BounceWalker::new(seed), |_| {})?;
        Ok(())
    };
    let start = Instant::now();
    if parallel {
        (0..args.episodes).into_par_iter().try_for_each(one)?;
    } else {
        (0..args.episodes).try_for_each(one)?;
    }
    let agent_steps = args.episodes as f64 * f64::from(args.steps) * args.agents as f64;
    Ok(agent_steps / start.elapsed().as_secs_f64())
}

/// Every bundled plan, prepared (also the plans of `loadtest --real-envs`).
pub fn bundled_spaces() -> anyhow::Result<Vec<Arc<PlanSpace>>> {
    Ok(bundled::all(&LoadOptions::default())?
        .into_iter()
        .map(|p| PlanSpace::new(p).map(Arc::new))
        .collect::<Result<_, _>>()?)
}

fn sim(args: &BenchArgs) -> anyhow::Result<()> {
    let spaces = bundled_spaces()?;
    let single = run_episodes(&spaces, args, false)?;
    let all = run_episodes(&spaces, args, true)?;
    let threads = rayon::current_num_threads();
    println!("sim agent-steps/s, 1 thread: {single:.0}");
    println!("sim agent-steps/s, {threads} threads: {all:.0} ({:.0} per core)", all / threads as f64);
    Ok(())
}

/// Median wall time of `reps` runs of `f` after one warm-up run, milliseconds.
fn median_ms(reps: usize, mut f: impl FnMut() -> anyhow::Result<()>) -> anyhow::Result<f64> {
    f()?;
    let mut times = Vec::with_capacity(reps);
    for _ in 0..reps.max(1) {
        let t = Instant::now();
        f()?;
        times.push(t.elapsed().as_secs_f64() * 1e3);
    }
    Ok(median(times))
}

/// The middle value (the upper one of an even count); `values` is not empty.
fn median(mut values: Vec<f64>) -> f64 {
    values.sort_by(f64::total_cmp);
    values[values.len() / 2]
}

fn update(args: &BenchArgs) -> anyhow::Result<()> {
    let sizes = SyntheticSizes { agents: args.agents, main: args.main, ghosts_per_main: args.ghosts_per_main, history_steps: 20 };
    let rollouts: Vec<Rollout> = if args.real {
        real_rollouts(args.episodes)?
    } else {
        (0..args.episodes).map(|i| Rollout::synthetic(sizes, args.decisions, i)).collect::<Result<_, _>>()?
    };
    let transitions: usize = rollouts.iter().map(|r| r.samples().len()).sum();
    let decisions: Vec<&HtpObservation> = rollouts.iter().flat_map(|r| r.decisions().iter().map(|d| &d.observation)).collect();
    let ghosts: Vec<usize> = decisions.iter().map(|o| o.n_ghosts()).collect();
    let config = crate::mappo::config::TrainConfig::load(args.config.as_deref())?;
    let mut trainer = crate::mappo::trainer::Trainer::new(config, 0, &args.device.device())?;
    let ms = median_ms(args.reps, || trainer.update(&rollouts).map(|_| ()))?;
    let what = if args.real {
        format!("{} real episodes (N = 3, 4), {} decisions, ghosts {}–{} (mean {:.0})", args.episodes, decisions.len(), ghosts.iter().min().unwrap_or(&0), ghosts.iter().max().unwrap_or(&0), ghosts.iter().sum::<usize>() as f64 / ghosts.len().max(1) as f64)
    } else {
        format!("{} episodes × {} decisions × {} agents ({} main × {} ghosts)", args.episodes, args.decisions, args.agents, args.main, args.main * args.ghosts_per_main)
    };
    println!("MAPPO update on {}, {what}, {transitions} transitions: {ms:.0} ms → {:.0} transitions/s", args.device.backend.name(), transitions as f64 / (ms / 1e3));
    Ok(())
}

fn htp(args: &BenchArgs) -> anyhow::Result<()> {
    let sizes = SyntheticSizes { agents: args.agents, main: args.main, ghosts_per_main: args.ghosts_per_main, history_steps: 20 };
    let tag = format!("n{}_m{}_g{}", args.agents, args.main, args.main * args.ghosts_per_main);
    let observations: Vec<HtpObservation> = (0..32).map(|seed| HtpObservation::synthetic(sizes, seed)).collect();
    let refs: Vec<&HtpObservation> = observations.iter().collect();
    let config = HtpConfig::default();
    let device = args.device.device();
    let name = args.device.backend.name();
    let model = HtpModel::seeded(&config, &device, 0)?;
    // Batches are built outside the timed region, as the PyTorch script does.
    for b in [1usize, 32] {
        let batch = HtpBatch::new(&refs[..b], &device)?;
        let ms = median_ms(args.reps, || {
            model.actor.forward(&batch).log_probs.into_data();
            Ok(())
        })?;
        println!("burn {name} forward {tag} b{b}: {ms:.2} ms");
    }
    let device = args.device.device().autodiff();
    let mut model = Some(HtpModel::seeded(&config, &device, 0)?);
    let (mut actor_optim, mut critic_optim) = (AdamConfig::new().init(), AdamConfig::new().init());
    let g = args.main * args.ghosts_per_main;
    // The trainer's step: the batch split into one shard per core (`mappo::parallel`).
    let shards: Vec<(HtpBatch, Tensor<3, Int>, f32)> = parallel::split(&refs, PpoConfig::default().grad_shards)
        .into_iter()
        .map(|part| {
            let n = part.len();
            let actions: Vec<i64> = (0..n * args.agents).map(|i| (i * 37 % g) as i64).collect();
            let a = Tensor::<3, Int>::from_data(TensorData::new(actions, [n, args.agents, 1]), &device);
            Ok((HtpBatch::new(&part, &device)?, a, n as f32 / 32.0))
        })
        .collect::<anyhow::Result<_>>()?;
    let mut step = || -> anyhow::Result<()> {
        let m = model.take().ok_or_else(|| anyhow::anyhow!("model lost"))?;
        let (grads, _) = parallel::sharded_gradients(&m, &device, shards.iter().collect(), parallel::Training::BOTH, |m, (batch, a, weight)| {
            let out = m.actor.forward(batch);
            let loss = out.log_probs.gather(2, a.clone()).mean().neg() + m.critic.forward(batch).powi_scalar(2).mean();
            Ok((loss.mul_scalar(*weight), ()))
        })?;
        let (Some(actor_grads), Some(critic_grads)) = (grads.actor, grads.critic) else { anyhow::bail!("both modules train") };
        let HtpModel { actor, critic } = m;
        model = Some(HtpModel { actor: actor_optim.step(1e-4, actor, actor_grads), critic: critic_optim.step(1e-4, critic, critic_grads) });
        Ok(())
    };
    if !args.torch {
        let ms = median_ms(args.reps, step)?;
        println!("burn {name} train_step {tag} b32: {ms:.1} ms");
        return Ok(());
    }
    let mut torch = TorchSteps::start(args)?;
    step()?;
    let mut pairs = Vec::with_capacity(args.reps);
    for _ in 0..args.reps.max(1) {
        std::thread::sleep(PAIR_GAP);
        let t = Instant::now();
        step()?;
        let burn_ms = t.elapsed().as_secs_f64() * 1e3;
        std::thread::sleep(PAIR_GAP);
        pairs.push((burn_ms, torch.step()?));
    }
    torch.finish()?;
    let ratios: Vec<f64> = pairs.iter().map(|(b, t)| b / t).collect();
    let (low, high) = ratios.iter().fold((f64::INFINITY, 0.0f64), |(l, h), &r| (l.min(r), h.max(r)));
    println!("burn {name} train_step {tag} b32: {:.1} ms", median(pairs.iter().map(|p| p.0).collect()));
    println!("torch train_step {tag} b32: {:.1} ms", median(pairs.iter().map(|p| p.1).collect()));
    println!("burn / torch train_step, {} alternating pairs: median {:.2}×, range {low:.2}–{high:.2}×", pairs.len(), median(ratios));
    Ok(())
}

/// Pause before each timed step of a burn/PyTorch pair, so the other side's worker threads
/// have stopped spinning and gone to sleep.
const PAIR_GAP: Duration = Duration::from_millis(300);

/// The PyTorch reference (`htp/benches/htp_torch.py --paired`) as a child process that times
/// one training step per request, so its steps alternate with burn's and both see the same
/// machine (a shared VM's load drifts over seconds).
struct TorchSteps {
    child: std::process::Child,
    input: std::process::ChildStdin,
    output: std::io::Lines<std::io::BufReader<std::process::ChildStdout>>,
}

impl TorchSteps {
    /// Starts the script and passes its forward timings through until it is ready.
    fn start(args: &BenchArgs) -> anyhow::Result<Self> {
        use std::io::BufRead;
        let script = concat!(env!("CARGO_MANIFEST_DIR"), "/../htp/benches/htp_torch.py");
        let mut child = std::process::Command::new("python3")
            .arg(script)
            .args(["--main", &args.main.to_string(), "--ghosts-per-main", &args.ghosts_per_main.to_string(), "--reps", &args.reps.to_string(), "--paired"])
            .stdin(std::process::Stdio::piped())
            .stdout(std::process::Stdio::piped())
            .spawn()
            .map_err(|e| anyhow::anyhow!("starting python3 {script}: {e}"))?;
        let (Some(input), Some(stdout)) = (child.stdin.take(), child.stdout.take()) else { anyhow::bail!("python3's pipes") };
        let mut torch = Self { child, input, output: std::io::BufReader::new(stdout).lines() };
        loop {
            match torch.output.next().transpose()? {
                Some(line) if line == "ready" => return Ok(torch),
                Some(line) => println!("{line}"),
                None => {
                    let status = torch.child.wait()?;
                    anyhow::bail!("{script} failed ({status}); is torch installed (pip install torch)?");
                }
            }
        }
    }

    /// One timed PyTorch training step, milliseconds.
    fn step(&mut self) -> anyhow::Result<f64> {
        use std::io::Write;
        writeln!(self.input, "step")?;
        self.input.flush()?;
        let line = self.output.next().transpose()?.ok_or_else(|| anyhow::anyhow!("the PyTorch script stopped"))?;
        line.trim().parse().map_err(|e| anyhow::anyhow!("the PyTorch script said {line:?}: {e}"))
    }

    /// Ends the script (its stdin closes) and checks that it exited cleanly.
    fn finish(self) -> anyhow::Result<()> {
        let Self { mut child, input, .. } = self;
        drop(input);
        let status = child.wait()?;
        anyhow::ensure!(status.success(), "the PyTorch script exited with {status}");
        Ok(())
    }
}

/// Replays recorded episodes through a topological map: µs per agent-step for the per-step
/// update, and for the per-decision ghost pruning spread over its 15 steps.
fn mapper(args: &BenchArgs) -> anyhow::Result<()> {
    let spaces = bundled_spaces()?;
    let cfg = EnvConfig { n_agents: args.agents, horizon: args.steps, ..EnvConfig::default() };
    let (mut observe, mut prune, mut agent_steps) = (Duration::ZERO, Duration::ZERO, 0u64);
    for seed in 0..args.episodes {
        let mut env = Env::new(spaces[seed as usize % spaces.len()].clone(), cfg, seed)?;
        let mut policy = by_name("nearest", seed)?;
        let mut topo = TopoMap::new(args.agents);
        let mut solver = mantm_common::fmm::FmmSolver::new();
        run_to_horizon(&mut env, policy.as_mut(), |env| {
            let t = Instant::now();
            topo.observe_team(env);
            observe += t.elapsed();
            agent_steps += env.agents().len() as u64;
            if env.tracker().step() % mantm_common::planners::GLOBAL_STEP_ENV_STEPS == 0 {
                let t = Instant::now();
                let frontiers = mantm_common::frontier::clusters(env.maps().merged());
                topo.prune_ghosts_with(env.maps().merged(), &frontiers, &mut solver);
                topo.refresh_edges(env.maps().merged(), &mut solver);
                prune += t.elapsed();
            }
        })?;
    }
    let per = |d: Duration| d.as_secs_f64() * 1e6 / agent_steps.max(1) as f64;
    println!("mapper update: {:.1} µs per agent-step ({agent_steps} agent-steps)", per(observe));
    println!("mapper pruning + edge refresh: {:.1} µs per agent-step amortised", per(prune));
    println!("mapper total: {:.1} µs per agent-step", per(observe + prune));
    Ok(())
}

/// Runs the chosen measurement and prints its figures.
pub fn run(args: BenchArgs) -> anyhow::Result<()> {
    match args.target {
        BenchTarget::Sim => sim(&args),
        BenchTarget::Htp => htp(&args),
        BenchTarget::Mapper => mapper(&args),
        BenchTarget::Update => update(&args),
    }
}
