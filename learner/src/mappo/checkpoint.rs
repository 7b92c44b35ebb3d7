//! Resumable trainer checkpoints: `checkpoints/ckpt-<update>-r<run>/` holds the weights in burn's
//! burnpack format (`model.bpk`: unlike safetensors it keeps each tensor's parameter id, which
//! the Adam states are keyed by), both Adam states
//! (`optim-actor.bpk`, `optim-critic.bpk`) and `state.json` (value normaliser, counters, seed,
//! config). A checkpoint is written into a temporary folder, synced and renamed into place; only
//! then does the `latest` file (itself replaced atomically) name it. A crash therefore leaves
//! the previous checkpoint as `latest`, never a torn one.
//!
//! Names carry the training run ([`Trainer::run`]), so a `--restart` beside an older run's
//! checkpoints never replaces the folder `latest` names, versions of the two runs are never
//! mixed up (`htp@<version>` and `GetWeights` serve this run's only), and pruning removes the
//! other runs' checkpoints first, then this run's oldest: the last `keep` of this run stay.
//! Folders from before run names (`ckpt-<update>`) count as another run's.

use super::config::TrainConfig;
use super::trainer::Trainer;
use anyhow::Context;
use burn::optim::OptimizerRecord;
use burn::tensor::{Bytes, Device};
use burn::store::{BurnpackStore, ModuleSnapshot};
use mantm_htp::HtpModel;
use mantm_htp::checkpoint as weights;
use mantm_htp::rl::advantage::ValueNorm;
use serde::{Deserialize, Serialize};
use std::path::{Path, PathBuf};

/// The non-tensor part of a checkpoint.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TrainerState {
    /// Updates done.
    pub updates: u64,
    /// Env steps consumed so far.
    pub env_steps: u64,
    /// Trainer seed.
    pub seed: u64,
    /// Return normaliser.
    pub value_norm: ValueNorm,
    /// Settings.
    pub config: TrainConfig,
    /// The training run (0 in checkpoints from before runs were recorded).
    #[serde(default)]
    pub run: u64,
}

const LATEST: &str = "latest";

fn sync_dir(dir: &Path) -> std::io::Result<()> {
    std::fs::File::open(dir)?.sync_all()
}

fn write_synced(path: &Path, bytes: &[u8]) -> anyhow::Result<()> {
    use std::io::Write;
    let mut f = std::fs::File::create(path).with_context(|| format!("creating {}", path.display()))?;
    f.write_all(bytes)?;
    f.sync_all()?;
    Ok(())
}

impl Trainer {
    /// Writes a checkpoint under `root` and returns its folder; keeps the newest `keep`.
    pub fn save_checkpoint(&self, root: &Path, env_steps: u64, keep: usize) -> anyhow::Result<PathBuf> {
        std::fs::create_dir_all(root).with_context(|| format!("creating {}", root.display()))?;
        let name = checkpoint_name(self.updates, self.run);
        let tmp = root.join(format!(".{name}.tmp-{}", std::process::id()));
        if tmp.exists() {
            std::fs::remove_dir_all(&tmp)?;
        }
        std::fs::create_dir(&tmp)?;
        let mut store = BurnpackStore::from_bytes(None);
        self.model().save_into(&mut store).map_err(|e| anyhow::anyhow!("weights: {e}"))?;
        write_synced(&tmp.join("model.bpk"), &store.get_bytes().map_err(|e| anyhow::anyhow!("weights: {e:?}"))?)?;
        let (actor, critic) = self.optimizer_records();
        write_synced(&tmp.join("optim-actor.bpk"), &actor.into_bytes().map_err(|e| anyhow::anyhow!("optimizer: {e:?}"))?)?;
        write_synced(&tmp.join("optim-critic.bpk"), &critic.into_bytes().map_err(|e| anyhow::anyhow!("optimizer: {e:?}"))?)?;
        let state = TrainerState { updates: self.updates, env_steps, seed: self.seed(), value_norm: self.value_norm.clone(), config: self.config.clone(), run: self.run };
        write_synced(&tmp.join("state.json"), serde_json::to_string_pretty(&state)?.as_bytes())?;
        sync_dir(&tmp)?;
        let dest = root.join(&name);
        // A folder of the same name (written just before a crash, never named by `latest`)
        // is moved aside, not deleted first, so a crash in between leaves it whole.
        let aside = root.join(format!(".{name}.old-{}", std::process::id()));
        let replaced = dest.exists();
        if replaced {
            std::fs::rename(&dest, &aside)?;
        }
        std::fs::rename(&tmp, &dest)?;
        sync_dir(root)?;
        weights::write_atomic(&root.join(LATEST), name.as_bytes())?;
        if replaced {
            std::fs::remove_dir_all(&aside).with_context(|| format!("removing {}", aside.display()))?;
        }
        // Other runs' checkpoints go first, then this run's oldest; never the one just written.
        let mut all: Vec<(bool, u64, PathBuf)> = checkpoints(root)
            .filter(|(_, _, path)| *path != dest)
            .map(|(version, run, path)| (run == Some(self.run), version, path))
            .collect();
        all.sort();
        for (_, _, old) in all.iter().take((all.len() + 1).saturating_sub(keep.max(1))) {
            std::fs::remove_dir_all(old).with_context(|| format!("removing {}", old.display()))?;
        }
        Ok(dest)
    }

    /// Loads the checkpoint `latest` names under `root` onto `device` (any backend, whichever
    /// wrote it); `None` when there is none.
    pub fn load_latest(root: &Path, device: &Device) -> anyhow::Result<Option<(Trainer, u64)>> {
        let latest = root.join(LATEST);
        if !latest.exists() {
            return Ok(None);
        }
        let name = std::fs::read_to_string(&latest).with_context(|| format!("reading {}", latest.display()))?;
        let dir = root.join(name.trim());
        let state = read_state(&dir)?;
        let model = read_model(&dir, &state.config, &device.clone().autodiff())?;
        let read = |file: &str| -> anyhow::Result<OptimizerRecord> {
            let path = dir.join(file);
            let bytes = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
            OptimizerRecord::from_bytes(Bytes::from_bytes_vec(bytes)).map_err(|e| anyhow::anyhow!("{}: {e:?}", path.display()))
        };
        let mut trainer = Trainer::with_model(model, state.config, state.seed, device);
        trainer.load_optimizer_records(read("optim-actor.bpk")?, read("optim-critic.bpk")?);
        trainer.value_norm = state.value_norm;
        trainer.updates = state.updates;
        // A checkpoint from before runs were recorded starts a run of its own.
        if state.run != 0 {
            trainer.run = state.run;
        }
        Ok(Some((trainer, state.env_steps)))
    }
}

fn read_state(dir: &Path) -> anyhow::Result<TrainerState> {
    serde_json::from_slice(&std::fs::read(dir.join("state.json")).with_context(|| format!("{}: no state.json", dir.display()))?)
        .with_context(|| format!("{}: bad state.json", dir.display()))
}

fn read_model(dir: &Path, config: &TrainConfig, device: &Device) -> anyhow::Result<HtpModel> {
    let path = dir.join("model.bpk");
    let bytes = std::fs::read(&path).with_context(|| format!("reading {}", path.display()))?;
    let mut model = HtpModel::new(&config.network, device)?;
    let applied = model
        .load_from(&mut BurnpackStore::from_bytes(Some(Bytes::from_bytes_vec(bytes))))
        .map_err(|e| anyhow::anyhow!("{}: {e}", path.display()))?;
    anyhow::ensure!(
        applied.missing.is_empty() && applied.unused.is_empty() && applied.errors.is_empty(),
        "{}: weights do not match the config ({} missing, {} unused, {} errors)",
        path.display(),
        applied.missing.len(),
        applied.unused.len(),
        applied.errors.len()
    );
    Ok(model)
}

/// The folder name of the checkpoint of `version` of training run `run`.
fn checkpoint_name(version: u64, run: u64) -> String {
    format!("ckpt-{version:08}-r{run:x}")
}

/// Every checkpoint folder under `root`: its version, its run (`None` for names from before
/// runs were recorded) and its path.
fn checkpoints(root: &Path) -> impl Iterator<Item = (u64, Option<u64>, PathBuf)> {
    std::fs::read_dir(root).into_iter().flatten().filter_map(|e| {
        let e = e.ok()?;
        let name = e.file_name();
        let rest = name.to_str()?.strip_prefix("ckpt-")?;
        let (version, run) = match rest.split_once("-r") {
            Some((v, r)) => (v.parse().ok()?, Some(u64::from_str_radix(r, 16).ok()?)),
            None => (rest.parse().ok()?, None),
        };
        Some((version, run, e.path()))
    })
}

/// Versions (update counts) of training run `run`'s checkpoints kept under `root`, oldest first.
pub fn kept_versions(root: &Path, run: u64) -> Vec<u64> {
    let mut versions: Vec<u64> = checkpoints(root).filter(|(_, r, _)| *r == Some(run)).map(|(v, _, _)| v).collect();
    versions.sort_unstable();
    versions
}

/// The inference weights and network config of run `run`'s checkpoint of `version` under
/// `root`, on `device`; `None` when it is not kept.
pub fn load_version(root: &Path, run: u64, version: u64, device: &Device) -> anyhow::Result<Option<(HtpModel, mantm_htp::HtpConfig)>> {
    let dir = root.join(checkpoint_name(version, run));
    if !dir.is_dir() {
        return Ok(None);
    }
    let state = read_state(&dir)?;
    Ok(Some((read_model(&dir, &state.config, device)?, state.config.network)))
}
