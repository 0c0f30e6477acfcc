//! A benchmark suite as data (`benchmarks/NAME.toml`): how many tasks, the seed each task is
//! drawn from, the set-ups they are drawn on, and the distributions of every drawn factor. The
//! suite's `version` names its tasks: task i of a version is the same run forever
//! (`benchmarks/NAME.lock` holds their fingerprints, `tests/benchmark_suites.rs` checks them).

use std::path::{Path, PathBuf};

use anyhow::{Context, Result, anyhow, bail};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use vs_scenario::MountingKind;

/// A number drawn per task: a constant, uniform on `[a, b]`, or one of a list (each equally
/// likely).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(untagged)]
pub enum Dist {
    /// Always this value.
    Fixed(f64),
    /// `{ uniform = [a, b] }`.
    Uniform {
        /// Bounds, a ≤ b.
        uniform: [f64; 2],
    },
    /// `{ choices = [v1, v2, ...] }`.
    Choices {
        /// The values.
        choices: Vec<f64>,
    },
}

impl Dist {
    /// The smallest and largest value it can give.
    pub fn range(&self) -> (f64, f64) {
        match self {
            Self::Fixed(v) => (*v, *v),
            Self::Uniform { uniform: [a, b] } => (*a, *b),
            Self::Choices { choices } => choices
                .iter()
                .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), v| {
                    (lo.min(*v), hi.max(*v))
                }),
        }
    }

    fn check(&self, field: &str, lo: f64, hi: f64) -> Result<()> {
        let ok = |v: f64| v.is_finite() && v >= lo && v <= hi;
        match self {
            Self::Fixed(v) if !ok(*v) => bail!("field `{field}`: {v} is outside [{lo}, {hi}]"),
            Self::Uniform { uniform: [a, b] } if !(ok(*a) && ok(*b) && a <= b) => {
                bail!("field `{field}`: uniform = [{a}, {b}] needs {lo} ≤ a ≤ b ≤ {hi}")
            }
            Self::Choices { choices } if choices.is_empty() || !choices.iter().all(|v| ok(*v)) => {
                bail!("field `{field}`: choices must be non-empty, each in [{lo}, {hi}]")
            }
            _ => Ok(()),
        }
    }
}

/// `[suite]`: the suite's identity and its success criterion.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SuiteHeader {
    /// Its name (the file stem by convention).
    pub name: String,
    /// Raised whenever a task changes (the generator or this file); the lock names it.
    pub version: u32,
    /// One line for the report.
    pub description: String,
    /// Number of tasks.
    pub tasks: usize,
    /// Task i is drawn from ChaCha8(seed) on stream i.
    pub seed: u64,
    /// The controller file scored when `--controller` is not given (`benchmarks/controllers/`).
    pub default_controller: String,
    /// Success: the average true error is below `threshold_px` by this time (s) and stays below.
    pub deadline_s: f64,
    /// The run goes on this long (s) after the deadline, so that "stays below" is tested.
    pub hold_s: f64,
    /// Success threshold on the average true pixel error (px).
    pub threshold_px: f64,
    /// Candidate draws a task may reject before the suite is refused.
    pub max_rejections: usize,
}

/// `[[setup]]`: one set-up tasks are drawn on, from a base scenario.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SetupSpec {
    /// Must match the base scenario's `mounting.kind`.
    pub kind: MountingKind,
    /// The base scenario (name under `scenarios/` or a path): robot, plant, true camera and
    /// board, sensor defaults, controller prior's form.
    pub base: String,
    /// Relative weight of this set-up among the suite's.
    pub weight: f64,
    /// Per-joint half-width (rad) of the goal's box around the base's `trajectory.center_q`.
    pub goal_spread_rad: f64,
    /// Per-joint half-width (rad) of the start's box around the goal.
    pub start_spread_rad: f64,
    /// Eye-to-hand only: the true camera moves from the base's pose by up to this (m) ...
    #[serde(default)]
    pub camera_translation_m: f64,
    /// ... and turns by up to this (deg), each axis uniform.
    #[serde(default)]
    pub camera_rotation_deg: f64,
}

/// `[draw]`: what every drawn task must satisfy.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DrawRules {
    /// Accepted range of the start's average pixel distance to the goal image (px).
    pub initial_error_px: [f64; 2],
    /// Every feature at least this far (px) from the image border at the start and the goal.
    pub min_margin_px: f64,
    /// Revolute joints at least this far (rad) from their limits at the start and the goal.
    pub limit_clearance_rad: f64,
    /// Links, tool, camera and features at least this high (m) above the floor.
    pub min_height_m: f64,
}

/// `[calibration]`: the controller's prior errors. A task draws a level c from `level`; each
/// error below is drawn with magnitude c × its value, in a uniformly random direction or sign.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CalibrationSpec {
    /// The level c.
    pub level: Dist,
    /// Relative error of each believed focal length at c = 1.
    pub focal_fraction: f64,
    /// Error of the believed principal point per axis (px) at c = 1.
    pub principal_point_px: f64,
    /// Error of the believed camera position (m) at c = 1.
    pub camera_translation_m: f64,
    /// Error of the believed camera orientation (deg) at c = 1.
    pub camera_rotation_deg: f64,
    /// Error of the believed board position (m) at c = 1.
    pub board_translation_m: f64,
    /// Error of each believed feature position per axis (m) at c = 1.
    pub feature_m: f64,
    /// θ̂_d(0) = scale × θ_d of the URDF (independent of c).
    pub dynamics_scale: Dist,
}

/// `[sensor]`: the camera's realism per task.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SensorDraw {
    /// Gaussian pixel noise σ (px).
    pub noise_px: Dist,
    /// Delay in frames (whole numbers).
    pub latency_frames: Dist,
    /// Probability that a frame is lost.
    pub drop_probability: Dist,
}

/// `[payload]`: a load picked up during the run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PayloadDraw {
    /// Probability that a task has one.
    pub probability: f64,
    /// Its mass (kg).
    pub mass_kg: Dist,
    /// When it is picked up (s).
    pub start_s: Dist,
    /// Its offset from the tool frame along z (m).
    pub offset_z_m: Dist,
}

/// `[occluder]`: a box standing in a line of sight between the start and the goal.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct OccluderDraw {
    /// Probability that a task has one.
    pub probability: f64,
    /// Half extent of the (cubic) box (m).
    pub half_extent_m: Dist,
    /// Where on the ray from the camera to a feature at the path's midpoint it stands (0: the
    /// camera, 1: the feature).
    pub ray_fraction: Dist,
}

/// A suite file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct SuiteFile {
    /// Identity and success criterion.
    pub suite: SuiteHeader,
    /// The set-ups.
    pub setup: Vec<SetupSpec>,
    /// Acceptance rules.
    pub draw: DrawRules,
    /// Prior errors.
    pub calibration: CalibrationSpec,
    /// Sensor realism.
    pub sensor: SensorDraw,
    /// Payload.
    pub payload: PayloadDraw,
    /// Occluder.
    pub occluder: OccluderDraw,
}

/// A loaded suite: the file and where it came from.
#[derive(Clone, Debug)]
pub struct Suite {
    /// The parsed file.
    pub file: SuiteFile,
    /// Its path.
    pub path: PathBuf,
    /// The repository root its base scenarios resolve against.
    pub root: PathBuf,
    /// The file's bytes (their hash is part of every task's fingerprint).
    pub text: String,
}

impl Suite {
    /// `benchmarks/NAME.toml` under `root`, or a path.
    pub fn resolve(name_or_path: &str, root: &Path) -> PathBuf {
        let direct = PathBuf::from(name_or_path);
        if direct.extension().is_some_and(|e| e == "toml") || direct.is_file() {
            return direct;
        }
        root.join("benchmarks").join(format!("{name_or_path}.toml"))
    }

    /// Loads and checks a suite; errors name the file and the field.
    pub fn load(name_or_path: &str, root: &Path) -> Result<Self> {
        let path = Self::resolve(name_or_path, root);
        let text = std::fs::read_to_string(&path)
            .map_err(|e| anyhow!("{}: cannot read the suite: {e}", path.display()))?;
        Self::parse(&text, &path, root)
    }

    /// Parses and checks a suite's text.
    pub fn parse(text: &str, path: &Path, root: &Path) -> Result<Self> {
        let file: SuiteFile =
            toml::from_str(text).map_err(|e| anyhow!("{}: {e}", path.display()))?;
        file.check()
            .with_context(|| format!("{}: invalid suite", path.display()))?;
        Ok(Self {
            file,
            path: path.to_path_buf(),
            root: root.to_path_buf(),
            text: text.to_owned(),
        })
    }

    /// The suite's name.
    pub fn name(&self) -> &str {
        &self.file.suite.name
    }

    /// Simulated duration of every task (s): the deadline and the hold.
    pub fn duration(&self) -> f64 {
        self.file.suite.deadline_s + self.file.suite.hold_s
    }
}

fn positive(field: &str, v: f64) -> Result<()> {
    if !(v.is_finite() && v > 0.0) {
        bail!("field `{field}`: must be a positive number, got {v}");
    }
    Ok(())
}

fn non_negative(field: &str, v: f64) -> Result<()> {
    if !(v.is_finite() && v >= 0.0) {
        bail!("field `{field}`: must be a non-negative number, got {v}");
    }
    Ok(())
}

fn probability(field: &str, v: f64) -> Result<()> {
    if !(0.0..=1.0).contains(&v) {
        bail!("field `{field}`: must be a probability in [0, 1], got {v}");
    }
    Ok(())
}

impl SuiteFile {
    /// Every rule of the file, each error naming its field.
    pub fn check(&self) -> Result<()> {
        let s = &self.suite;
        if s.tasks == 0 {
            bail!("field `suite.tasks`: must be at least 1");
        }
        positive("suite.deadline_s", s.deadline_s)?;
        non_negative("suite.hold_s", s.hold_s)?;
        positive("suite.threshold_px", s.threshold_px)?;
        if s.max_rejections == 0 {
            bail!("field `suite.max_rejections`: must be at least 1");
        }
        if self.setup.is_empty() {
            bail!("field `setup`: at least one [[setup]] is needed");
        }
        for (i, st) in self.setup.iter().enumerate() {
            let f = |k: &str| format!("setup[{i}].{k}");
            positive(&f("weight"), st.weight)?;
            non_negative(&f("goal_spread_rad"), st.goal_spread_rad)?;
            positive(&f("start_spread_rad"), st.start_spread_rad)?;
            non_negative(&f("camera_translation_m"), st.camera_translation_m)?;
            non_negative(&f("camera_rotation_deg"), st.camera_rotation_deg)?;
            if st.kind == MountingKind::EyeInHand
                && (st.camera_translation_m > 0.0 || st.camera_rotation_deg > 0.0)
            {
                bail!(
                    "field `{}`: the eye-in-hand camera rides on the tool; its pose is not drawn (set 0)",
                    f("camera_translation_m")
                );
            }
        }
        let d = &self.draw;
        let [lo, hi] = d.initial_error_px;
        if !(lo.is_finite() && hi.is_finite() && 0.0 <= lo && lo < hi) {
            bail!("field `draw.initial_error_px`: needs 0 ≤ min < max, got [{lo}, {hi}]");
        }
        non_negative("draw.min_margin_px", d.min_margin_px)?;
        non_negative("draw.limit_clearance_rad", d.limit_clearance_rad)?;
        non_negative("draw.min_height_m", d.min_height_m)?;
        let c = &self.calibration;
        c.level.check("calibration.level", 0.0, 10.0)?;
        for (k, v) in [
            ("focal_fraction", c.focal_fraction),
            ("principal_point_px", c.principal_point_px),
            ("camera_translation_m", c.camera_translation_m),
            ("camera_rotation_deg", c.camera_rotation_deg),
            ("board_translation_m", c.board_translation_m),
            ("feature_m", c.feature_m),
        ] {
            non_negative(&format!("calibration.{k}"), v)?;
        }
        if c.focal_fraction * c.level.range().1 >= 0.9 {
            bail!("field `calibration.focal_fraction`: × the largest level must stay below 0.9");
        }
        c.dynamics_scale
            .check("calibration.dynamics_scale", 0.05, 10.0)?;
        let sn = &self.sensor;
        sn.noise_px.check("sensor.noise_px", 0.0, 50.0)?;
        sn.latency_frames
            .check("sensor.latency_frames", 0.0, 30.0)?;
        sn.drop_probability
            .check("sensor.drop_probability", 0.0, 0.99)?;
        let p = &self.payload;
        probability("payload.probability", p.probability)?;
        p.mass_kg.check("payload.mass_kg", 0.0, 5.0)?;
        p.start_s.check("payload.start_s", 0.0, s.deadline_s)?;
        p.offset_z_m.check("payload.offset_z_m", -0.5, 0.5)?;
        let o = &self.occluder;
        probability("occluder.probability", o.probability)?;
        o.half_extent_m.check("occluder.half_extent_m", 1e-3, 0.5)?;
        o.ray_fraction.check("occluder.ray_fraction", 0.05, 0.95)?;
        Ok(())
    }
}
