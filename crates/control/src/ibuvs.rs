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

use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use serde::{Deserialize, Serialize};
use vs_robot::{CameraMounting, RobotModel};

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

/// Gains and numerical safeguards of the IBUVS family.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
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
    /// Ψ_z⁻¹ = psi_z_inv·I (46); 0 freezes θ̂_z.
    pub psi_z_inv: f64,
    /// Pixels per controller image unit: the law runs on y / image_scale (NOTES §2: for α1 < 1 the
    /// unit changes the controller).
    pub image_scale: f64,
    /// Lower bound on every ẑ_i (m).
    pub depth_min: f64,
    /// Upper bound on every ẑ_i (m).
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
    #[serde(default = "default_max_pixel_age")]
    pub max_pixel_age: f64,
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
        positive("depth_max", self.depth_max)?;
        if self.depth_max <= self.depth_min {
            return Err(bad("depth_max", "must exceed depth_min".into()));
        }
        positive("sigma_threshold", self.sigma_threshold)?;
        non_negative("mu_max", self.mu_max)?;
        non_negative("ddq_r_filter_tau", self.ddq_r_filter_tau)?;
        positive("residual_warning", self.residual_warning)?;
        positive("max_pixel_age", self.max_pixel_age)?;
        Ok(())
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
        let inv = 1.0 / cfg.image_scale;
        Ok(Self {
            theta_k: init.theta_k.iter().map(|t| scale_theta_k(t, inv)).collect(),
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
            rows.push(Row {
                i,
                y,
                err,
                dy_r,
                z_hat,
                q_hat,
            });
        }

        // (33)-(34): q̇_r = Q̂⁺ Ẑ ẏ_r over the visible features.
        let m = 2 * rows.len();
        let mut q_stack = std::mem::take(&mut self.last_q_stack);
        let mut rhs = std::mem::take(&mut self.rhs);
        let mut err_stack = std::mem::take(&mut self.err_stack);
        if q_stack.shape() != (m, n) {
            q_stack = DMatrix::zeros(m, n);
            rhs = DVector::zeros(m);
            err_stack = DVector::zeros(m);
        }
        for (k, r) in rows.iter().enumerate() {
            q_stack
                .view_mut((2 * k, 0), (2, n))
                .copy_from(&r.q_hat.columns(0, n));
            rhs[2 * k] = r.z_hat * r.dy_r[0];
            rhs[2 * k + 1] = r.z_hat * r.dy_r[1];
            err_stack[2 * k] = r.err[0];
            err_stack[2 * k + 1] = r.err[1];
        }
        let (dq_r, residual) = if rows.is_empty() {
            warnings.push(Warning::new(WarningKind::NoFeatures, None));
            (DVector::zeros(n), 0.0)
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
            let dq_r = sol.x;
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
            }
            let residual = (&q_stack * &dq_r - &rhs).norm();
            if residual > self.cfg.residual_warning * rhs.norm().max(1e-12) {
                warnings.push(Warning::with_values(
                    WarningKind::LargeResidual,
                    None,
                    [residual, rhs.norm(), 0.0],
                ));
            }
            (dq_r, residual)
        };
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

        // Adaptive laws (44)-(46), explicit Euler over the control period.
        if self.cfg.psi_d_inv > 0.0 {
            self.theta_d -= y_d_t_s * (self.cfg.psi_d_inv * dt);
        }
        for (k, r) in rows.iter().enumerate() {
            let ky_sig = [self.cfg.k_y * sig_e[2 * k], self.cfg.k_y * sig_e[2 * k + 1]];
            if self.cfg.psi_k_inv > 0.0 {
                let g = regressor::y_k_transpose_times(r.y, r.err, a1, &a_dq, &b_dq, ky_sig);
                self.theta_k[r.i] += g * (self.cfg.psi_k_inv * dt);
            }
            if self.cfg.psi_z_inv > 0.0 {
                let g = regressor::y_z_transpose_times(r.dy_r, &t_q.r, &t_q.p, ky_sig);
                self.theta_z[r.i] -= g * (self.cfg.psi_z_inv * dt);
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
