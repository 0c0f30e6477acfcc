//! A controller to score (`benchmarks/controllers/NAME.toml`): its leaderboard name, its rate
//! and its scheme with every gain, and optional per-set-up overrides. Applied to a task, it
//! replaces the task's `controller.rate_hz`, `update_on` and `scheme`; the task keeps its own
//! drawn `controller.prior`, so every contender starts from the same beliefs.

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use schemars::JsonSchema;
use serde::Deserialize;
use vs_scenario::{LoadedScenario, MountingKind, SchemeSpec, UpdateOn};

/// `[controller]` of a controller file.
#[derive(Clone, Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
struct ControllerSection {
    /// Control rate (Hz), as a scenario's `controller.rate_hz`.
    rate_hz: f64,
    /// What triggers an update, as a scenario's `controller.update_on`.
    #[serde(default)]
    update_on: UpdateOn,
    /// The scheme and its gains, as a scenario's `[controller.scheme]`.
    #[schemars(schema_with = "scheme_schema")]
    scheme: toml::Table,
}

/// `[controller.scheme]` of a contender file: a scenario's (the shipped schemes' keys, see
/// `testbed::docs`).
fn scheme_schema(generator: &mut schemars::SchemaGenerator) -> schemars::Schema {
    generator.subschema_for::<SchemeSpec>()
}

/// `[eye_to_hand]` / `[eye_in_hand]`: keys merged over `[controller.scheme]` for that set-up.
#[derive(Clone, Debug, Default, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
struct SetupOverride {
    /// Keys of `[controller.scheme]` replaced for this set-up (tables merged key by key).
    #[serde(default)]
    #[schemars(schema_with = "vs_scenario::any_table")]
    scheme: toml::Table,
}

/// A controller file (`benchmarks/controllers/NAME.toml`) as written: its name, what it is,
/// its `[controller]` section and the per-set-up scheme overrides.
#[derive(Clone, Debug, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ContenderFile {
    /// The contender's name on the leaderboard.
    name: String,
    /// What it is, and where its gains come from.
    description: String,
    /// The controller every task runs, over the task scenario's own.
    controller: ControllerSection,
    /// Scheme overrides for the eye-to-hand tasks.
    #[serde(default)]
    eye_to_hand: SetupOverride,
    /// Scheme overrides for the eye-in-hand tasks.
    #[serde(default)]
    eye_in_hand: SetupOverride,
}

/// A loaded controller file.
#[derive(Clone, Debug)]
pub struct Contender {
    /// Leaderboard name.
    pub name: String,
    /// One line.
    pub description: String,
    /// The file.
    pub path: PathBuf,
    file: ContenderFile,
}

/// Merges `over` into `base`, tables recursively, other values replaced.
fn merge(base: &mut toml::Table, over: &toml::Table) {
    for (k, v) in over {
        match (base.get_mut(k), v) {
            (Some(toml::Value::Table(b)), toml::Value::Table(o)) => merge(b, o),
            _ => {
                base.insert(k.clone(), v.clone());
            }
        }
    }
}

impl Contender {
    /// `benchmarks/controllers/NAME.toml` under `root`, or a path.
    pub fn resolve(name_or_path: &str, root: &Path) -> PathBuf {
        let direct = PathBuf::from(name_or_path);
        if direct.extension().is_some_and(|e| e == "toml") || direct.is_file() {
            return direct;
        }
        root.join("benchmarks")
            .join("controllers")
            .join(format!("{name_or_path}.toml"))
    }

    /// Loads a controller file; errors name the file and field.
    pub fn load(name_or_path: &str, root: &Path) -> Result<Self> {
        let path = Self::resolve(name_or_path, root);
        let text = std::fs::read_to_string(&path).map_err(|e| {
            anyhow!(
                "{}: cannot read the controller file: {e} (the shipped ones: {})",
                path.display(),
                Self::shipped(root).join(", ")
            )
        })?;
        let file: ContenderFile =
            toml::from_str(&text).map_err(|e| anyhow!("{}: {e}", path.display()))?;
        if !(file.controller.rate_hz.is_finite() && file.controller.rate_hz > 0.0) {
            bail!(
                "{}: field `controller.rate_hz`: must be positive, got {}",
                path.display(),
                file.controller.rate_hz
            );
        }
        if !file.controller.scheme.contains_key("kind") {
            bail!(
                "{}: field `controller.scheme.kind`: missing",
                path.display()
            );
        }
        Ok(Self {
            name: file.name.clone(),
            description: file.description.clone(),
            path,
            file,
        })
    }

    /// The names of the shipped controller files, sorted.
    pub fn shipped(root: &Path) -> Vec<String> {
        let mut names: Vec<String> = std::fs::read_dir(root.join("benchmarks").join("controllers"))
            .into_iter()
            .flatten()
            .flatten()
            .filter_map(|e| {
                let p = e.path();
                (p.extension()? == "toml").then(|| p.file_stem()?.to_str().map(str::to_owned))?
            })
            .collect();
        names.sort();
        names
    }

    /// Writes every task with this controller applied as a scenario file under `dir` (created):
    /// `testbed --scenario DIR/task_NNNN.toml` reruns the benchmark's run of that task (the same
    /// plant, sensor, controller and seed), in the viewer if wanted. Returns the paths.
    pub fn export(
        &self,
        suite: &super::Suite,
        tasks: &[super::Task],
        dir: &Path,
    ) -> Result<Vec<PathBuf>> {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
        tasks
            .iter()
            .map(|t| {
                let path = dir.join(t.file_name());
                std::fs::write(&path, self.task_text(suite, t)?)
                    .with_context(|| format!("writing {}", path.display()))?;
                Ok(path)
            })
            .collect()
    }

    /// Task `task` with this controller applied, as a scenario file's text (what
    /// [`Self::export`] writes): the run the benchmark scores, for any loader of scenarios.
    pub fn task_text(&self, suite: &super::Suite, task: &super::Task) -> Result<String> {
        let note = format!(
            "# The controller is benchmarks/controllers/{}'s (`{}`), applied as `testbed benchmark` applies it.\n",
            self.path
                .file_name()
                .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
            self.name
        );
        let applied = self.apply(&task.scenario)?;
        task.text_of(suite, &applied.scenario, &note)
    }

    /// The task with this controller: rate, trigger and scheme replaced (the set-up's overrides
    /// merged), the scheme's `name` set to the contender's when the scheme has one.
    pub fn apply(&self, task: &LoadedScenario) -> Result<LoadedScenario> {
        let mut out = task.clone();
        let c = &self.file.controller;
        let mut scheme = c.scheme.clone();
        let over = match task.scenario.mounting.kind {
            MountingKind::EyeToHand => &self.file.eye_to_hand,
            MountingKind::EyeInHand => &self.file.eye_in_hand,
        };
        merge(&mut scheme, &over.scheme);
        let kind = scheme
            .remove("kind")
            .and_then(|k| k.as_str().map(str::to_owned))
            .ok_or_else(|| {
                anyhow!(
                    "{}: field `controller.scheme.kind`: must be a string",
                    self.path.display()
                )
            })?;
        let ctl = &mut out.scenario.controller;
        ctl.rate_hz = c.rate_hz;
        ctl.update_on = c.update_on;
        ctl.scheme = SchemeSpec {
            kind,
            params: scheme,
        };
        crate::study::check(&out).with_context(|| {
            format!(
                "controller file {} applied to {}",
                self.path.display(),
                task.path.display()
            )
        })?;
        Ok(out)
    }
}
