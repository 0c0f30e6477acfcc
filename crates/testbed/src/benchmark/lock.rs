//! A suite's lock (`benchmarks/NAME.lock`): the SHA-256 of every task's scenario text for one
//! suite version, with the task's controller scheme, rate and trigger left out (every contender
//! replaces them: they are not the task's; [`FORMAT`] 2). A generator or suite change that changes a task fails
//! `tests/benchmark_suites.rs` until the suite's `version` is raised and the lock re-recorded
//! (`testbed benchmark --suite NAME --record-lock`, which refuses to re-record a version whose
//! tasks changed).

use std::path::PathBuf;

use anyhow::{Context, Result, anyhow, bail};
use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use super::draw::Task;
use super::suite::Suite;

/// What a task's fingerprint covers. 1: the whole scenario text, the base scenario's
/// controller scheme included, so that a change of a base's shipped controller (which no
/// contender runs) changed every task; 2: the text without it ([`task_digest`]).
pub const FORMAT: u32 = 2;

fn format_1() -> u32 {
    1
}

/// The lock file's contents.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Lock {
    /// Suite name.
    pub suite: String,
    /// The version these tasks are.
    pub version: u32,
    /// What the fingerprints cover ([`FORMAT`]); absent: 1.
    #[serde(default = "format_1")]
    pub format: u32,
    /// SHA-256 (hex) of each task's scenario text, in task order.
    pub task_sha256: Vec<String>,
}

/// The SHA-256 (hex) of a task's scenario text, its `controller.scheme`, `rate_hz` and
/// `update_on` set aside: [`super::Contender::apply`] replaces all three, so they are the
/// contender's, not the task's (the drawn `controller.prior` stays in).
pub fn task_digest(suite: &Suite, task: &Task) -> Result<String> {
    let mut scenario = task.scenario.scenario.clone();
    let ctl = &mut scenario.controller;
    ctl.scheme = vs_scenario::SchemeSpec {
        kind: "the contender's".into(),
        params: toml::Table::new(),
    };
    ctl.rate_hz = 0.0;
    ctl.update_on = Default::default();
    let text = task.text_of(suite, &scenario, "")?;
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
            format: FORMAT,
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
        if recorded.format != self.format {
            bail!(
                "suite `{}`'s lock is of format {}, this testbed's {}: re-record it (`testbed benchmark --suite {} --record-lock`)",
                self.suite,
                recorded.format,
                self.format,
                self.suite
            );
        }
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

    /// Writes the lock, refusing to overwrite a lock of the same version and format with other
    /// tasks (a lock of another format is re-recorded: its fingerprints cover something else).
    pub fn record(&self, suite: &Suite) -> Result<PathBuf> {
        if let Some(old) = Self::read(suite)?
            && old.version == self.version
            && old.format == self.format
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
            "# Fingerprints of suite `{}` version {}'s tasks (SHA-256 of each task's scenario text without the\n# controller scheme, rate and trigger that every contender replaces), written by\n# `testbed benchmark --suite {} --record-lock`; tests/benchmark_suites.rs checks them.\nsuite = \"{}\"\nversion = {}\nformat = {}\ntask_sha256 = [\n{digests}]\n",
            self.suite, self.version, self.suite, self.suite, self.version, self.format
        );
        std::fs::write(&path, text).with_context(|| format!("writing {}", path.display()))?;
        Ok(path)
    }
}
