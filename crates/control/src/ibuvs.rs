//! IBUVS-F, the paper's finite-time adaptive controller (31)-(46), and its special cases IBUVS-A
//! (α1 = α2 = 1, ref. [31]) and IBUVS-AAG (IBUVS-A with the adaptive gain (66), ref. [32]).
//!
//! Choices the paper leaves open (NOTES §1-2), made here and documented in the scenario files:
//! - Several features are stacked: Δy ∈ R^{2N}, Q̂ ∈ R^{2N×n}, one ẑ_i per feature, and
//!   q̇_r = Q̂⁺ Ẑ ẏ_r (33) with Ẑ = diag(ẑ_i I₂). For 2N > n the right inverse (34) does not exist;
//!   Q̂⁺ is the damped least-squares pseudo-inverse ([`crate::DampedSolver`]), exact (34)
//!   for 2N ≤ n and well-conditioned Q̂, least squares otherwise; the residual ‖Q̂q̇_r − Ẑẏ_r‖ is
//!   reported in [`Telemetry::residual`].
//! - q̈_r = d/dt q̇_r is a first-order-filtered finite difference of q̇_r over the control period
//!   (time constant `ddq_r_filter_tau`); between camera frames the measured pixels are
//!   optionally extrapolated with the model's own image velocity ŷ̇ = D̂q̇/ẑ (`predict_pixels`), so
//!   that q̇_r does not jump at every frame.
//! - ẑ_i is kept in [z_min, z_max] by projecting θ̂_z,i onto the half-space where the bound holds.
//! - A hidden feature's rows leave the law and its estimates stop adapting until it returns.
//! - With four features the stacked Q̂ is 8 × 6 and (33) holds only in least squares:
//!   ρ = Q̂q̇_r − Ẑẏ_r ≠ 0 adds the indefinite term sig(Δy)^α1ᵀ K_y ρ to V̇ (57) (it enters (50)
//!   as +ρ, hence (53)). Both are reported ([`Telemetry::lsq_residual`],
//!   [`Telemetry::residual_power`]). [`LawMode::Square`] keeps the law inside the theorem
//!   (n/2 features, Q̂ square, (34) exact); [`RobustAdaptation`] bounds the estimates of the
//!   stacked law instead.

use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use serde::{Deserialize, Serialize};
use vs_robot::{CameraMounting, RobotModel};

use crate::config_file::{IbuvsConfigFile, ImageUnits, UnitSource};
use crate::regressor::{self, P1, P2};
use crate::{
    ControlError, ControlInput, ControlOutput, Controller, DampedSolver, Telemetry, Warning,
    WarningKind, sig, sig_scalar,
};

/// Joints a Q̂ row block holds without allocating (the MICO has 6).
const MAX_DOF: usize = 8;

/// How λ of (31) is chosen.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum GainSchedule {
    /// Constant λ.
    Constant {
        /// λ of (31) (1/s).
        lambda: f64,
    },
    /// The adaptive gain (66) of IBUVS-AAG: λ(x) = a·exp(−b·x) + c with a = λ(0) − λ(∞),
    /// b = λ'(0)/a, c = λ(∞), x = ‖Δy‖∞ / `error_unit_px` (the paper's infinity norm of the image
    /// error; in normalised image units when `error_unit_px` is a nominal focal length, as ViSP).
    Adaptive {
        /// λ(∞), the gain for large errors.
        lambda_inf: f64,
        /// λ(0), the gain at zero error.
        lambda_zero: f64,
        /// λ'(0), the slope at zero error (magnitude).
        slope_zero: f64,
        /// Pixels per unit of x.
        error_unit_px: f64,
    },
}

impl GainSchedule {
    /// λ for an image error of infinity norm `err_inf_px` (pixels), (31) or (66).
    pub fn lambda(&self, err_inf_px: f64) -> f64 {
        match *self {
            Self::Constant { lambda } => lambda,
            Self::Adaptive {
                lambda_inf,
                lambda_zero,
                slope_zero,
                error_unit_px,
            } => {
                let a = lambda_zero - lambda_inf;
                if a.abs() < 1e-15 {
                    return lambda_inf;
                }
                let b = slope_zero / a;
                a * (-b * err_inf_px / error_unit_px).exp() + lambda_inf
            }
        }
    }
}

/// Which features the law of (31)-(36) uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum LawMode {
    /// Every visible feature, stacked: Q̂ ∈ R^{2N×n}, q̇_r the damped least-squares solution of
    /// (33). With 2N > n, Q̂q̇_r = Ẑẏ_r holds only in least squares and V̇ (57) gains
    /// sig(Δy)^α1ᵀ K_y ρ, ρ = Q̂q̇_r − Ẑẏ_r, which has no sign: the theorem does not cover it.
    #[default]
    Stacked,
    /// n/2 features in the law (3 for a 6-joint arm): Q̂ is n × n and (34) is its exact inverse,
    /// so ρ = 0 and (57) holds as the paper derives it (while Q̂ is non-singular; the damping
    /// of [`IbuvsConfig::sigma_threshold`] still acts near singularity). The law's features are
    /// the first n/2 visible ones in the order of [`IbuvsConfig::law_features`] followed by the
    /// others in index order: when one of them is lost, the first visible monitored feature
    /// takes its place (with its own estimates); with fewer than n/2 visible, the law uses the
    /// ones there are (Q̂ wide, (34) exact). The other features are monitored only: their
    /// error is reported, ẑ is kept in its bounds, their θ̂_k, θ̂_z do not adapt (they are not in
    /// V of (52)).
    Square,
}

/// When the image laws (45)-(46) integrate.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AdaptOn {
    /// At every control update (explicit Euler over the control period), on the held or
    /// extrapolated pixels ([`IbuvsConfig::predict_pixels`]) between frames.
    #[default]
    EveryUpdate,
    /// Only at updates that bring a new frame (`ControlInput::new_frame`), over the time since
    /// the previous one (capped at `max_pixel_age`): the laws see measured pixels only, never
    /// the extrapolation, which is an observer the paper does not have. The dynamics law (44)
    /// runs on encoders and keeps integrating at every update.
    Frames,
}

/// Robust modifications of the adaptive laws (44)-(46) for the stacked case, where the paper's
/// V̇ (57) does not hold (see [`LawMode::Stacked`]). All off by default. None of them restores
/// finite-time convergence; what each still guarantees:
///
/// - **Projection** (`projection_k`, `projection_z`): after each step of (45) / (46),
///   θ̂_i is projected (Euclidean, the discrete projection operator) onto the ball
///   ‖θ̂_i − θ̂_i(0)‖ ≤ r·‖θ̂_i(0)‖ around its prior. The estimates stay in the ball whatever the
///   inputs; because Ψ = ψI the projection is also the Ψ-weighted one, and a projection onto a
///   convex set that contains the true θ_i never increases ‖θ̂ − θ‖_Ψ, so it does not increase
///   V of (52): when the truth is in the ball every property of the unprojected law is kept
///   (the theorem's in the square case). It does not remove the indefinite ρ term of the
///   stacked law: there it gives bounded estimates, not convergence.
/// - **σ-modification** (`sigma_*`): θ̂̇ = law − σ(θ̂ − θ̂(0)) for (44), (45), (46). V̇ gains
///   −σ‖Δθ‖²_Ψ + σΔθᵀΨ(θ − θ̂(0)): errors and estimates are uniformly ultimately bounded, with
///   a residual set that grows with σ‖θ − θ̂(0)‖; zero error is no longer an equilibrium unless
///   θ̂ = θ̂(0) there (bounded errors, not convergence, not finite time).
/// - **e-modification** (`e_mod_*`): θ̂̇ = law − ν‖w‖(θ̂ − θ̂(0)), with w the law's own error
///   signal (s_q for (44), K_y sig(Δy_i)^α1 of the feature for (45)-(46)): the leakage vanishes
///   with the error, so the estimates stop being pulled to the prior at zero error, with the
///   same kind of ultimate bound as σ-modification away from it.
///
/// Each acts only where its law adapts (Ψ⁻¹ > 0).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RobustAdaptation {
    /// r_k of the projection of θ̂_k,i (45), relative to ‖θ̂_k,i(0)‖; absent: off.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub projection_k: Option<f64>,
    /// r_z of the projection of θ̂_z,i (46), relative to ‖θ̂_z,i(0)‖; absent: off. It acts
    /// before the depth-bound projection of the next update (both are projections onto convex
    /// sets, each non-expansive toward a truth inside it).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub projection_z: Option<f64>,
    /// σ of (44) (1/s).
    pub sigma_d: f64,
    /// σ of (45) (1/s).
    pub sigma_k: f64,
    /// σ of (46) (1/s).
    pub sigma_z: f64,
    /// ν of (44) (1/s per unit of ‖s_q‖).
    pub e_mod_d: f64,
    /// ν of (45) (1/s per unit of ‖K_y sig(Δy_i)^α1‖).
    pub e_mod_k: f64,
    /// ν of (46) (1/s per unit of ‖K_y sig(Δy_i)^α1‖).
    pub e_mod_z: f64,
}

impl RobustAdaptation {
    fn leak_d(&self) -> bool {
        self.sigma_d > 0.0 || self.e_mod_d > 0.0
    }
    fn leak_k(&self) -> bool {
        self.sigma_k > 0.0 || self.e_mod_k > 0.0
    }
    fn leak_z(&self) -> bool {
        self.sigma_z > 0.0 || self.e_mod_z > 0.0
    }
}

/// Projects `est` onto the ball ‖est − center‖ ≤ radius (Euclidean).
fn project_ball<const P: usize>(
    est: &mut SVector<f64, P>,
    center: &SVector<f64, P>,
    radius: f64,
) -> bool {
    let dev = *est - center;
    let d = dev.norm();
    if d > radius {
        *est = center + dev * (radius / d);
        true
    } else {
        false
    }
}

/// Gains and numerical safeguards of the IBUVS family.
///
/// In a scenario file `image_scale` and `gain.error_unit_px` may be `"prior"` and `depth_max`
/// and `max_pixel_age` may be `"off"` (see [`crate::UnitSpec`]); the options after
/// `max_pixel_age` default to the behaviour before they existed.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(from = "IbuvsConfigFile", into = "IbuvsConfigFile")]
pub struct IbuvsConfig {
    /// Display name ("IBUVS-F", "IBUVS-A", "IBUVS-AAG").
    pub name: String,
    /// λ of (31), constant or (66).
    pub gain: GainSchedule,
    /// α1 of (36), 0 < α1 ≤ 1 (1 gives IBUVS-A); α2 = 2α1/(1 + α1).
    pub alpha1: f64,
    /// K_y = k_y·I (36).
    pub k_y: f64,
    /// K_s = diag(k_s) (36), one per joint (N·m per (rad/s)^α2).
    pub k_s: Vec<f64>,
    /// Ψ_d⁻¹ = psi_d_inv·I (44); 0 freezes θ̂_d.
    pub psi_d_inv: f64,
    /// Ψ_k⁻¹ = psi_k_inv·I (45); 0 freezes θ̂_k.
    pub psi_k_inv: f64,
    /// Ψ_z⁻¹ = psi_z_inv·I (46); 0 stops the law (46), but not the depth-bound projection: ẑ =
    /// Y_z(q)θ̂_z still changes with q, and when it leaves [depth_min, depth_max] θ̂_z is
    /// projected back (a frozen θ̂_z would hand the law a depth outside the bounds).
    pub psi_z_inv: f64,
    /// Pixels per controller image unit: the law runs on y / image_scale (NOTES §2: for α1 < 1 the
    /// unit changes the controller). `"prior"` in a file: the prior's nominal focal length
    /// √(fx·fy) ([`Self::resolve_prior_units`]); [`Self::units`] says which. Assign a number
    /// with [`Self::set_image_scale`] so that the source follows.
    pub image_scale: f64,
    /// Lower bound on every ẑ_i (m). It cannot be switched off: ẑ divides the extrapolation
    /// (22) and scales q̇_r (33), and ẑ ≤ 0 would reverse the law.
    pub depth_min: f64,
    /// Upper bound on every ẑ_i (m); `"off"` in a file (+∞): no upper bound.
    pub depth_max: f64,
    /// Smallest singular value of Q̂ (controller units) below which the pseudo-inverse damps.
    pub sigma_threshold: f64,
    /// Largest damping factor μ of the pseudo-inverse.
    pub mu_max: f64,
    /// Time constant of the q̈_r filter (s); 0 takes the raw finite difference.
    pub ddq_r_filter_tau: f64,
    /// Extrapolate pixels between frames with ŷ̇ = D̂q̇/ẑ.
    pub predict_pixels: bool,
    /// Residual ‖Q̂q̇_r − Ẑẏ_r‖ / ‖Ẑẏ_r‖ above which a warning is raised.
    pub residual_warning: f64,
    /// Pixels older than this (s) are stale: every feature leaves the law (q̇_r = 0, no
    /// kinematic or depth adaptation) until a frame arrives. Extrapolating or adapting on old
    /// pixels diverges: a 2 s camera drop drove ‖θ̂_k‖ to 2500× its initial value in eth_cam2.
    /// Default 0.1 s; `"off"` in a file (+∞): pixels are never stale.
    pub max_pixel_age: f64,
    /// Which features the law uses (default: every visible one, stacked).
    pub law: LawMode,
    /// [`LawMode::Square`]: the features (1-based, as `u1`…`u4` of the trace) preferred for the
    /// law, n/2 of them; empty: the first n/2. Ignored by the stacked law.
    pub law_features: Vec<usize>,
    /// Projection, σ- and e-modification of (44)-(46) (default: none).
    pub robust: RobustAdaptation,
    /// When (45)-(46) integrate (default: every update).
    pub adapt_on: AdaptOn,
    /// Where `image_scale` and `gain.error_unit_px` come from (not a key of the file: the file
    /// says it by writing `"prior"` or a number).
    pub units: ImageUnits,
}

/// Default [`IbuvsConfig::max_pixel_age`]: three frame periods of a 30 Hz camera.
pub fn default_max_pixel_age() -> f64 {
    0.1
}

impl IbuvsConfig {
    /// α2 = 2α1/(1 + α1) of (36).
    pub fn alpha2(&self) -> f64 {
        2.0 * self.alpha1 / (1.0 + self.alpha1)
    }

    /// Sets `image_scale` to an explicit number of pixels.
    pub fn set_image_scale(&mut self, px: f64) {
        self.image_scale = px;
        self.units.image_scale = UnitSource::Explicit;
    }

    /// Sets the adaptive gain's `error_unit_px` to an explicit number of pixels (no effect on a
    /// constant gain).
    pub fn set_error_unit_px(&mut self, px: f64) {
        if let GainSchedule::Adaptive { error_unit_px, .. } = &mut self.gain {
            *error_unit_px = px;
            self.units.error_unit_px = UnitSource::Explicit;
        }
    }

    /// This configuration with every unit given as `"prior"` set to `prior_focal_px`, the
    /// nominal focal length of the controller's prior intrinsics (the scenario loader passes
    /// √(fx·fy) of `controller.prior.intrinsics`: the controller never sees the true camera).
    /// The sources stay [`UnitSource::Prior`]. A `"prior"` unit that holds a number other than
    /// the placeholder 0 or `prior_focal_px` was assigned in code without
    /// [`Self::set_image_scale`]: that is refused rather than silently overwritten.
    pub fn resolve_prior_units(&self, prior_focal_px: f64) -> Result<IbuvsConfig, ControlError> {
        if !(prior_focal_px.is_finite() && prior_focal_px > 0.0) {
            return Err(ControlError::BadConfig {
                field: "prior intrinsics".into(),
                reason: format!("nominal focal length must be positive, got {prior_focal_px}"),
            });
        }
        let fill = |field: &str, v: &mut f64| {
            if *v == 0.0 || *v == prior_focal_px {
                *v = prior_focal_px;
                Ok(())
            } else {
                Err(ControlError::BadConfig {
                    field: field.to_string(),
                    reason: format!(
                        "is \"prior\" ({prior_focal_px} px) but holds {v}: set a number with \
                         IbuvsConfig::set_image_scale / set_error_unit_px"
                    ),
                })
            }
        };
        let mut out = self.clone();
        if out.units.image_scale == UnitSource::Prior {
            fill("image_scale", &mut out.image_scale)?;
        }
        if out.units.error_unit_px == UnitSource::Prior
            && let GainSchedule::Adaptive { error_unit_px, .. } = &mut out.gain
        {
            fill("gain.error_unit_px", error_unit_px)?;
        }
        Ok(out)
    }

    /// The checks of the options of issue 11 (law mode, law features, robust adaptation), with
    /// field names relative to the scheme table; `n_features` when known.
    pub fn validate_options(
        &self,
        dof: usize,
        n_features: Option<usize>,
    ) -> Result<(), ControlError> {
        let bad = |field: String, reason: String| ControlError::BadConfig { field, reason };
        if self.law == LawMode::Square {
            if !dof.is_multiple_of(2) {
                return Err(bad(
                    "law".into(),
                    format!("\"square\" needs an even number of joints (n/2 features), got {dof}"),
                ));
            }
            let k = dof / 2;
            if !self.law_features.is_empty() && self.law_features.len() != k {
                return Err(bad(
                    "law_features".into(),
                    format!(
                        "needs {k} features (n/2 for {dof} joints), got {}",
                        self.law_features.len()
                    ),
                ));
            }
            if let Some(nf) = n_features
                && nf < k
            {
                return Err(bad(
                    "law".into(),
                    format!("\"square\" needs at least {k} features, the board has {nf}"),
                ));
            }
            for (i, &f) in self.law_features.iter().enumerate() {
                let max = n_features.unwrap_or(usize::MAX);
                if f == 0 || f > max {
                    return Err(bad(
                        format!("law_features[{i}]"),
                        match n_features {
                            Some(nf) => format!("features are numbered 1 to {nf}, got {f}"),
                            None => "features are numbered from 1, got 0".into(),
                        },
                    ));
                }
                if self.law_features[..i].contains(&f) {
                    return Err(bad(
                        format!("law_features[{i}]"),
                        format!("feature {f} is listed twice"),
                    ));
                }
            }
        } else if !self.law_features.is_empty() {
            return Err(bad(
                "law_features".into(),
                "applies to law = \"square\" only".into(),
            ));
        }
        let r = &self.robust;
        for (name, v) in [
            ("projection_k", r.projection_k),
            ("projection_z", r.projection_z),
        ] {
            if let Some(v) = v
                && !(v.is_finite() && v > 0.0)
            {
                return Err(bad(
                    format!("robust.{name}"),
                    format!("must be a positive number (relative radius), got {v}"),
                ));
            }
        }
        for (name, v) in [
            ("sigma_d", r.sigma_d),
            ("sigma_k", r.sigma_k),
            ("sigma_z", r.sigma_z),
            ("e_mod_d", r.e_mod_d),
            ("e_mod_k", r.e_mod_k),
            ("e_mod_z", r.e_mod_z),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(
                    format!("robust.{name}"),
                    format!("must be a non-negative number, got {v}"),
                ));
            }
        }
        Ok(())
    }

    fn validate(&self, dof: usize) -> Result<(), ControlError> {
        let bad = |field: &str, reason: String| ControlError::BadConfig {
            field: field.to_string(),
            reason,
        };
        let positive = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(bad(field, format!("must be a positive number, got {v}")))
            }
        };
        let unresolved = |field: &str| {
            bad(
                field,
                "is \"prior\" and was not resolved: fill it from the prior's intrinsics first \
                 (IbuvsConfig::resolve_prior_units, vs_scenario::resolve_controller_units)"
                    .into(),
            )
        };
        if self.units.image_scale == UnitSource::Prior && self.image_scale == 0.0 {
            return Err(unresolved("image_scale"));
        }
        if let GainSchedule::Adaptive { error_unit_px, .. } = self.gain
            && self.units.error_unit_px == UnitSource::Prior
            && error_unit_px == 0.0
        {
            return Err(unresolved("error_unit_px"));
        }
        let positive_or_off = |field: &str, v: f64| {
            if v > 0.0 && !v.is_nan() {
                Ok(())
            } else {
                Err(bad(
                    field,
                    format!("must be a positive number or \"off\", got {v}"),
                ))
            }
        };
        let non_negative = |field: &str, v: f64| {
            if v.is_finite() && v >= 0.0 {
                Ok(())
            } else {
                Err(bad(
                    field,
                    format!("must be a non-negative number, got {v}"),
                ))
            }
        };
        if !(self.alpha1.is_finite() && self.alpha1 > 0.0 && self.alpha1 <= 1.0) {
            return Err(bad(
                "alpha1",
                format!("must be in (0, 1], got {}", self.alpha1),
            ));
        }
        match &self.gain {
            GainSchedule::Constant { lambda } => positive("lambda", *lambda)?,
            GainSchedule::Adaptive {
                lambda_inf,
                lambda_zero,
                slope_zero,
                error_unit_px,
            } => {
                positive("lambda_inf", *lambda_inf)?;
                positive("lambda_zero", *lambda_zero)?;
                non_negative("slope_zero", *slope_zero)?;
                positive("error_unit_px", *error_unit_px)?;
                if lambda_zero < lambda_inf {
                    return Err(bad(
                        "lambda_zero",
                        "must not be below lambda_inf (66)".into(),
                    ));
                }
            }
        }
        positive("k_y", self.k_y)?;
        if self.k_s.len() != dof {
            return Err(bad(
                "k_s",
                format!(
                    "needs {dof} entries (one per joint), got {}",
                    self.k_s.len()
                ),
            ));
        }
        for &k in &self.k_s {
            positive("k_s", k)?;
        }
        non_negative("psi_d_inv", self.psi_d_inv)?;
        non_negative("psi_k_inv", self.psi_k_inv)?;
        non_negative("psi_z_inv", self.psi_z_inv)?;
        positive("image_scale", self.image_scale)?;
        positive("depth_min", self.depth_min)?;
        positive_or_off("depth_max", self.depth_max)?;
        if self.depth_max <= self.depth_min {
            return Err(bad("depth_max", "must exceed depth_min".into()));
        }
        positive("sigma_threshold", self.sigma_threshold)?;
        non_negative("mu_max", self.mu_max)?;
        non_negative("ddq_r_filter_tau", self.ddq_r_filter_tau)?;
        positive("residual_warning", self.residual_warning)?;
        positive_or_off("max_pixel_age", self.max_pixel_age)?;
        self.validate_options(dof, None)
    }
}

/// Initial estimates θ̂(0): dynamics (10 per link), kinematics (36 per feature, pixel units) and
/// depth (13 per feature), all the controller's prior knowledge of the unknowns.
#[derive(Clone, Debug, PartialEq)]
pub struct InitialEstimates {
    /// θ̂_d(0).
    pub theta_d: DVector<f64>,
    /// θ̂_k,i(0) per feature, in pixels.
    pub theta_k: Vec<SVector<f64, P1>>,
    /// θ̂_z,i(0) per feature.
    pub theta_z: Vec<SVector<f64, P2>>,
}

/// The true quantities the Lyapunov function (52) needs; only an evaluator that knows the plant
/// (the testbed) can supply them, the controller never uses them.
pub struct LyapunovTruth<'a> {
    /// v ↦ H(q) v of the plant (its mass matrix times a joint vector; `None` if it cannot).
    pub mass_times: &'a dyn Fn(&[f64]) -> Option<DVector<f64>>,
    /// θ_d of the plant.
    pub theta_d: &'a DVector<f64>,
    /// θ_k,i (pixel units).
    pub theta_k: &'a [SVector<f64, P1>],
    /// θ_z,i.
    pub theta_z: &'a [SVector<f64, P2>],
    /// True depths z_i (m).
    pub depths: &'a [f64],
}

/// The IBUVS family of controllers.
#[derive(Clone)]
pub struct Ibuvs {
    cfg: IbuvsConfig,
    model: RobotModel,
    mounting: CameraMounting,
    n_features: usize,
    theta_d: DVector<f64>,
    /// In controller units (rows 1-2 of M̄ divided by image_scale).
    theta_k: Vec<SVector<f64, P1>>,
    theta_z: Vec<SVector<f64, P2>>,
    /// θ̂(0), the centres of [`RobustAdaptation`] (θ̂_k in controller units).
    theta_d0: DVector<f64>,
    theta_k0: Vec<SVector<f64, P1>>,
    theta_z0: Vec<SVector<f64, P2>>,
    /// Time since (45)-(46) last integrated, for [`AdaptOn::Frames`].
    adapt_elapsed: f64,
    /// [`LawMode::Square`]: features in order of preference for the law (0-based).
    law_order: Vec<usize>,
    /// Joint positions of the last update and the pixel (controller units) each feature was
    /// last used at, for [`Controller::image_jacobian`].
    last_q: Vec<f64>,
    last_y: Vec<Option<[f64; 2]>>,
    prev_dq_r: Option<DVector<f64>>,
    ddq_r: DVector<f64>,
    telemetry: Telemetry,
    /// Last image error per feature in controller units (0 for hidden ones), for V.
    error_units: Vec<[f64; 2]>,
    visible: Vec<bool>,
    /// Q̂ of the last update (visible features' rows), for the condition number on demand.
    last_q_stack: DMatrix<f64>,
    /// Damped least squares for (33), carrying the eigenvectors of Q̂ᵀQ̂ between updates.
    solver: DampedSolver,
    /// Reused buffers of the update.
    rows: Vec<Row>,
    parts: regressor::JacobianParts,
    rhs: DVector<f64>,
    err_stack: DVector<f64>,
}

/// One visible feature in an update: measured (optionally extrapolated) pixel, error, the
/// reference image velocity of (31), ẑ and its two rows of Q̂ (32).
#[derive(Clone, Debug)]
struct Row {
    i: usize,
    /// In the law (every visible feature for the stacked law), or monitored only.
    in_law: bool,
    y: [f64; 2],
    err: [f64; 2],
    dy_r: [f64; 2],
    z_hat: f64,
    q_hat: SMatrix<f64, 2, MAX_DOF>,
}

/// σ_min/σ_max of Q̂ (0 for an empty or non-finite one).
fn inverse_condition(q: &DMatrix<f64>) -> f64 {
    match crate::singular_values_via_gram(q) {
        Some(sv) if sv.first().is_some_and(|&m| m > 0.0) => sv[sv.len() - 1] / sv[0],
        _ => 0.0,
    }
}

/// θ_k in pixels → controller units: rows 1-2 of M̄ scale by 1/image_scale.
fn scale_theta_k(th: &SVector<f64, P1>, factor: f64) -> SVector<f64, P1> {
    let mut out = *th;
    for r in 0..2 {
        for a in 0..3 {
            out[3 * r + a] *= factor;
            for b in 0..3 {
                out[9 + 9 * r + 3 * a + b] *= factor;
            }
        }
    }
    out
}

impl Ibuvs {
    /// A controller for `model` with the camera mounted as `mounting` (Table 1: which T(q) the
    /// unified model uses; a structural fact, not a parameter).
    pub fn new(
        model: RobotModel,
        mounting: CameraMounting,
        cfg: IbuvsConfig,
        init: InitialEstimates,
    ) -> Result<Self, ControlError> {
        let dof = model.dof();
        cfg.validate(dof)?;
        if dof > MAX_DOF {
            return Err(ControlError::BadConfig {
                field: "robot".into(),
                reason: format!("IBUVS supports up to {MAX_DOF} joints, the robot has {dof}"),
            });
        }
        let n_features = init.theta_k.len();
        if n_features == 0 || init.theta_z.len() != n_features {
            return Err(ControlError::BadConfig {
                field: "initial estimates".into(),
                reason: format!(
                    "need one θ̂_k and one θ̂_z per feature, got {} and {}",
                    init.theta_k.len(),
                    init.theta_z.len()
                ),
            });
        }
        if init.theta_d.len() != vs_robot::PARAMS_PER_LINK * dof {
            return Err(ControlError::BadConfig {
                field: "theta_d".into(),
                reason: format!(
                    "needs {} entries, got {}",
                    vs_robot::PARAMS_PER_LINK * dof,
                    init.theta_d.len()
                ),
            });
        }
        let finite = init.theta_d.iter().all(|v| v.is_finite())
            && init.theta_k.iter().all(|t| t.iter().all(|v| v.is_finite()))
            && init.theta_z.iter().all(|t| t.iter().all(|v| v.is_finite()));
        if !finite {
            return Err(ControlError::BadConfig {
                field: "initial estimates".into(),
                reason: "contain a non-finite number".into(),
            });
        }
        cfg.validate_options(dof, Some(n_features))?;
        let inv = 1.0 / cfg.image_scale;
        let theta_k: Vec<_> = init.theta_k.iter().map(|t| scale_theta_k(t, inv)).collect();
        let law_order = cfg
            .law_features
            .iter()
            .map(|&f| f - 1)
            .chain((0..n_features).filter(|i| !cfg.law_features.contains(&(i + 1))))
            .collect();
        Ok(Self {
            theta_d0: init.theta_d.clone(),
            theta_k0: theta_k.clone(),
            theta_z0: init.theta_z.clone(),
            adapt_elapsed: 0.0,
            law_order,
            last_q: Vec::with_capacity(dof),
            last_y: vec![None; n_features],
            theta_k,
            theta_z: init.theta_z,
            theta_d: init.theta_d,
            prev_dq_r: None,
            ddq_r: DVector::zeros(dof),
            telemetry: Telemetry::default(),
            error_units: vec![[0.0; 2]; n_features],
            visible: vec![false; n_features],
            last_q_stack: DMatrix::zeros(0, dof),
            solver: DampedSolver::default(),
            rows: Vec::with_capacity(n_features),
            parts: regressor::JacobianParts {
                per_joint: Vec::with_capacity(dof),
            },
            rhs: DVector::zeros(0),
            err_stack: DVector::zeros(0),
            cfg,
            model,
            mounting,
            n_features,
        })
    }

    /// The configuration.
    pub fn config(&self) -> &IbuvsConfig {
        &self.cfg
    }

    /// V of (52) for the state of the last update, given the plant's truth. Estimates whose
    /// adaptation is off (Ψ⁻¹ = 0) contribute a constant and are left out.
    pub fn lyapunov_value(&self, truth: &LyapunovTruth<'_>) -> f64 {
        let a1 = self.cfg.alpha1;
        let v1: f64 = self
            .error_units
            .iter()
            .zip(truth.depths)
            .map(|(e, z)| {
                z / (a1 + 1.0)
                    * self.cfg.k_y
                    * (e[0].abs().powf(a1 + 1.0) + e[1].abs().powf(a1 + 1.0))
            })
            .sum();
        let s = &self.telemetry.s_q;
        let v2 = match (truth.mass_times)(s) {
            Some(hs) if hs.len() == s.len() => {
                0.5 * hs.iter().zip(s).map(|(a, b)| a * b).sum::<f64>()
            }
            _ => 0.0,
        };
        let mut v3 = 0.0;
        if self.cfg.psi_d_inv > 0.0 {
            v3 += 0.5 / self.cfg.psi_d_inv * (&self.theta_d - truth.theta_d).norm_squared();
        }
        let inv = 1.0 / self.cfg.image_scale;
        if self.cfg.psi_k_inv > 0.0 {
            for (est, tru) in self.theta_k.iter().zip(truth.theta_k) {
                v3 += 0.5 / self.cfg.psi_k_inv * (est - scale_theta_k(tru, inv)).norm_squared();
            }
        }
        if self.cfg.psi_z_inv > 0.0 {
            for (est, tru) in self.theta_z.iter().zip(truth.theta_z) {
                v3 += 0.5 / self.cfg.psi_z_inv * (est - tru).norm_squared();
            }
        }
        v1 + v2 + v3
    }

    fn fail(&self, t: f64, quantity: &'static str, diagnosis: String) -> ControlError {
        ControlError::NotFinite {
            controller: self.cfg.name.clone(),
            t,
            quantity,
            diagnosis,
        }
    }
}

impl Controller for Ibuvs {
    fn name(&self) -> &str {
        &self.cfg.name
    }

    fn estimates(&self) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        (
            self.theta_d.iter().copied().collect(),
            self.theta_k
                .iter()
                .flat_map(|t| t.iter().copied())
                .collect(),
            self.theta_z
                .iter()
                .flat_map(|t| t.iter().copied())
                .collect(),
        )
    }

    fn telemetry(&self) -> Telemetry {
        // The condition number is diagnostics only: computed when asked, not every update.
        let mut t = self.telemetry.clone();
        t.jacobian_inverse_condition = inverse_condition(&self.last_q_stack);
        t
    }

    fn lyapunov(&self, truth: &LyapunovTruth<'_>) -> Option<f64> {
        Some(self.lyapunov_value(truth))
    }

    /// D̂(y)/ẑ of every feature (22), in pixels per radian, at the last update's joint
    /// positions and, per feature, the pixel that update used (extrapolated when
    /// `predict_pixels`; the last visible one for a feature hidden since), with the estimates
    /// after that update's adaptation step. `None` until every feature has been seen.
    fn image_jacobian(&self) -> Option<DMatrix<f64>> {
        if self.last_q.is_empty() {
            return None;
        }
        let t = self
            .model
            .unified_transform(&self.last_q, self.mounting)
            .ok()?;
        let s = self.cfg.image_scale;
        let pixels: Option<Vec<[f64; 2]>> = self
            .last_y
            .iter()
            .map(|y| y.map(|y| [y[0] * s, y[1] * s]))
            .collect();
        let theta_k: Vec<_> = self.theta_k.iter().map(|t| scale_theta_k(t, s)).collect();
        Some(regressor::image_jacobian(
            &t,
            &pixels?,
            &theta_k,
            &self.theta_z,
        ))
    }

    fn update(&mut self, input: &ControlInput<'_>) -> Result<ControlOutput, ControlError> {
        let n = self.model.dof();
        let nf = self.n_features;
        let bad_input = |reason: String| ControlError::BadInput {
            controller: self.cfg.name.clone(),
            reason,
        };
        if input.q.len() != n || input.dq.len() != n {
            return Err(bad_input(format!(
                "expected {n} joint positions and velocities"
            )));
        }
        if input.pixels.len() != nf || input.desired.y.len() != nf || input.desired.dy.len() != nf {
            return Err(bad_input(format!(
                "expected {nf} features in pixels and desired trajectory"
            )));
        }
        if !(input.dt.is_finite() && input.dt > 0.0) {
            return Err(bad_input(format!("dt must be positive, got {}", input.dt)));
        }
        let s = self.cfg.image_scale;
        let a1 = self.cfg.alpha1;
        let a2 = self.cfg.alpha2();
        let dt = input.dt;
        let mut warnings = Vec::new();
        self.adapt_elapsed += dt;

        let t_q = self
            .model
            .unified_transform(input.q, self.mounting)
            .map_err(|e| bad_input(e.to_string()))?;
        let (a_dq, b_dq) = regressor::directional(&t_q, input.dq);
        let depth_row = regressor::depth_row(&t_q.r, &t_q.p);

        // Per visible feature (see [`Row`]). The buffers are the controller's, reused: no
        // allocation per update once sized.
        let mut rows = std::mem::take(&mut self.rows);
        rows.clear();
        let mut parts = std::mem::take(&mut self.parts);
        let mut err_inf_px = 0.0_f64;
        for i in 0..nf {
            if let (Some(p), yd) = (input.pixels[i], input.desired.y[i]) {
                err_inf_px = err_inf_px
                    .max((p[0] - yd[0]).abs())
                    .max((p[1] - yd[1]).abs());
            }
        }
        let lambda = self.cfg.gain.lambda(err_inf_px);
        let stale = input.pixel_age > self.cfg.max_pixel_age;
        if stale {
            warnings.push(Warning::with_values(
                WarningKind::StalePixels,
                None,
                [input.pixel_age, self.cfg.max_pixel_age, 0.0],
            ));
        }
        for i in 0..nf {
            let pixel = if stale { None } else { input.pixels[i] };
            let Some(p) = pixel else {
                self.visible[i] = false;
                self.error_units[i] = [0.0; 2];
                warnings.push(Warning::new(WarningKind::FeatureLost, Some(i)));
                continue;
            };
            self.visible[i] = true;
            // Depth estimate (28) with projection onto [z_min, z_max].
            let mut z_hat = (depth_row * self.theta_z[i])[0];
            let bound = if z_hat < self.cfg.depth_min {
                Some(self.cfg.depth_min)
            } else if z_hat > self.cfg.depth_max {
                Some(self.cfg.depth_max)
            } else {
                None
            };
            if let Some(zb) = bound {
                let nrm = depth_row.norm_squared();
                self.theta_z[i] += depth_row.transpose() * ((zb - z_hat) / nrm);
                z_hat = zb;
                warnings.push(Warning::with_values(
                    WarningKind::DepthAtBound,
                    Some(i),
                    [zb, 0.0, 0.0],
                ));
            }
            let mut y = [p[0] / s, p[1] / s];
            parts.recompute(&t_q, &self.theta_k[i]);
            if self.cfg.predict_pixels && input.pixel_age > 0.0 {
                // ŷ̇ = D̂(y) q̇ / ẑ (22) at the measured pixel.
                let (mut du, mut dv) = (0.0, 0.0);
                for (pj, &w) in parts.per_joint.iter().zip(input.dq) {
                    du += (pj[0] - y[0] * pj[2]) * w;
                    dv += (pj[1] - y[1] * pj[2]) * w;
                }
                y = [
                    y[0] + du / z_hat * input.pixel_age,
                    y[1] + dv / z_hat * input.pixel_age,
                ];
            }
            let yd = input.desired.y[i];
            let dyd = input.desired.dy[i];
            let err = [y[0] - yd[0] / s, y[1] - yd[1] / s];
            let dy_r = [dyd[0] / s - lambda * err[0], dyd[1] / s - lambda * err[1]];
            // (32): Q̂ = D̂(y) + Δy d̂ᵀ/(1 + α1), at the extrapolated pixel when predicting.
            let q_hat = SMatrix::<f64, 2, MAX_DOF>::from_fn(|r, j| {
                parts
                    .per_joint
                    .get(j)
                    .map_or(0.0, |pj| pj[r] - y[r] * pj[2] + err[r] * pj[2] / (1.0 + a1))
            });
            self.error_units[i] = err;
            self.last_y[i] = Some(y);
            rows.push(Row {
                i,
                in_law: true,
                y,
                err,
                dy_r,
                z_hat,
                q_hat,
            });
        }

        if self.cfg.law == LawMode::Square {
            // n/2 features in the law, by preference; the others are monitored only.
            let k = n / 2;
            for r in rows.iter_mut() {
                r.in_law = false;
            }
            let mut taken = 0;
            for &f in &self.law_order {
                if taken == k {
                    break;
                }
                if let Some(r) = rows.iter_mut().find(|r| r.i == f) {
                    r.in_law = true;
                    taken += 1;
                }
            }
            for r in rows.iter().filter(|r| !r.in_law) {
                self.error_units[r.i] = [0.0; 2];
            }
        }

        // (33)-(34): q̇_r = Q̂⁺ Ẑ ẏ_r over the features in the law.
        let m = 2 * rows.iter().filter(|r| r.in_law).count();
        let mut q_stack = std::mem::take(&mut self.last_q_stack);
        let mut rhs = std::mem::take(&mut self.rhs);
        let mut err_stack = std::mem::take(&mut self.err_stack);
        if q_stack.shape() != (m, n) {
            q_stack = DMatrix::zeros(m, n);
            rhs = DVector::zeros(m);
            err_stack = DVector::zeros(m);
        }
        for (k, r) in rows.iter().filter(|r| r.in_law).enumerate() {
            q_stack
                .view_mut((2 * k, 0), (2, n))
                .copy_from(&r.q_hat.columns(0, n));
            rhs[2 * k] = r.z_hat * r.dy_r[0];
            rhs[2 * k + 1] = r.z_hat * r.dy_r[1];
            err_stack[2 * k] = r.err[0];
            err_stack[2 * k + 1] = r.err[1];
        }
        let (dq_r, rho) = if m == 0 {
            warnings.push(Warning::new(WarningKind::NoFeatures, None));
            (DVector::zeros(n), DVector::zeros(0))
        } else {
            let sol = self
                .solver
                .solve(&q_stack, &rhs, self.cfg.sigma_threshold, self.cfg.mu_max)
                .ok_or_else(|| {
                    self.fail(
                        input.t,
                        "Q̂",
                        format!("eigen decomposition failed; ‖Q̂‖ = {:.3e}", q_stack.norm()),
                    )
                })?;
            let mut dq_r = sol.x;
            if sol.damping > 0.0 {
                warnings.push(Warning::with_values(
                    WarningKind::NearSingularJacobian,
                    None,
                    [
                        sol.sigma_min.unwrap_or(0.0),
                        self.cfg.sigma_threshold,
                        sol.damping,
                    ],
                ));
            } else if self.cfg.law == LawMode::Square && m == n {
                // (34) for a square Q̂ is Q̂⁻¹: solve with it directly (LU) rather than through
                // the normal equations, whose rounding grows with cond(Q̂)².
                if let Some(x) = q_stack.clone().lu().solve(&rhs)
                    && x.iter().all(|v| v.is_finite())
                {
                    dq_r = x;
                }
            }
            // ρ = Q̂q̇_r − Ẑẏ_r: zero where (33)-(34) hold exactly.
            let rho = &q_stack * &dq_r - &rhs;
            let residual = rho.norm();
            if residual > self.cfg.residual_warning * rhs.norm().max(1e-12) {
                warnings.push(Warning::with_values(
                    WarningKind::LargeResidual,
                    None,
                    [residual, rhs.norm(), 0.0],
                ));
            }
            (dq_r, rho)
        };
        let residual = if m == 0 { 0.0 } else { rho.norm() };
        if dq_r.iter().any(|v| !v.is_finite()) {
            return Err(self.fail(
                input.t,
                "q̇_r",
                format!(
                    "‖Ẑẏ_r‖ = {:.3e}, 1/cond(Q̂) = {:.3e}",
                    rhs.norm(),
                    inverse_condition(&q_stack)
                ),
            ));
        }

        // q̈_r by a filtered finite difference of q̇_r.
        if let Some(prev) = &self.prev_dq_r {
            let raw = (&dq_r - prev) / dt;
            let w = if self.cfg.ddq_r_filter_tau > 0.0 {
                dt / (self.cfg.ddq_r_filter_tau + dt)
            } else {
                1.0
            };
            self.ddq_r = &self.ddq_r + (raw - &self.ddq_r) * w;
        }
        self.prev_dq_r = Some(dq_r.clone());

        let dq = DVector::from_column_slice(input.dq);
        let s_q = &dq - &dq_r;
        // Y_d θ̂_d for (36) and Y_dᵀ s_q for (44), without forming Y_d.
        let (y_d_theta, y_d_t_s) = self
            .model
            .slotine_li_products(
                input.q,
                input.dq,
                dq_r.as_slice(),
                self.ddq_r.as_slice(),
                &self.theta_d,
                s_q.as_slice(),
            )
            .map_err(|e| bad_input(e.to_string()))?;

        // (36): τ = Y_d θ̂_d − Q̂ᵀ K_y sig(Δy)^α1 − K_s sig(s_q)^α2.
        let sig_e = DVector::from_vec(sig(err_stack.as_slice(), a1));
        let mut tau = y_d_theta;
        if m > 0 {
            tau -= q_stack.transpose() * (&sig_e * self.cfg.k_y);
        }
        for j in 0..n {
            tau[j] -= self.cfg.k_s[j] * sig_scalar(s_q[j], a2);
        }
        if let Some(j) = tau.iter().position(|v| !v.is_finite()) {
            return Err(self.fail(
                input.t,
                "τ",
                format!(
                    "joint {j}; ‖Δy‖ = {:.3e}, ‖s_q‖ = {:.3e}, ‖θ̂_d‖ = {:.3e}, 1/cond(Q̂) = {:.3e}",
                    err_stack.norm(),
                    s_q.norm(),
                    self.theta_d.norm(),
                    inverse_condition(&q_stack)
                ),
            ));
        }

        // Adaptive laws (44)-(46), explicit Euler over the control period; the robust
        // modifications (leakage from the estimate before the step, projection after it) only
        // when configured.
        let robust = &self.cfg.robust;
        if self.cfg.psi_d_inv > 0.0 {
            let leak = robust.leak_d().then(|| {
                let nu = robust.sigma_d + robust.e_mod_d * s_q.norm();
                (&self.theta_d - &self.theta_d0) * (nu * dt)
            });
            self.theta_d -= y_d_t_s * (self.cfg.psi_d_inv * dt);
            if let Some(l) = leak {
                self.theta_d -= l;
            }
        }
        let h_image = match self.cfg.adapt_on {
            AdaptOn::EveryUpdate => Some(dt),
            AdaptOn::Frames if input.new_frame => {
                Some(self.adapt_elapsed.min(self.cfg.max_pixel_age))
            }
            AdaptOn::Frames => None,
        };
        if let Some(h) = h_image {
            if self.cfg.adapt_on == AdaptOn::Frames {
                self.adapt_elapsed = 0.0;
            }
            for (k, r) in rows.iter().filter(|r| r.in_law).enumerate() {
                let ky_sig = [self.cfg.k_y * sig_e[2 * k], self.cfg.k_y * sig_e[2 * k + 1]];
                let w_norm = || (ky_sig[0] * ky_sig[0] + ky_sig[1] * ky_sig[1]).sqrt();
                if self.cfg.psi_k_inv > 0.0 {
                    let leak = robust.leak_k().then(|| {
                        let nu = robust.sigma_k + robust.e_mod_k * w_norm();
                        (self.theta_k[r.i] - self.theta_k0[r.i]) * (nu * h)
                    });
                    let g = regressor::y_k_transpose_times(r.y, r.err, a1, &a_dq, &b_dq, ky_sig);
                    self.theta_k[r.i] += g * (self.cfg.psi_k_inv * h);
                    if let Some(l) = leak {
                        self.theta_k[r.i] -= l;
                    }
                    if let Some(rad) = robust.projection_k {
                        let radius = rad * self.theta_k0[r.i].norm();
                        project_ball(&mut self.theta_k[r.i], &self.theta_k0[r.i], radius);
                    }
                }
                if self.cfg.psi_z_inv > 0.0 {
                    let leak = robust.leak_z().then(|| {
                        let nu = robust.sigma_z + robust.e_mod_z * w_norm();
                        (self.theta_z[r.i] - self.theta_z0[r.i]) * (nu * h)
                    });
                    let g = regressor::y_z_transpose_times(r.dy_r, &t_q.r, &t_q.p, ky_sig);
                    self.theta_z[r.i] -= g * (self.cfg.psi_z_inv * h);
                    if let Some(l) = leak {
                        self.theta_z[r.i] -= l;
                    }
                    if let Some(rad) = robust.projection_z {
                        let radius = rad * self.theta_z0[r.i].norm();
                        project_ball(&mut self.theta_z[r.i], &self.theta_z0[r.i], radius);
                    }
                }
            }
        }
        let estimates_finite = self.theta_d.iter().all(|v| v.is_finite())
            && self.theta_k.iter().all(|t| t.iter().all(|v| v.is_finite()))
            && self.theta_z.iter().all(|t| t.iter().all(|v| v.is_finite()));
        if !estimates_finite {
            return Err(self.fail(input.t, "θ̂", "an adaptive law diverged".into()));
        }

        // Telemetry in place: its buffers keep their allocations between updates.
        let tel = &mut self.telemetry;
        tel.image_error.clear();
        tel.image_error.resize(2 * nf, 0.0);
        tel.depth_estimates.clear();
        tel.depth_estimates.resize(nf, f64::NAN);
        for r in &rows {
            tel.image_error[2 * r.i] = r.err[0] * s;
            tel.image_error[2 * r.i + 1] = r.err[1] * s;
            tel.depth_estimates[r.i] = r.z_hat;
        }
        for (d, th) in tel.depth_estimates.iter_mut().zip(&self.theta_z) {
            if d.is_nan() {
                *d = (depth_row * th)[0];
            }
        }
        let norm = |it: &mut dyn Iterator<Item = f64>| it.sum::<f64>().sqrt();
        tel.theta_d_norm = Some(self.theta_d.norm());
        tel.theta_k_norm = Some(norm(&mut self.theta_k.iter().map(|t| t.norm_squared())));
        tel.theta_z_norm = Some(norm(&mut self.theta_z.iter().map(|t| t.norm_squared())));
        tel.s_q.clear();
        tel.s_q.extend(s_q.iter());
        tel.dq_r.clear();
        tel.dq_r.extend(dq_r.iter());
        tel.jacobian_inverse_condition = f64::NAN;
        tel.residual = residual;
        tel.lambda = lambda;
        // ρ per feature, the term sig(Δy)ᵀK_yρ it adds to V̇ (57), and (57)'s image term with ẑ.
        tel.lsq_residual.clear();
        tel.lsq_residual.resize(2 * nf, 0.0);
        tel.law_features.clear();
        let mut power = 0.0;
        let mut dissipation = 0.0;
        for (k, r) in rows.iter().filter(|r| r.in_law).enumerate() {
            tel.law_features.push(r.i);
            for c in 0..2 {
                let w = self.cfg.k_y * sig_e[2 * k + c];
                tel.lsq_residual[2 * r.i + c] = rho[2 * k + c];
                power += w * rho[2 * k + c];
                dissipation += lambda * r.z_hat * r.err[c] * w;
            }
        }
        tel.residual_power = power;
        tel.image_dissipation = dissipation;
        self.last_q.clear();
        self.last_q.extend_from_slice(input.q);
        self.last_q_stack = q_stack;
        self.rhs = rhs;
        self.err_stack = err_stack;
        self.rows = rows;
        self.parts = parts;
        Ok(ControlOutput {
            tau: tau.iter().copied().collect(),
            warnings,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The projection onto the ball is non-expansive toward any point inside it, so it never
    /// increases ‖θ̂ − θ‖ (hence V of (52), Ψ = ψI) when the truth θ is in the ball.
    #[test]
    fn the_ball_projection_never_moves_away_from_a_truth_inside_it() {
        let mut seed = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
        };
        let center = SVector::<f64, 4>::from_fn(|_, _| next());
        let radius = 0.3;
        let mut projected = 0;
        for _ in 0..10_000 {
            let mut truth = SVector::<f64, 4>::from_fn(|_, _| next());
            let d = (truth - center).norm();
            if d > radius {
                truth = center + (truth - center) * (radius / d * next().abs());
            }
            let x = center + SVector::<f64, 4>::from_fn(|_, _| 3.0 * next());
            let mut p = x;
            if project_ball(&mut p, &center, radius) {
                projected += 1;
            }
            assert!((p - center).norm() <= radius * (1.0 + 1e-12));
            assert!((p - truth).norm() <= (x - truth).norm() + 1e-12);
        }
        assert!(projected > 1000);
    }
}
