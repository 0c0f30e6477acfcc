//! Three baselines a visual servoing user reaches for first. NOT from the paper: they are here
//! to compare the paper's schemes against.
//!
//! - [`CalibratedIbvs`]: classic image-based visual servoing (Chaumette & Hutchinson, IEEE RAM
//!   2006): the point-feature interaction matrix with the *known* intrinsics and hand-eye
//!   calibration and a constant depth estimate, q̇_ref = J⁺(ẏ_d − λ e), tracked by a
//!   computed-torque (Slotine-Li) joint loop on the nominal dynamics.
//! - [`BroydenIbvs`]: model-free uncalibrated servoing (Jägersand 1997; Piepmeier 2004): the image
//!   Jacobian J ≈ ∂y/∂q is updated by Broyden's rank-one rule at every frame, same joint loop.
//! - [`KalmanJacobianIbvs`] ([`kalman`]): the same law with J estimated by a Kalman filter
//!   (Qian & Su, ICRA 2002; Hosoda & Asada, IROS 1994), the stochastic counterpart of Broyden.
//!
//! All see only encoders, pixels and the desired trajectory (plus, for the calibrated one, the
//! calibration it is given, as a real calibrated system would have).

use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, Vector3};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use vs_robot::{CameraMounting, RobotModel};

pub mod kalman;

pub use kalman::{KalmanJacobianConfig, KalmanJacobianEstimator, KalmanJacobianIbvs, KalmanStep};

use crate::{
    ControlError, ControlInput, ControlOutput, Controller, PinvDamping, Telemetry, Warning,
    WarningKind, damped_pseudo_inverse,
};

/// The joint loop shared by the baselines: τ = Y_d(q, q̇, q̇_ref, q̈_ref)θ_nom − K_v(q̇ − q̇_ref)
/// (the Slotine-Li computed torque on the nominal dynamics), optionally − K_i∫(q̇ − q̇_ref)dt.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct JointLoopConfig {
    /// Velocity gain per joint (N·m·s/rad).
    pub k_v: Vec<f64>,
    /// Time constant of the q̈_ref filter (s).
    pub ddq_filter_tau: f64,
    /// Integral gain per joint (N·m/rad) on ∫(q̇ − q̇_ref)dt; empty (the default): none. Without
    /// it a torque the nominal dynamics miss (a prior 20 % light, an unmodelled payload) leaves
    /// q̇ short of q̇_ref by τ_missing/K_v, which the image loop turns into an error of
    /// J·τ_missing/(K_v λ): a few hundred pixels on eth_cam2. IBUVS absorbs it with (44).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub k_i: Vec<f64>,
}

#[derive(Clone)]
struct JointLoop {
    cfg: JointLoopConfig,
    theta: DVector<f64>,
    prev: Option<DVector<f64>>,
    ddq: DVector<f64>,
    /// ∫(q̇ − q̇_ref)dt (rad), when `k_i` is set.
    integral: DVector<f64>,
}

impl JointLoop {
    fn new(cfg: &JointLoopConfig, theta_nominal: DVector<f64>, dof: usize) -> Self {
        Self {
            cfg: cfg.clone(),
            theta: theta_nominal,
            prev: None,
            ddq: DVector::zeros(dof),
            integral: DVector::zeros(dof),
        }
    }

    fn torque(
        &mut self,
        model: &RobotModel,
        input: &ControlInput<'_>,
        dq_ref: &DVector<f64>,
    ) -> Result<DVector<f64>, String> {
        if let Some(p) = &self.prev {
            let raw = (dq_ref - p) / input.dt;
            let w = input.dt / (self.cfg.ddq_filter_tau + input.dt);
            self.ddq = &self.ddq + (raw - &self.ddq) * w;
        }
        self.prev = Some(dq_ref.clone());
        // Only Y_d θ is needed (no adaptation here); s = 0 skips nothing costly.
        let zero = vec![0.0; input.dq.len()];
        let (mut tau, _) = model
            .slotine_li_products(
                input.q,
                input.dq,
                dq_ref.as_slice(),
                self.ddq.as_slice(),
                &self.theta,
                &zero,
            )
            .map_err(|e| e.to_string())?;
        for j in 0..tau.len() {
            tau[j] -= self.cfg.k_v[j] * (input.dq[j] - dq_ref[j]);
        }
        for (j, &k) in self.cfg.k_i.iter().enumerate() {
            self.integral[j] += (input.dq[j] - dq_ref[j]) * input.dt;
            tau[j] -= k * self.integral[j];
        }
        Ok(tau)
    }
}

fn check_finite(name: &str, t: f64, tau: &DVector<f64>) -> Result<(), ControlError> {
    match tau.iter().position(|v| !v.is_finite()) {
        None => Ok(()),
        Some(j) => Err(ControlError::NotFinite {
            controller: name.to_string(),
            t,
            quantity: "τ",
            diagnosis: format!("joint {j}"),
        }),
    }
}

/// Calibration given to the classic scheme.
#[derive(Clone, Debug, PartialEq)]
pub struct Calibration {
    /// fx, fy, u0, v0 (px).
    pub intrinsics: [f64; 4],
    /// Camera mounting (Table 1).
    pub mounting: CameraMounting,
    /// Eye-to-hand: camera_from_base (T_b^c); eye-in-hand: camera_from_tool (T_e^c).
    pub camera_from_mount: Isometry3<f64>,
}

/// Gains of [`CalibratedIbvs`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct CalibratedIbvsConfig {
    /// Image gain λ (1/s).
    pub lambda: f64,
    /// Constant depth estimate Z (m) used in the interaction matrix.
    pub depth_estimate: f64,
    /// Pseudo-inverse damping threshold on σ_min (px/rad) and its largest μ.
    pub sigma_threshold: f64,
    /// Largest damping factor.
    pub mu_max: f64,
    /// Joint loop.
    pub joint_loop: JointLoopConfig,
}

/// Classic calibrated IBVS with a computed-torque joint loop (not from the paper).
#[derive(Clone)]
pub struct CalibratedIbvs {
    model: RobotModel,
    calib: Calibration,
    cfg: CalibratedIbvsConfig,
    joint: JointLoop,
    telemetry: Telemetry,
}

impl CalibratedIbvs {
    const NAME: &str = "IBVS-calibrated";

    /// A controller with the given calibration and nominal dynamic parameters.
    pub fn new(
        model: RobotModel,
        calib: Calibration,
        cfg: CalibratedIbvsConfig,
        theta_nominal: DVector<f64>,
    ) -> Result<Self, ControlError> {
        validate_loop(&cfg.joint_loop, model.dof())?;
        if !(cfg.lambda > 0.0
            && cfg.depth_estimate > 0.0
            && cfg.sigma_threshold > 0.0
            && cfg.mu_max >= 0.0)
        {
            return Err(ControlError::BadConfig {
                field: "calibrated_ibvs".into(),
                reason:
                    "lambda, depth_estimate, sigma_threshold must be positive, mu_max non-negative"
                        .into(),
            });
        }
        Ok(Self {
            joint: JointLoop::new(&cfg.joint_loop, theta_nominal, model.dof()),
            model,
            calib,
            cfg,
            telemetry: Telemetry::default(),
        })
    }

    /// Image Jacobian rows (2 × n, px/rad) of a feature seen at `pixel`, depth `z`.
    fn jacobian_rows(&self, q: &[f64], pixel: [f64; 2], z: f64) -> Result<DMatrix<f64>, String> {
        let [fx, fy, u0, v0] = self.calib.intrinsics;
        let tool = self.model.tool_pose(q).map_err(|e| e.to_string())?;
        let jac = self
            .model
            .geometric_jacobian(q)
            .map_err(|e| e.to_string())?;
        let camera_from_base = match self.calib.mounting {
            CameraMounting::EyeToHand => self.calib.camera_from_mount,
            CameraMounting::EyeInHand => self.calib.camera_from_mount * tool.inverse(),
        };
        let r_cb: Matrix3<f64> = *camera_from_base.rotation.to_rotation_matrix().matrix();
        let (x, y) = ((pixel[0] - u0) / fx, (pixel[1] - v0) / fy);
        let p_c = Vector3::new(x * z, y * z, z);
        let p_b = camera_from_base.inverse_transform_point(&p_c.into()).coords;
        let o_t = tool.translation.vector;
        let o_c = camera_from_base.inverse().translation.vector;
        let n = self.model.dof();
        let mut out = DMatrix::zeros(2, n);
        for j in 0..n {
            let v = Vector3::new(jac[(0, j)], jac[(1, j)], jac[(2, j)]);
            let w = Vector3::new(jac[(3, j)], jac[(4, j)], jac[(5, j)]);
            // Velocity of the point relative to the camera, in camera axes, per unit q̇_j.
            let dp_c = match self.calib.mounting {
                CameraMounting::EyeToHand => r_cb * (v + w.cross(&(p_b - o_t))),
                CameraMounting::EyeInHand => {
                    let v_cam = v + w.cross(&(o_c - o_t));
                    -(r_cb * (v_cam + w.cross(&(p_b - o_c))))
                }
            };
            // Perspective: ẋ = (Ẋ − x Ż)/Z, then to pixels.
            out[(0, j)] = fx * (dp_c.x - x * dp_c.z) / z;
            out[(1, j)] = fy * (dp_c.y - y * dp_c.z) / z;
        }
        Ok(out)
    }
}

fn validate_loop(l: &JointLoopConfig, dof: usize) -> Result<(), ControlError> {
    if l.k_v.len() != dof
        || l.k_v.iter().any(|k| !(k.is_finite() && *k > 0.0))
        || l.ddq_filter_tau.is_nan()
        || l.ddq_filter_tau < 0.0
    {
        return Err(ControlError::BadConfig {
            field: "joint_loop".into(),
            reason: format!("k_v needs {dof} positive entries and ddq_filter_tau ≥ 0"),
        });
    }
    if !(l.k_i.is_empty() || l.k_i.len() == dof)
        || l.k_i.iter().any(|k| !(k.is_finite() && *k >= 0.0))
    {
        return Err(ControlError::BadConfig {
            field: "joint_loop.k_i".into(),
            reason: format!("needs {dof} non-negative entries (or none)"),
        });
    }
    Ok(())
}

/// (J, ẏ_d − λe, e) of the visible features and the warnings of stacking them.
type Stacked = (DMatrix<f64>, DVector<f64>, Vec<f64>, Vec<Warning>);

/// The pixels and joint angles of the last frame.
type FrameRecord = (Vec<Option<[f64; 2]>>, Vec<f64>);

/// Stacks the visible features' rows: (J, ẏ_d − λe, e) and the warnings.
fn stack(
    input: &ControlInput<'_>,
    lambda: f64,
    rows_of: &mut dyn FnMut(usize, [f64; 2]) -> Result<DMatrix<f64>, String>,
    n: usize,
) -> Result<Stacked, String> {
    let mut warnings = Vec::new();
    let nf = input.pixels.len();
    let mut j_rows = Vec::new();
    let mut rhs = Vec::new();
    let mut err = vec![0.0; 2 * nf];
    for i in 0..nf {
        let Some(p) = input.pixels[i] else {
            warnings.push(Warning::new(WarningKind::FeatureLost, Some(i)));
            continue;
        };
        let yd = input.desired.y[i];
        let dyd = input.desired.dy[i];
        let e = [p[0] - yd[0], p[1] - yd[1]];
        err[2 * i] = e[0];
        err[2 * i + 1] = e[1];
        j_rows.push(rows_of(i, p)?);
        rhs.push(dyd[0] - lambda * e[0]);
        rhs.push(dyd[1] - lambda * e[1]);
    }
    let mut j = DMatrix::zeros(2 * j_rows.len(), n);
    for (k, r) in j_rows.iter().enumerate() {
        j.view_mut((2 * k, 0), (2, n)).copy_from(r);
    }
    Ok((j, DVector::from_vec(rhs), err, warnings))
}

/// q̇_ref = J⁺ rhs by the damped pseudo-inverse; returns (q̇_ref, σ_min/σ_max, μ²).
fn reference_velocity(
    j: &DMatrix<f64>,
    rhs: &DVector<f64>,
    n: usize,
    sigma: f64,
    mu: f64,
    warnings: &mut Vec<Warning>,
) -> (DVector<f64>, f64, f64) {
    if j.nrows() == 0 {
        warnings.push(Warning::new(WarningKind::NoFeatures, None));
        return (DVector::zeros(n), 0.0, 0.0);
    }
    match damped_pseudo_inverse(j, sigma, mu) {
        Some(p) => {
            if p.damping > 0.0 {
                let smin = p.singular_values.last().copied().unwrap_or(0.0);
                warnings.push(Warning::with_values(
                    WarningKind::NearSingularJacobian,
                    None,
                    [smin, sigma, p.damping],
                ));
            }
            let smax = p.singular_values.first().copied().unwrap_or(0.0);
            let smin = p.singular_values.last().copied().unwrap_or(0.0);
            let cond = if smax > 0.0 { smin / smax } else { 0.0 };
            (&p.inverse * rhs, cond, p.damping)
        }
        None => (DVector::zeros(n), 0.0, 0.0),
    }
}

/// The error of a bad input to controller `name`.
fn bad_input(name: &str) -> impl Fn(String) -> ControlError {
    move |reason| ControlError::BadInput {
        controller: name.to_string(),
        reason,
    }
}

/// The end of both baselines' update, `law` = (name, λ, `sigma_threshold`, `mu_max`):
/// q̇_ref = J⁺(ẏ_d − λe) by the pseudo-inverse damped below `sigma_threshold` (μ up to
/// `mu_max`), the joint loop's τ, and the update's telemetry (without depth estimates: the
/// caller adds its own).
fn finish_update(
    model: &RobotModel,
    joint: &mut JointLoop,
    input: &ControlInput<'_>,
    (j, rhs, err, mut warnings): Stacked,
    (name, lambda, sigma_threshold, mu_max): (&str, f64, f64, f64),
) -> Result<(ControlOutput, Telemetry), ControlError> {
    let (dq_ref, cond, mu2) = reference_velocity(
        &j,
        &rhs,
        model.dof(),
        sigma_threshold,
        mu_max,
        &mut warnings,
    );
    let tau = joint
        .torque(model, input, &dq_ref)
        .map_err(bad_input(name))?;
    check_finite(name, input.t, &tau)?;
    let telemetry = Telemetry {
        image_error: err,
        s_q: input
            .dq
            .iter()
            .zip(dq_ref.iter())
            .map(|(a, b)| a - b)
            .collect(),
        dq_r: dq_ref.iter().copied().collect(),
        jacobian_inverse_condition: cond,
        lambda,
        pinv: Some(PinvDamping {
            mu2,
            sigma_threshold,
            mu_max,
        }),
        ..Telemetry::default()
    };
    let out = ControlOutput {
        tau: tau.iter().copied().collect(),
        warnings,
    };
    Ok((out, telemetry))
}

/// Refuses an estimated image Jacobian whose rows are not two per feature of `input`.
fn check_jacobian_rows(
    name: &str,
    jacobian: &DMatrix<f64>,
    input: &ControlInput<'_>,
) -> Result<(), ControlError> {
    if jacobian.nrows() != 2 * input.pixels.len() {
        return Err(bad_input(name)(
            "initial Jacobian rows do not match the number of features".into(),
        ));
    }
    Ok(())
}

/// The update of a baseline with an estimated image Jacobian (Broyden's, the Kalman
/// filter's): the visible features' rows of `jacobian` stacked, then [`finish_update`].
fn estimated_jacobian_update(
    model: &RobotModel,
    joint: &mut JointLoop,
    input: &ControlInput<'_>,
    jacobian: &DMatrix<f64>,
    law: (&str, f64, f64, f64),
) -> Result<(ControlOutput, Telemetry), ControlError> {
    let stacked = {
        let mut rows = |i: usize, _: [f64; 2]| Ok(jacobian.rows(2 * i, 2).into_owned());
        stack(input, law.1, &mut rows, model.dof()).map_err(bad_input(law.0))?
    };
    finish_update(model, joint, input, stacked, law)
}

impl Controller for CalibratedIbvs {
    fn name(&self) -> &str {
        Self::NAME
    }

    fn telemetry(&self) -> Telemetry {
        self.telemetry.clone()
    }

    fn update(&mut self, input: &ControlInput<'_>) -> Result<ControlOutput, ControlError> {
        let n = self.model.dof();
        let z = self.cfg.depth_estimate;
        let q = input.q.to_vec();
        let stacked = {
            let mut rows = |_: usize, p: [f64; 2]| self.jacobian_rows(&q, p, z);
            stack(input, self.cfg.lambda, &mut rows, n).map_err(bad_input(Self::NAME))?
        };
        let law = (
            Self::NAME,
            self.cfg.lambda,
            self.cfg.sigma_threshold,
            self.cfg.mu_max,
        );
        let (out, telemetry) = finish_update(&self.model, &mut self.joint, input, stacked, law)?;
        self.telemetry = Telemetry {
            depth_estimates: vec![z; input.pixels.len()],
            ..telemetry
        };
        Ok(out)
    }
}

/// Gains of [`BroydenIbvs`].
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct BroydenConfig {
    /// Image gain λ (1/s).
    pub lambda: f64,
    /// Broyden step β ∈ (0, 1].
    pub beta: f64,
    /// Smallest joint motion between frames (rad) that triggers an update.
    pub min_motion: f64,
    /// Pseudo-inverse damping threshold on σ_min (px/rad).
    pub sigma_threshold: f64,
    /// Largest damping factor.
    pub mu_max: f64,
    /// Joint loop.
    pub joint_loop: JointLoopConfig,
}

/// Model-free uncalibrated IBVS with a Broyden-updated image Jacobian (not from the paper).
#[derive(Clone)]
pub struct BroydenIbvs {
    model: RobotModel,
    cfg: BroydenConfig,
    jacobian: DMatrix<f64>,
    last_frame: Option<FrameRecord>,
    joint: JointLoop,
    telemetry: Telemetry,
}

impl BroydenIbvs {
    const NAME: &str = "IBVS-Broyden";

    /// A controller starting from the image Jacobian `initial_jacobian` (2N × n, px/rad).
    pub fn new(
        model: RobotModel,
        cfg: BroydenConfig,
        initial_jacobian: DMatrix<f64>,
        theta_nominal: DVector<f64>,
    ) -> Result<Self, ControlError> {
        validate_loop(&cfg.joint_loop, model.dof())?;
        if initial_jacobian.ncols() != model.dof()
            || !initial_jacobian.nrows().is_multiple_of(2)
            || initial_jacobian.iter().any(|v| !v.is_finite())
        {
            return Err(ControlError::BadConfig {
                field: "initial_jacobian".into(),
                reason: format!("must be a finite 2N × {} matrix", model.dof()),
            });
        }
        if !(cfg.lambda > 0.0 && cfg.beta > 0.0 && cfg.beta <= 1.0 && cfg.min_motion > 0.0) {
            return Err(ControlError::BadConfig {
                field: "broyden".into(),
                reason: "lambda > 0, 0 < beta ≤ 1, min_motion > 0".into(),
            });
        }
        Ok(Self {
            joint: JointLoop::new(&cfg.joint_loop, theta_nominal, model.dof()),
            model,
            cfg,
            jacobian: initial_jacobian,
            last_frame: None,
            telemetry: Telemetry::default(),
        })
    }

    fn broyden_update(&mut self, pixels: &[Option<[f64; 2]>], q: &[f64]) {
        if let Some((old_px, old_q)) = &self.last_frame {
            let dq = DVector::from_iterator(q.len(), q.iter().zip(old_q).map(|(a, b)| a - b));
            let nrm2 = dq.norm_squared();
            if nrm2.sqrt() < self.cfg.min_motion {
                return;
            }
            for (i, (now, before)) in pixels.iter().zip(old_px).enumerate() {
                if let (Some(a), Some(b)) = (now, before) {
                    let mut block = self.jacobian.rows_mut(2 * i, 2);
                    let pred = &block * &dq;
                    let dy = nalgebra::Vector2::new(a[0] - b[0], a[1] - b[1]);
                    let corr = (dy - pred) * dq.transpose() * (self.cfg.beta / nrm2);
                    block += corr;
                }
            }
        }
        self.last_frame = Some((pixels.to_vec(), q.to_vec()));
    }
}

impl Controller for BroydenIbvs {
    fn name(&self) -> &str {
        Self::NAME
    }

    fn telemetry(&self) -> Telemetry {
        self.telemetry.clone()
    }

    fn update(&mut self, input: &ControlInput<'_>) -> Result<ControlOutput, ControlError> {
        check_jacobian_rows(Self::NAME, &self.jacobian, input)?;
        if input.new_frame {
            self.broyden_update(input.pixels, input.q);
        }
        let law = (
            Self::NAME,
            self.cfg.lambda,
            self.cfg.sigma_threshold,
            self.cfg.mu_max,
        );
        let (out, telemetry) =
            estimated_jacobian_update(&self.model, &mut self.joint, input, &self.jacobian, law)?;
        self.telemetry = telemetry;
        Ok(out)
    }
}
