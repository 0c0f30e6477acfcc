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
//! - The optional pixel filter ([`PixelFilter`], the paper's future work on noise): a Kalman
//!   filter per feature on the measured pixels, driven by (22); the law's Δy, Q̂ (32) and ẏ_r
//!   (31) use the filtered pixel, the adaptive laws (45)-(46) the measured one.

mod config;
mod pixel_filter;
mod update;

pub use config::{
    AdaptOn, Discretization, GainArgument, GainSchedule, IbuvsConfig, IbuvsLimits, JointSpeedUnit,
    LawMode, ReferenceForm, RobustAdaptation, default_max_pixel_age,
};
pub use pixel_filter::PixelFilter;

use pixel_filter::PixelKalman;

use nalgebra::{DMatrix, DVector, SMatrix, SVector};
use vs_robot::{CameraMounting, RobotModel};

use crate::regressor::{self, P1, P2};
use crate::{ControlError, ControlInput, ControlOutput, Controller, DampedSolver, Telemetry};

/// Joints a Q̂ row block holds without allocating (the MICO has 6).
const MAX_DOF: usize = 8;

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
    /// θ̂(0), the centres of [`RobustAdaptation`] (θ̂_k in controller units); θ̂_d(0) is also
    /// the prior inertia of [`Discretization::Implicit`].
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
    /// The last image stage's outputs, held by the joint stages until the next frame.
    image: Option<ImageStage>,
    telemetry: Telemetry,
    /// Last image error per feature in controller units (0 for hidden ones), for V.
    error_units: Vec<[f64; 2]>,
    visible: Vec<bool>,
    /// Q̂ of the last update (visible features' rows), for the condition number on demand.
    last_q_stack: DMatrix<f64>,
    /// The pixel filter's state, when configured.
    pixel_filter: Option<PixelKalman>,
    /// Damped least squares for (33), carrying the eigenvectors of Q̂ᵀQ̂ between updates.
    solver: DampedSolver,
    /// Reused buffers of the update.
    rows: Vec<Row>,
    parts: regressor::JacobianParts,
    rhs: DVector<f64>,
    err_stack: DVector<f64>,
}

/// What the image stage of the split loop leaves the joint stage (with q̈_r, kept in
/// [`Ibuvs`]'s filter state): held between camera frames.
#[derive(Clone, Debug)]
struct ImageStage {
    /// q̇_r of (33).
    dq_r: DVector<f64>,
    /// Q̂ᵀ K_y sig(Δy)^α1, the image term of (36) (subtracted from the torque).
    image_tau: DVector<f64>,
    /// [`Discretization::Implicit`]: each joint's effective prior inertia 1/(Ĥ⁻¹)_jj at the image
    /// stage's q, for the joint term's prediction; `None` for the explicit law or where Ĥ was
    /// invalid.
    joint_inertia: Option<DVector<f64>>,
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
    /// With the pixel filter: the measured (as without it, optionally extrapolated) pixel, its
    /// Δy and ẏ_r, for (45)-(46); `None`: they are the law's.
    adapt: Option<AdaptPixel>,
}

/// The measured pixel of a [`Row`] whose law pixel is filtered, in controller units.
#[derive(Clone, Copy, Debug)]
struct AdaptPixel {
    y: [f64; 2],
    err: [f64; 2],
    dy_r: [f64; 2],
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
        let n_features = init.theta_k.len();
        cfg.check(&IbuvsLimits {
            dof,
            n_features: Some(n_features),
            newest_pixel_age_s: None,
        })?;
        if dof > MAX_DOF {
            return Err(ControlError::BadConfig {
                field: "robot".into(),
                reason: format!("IBUVS supports up to {MAX_DOF} joints, the robot has {dof}"),
            });
        }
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
            image: None,
            telemetry: Telemetry::default(),
            error_units: vec![[0.0; 2]; n_features],
            visible: vec![false; n_features],
            last_q_stack: DMatrix::zeros(0, dof),
            solver: DampedSolver::default(),
            pixel_filter: cfg
                .pixel_filter
                .as_ref()
                .map(|f| PixelKalman::new(f, n_features)),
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
        self.control_step(input)
    }

    fn splits(&self) -> bool {
        true
    }

    /// The image stage alone (see [`Controller::image_update`]): q̇_r (33), q̈_r, the image
    /// term of (36) and (45)-(46) over `input.dt`, held until the next image stage.
    fn image_update(
        &mut self,
        input: &ControlInput<'_>,
    ) -> Result<Vec<crate::Warning>, ControlError> {
        self.check_input(input)?;
        let mut warnings = Vec::new();
        self.image_stage(input, &mut warnings)?;
        Ok(warnings)
    }

    /// The joint stage alone (see [`Controller::joint_update`]): Y_d θ̂_d with (44) over
    /// `input.dt` and −K_s sig(s_q)^α2 on the encoders, the image terms held.
    fn joint_update(&mut self, input: &ControlInput<'_>) -> Result<ControlOutput, ControlError> {
        self.check_input(input)?;
        let tau = self.joint_stage(input)?;
        Ok(ControlOutput {
            tau,
            warnings: Vec::new(),
        })
    }
}
