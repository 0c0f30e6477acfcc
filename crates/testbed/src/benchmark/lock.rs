//! A suite's lock (`benchmarks/NAME.lock`): the SHA-256 of every task's scenario text for one
//! suite version. A generator or suite change that changes a task fails
//! `tests/benchmark_suites.rs` until the suite's `version` is raised and the lock re-recorded
//! (`testbed benchmark --suite NAME --record-lock`, which refuses to re-record a version whose
//! tasks changed).

use std::path::PathBuf;

use anyhow::{Context, Result, anyhow, bail};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::draw::Task;
use super::suite::Suite;

/// The lock file's contents.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lock {
    /// Suite name.
    pub suite: String,
    /// The version these tasks are.
    pub version: u32,
    /// SHA-256 (hex) of each task's scenario text, in task order.
    pub task_sha256: Vec<String>,
}

/// The SHA-256 (hex) of a task's scenario text.
pub fn task_digest(suite: &Suite, task: &Task) -> Result<String> {
    let text = task.scenario_text(suite)?;
    Ok(Sha256::digest(text.as_bytes())
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect())
}

impl Lock {
    /// The lock of `tasks` (every task of `suite`).
    pub fn of(suite: &Suite, tasks: &[Task]) -> Result<Self> {
        Ok(Self {
            suite: suite.name().to_owned(),
            version: suite.file.suite.version,
            task_sha256: tasks
                .iter()
                .map(|t| task_digest(suite, t))
                .collect::<Result<_>>()?,
        })
    }

    /// Where the lock of `suite` lives: beside the suite file, `.lock` for `.toml`.
    pub fn path(suite: &Suite) -> PathBuf {
        suite.path.with_extension("lock")
    }

    /// Reads the recorded lock of `suite`, `None` if there is none.
    pub fn read(suite: &Suite) -> Result<Option<Self>> {
        let path = Self::path(suite);
        if !path.exists() {
            return Ok(None);
        }
        let text = std::fs::read_to_string(&path)
            .with_context(|| format!("reading {}", path.display()))?;
        toml::from_str(&text)
            .map(Some)
            .map_err(|e| anyhow!("{}: {e}", path.display()))
    }

    /// Compares the tasks drawn now (`self`) with the recorded lock: `Ok` when they are the same
    /// tasks of the same version; otherwise an error saying which tasks changed and what to do.
    pub fn verify(&self, recorded: &Lock) -> Result<()> {
        if recorded.version != self.version {
            bail!(
                "suite `{}` is version {}, its lock records version {}: re-record the lock (`testbed benchmark --suite {} --record-lock`)",
                self.suite,
                self.version,
                recorded.version,
                self.suite
            );
        }
        let changed: Vec<usize> = (0..self.task_sha256.len().max(recorded.task_sha256.len()))
            .filter(|&i| self.task_sha256.get(i) != recorded.task_sha256.get(i))
            .collect();
        if !changed.is_empty() {
            bail!(
                "suite `{}` version {}: {} task(s) differ from the lock (first: task {}); a change that changes a task must raise `suite.version` (then re-record the lock)",
                self.suite,
                self.version,
                changed.len(),
                changed[0]
            );
        }
        Ok(())
    }

    /// Writes the lock, refusing to overwrite a lock of the same version with other tasks.
    pub fn record(&self, suite: &Suite) -> Result<PathBuf> {
        if let Some(old) = Self::read(suite)?
            && old.version == self.version
            && old != *self
        {
            bail!(
                "{}: version {} is recorded with other tasks; raise `suite.version` in {} first",
                Self::path(suite).display(),
                self.version,
                suite.path.display()
            );
        }
        let path = Self::path(suite);
        let digests: String = self
            .task_sha256
            .iter()
            .map(|d| format!("    \"{d}\",\n"))
            .collect();
        let text = format!(
            "# Fingerprints of suite `{}` version {}'s tasks (SHA-256 of each task's scenario text), written by\n# `testbed benchmark --suite {} --record-lock`; tests/benchmark_suites.rs checks them.\nsuite = \"{}\"\nversion = {}\ntask_sha256 = [\n{digests}]\n",
            self.suite, self.version, self.suite, self.suite, self.version
        );
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
        Ok(path)
    }
}
