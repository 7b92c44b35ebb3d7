//! A run's TensorBoard event file, `events.out.tfevents.<unix s>.<host>.<pid>`, appended to as
//! updates land: one record per update with the same scalars as its `metrics.csv` row (the
//! step is the update number), so `tensorboard --logdir runs/` shows a run while it trains.
//! Each process that opens the run folder starts a new file, as TensorFlow's writers do.

use crate::clock::unix_secs;
use anyhow::Context;
use mantm_proto::tfevents;
use std::io::Write;
use std::path::{Path, PathBuf};

/// An open event file.
pub struct EventLog {
    path: PathBuf,
    file: std::fs::File,
}


impl EventLog {
    /// Creates a new event file in `dir` and writes its version record.
    pub fn create(dir: &Path) -> anyhow::Result<Self> {
        let host = std::fs::read_to_string("/proc/sys/kernel/hostname").map_or_else(|_| "localhost".to_string(), |h| h.trim().to_string());
        let host: String = host.chars().filter(|c| c.is_ascii_alphanumeric() || *c == '-' || *c == '.').collect();
        let wall = unix_secs();
        let path = dir.join(format!("events.out.tfevents.{}.{host}.{}", wall as u64, std::process::id()));
        let mut file = std::fs::OpenOptions::new().create_new(true).append(true).open(&path).with_context(|| format!("creating {}", path.display()))?;
        file.write_all(&tfevents::file_version_record(wall)).with_context(|| format!("writing {}", path.display()))?;
        Ok(Self { path, file })
    }

    /// The file's path.
    pub fn path(&self) -> &Path {
        &self.path
    }

    /// Appends the numeric fields of `row` (a serde struct) but `step_field` as scalars at the
    /// step `step_field` holds, and flushes, so a reader sees the update at once.
    pub fn write_row<T: serde::Serialize>(&mut self, row: &T, step_field: &str) -> anyhow::Result<()> {
        let serde_json::Value::Object(fields) = serde_json::to_value(row)? else { anyhow::bail!("a row is a struct") };
        let step = fields.get(step_field).and_then(serde_json::Value::as_i64).with_context(|| format!("no integer `{step_field}`"))?;
        let scalars: Vec<(&str, f64)> = fields.iter().filter(|(k, _)| k.as_str() != step_field).filter_map(|(k, v)| Some((k.as_str(), v.as_f64()?))).collect();
        self.file.write_all(&tfevents::scalars_record(unix_secs(), step, &scalars)).with_context(|| format!("writing {}", self.path.display()))?;
        self.file.flush()?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::EventLog;

    #[derive(serde::Serialize)]
    struct R {
        update: u64,
        reward: f64,
        eval_steps: Option<f64>,
    }

    #[test]
    fn rows_become_scalars_at_their_update_and_absent_values_are_left_out() {
        let dir = tempfile::tempdir().expect("tempdir");
        let mut log = EventLog::create(dir.path()).expect("create");
        log.write_row(&R { update: 1, reward: 0.5, eval_steps: None }, "update").expect("row");
        log.write_row(&R { update: 2, reward: 0.75, eval_steps: Some(150.0) }, "update").expect("row");
        let events = mantm_proto::tfevents::read_records(&std::fs::read(log.path()).expect("read")).expect("records");
        assert_eq!(events.len(), 3, "version + two rows");
        assert_eq!((events[1].step, events[1].scalars()), (1, vec![("reward", 0.5)]));
        assert_eq!((events[2].step, events[2].scalars()), (2, vec![("eval_steps", 150.0), ("reward", 0.75)]));
    }
}
