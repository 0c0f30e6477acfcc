//! One controller registry. `controller.scheme.kind` names a registered scheme; its parser
//! turns the scheme's data (the `params` of a [`vs_scenario::SchemeSpec`]) into a typed [`Scheme`] once,
//! applying every rule of the section in one place, and the scheme builds the controller from
//! the controller's prior ([`BuildContext`]). The lookup in [`ControllerRegistry::parse`] is the
//! only place that dispatches on the kind.
//!
//! A new scheme is one file (its controller, its typed configuration, its parser and its
//! [`Scheme`]) plus one line: `registry.register("my_scheme", my_scheme::parse)`.

mod baselines;
mod ibuvs;
mod prior;

use std::path::Path;

use anyhow::Result;
use serde::de::DeserializeOwned;
use vs_control::Controller;
use vs_control::baselines::Calibration;
use vs_scenario::{LoadedScenario, PriorSpec, ScenarioError, SchemeSpec, SensorSpec};

pub use baselines::{BroydenScheme, CalibratedScheme, KalmanJacobianScheme};
pub use ibuvs::{IbuvsFile, IbuvsScheme, UnitProvenance, UnitSpec, edit_ibuvs, prior_focal_px};
pub use prior::{ControllerPrior, prior_image_jacobian};

/// What a scheme's parse may read besides its own section: nothing of the true camera, board
/// or dynamics.
#[derive(Clone, Copy, Debug)]
pub struct SchemeContext<'a> {
    /// The scenario file (for errors).
    pub file: &'a Path,
    /// The robot's joints (URDF): one entry of every per-joint gain.
    pub dof: usize,
    /// The board's features, when known.
    pub n_features: Option<usize>,
    /// `controller.prior`: what a `"prior"` unit is filled from.
    pub prior: &'a PriorSpec,
    /// `[sensor]`: its frame period and latency bound how old the newest pixels are.
    pub sensor: &'a SensorSpec,
}

impl<'a> SchemeContext<'a> {
    /// The context of `loaded`'s scheme for a robot of `dof` joints and a board of `n_features`
    /// features (`None`: not known yet).
    pub fn of(loaded: &'a LoadedScenario, dof: usize, n_features: Option<usize>) -> Self {
        Self {
            file: &loaded.path,
            dof,
            n_features,
            prior: &loaded.scenario.controller.prior,
            sensor: &loaded.scenario.sensor,
        }
    }

    /// An error about `controller.scheme.FIELD`.
    pub fn err(&self, field: &str, reason: impl Into<String>) -> ScenarioError {
        ScenarioError::Invalid {
            file: self.file.to_path_buf(),
            field: format!("controller.scheme.{field}"),
            reason: reason.into(),
        }
    }

    /// A [`vs_control::ControlError`] of a configuration check, its field under
    /// `controller.scheme`.
    pub fn control_error(&self, e: vs_control::ControlError) -> ScenarioError {
        match e {
            vs_control::ControlError::BadConfig { field, reason } => self.err(&field, reason),
            other => ScenarioError::Invalid {
                file: self.file.to_path_buf(),
                field: "controller.scheme".into(),
                reason: other.to_string(),
            },
        }
    }

    /// The scheme's keys as its file form `T` (unknown keys, wrong types and missing keys named
    /// under `controller.scheme`).
    pub fn section<T: DeserializeOwned>(&self, params: &toml::Table) -> Result<T, ScenarioError> {
        vs_scenario::parse_section(self.file, "controller.scheme", params)
    }

    /// Age (s) of the newest pixels the camera delivers, (latency + 1 frame) / frame rate; `None`
    /// for a continuous camera (a frame at every update).
    pub fn newest_pixel_age_s(&self) -> Option<f64> {
        let s = self.sensor;
        (!s.continuous).then(|| (s.latency_frames as f64 + 1.0) / s.frame_rate_hz)
    }
}

/// What a scheme's controller is built from: the controller's prior, and (for the calibrated
/// baseline alone) the true calibration.
pub struct BuildContext<'a> {
    /// The prior: kinematic model, mounting kind, believed rig, θ̂_d(0), rate.
    pub prior: &'a ControllerPrior,
    /// q(0) (rad), where a scheme may evaluate its prior image Jacobian.
    pub initial_q: &'a [f64],
    /// The true intrinsics and hand-eye transform. The single exception to calibration-free:
    /// the calibrated IBVS baseline is by definition given the calibration; no other scheme may
    /// read this.
    pub true_calibration: Calibration,
    /// The scenario file (for errors).
    pub file: &'a Path,
}

impl BuildContext<'_> {
    /// `FILE: field `controller.scheme``, the context of a constructor's error.
    pub fn field(&self) -> String {
        format!("{}: field `controller.scheme`", self.file.display())
    }
}

/// A parsed scheme: its typed configuration, ready to build its controller.
pub trait Scheme: Send + Sync {
    /// The controller, started from the prior.
    fn build(&self, ctx: &BuildContext<'_>) -> Result<Box<dyn Controller>>;
    /// The scheme as run (every default filled in), for the resolved scenario.
    fn as_run(&self) -> serde_json::Value;
    /// Where each of its image units came from (`controller.units` of the resolved scenario).
    fn units(&self) -> Vec<UnitProvenance> {
        Vec::new()
    }
    /// Its other parameters with a physical unit (`controller.parameters`).
    fn parameters(&self) -> serde_json::Value {
        serde_json::json!([])
    }
    /// Bounds [min, max] (m) the controller keeps its depth estimates in, if it estimates depth
    /// (the watchdog checks them).
    fn depth_limits(&self) -> Option<(f64, f64)> {
        None
    }
}

/// A registered parser: the scheme's keys (all but `kind`) → its typed scheme.
pub type SchemeParser =
    fn(&toml::Table, &SchemeContext<'_>) -> Result<Box<dyn Scheme>, ScenarioError>;

/// The scheme kinds a run may name, each with its parser.
#[derive(Clone)]
pub struct ControllerRegistry {
    parsers: Vec<(String, SchemeParser)>,
}

impl Default for ControllerRegistry {
    fn default() -> Self {
        Self::shipped()
    }
}

impl ControllerRegistry {
    /// No scheme.
    pub fn empty() -> Self {
        Self {
            parsers: Vec::new(),
        }
    }

    /// The shipped schemes, under the kind names the scenario files use.
    pub fn shipped() -> Self {
        let mut r = Self::empty();
        r.register("ibuvs", ibuvs::parse);
        r.register("calibrated_ibvs", baselines::parse_calibrated);
        r.register("broyden", baselines::parse_broyden);
        r.register("kalman_jacobian", baselines::parse_kalman_jacobian);
        r
    }

    /// The JSON Schema of each shipped scheme's `[controller.scheme]` keys (besides `kind`),
    /// generated from the typed configuration its parser deserializes: `(kind, schema)` in the
    /// order of [`ControllerRegistry::shipped`]. The schema files (`schema/`) are made from them.
    pub fn shipped_schemas(
        generator: &mut schemars::SchemaGenerator,
    ) -> Vec<(&'static str, schemars::Schema)> {
        use vs_control::baselines::{BroydenConfig, CalibratedIbvsConfig, KalmanJacobianConfig};
        vec![
            ("ibuvs", generator.subschema_for::<IbuvsFile>()),
            (
                "calibrated_ibvs",
                generator.subschema_for::<CalibratedIbvsConfig>(),
            ),
            ("broyden", generator.subschema_for::<BroydenConfig>()),
            (
                "kalman_jacobian",
                generator.subschema_for::<KalmanJacobianConfig>(),
            ),
        ]
    }

    /// Registers (or replaces) the parser of `kind`.
    pub fn register(&mut self, kind: &str, parser: SchemeParser) -> &mut Self {
        self.parsers.retain(|(k, _)| k != kind);
        self.parsers.push((kind.to_owned(), parser));
        self
    }

    /// The registered kinds, in registration order.
    pub fn kinds(&self) -> Vec<&str> {
        self.parsers.iter().map(|(k, _)| k.as_str()).collect()
    }

    /// The factory: the typed scheme of `loaded`'s `controller.scheme` by its kind's parser
    /// (for a robot of `dof` joints and a board of `n_features` features), and its controller
    /// built from the prior ([`Scheme::build`]), in one call.
    pub fn compile(
        &self,
        loaded: &LoadedScenario,
        (dof, n_features): (usize, usize),
        build: &BuildContext<'_>,
    ) -> Result<(Box<dyn Scheme>, Box<dyn Controller>)> {
        let ctx = SchemeContext::of(loaded, dof, Some(n_features));
        let scheme = self.parse(&loaded.scenario.controller.scheme, &ctx)?;
        let controller = scheme.build(build)?;
        Ok((scheme, controller))
    }

    /// The typed scheme of `spec`, by its kind's parser.
    pub fn parse(
        &self,
        spec: &SchemeSpec,
        ctx: &SchemeContext<'_>,
    ) -> Result<Box<dyn Scheme>, ScenarioError> {
        let Some((_, parser)) = self.parsers.iter().find(|(k, _)| *k == spec.kind) else {
            let known: Vec<String> = self.kinds().iter().map(|k| format!("`{k}`")).collect();
            return Err(ctx.err(
                "kind",
                format!(
                    "unknown variant `{}`: the registered scheme kinds are {}",
                    spec.kind,
                    known.join(", ")
                ),
            ));
        };
        parser(&spec.params, ctx)
    }
}

/// The scheme of a loaded scenario parsed and checked without building its world (studies check
/// every job before running any): the joints are `robot.initial_q`'s, the features unknown
/// (both are checked against the URDF and the board when the world is built).
pub fn parse_scheme(
    registry: &ControllerRegistry,
    loaded: &LoadedScenario,
) -> Result<Box<dyn Scheme>, ScenarioError> {
    let sc = &loaded.scenario;
    let ctx = SchemeContext::of(loaded, sc.robot.initial_q.len(), None);
    registry.parse(&sc.controller.scheme, &ctx)
}

/// The resolved scenario's `controller` entry: the scheme as run, the provenance of its units
/// and of its other parameters.
pub fn resolved_json(scheme: &dyn Scheme) -> serde_json::Value {
    serde_json::json!({
        "scheme_as_run": scheme.as_run(),
        "units": scheme.units(),
        "units_meaning": "where each number of the controller with a unit of the image comes from: the controller's prior or an explicit number in the scenario",
        "parameters": scheme.parameters(),
    })
}
