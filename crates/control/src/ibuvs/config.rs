//! The configuration of the IBUVS family: λ of (31) and (66), the gains of (36), the adaptive
//! laws (44)-(46) and their robust modifications, and the numerical safeguards.

use nalgebra::SVector;
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use super::PixelFilter;
use crate::ControlError;
use crate::units::{ImageUnits, UnitSource};

/// How λ of (31) is chosen.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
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
        let unit = match *self {
            Self::Adaptive { error_unit_px, .. } => error_unit_px,
            Self::Constant { .. } => 1.0,
        };
        // −b·e/unit in this order: the recorded torques (golden_tau) depend on it.
        self.schedule(|b| -b * err_inf_px / unit)
    }

    /// λ of (66) at x itself (no unit applied); the constant λ for a constant gain.
    pub fn lambda_of_x(&self, x: f64) -> f64 {
        self.schedule(|b| -b * x)
    }

    /// (66) with its exponent −b·x given by `exponent(b)`, b = λ'(0)/a.
    fn schedule(&self, exponent: impl FnOnce(f64) -> f64) -> f64 {
        match *self {
            Self::Constant { lambda } => lambda,
            Self::Adaptive {
                lambda_inf,
                lambda_zero,
                slope_zero,
                ..
            } => {
                let a = lambda_zero - lambda_inf;
                if a.abs() < 1e-15 {
                    return lambda_inf;
                }
                a * exponent(slope_zero / a).exp() + lambda_inf
            }
        }
    }
}

/// Which features the law of (31)-(36) uses.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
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
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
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

/// Which reference velocity ẏ_r the law uses: readings of (31) the paper's text admits (issue
/// 20). The paper prints (31) as ẏ_r = ẏ_d − λΔy and calls the scheme finite-time through α1
/// of (36) alone; the finite-time literature's reference puts the fraction in ẏ_r too.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum ReferenceForm {
    /// ẏ_r = ẏ_d − λΔy, (31) as printed.
    #[default]
    Printed,
    /// ẏ_r = ẏ_d − λ sig(Δy)^α1 (in the controller's image unit): the fractional reference of
    /// the finite-time literature (the same as printed for α1 = 1).
    Fractional,
}

/// The unit of s_q in K_s sig(s_q)^α2 of (36) (issue 20). The paper writes sig(s_q)^α2 with no
/// unit; for α2 < 1 the unit changes the law (as the image unit does for α1), and the MICO's API
/// (kinova-ros `JointVelocity`) reports joint speeds in degrees per second.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub enum JointSpeedUnit {
    /// rad/s (SI; K_s in N·m per (rad/s)^α2).
    #[default]
    #[serde(rename = "rad/s")]
    RadPerS,
    /// deg/s, as the MICO's API reports joint speeds (K_s in N·m per (deg/s)^α2).
    #[serde(rename = "deg/s")]
    DegPerS,
}

impl JointSpeedUnit {
    /// The unit's value of 1 rad/s.
    pub fn per_rad_s(self) -> f64 {
        match self {
            Self::RadPerS => 1.0,
            Self::DegPerS => 180.0 / std::f64::consts::PI,
        }
    }
}

/// How the fractional terms K_s sig(s_q)^α2 and Q̂ᵀK_y sig(Δy)^α1 of (36) are computed in
/// discrete time. The paper gives the continuous law only; its explicit sampling has an
/// infinite loop gain at zero (the slope of sig(·)^α, α < 1), so at any sampling rate the
/// sampled loop settles into a period-2 torque cycle near convergence (NOTES §2). Terms with
/// α = 1 (IBUVS-A, IBUVS-AAG) are Lipschitz and computed as written under either value.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum Discretization {
    /// The paper's literal law: each term evaluated at the sample (explicit Euler).
    #[default]
    Explicit,
    /// The implicit (backward-Euler) discretization of the fractional terms (Acary & Brogliato,
    /// Systems & Control Letters 59, 2010; Huber, Acary, Brogliato & Plestan, CDC 2014;
    /// Brogliato & Polyakov, CDC 2015): each term is evaluated at the next sample of its own
    /// nominal loop, predicted with the controller's prior inertia Ĥ = H(q; θ̂_d(0)) +
    /// diag([`IbuvsConfig::prior_armature`]) over the period its output is held ([`crate::sig_implicit`], one
    /// scalar equation per joint or image coordinate):
    /// - joint j: ĥ_j (s⁺ − s) = −h K_s,j sig(s⁺)^α2, h the joint stage's period and
    ///   ĥ_j = 1/(Ĥ⁻¹)_jj the inertia joint j's own torque meets (the others free), and the term
    ///   is K_s,j sig(s⁺)^α2;
    /// - image coordinate i: Δy⁺ − Δy = −h² g_i K_y sig(Δy⁺)^α1, h the image stage's period and
    ///   g_i = (Q̂Ĥ⁻¹Q̂ᵀ)_ii / ẑ_i the coordinate's response to its own torque, and the term is
    ///   K_y sig(Δy⁺)^α1.
    ///
    /// Far from zero the terms are the explicit ones; near zero each becomes linear with the
    /// dead-beat slope (ĥ_j/h for the joint term), so the sampled loop converges without
    /// changing sign while the predicted response is below twice the true one. Where Ĥ is not positive definite or not
    /// finite, the explicit terms are used and the update warns
    /// ([`crate::WarningKind::ImplicitFallback`]).
    Implicit,
}

/// What x of the adaptive gain (66) measures (issue 20). The paper: "x is the infinity norm of
/// the image error"; ViSP's `vpAdaptiveGain`, which (66) is, is evaluated in `vpServo` at the
/// velocity the law would command, ‖L⁺e‖∞.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum GainArgument {
    /// x = ‖Δy‖∞ / `error_unit_px` (the paper's sentence).
    #[default]
    ImageError,
    /// x = ‖Q̂⁺ẐΔy‖∞ (rad): ViSP's ‖L⁺e‖∞ with the law's own pseudo-inverse (34) and Ẑ (33);
    /// `error_unit_px` is then unused.
    JointReference,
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
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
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
    pub(super) fn leak_d(&self) -> bool {
        self.sigma_d > 0.0 || self.e_mod_d > 0.0
    }
    pub(super) fn leak_k(&self) -> bool {
        self.sigma_k > 0.0 || self.e_mod_k > 0.0
    }
    pub(super) fn leak_z(&self) -> bool {
        self.sigma_z > 0.0 || self.e_mod_z > 0.0
    }
}

/// Projects `est` onto the ball ‖est − center‖ ≤ radius (Euclidean).
pub(super) fn project_ball<const P: usize>(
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
/// The typed form: every number is the one the controller uses. A scenario writes it as its
/// `[controller.scheme]` (the testbed parses that, `"prior"` units and `"off"` limits
/// included); every rule is [`Self::check`].
#[derive(Clone, Debug, PartialEq, JsonSchema)]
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
    /// A Kalman filter on the measured pixels (`[controller.scheme.pixel_filter]`; default
    /// none: the law sees the pixels as measured). With it, Δy, Q̂ (32) and ẏ_r (31) of the law,
    /// [`crate::Telemetry::image_error`] and the Lyapunov value use the filtered pixel; the
    /// adaptive laws (45)-(46) keep the measured one, and λ of (66) the measured ‖Δy‖∞.
    pub pixel_filter: Option<PixelFilter>,
    /// Whether Y_d θ̂_d of (36) holds the gravity term g (the paper's Y_d θ_d = H q̈_r +
    /// (½Ḣ + C) q̇_r + g, default true). False where the arm's base compensates gravity itself
    /// (`[controller.driver] gravity_compensation`, the MICO's torque mode): Y_d θ = H q̈_r +
    /// (½Ḣ + C) q̇_r, else the base's g and the controller's add up to 2g.
    pub regressor_gravity: bool,
    /// Which ẏ_r of (31) the law uses (default: as printed).
    pub reference: ReferenceForm,
    /// The unit of s_q in K_s sig(s_q)^α2 of (36) (default rad/s).
    pub joint_speed_unit: JointSpeedUnit,
    /// What x of (66) measures (default ‖Δy‖∞); only with an adaptive gain.
    pub gain_argument: GainArgument,
    /// How the fractional terms of (36) are sampled (default: explicit, the paper's literal
    /// law).
    pub discretization: Discretization,
    /// The controller's own belief of each joint's reflected rotor inertia (kg·m², ≥ 0), which
    /// the URDF's inertials (θ̂_d(0)) lack: added to the diagonal of H(q; θ̂_d(0)) where
    /// [`Discretization::Implicit`] predicts the arm's response; the regressor of (36) does not
    /// model it. Empty: none.
    pub prior_armature: Vec<f64>,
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

    /// Every rule of this configuration, in one place (the scenario parse and [`crate::Ibuvs::new`]
    /// both apply it); fields are named relative to the scheme table (`gain.lambda`, `k_s[2]`).
    /// What the rules need from outside the section comes in `limits`.
    pub fn check(&self, limits: &IbuvsLimits) -> Result<(), ControlError> {
        let r = Rules;
        if self.units.image_scale == UnitSource::Prior && self.image_scale == 0.0 {
            return Err(Rules::unresolved("image_scale"));
        }
        if let GainSchedule::Adaptive { error_unit_px, .. } = self.gain
            && self.units.error_unit_px == UnitSource::Prior
            && error_unit_px == 0.0
        {
            return Err(Rules::unresolved("gain.error_unit_px"));
        }
        r.finite("alpha1", self.alpha1)?;
        if !(self.alpha1 > 0.0 && self.alpha1 <= 1.0) {
            return Err(Rules::bad(
                "alpha1",
                format!("must be in (0, 1], got {}", self.alpha1),
            ));
        }
        r.positive("k_y", self.k_y)?;
        let dof = limits.dof;
        if self.k_s.len() != dof {
            return Err(Rules::bad(
                "k_s",
                format!(
                    "needs {dof} entries (one per joint, as the robot has), got {}",
                    self.k_s.len()
                ),
            ));
        }
        for (i, &k) in self.k_s.iter().enumerate() {
            r.finite(&format!("k_s[{i}]"), k)?;
        }
        for (i, &k) in self.k_s.iter().enumerate() {
            r.positive(&format!("k_s[{i}]"), k)?;
        }
        if !self.prior_armature.is_empty() && self.prior_armature.len() != dof {
            return Err(Rules::bad(
                "prior_armature",
                format!(
                    "needs {dof} entries (kg·m², one per joint), got {}",
                    self.prior_armature.len()
                ),
            ));
        }
        for (i, &a) in self.prior_armature.iter().enumerate() {
            r.non_negative(&format!("prior_armature[{i}]"), a)?;
        }
        r.non_negative("psi_d_inv", self.psi_d_inv)?;
        r.non_negative("psi_k_inv", self.psi_k_inv)?;
        r.non_negative("psi_z_inv", self.psi_z_inv)?;
        r.positive("image_scale", self.image_scale)?;
        r.positive("depth_min", self.depth_min)?;
        r.positive_or_off("depth_max", self.depth_max)?;
        if self.depth_max <= self.depth_min {
            return Err(Rules::bad(
                "depth_max",
                format!(
                    "must exceed depth_min ({} m), got {}",
                    self.depth_min, self.depth_max
                ),
            ));
        }
        r.positive("sigma_threshold", self.sigma_threshold)?;
        r.non_negative("mu_max", self.mu_max)?;
        r.non_negative("ddq_r_filter_tau", self.ddq_r_filter_tau)?;
        r.positive("residual_warning", self.residual_warning)?;
        r.positive_or_off("max_pixel_age", self.max_pixel_age)?;
        // Every frame arrives latency + up to one period after capture: a limit below that
        // would call every frame stale and switch the image feedback off for good.
        if let Some(newest) = limits.newest_pixel_age_s
            && self.max_pixel_age <= newest
        {
            return Err(Rules::bad(
                "max_pixel_age",
                format!(
                    "must exceed the sensor's latency plus one frame period ({newest:.4} s), got {}",
                    self.max_pixel_age
                ),
            ));
        }
        self.check_gain()?;
        if self.gain_argument == GainArgument::JointReference
            && matches!(self.gain, GainSchedule::Constant { .. })
        {
            return Err(Rules::bad(
                "gain_argument",
                "\"joint_reference\" is x of the adaptive gain (66): needs gain.kind = \"adaptive\""
                    .into(),
            ));
        }
        self.check_options(dof, limits.n_features)
    }

    /// λ of (31), constant or (66) with λ(0) ≥ λ(∞).
    fn check_gain(&self) -> Result<(), ControlError> {
        let r = Rules;
        match &self.gain {
            GainSchedule::Constant { lambda } => r.positive("gain.lambda", *lambda),
            GainSchedule::Adaptive {
                lambda_inf,
                lambda_zero,
                slope_zero,
                error_unit_px,
            } => {
                r.positive("gain.lambda_inf", *lambda_inf)?;
                r.positive("gain.lambda_zero", *lambda_zero)?;
                r.non_negative("gain.slope_zero", *slope_zero)?;
                r.positive("gain.error_unit_px", *error_unit_px)?;
                if lambda_zero < lambda_inf {
                    return Err(Rules::bad(
                        "gain.lambda_zero",
                        format!(
                            "must not be below lambda_inf ({lambda_inf}) (66), got {lambda_zero}"
                        ),
                    ));
                }
                Ok(())
            }
        }
    }

    /// The options of issue 11 (law mode, law features, robust adaptation) and issue 21 (the
    /// pixel filter).
    fn check_options(&self, dof: usize, n_features: Option<usize>) -> Result<(), ControlError> {
        let bad = Rules::bad;
        if self.law == LawMode::Square {
            if !dof.is_multiple_of(2) {
                return Err(bad(
                    "law",
                    format!("\"square\" needs an even number of joints (n/2 features), got {dof}"),
                ));
            }
            let k = dof / 2;
            if !self.law_features.is_empty() && self.law_features.len() != k {
                return Err(bad(
                    "law_features",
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
                    "law",
                    format!("\"square\" needs at least {k} features, the board has {nf}"),
                ));
            }
            for (i, &f) in self.law_features.iter().enumerate() {
                let max = n_features.unwrap_or(usize::MAX);
                if f == 0 || f > max {
                    return Err(bad(
                        &format!("law_features[{i}]"),
                        match n_features {
                            Some(nf) => format!("features are numbered 1 to {nf}, got {f}"),
                            None => "features are numbered from 1, got 0".into(),
                        },
                    ));
                }
                if self.law_features[..i].contains(&f) {
                    return Err(bad(
                        &format!("law_features[{i}]"),
                        format!("feature {f} is listed twice"),
                    ));
                }
            }
        } else if !self.law_features.is_empty() {
            return Err(bad(
                "law_features",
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
                    &format!("robust.{name}"),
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
            Rules.non_negative(&format!("robust.{name}"), v)?;
        }
        match &self.pixel_filter {
            Some(f) => f.check(),
            None => Ok(()),
        }
    }
}

/// What [`IbuvsConfig::check`] needs from outside the scheme's own section.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct IbuvsLimits {
    /// The robot's joints (one `k_s` entry each).
    pub dof: usize,
    /// The board's features, when known (`law_features` are numbered from 1 to it).
    pub n_features: Option<usize>,
    /// Age (s) of the newest pixels the sensor can deliver, (latency + 1 frame) / frame rate;
    /// `None` for a camera that delivers at every update. `max_pixel_age` must exceed it.
    pub newest_pixel_age_s: Option<f64>,
}

/// The number rules, each error naming the field.
struct Rules;

impl Rules {
    fn bad(field: &str, reason: String) -> ControlError {
        ControlError::BadConfig {
            field: field.to_string(),
            reason,
        }
    }
    fn unresolved(field: &str) -> ControlError {
        Self::bad(
            field,
            "is \"prior\" and was not resolved: fill it from the prior's intrinsics first \
             (IbuvsConfig::resolve_prior_units, or the testbed's scheme parse)"
                .into(),
        )
    }
    fn finite(&self, field: &str, v: f64) -> Result<(), ControlError> {
        if v.is_finite() {
            Ok(())
        } else {
            Err(Self::bad(
                field,
                format!("must be a finite number, got {v}"),
            ))
        }
    }
    fn positive(&self, field: &str, v: f64) -> Result<(), ControlError> {
        if v.is_finite() && v > 0.0 {
            Ok(())
        } else {
            Err(Self::bad(
                field,
                format!("must be a positive number, got {v}"),
            ))
        }
    }
    fn positive_or_off(&self, field: &str, v: f64) -> Result<(), ControlError> {
        if v > 0.0 && !v.is_nan() {
            Ok(())
        } else {
            Err(Self::bad(
                field,
                format!("must be a positive number or \"off\", got {v}"),
            ))
        }
    }
    fn non_negative(&self, field: &str, v: f64) -> Result<(), ControlError> {
        if v.is_finite() && v >= 0.0 {
            Ok(())
        } else {
            Err(Self::bad(
                field,
                format!("must be a non-negative number, got {v}"),
            ))
        }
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
