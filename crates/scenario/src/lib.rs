//! Scenarios: a TOML file fully describes a run (robot, camera, board, mounting, initial state,
//! desired trajectory, controller and gains, rates, sensor realism, duration, seed). Experiments
//! are data; the code holds no scenario constants.
//!
//! Every table rejects unknown keys; every number is validated after parsing, and an error names
//! the file, the field (as a dotted path) and the reason. This crate is data only: the sections
//! that belong to another crate's type (`[controller.scheme]`, `[sensor.render]`,
//! `[sensor.tracker]`) are kept as TOML tables and parsed by the testbed's compile step
//! ([`parse_section`] keeps its errors' file and field).
#![warn(missing_docs)]

mod error;
mod schema;
mod section;
mod validate;

use std::path::{Path, PathBuf};

pub use error::ScenarioError;
pub use schema::*;
pub use section::parse_section;

/// A scenario as loaded: the parsed file, where it came from, and the repository root that its
/// asset paths are relative to.
#[derive(Clone, Debug)]
pub struct LoadedScenario {
    /// The scenario.
    pub scenario: Scenario,
    /// The file it was read from.
    pub path: PathBuf,
    /// Directory that relative asset paths resolve against.
    pub root: PathBuf,
}

impl LoadedScenario {
    /// Resolves an asset path from the scenario against the root.
    pub fn asset(&self, p: &str) -> PathBuf {
        let p = Path::new(p);
        if p.is_absolute() {
            p.to_path_buf()
        } else {
            self.root.join(p)
        }
    }
}

/// Finds a scenario by name (`scenarios/NAME.toml` under `root`, NAME may name a
/// sub-directory: `rendered/eth_cam2`) or by path.
pub fn resolve(name_or_path: &str, root: &Path) -> Result<PathBuf, ScenarioError> {
    let direct = PathBuf::from(name_or_path);
    if direct.extension().is_some_and(|e| e == "toml") || direct.components().count() > 1 {
        if direct.is_file() {
            return Ok(direct);
        }
        let under = root.join("scenarios").join(format!("{name_or_path}.toml"));
        return if direct.extension().is_none() && under.is_file() {
            Ok(under)
        } else {
            Err(ScenarioError::NotFound {
                name: name_or_path.to_string(),
                looked_in: vec![direct, under],
            })
        };
    }
    let candidate = root.join("scenarios").join(format!("{name_or_path}.toml"));
    if candidate.is_file() {
        Ok(candidate)
    } else {
        Err(ScenarioError::NotFound {
            name: name_or_path.to_string(),
            looked_in: vec![candidate],
        })
    }
}

/// Parses and validates a scenario from text; `path` labels errors, `root` resolves assets.
pub fn parse(text: &str, path: &Path, root: &Path) -> Result<LoadedScenario, ScenarioError> {
    let scenario: Scenario =
        toml::from_str(text).map_err(|e| validate::parse_error(text, path, &e))?;
    let loaded = LoadedScenario {
        scenario,
        path: path.to_path_buf(),
        root: root.to_path_buf(),
    };
    validate::scenario(&loaded)?;
    Ok(loaded)
}

/// Reads, parses and validates a scenario file.
pub fn load(path: &Path, root: &Path) -> Result<LoadedScenario, ScenarioError> {
    let text = std::fs::read_to_string(path).map_err(|e| ScenarioError::Io {
        file: path.to_path_buf(),
        reason: e.to_string(),
    })?;
    if let Ok(table) = toml::from_str::<toml::Table>(&text)
        && let Some(study) = table.get("study").and_then(|v| v.as_str())
    {
        return Err(ScenarioError::Invalid {
            file: path.to_path_buf(),
            field: "study".into(),
            reason: format!(
                "this file is a study, not a single run: run it with `testbed {study}`"
            ),
        });
    }
    match merged_over_base(&text, path, 0)? {
        None => parse(&text, path, root),
        Some((merged, _)) if merged.lines().any(|l| l.starts_with("study = ")) => {
            Err(ScenarioError::Invalid {
                file: path.to_path_buf(),
                field: "study".into(),
                reason: "this file extends a study, not a single run: run it with `testbed table5 --study`".into(),
            })
        }
        Some((merged, base)) => parse(&merged, path, root).map_err(|e| match e {
            ScenarioError::Parse { file, reason } => ScenarioError::Parse {
                file,
                reason: format!(
                    "{reason} (lines of the merge of this file over {})",
                    base.display()
                ),
            },
            other => other,
        }),
    }
}

/// The text of a file that may `extends = "…"` another (see [`load`]): the merge of its keys
/// over the base's, as TOML, or the text itself when it extends nothing. For study files
/// (`scenarios/rendered/table5.toml`), which are read outside [`load`].
pub fn extended_text(text: &str, path: &Path) -> Result<String, ScenarioError> {
    Ok(merged_over_base(text, path, 0)?.map_or_else(|| text.to_owned(), |(merged, _)| merged))
}

/// Deepest chain of `extends` a scenario may have.
const MAX_EXTENDS_DEPTH: usize = 4;

/// A scenario file may start from another: `extends = "eth_cam2.toml"` (a path relative to its
/// own directory) takes every table of that file and overlays this file's keys on it, tables
/// merged key by key, any other value (numbers, arrays, strings) replaced. So a variant is
/// written as data by its differences only (`scenarios/rendered/*.toml`). Returns the merged
/// TOML and the base's path, or `None` when the file extends nothing (it is parsed as it is).
fn merged_over_base(
    text: &str,
    path: &Path,
    depth: usize,
) -> Result<Option<(String, PathBuf)>, ScenarioError> {
    let table: toml::Table = match toml::from_str(text) {
        Ok(t) => t,
        // The syntax error is reported by `parse`, with its line.
        Err(_) => return Ok(None),
    };
    let Some(base) = table.get("extends") else {
        return Ok(None);
    };
    let invalid = |reason: String| ScenarioError::Invalid {
        file: path.to_path_buf(),
        field: "extends".into(),
        reason,
    };
    let base = base
        .as_str()
        .ok_or_else(|| invalid("must be the path of the scenario file it extends".into()))?;
    if depth >= MAX_EXTENDS_DEPTH {
        return Err(invalid(format!(
            "more than {MAX_EXTENDS_DEPTH} files extend one another (a cycle?)"
        )));
    }
    let base_path = path.parent().unwrap_or(Path::new(".")).join(base);
    let base_text = std::fs::read_to_string(&base_path)
        .map_err(|e| invalid(format!("cannot read {}: {e}", base_path.display())))?;
    let base_text = match merged_over_base(&base_text, &base_path, depth + 1)? {
        Some((merged, _)) => merged,
        None => base_text,
    };
    let mut merged: toml::Table = toml::from_str(&base_text).map_err(|e| ScenarioError::Parse {
        file: base_path.clone(),
        reason: e.to_string(),
    })?;
    let mut overlay = table;
    overlay.remove("extends");
    overlay_tables(&mut merged, overlay);
    let text = toml::to_string(&merged).map_err(|e| invalid(format!("cannot merge: {e}")))?;
    Ok(Some((text, base_path)))
}

/// `over`'s keys into `base`: tables merged recursively, other values replaced.
fn overlay_tables(base: &mut toml::Table, over: toml::Table) {
    for (k, v) in over {
        match (base.get_mut(&k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => overlay_tables(b, o),
            (_, v) => {
                base.insert(k, v);
            }
        }
    }
}

/// Every `scenarios/*.toml` under `root` (and `scenarios/DIR/*.toml`, named `DIR/stem`) with
/// its description, sorted by name.
pub fn list(root: &Path) -> Vec<(String, Result<String, ScenarioError>)> {
    let mut out = Vec::new();
    let dir = root.join("scenarios");
    list_dir(&dir, "", &mut out);
    // One level of sub-directories (`scenarios/rendered/*.toml`), named `dir/stem`.
    if let Ok(entries) = std::fs::read_dir(&dir) {
        for entry in entries.flatten() {
            let p = entry.path();
            if p.is_dir()
                && let Some(sub) = p.file_name().map(|s| s.to_string_lossy().into_owned())
            {
                list_dir(&p, &format!("{sub}/"), &mut out);
            }
        }
    }
    out.sort_by(|a, b| a.0.cmp(&b.0));
    out
}

/// The `*.toml` files of `dir` with their descriptions, named `prefix` + stem.
fn list_dir(dir: &Path, prefix: &str, out: &mut Vec<(String, Result<String, ScenarioError>)>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for entry in entries.flatten() {
        let p = entry.path();
        if p.extension().is_some_and(|e| e == "toml") {
            let name = p
                .file_stem()
                .map(|s| format!("{prefix}{}", s.to_string_lossy()))
                .unwrap_or_default();
            let desc = std::fs::read_to_string(&p)
                .map_err(|e| ScenarioError::Io {
                    file: p.clone(),
                    reason: e.to_string(),
                })
                .and_then(|t| {
                    let v: toml::Table = toml::from_str(&t).map_err(|e| ScenarioError::Parse {
                        file: p.clone(),
                        reason: e.to_string(),
                    })?;
                    Ok(v.get("description")
                        .and_then(|d| d.as_str())
                        .unwrap_or("(no description)")
                        .to_string())
                });
            out.push((name, desc));
        }
    }
}
