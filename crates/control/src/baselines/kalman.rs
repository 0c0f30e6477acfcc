//! Uncalibrated IBVS with a Kalman-filtered image Jacobian: the standard stochastic baseline
//! beside Broyden's rule. NOT from the paper.
//!
//! Sources: Qian & Su, "Online estimation of image Jacobian matrix by Kalman-Bucy filter for
//! uncalibrated stereo vision feedback", ICRA 2002 (the entries of J as the state of a
//! random-walk model observed through Δy = J Δq); Hosoda & Asada, "Versatile visual servoing
//! without knowledge of true Jacobian", IROS 1994 (the same recursion as least squares with
//! forgetting, which a per-step process noise q·I plays the role of).
//!
//! Model, per row j_r of J (2N × n, px/rad): j_r(k+1) = j_r(k) + w, w ~ N(0, qI) per filter step
//! (the Jacobian changes with the motion, not with the clock, so frames without motion add
//! nothing); measurement Δy_r = Δqᵀ j_r + v between two frames. With Q = qI for every row and
//! the same Δq, each row's covariance follows the same recursion:
//! P⁻ = P + qI; K = P⁻Δq / (ΔqᵀP⁻Δq + R); j_r += K (Δy_r − Δqᵀ j_r); P = (I − KΔqᵀ)P⁻.
//! Choices of the testbed, not of the sources:
//! - One P per feature, shared by its two rows (always measured together): while every feature
//!   is visible they are all equal (the single P of the sources); a hidden feature's rows are
//!   not measured, so its P only grows (P⁻ = P + qI) until it returns.
//! - R = 2σ²: Δy is the difference of two pixels of noise σ each (the lag-one correlation of
//!   successive Δy, −½, is ignored, as in the sources).
//! - P = (I − KΔqᵀ)P⁻(I − KΔqᵀ)ᵀ + R KKᵀ (Joseph form, equal to the above in exact arithmetic),
//!   symmetrised: P stays symmetric positive definite in floating point.
//! - A step that yields a non-finite number is skipped (J and P of that feature kept) and
//!   counted ([`KalmanJacobianEstimator::skipped`]): no NaN reaches the law.
//!
//! The law and the joint loop are Broyden's ([`super::BroydenIbvs`]): q̇_ref = J⁺(ẏ_d − λe) with
//! the damped pseudo-inverse, τ by the computed-torque joint loop on the nominal dynamics.

use nalgebra::{DMatrix, DVector};
use schemars::JsonSchema;
use serde::{Deserialize, Serialize};
use vs_robot::RobotModel;

use super::{
    FrameRecord, JointLoop, JointLoopConfig, check_jacobian_rows, estimated_jacobian_update,
    validate_loop,
};
use crate::{ControlError, ControlInput, ControlOutput, Controller, Telemetry};

/// Gains of [`KalmanJacobianIbvs`] (`[controller.scheme]` of kind `kalman_jacobian`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct KalmanJacobianConfig {
    /// Image gain λ (1/s) of q̇_ref = J⁺(ẏ_d − λe).
    pub lambda: f64,
    /// Process noise q of the random walk of every entry of J (px²/rad² per filter step, i.e.
    /// per frame with ‖Δq‖ ≥ `min_motion`): how fast the filter believes J changes; 0 makes it
    /// recursive least squares without forgetting.
    pub process_noise: f64,
    /// σ of one measured pixel (px): the controller's belief about its tracker (R = 2σ² for the
    /// difference Δy of two frames), never read from the sensor.
    pub measurement_noise_px: f64,
    /// Standard deviation of the prior J0's entries (px/rad): P(0) = initial_std²·I.
    pub initial_std: f64,
    /// Smallest joint motion ‖Δq‖ between frames (rad) that triggers a filter step; smaller
    /// motions accumulate until it is reached.
    pub min_motion: f64,
    /// Pseudo-inverse damping threshold on σ_min(J) (px/rad).
    pub sigma_threshold: f64,
    /// Largest damping factor μ of the pseudo-inverse (px/rad).
    pub mu_max: f64,
    /// Joint loop.
    pub joint_loop: JointLoopConfig,
}

impl KalmanJacobianConfig {
    /// Every rule of the section, the error naming its field (relative to the scheme table).
    pub fn check(&self) -> Result<(), ControlError> {
        let bad = |field: &str, what: &str, v: f64| ControlError::BadConfig {
            field: field.into(),
            reason: format!("must be {what}, got {v}"),
        };
        for (field, v) in [
            ("lambda", self.lambda),
            ("measurement_noise_px", self.measurement_noise_px),
            ("initial_std", self.initial_std),
            ("min_motion", self.min_motion),
            ("sigma_threshold", self.sigma_threshold),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(bad(field, "a positive number", v));
            }
        }
        for (field, v) in [
            ("process_noise", self.process_noise),
            ("mu_max", self.mu_max),
        ] {
            if !(v.is_finite() && v >= 0.0) {
                return Err(bad(field, "a non-negative number", v));
            }
        }
        Ok(())
    }
}

/// What one frame did to the estimator.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum KalmanStep {
    /// The first frame: recorded, nothing to difference yet.
    First,
    /// ‖Δq‖ < `min_motion`: no step, the motion accumulates.
    TooLittleMotion,
    /// A filter step; `skipped` features had a non-finite result and kept their J and P.
    Updated {
        /// Features measured in both frames and corrected.
        corrected: usize,
        /// Features whose step was refused as non-finite.
        skipped: usize,
    },
}

/// The Kalman estimator of the image Jacobian alone (the controller's state), see the module
/// documentation.
#[derive(Clone, Debug)]
pub struct KalmanJacobianEstimator {
    jacobian: DMatrix<f64>,
    covariance: Vec<DMatrix<f64>>,
    process_noise: f64,
    measurement_var: f64,
    min_motion: f64,
    last_frame: Option<FrameRecord>,
    skipped: u64,
}

impl KalmanJacobianEstimator {
    /// Starts from J0 = `initial_jacobian` (2N × n, px/rad) and P(0) = `initial_std`²·I; `cfg`
    /// gives q, σ and min_motion (checked by [`KalmanJacobianConfig::check`]).
    pub fn new(
        initial_jacobian: DMatrix<f64>,
        cfg: &KalmanJacobianConfig,
    ) -> Result<Self, ControlError> {
        cfg.check()?;
        let n = initial_jacobian.ncols();
        if n == 0
            || !initial_jacobian.nrows().is_multiple_of(2)
            || initial_jacobian.iter().any(|v| !v.is_finite())
        {
            return Err(ControlError::BadConfig {
                field: "initial_jacobian".into(),
                reason: "must be a finite 2N × n matrix".into(),
            });
        }
        let p0 = DMatrix::identity(n, n) * cfg.initial_std.powi(2);
        Ok(Self {
            covariance: vec![p0; initial_jacobian.nrows() / 2],
            jacobian: initial_jacobian,
            process_noise: cfg.process_noise,
            measurement_var: 2.0 * cfg.measurement_noise_px.powi(2),
            min_motion: cfg.min_motion,
            last_frame: None,
            skipped: 0,
        })
    }

    /// The estimate J (2N × n, px/rad).
    pub fn jacobian(&self) -> &DMatrix<f64> {
        &self.jacobian
    }

    /// The covariance P (n × n, px²/rad²) of feature `i`'s rows.
    pub fn covariance(&self, i: usize) -> &DMatrix<f64> {
        &self.covariance[i]
    }

    /// Feature steps refused as non-finite so far.
    pub fn skipped(&self) -> u64 {
        self.skipped
    }

    /// One frame: `pixels` (None: not visible) at joint angles `q`.
    pub fn observe(&mut self, pixels: &[Option<[f64; 2]>], q: &[f64]) -> KalmanStep {
        let Some((old_px, old_q)) = &self.last_frame else {
            self.last_frame = Some((pixels.to_vec(), q.to_vec()));
            return KalmanStep::First;
        };
        let dq = DVector::from_iterator(q.len(), q.iter().zip(old_q).map(|(a, b)| a - b));
        if dq.norm() < self.min_motion {
            return KalmanStep::TooLittleMotion;
        }
        let n = dq.len();
        let eye = DMatrix::<f64>::identity(n, n);
        let (mut corrected, mut skipped) = (0, 0);
        for i in 0..self.covariance.len() {
            let p_prior = &self.covariance[i] + &eye * self.process_noise;
            let (Some(a), Some(b)) = (pixels.get(i).copied().flatten(), old_px[i]) else {
                // Not measured: the random walk goes on, the estimate stays.
                if p_prior.iter().all(|v| v.is_finite()) {
                    self.covariance[i] = p_prior;
                }
                continue;
            };
            let p_dq = &p_prior * &dq;
            let s = dq.dot(&p_dq) + self.measurement_var;
            let k = p_dq / s;
            let mut rows = self.jacobian.rows(2 * i, 2).into_owned();
            for (c, dy) in [a[0] - b[0], a[1] - b[1]].into_iter().enumerate() {
                let innovation = dy - (rows.row(c) * &dq)[0];
                for j in 0..n {
                    rows[(c, j)] += k[j] * innovation;
                }
            }
            let a_m = &eye - &k * dq.transpose();
            let mut p =
                &a_m * &p_prior * a_m.transpose() + &k * k.transpose() * self.measurement_var;
            p = (&p + p.transpose()) * 0.5;
            if rows.iter().chain(p.iter()).all(|v| v.is_finite()) {
                self.jacobian.rows_mut(2 * i, 2).copy_from(&rows);
                self.covariance[i] = p;
                corrected += 1;
            } else {
                skipped += 1;
            }
        }
        self.skipped += skipped as u64;
        self.last_frame = Some((pixels.to_vec(), q.to_vec()));
        KalmanStep::Updated { corrected, skipped }
    }
}

/// Model-free uncalibrated IBVS with a Kalman-filtered image Jacobian (not from the paper).
#[derive(Clone)]
pub struct KalmanJacobianIbvs {
    model: RobotModel,
    cfg: KalmanJacobianConfig,
    estimator: KalmanJacobianEstimator,
    joint: JointLoop,
    telemetry: Telemetry,
}

impl KalmanJacobianIbvs {
    const NAME: &str = "IBVS-Kalman";

    /// A controller starting from the image Jacobian `initial_jacobian` (2N × n, px/rad), the
    /// same J0 as [`super::BroydenIbvs`].
    pub fn new(
        model: RobotModel,
        cfg: KalmanJacobianConfig,
        initial_jacobian: DMatrix<f64>,
        theta_nominal: DVector<f64>,
    ) -> Result<Self, ControlError> {
        validate_loop(&cfg.joint_loop, model.dof())?;
        if initial_jacobian.ncols() != model.dof() {
            return Err(ControlError::BadConfig {
                field: "initial_jacobian".into(),
                reason: format!("must be a finite 2N × {} matrix", model.dof()),
            });
        }
        Ok(Self {
            estimator: KalmanJacobianEstimator::new(initial_jacobian, &cfg)?,
            joint: JointLoop::new(&cfg.joint_loop, theta_nominal, model.dof()),
            model,
            cfg,
            telemetry: Telemetry::default(),
        })
    }

    /// The estimator (J and its covariances).
    pub fn estimator(&self) -> &KalmanJacobianEstimator {
        &self.estimator
    }
}

impl Controller for KalmanJacobianIbvs {
    fn name(&self) -> &str {
        Self::NAME
    }

    fn telemetry(&self) -> Telemetry {
        self.telemetry.clone()
    }

    /// The filter's J (px/rad).
    fn image_jacobian(&self) -> Option<DMatrix<f64>> {
        Some(self.estimator.jacobian.clone())
    }

    fn update(&mut self, input: &ControlInput<'_>) -> Result<ControlOutput, ControlError> {
        check_jacobian_rows(Self::NAME, &self.estimator.jacobian, input)?;
        if input.new_frame {
            self.estimator.observe(input.pixels, input.q);
        }
        let law = (
            Self::NAME,
            self.cfg.lambda,
            self.cfg.sigma_threshold,
            self.cfg.mu_max,
        );
        let (out, telemetry) = estimated_jacobian_update(
            &self.model,
            &mut self.joint,
            input,
            &self.estimator.jacobian,
            law,
        )?;
        self.telemetry = telemetry;
        Ok(out)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::baselines::{BroydenConfig, BroydenIbvs};

    /// xorshift64* uniforms in [0, 1) and Box-Muller normals: a sequence fixed by the seed.
    struct Rng(u64);
    impl Rng {
        fn uniform(&mut self) -> f64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            (self.0.wrapping_mul(0x2545_f491_4f6c_dd1d) >> 11) as f64 / (1u64 << 53) as f64
        }
        fn normal(&mut self) -> f64 {
            let u = self.uniform().max(1e-300);
            (-2.0 * u.ln()).sqrt() * (std::f64::consts::TAU * self.uniform()).cos()
        }
    }

    fn joint_loop() -> JointLoopConfig {
        JointLoopConfig {
            k_v: vec![3.0, 3.0, 3.0, 1.0, 1.0, 1.0],
            ddq_filter_tau: 0.02,
            k_i: Vec::new(),
        }
    }

    fn config(process_noise: f64, sigma_px: f64) -> KalmanJacobianConfig {
        KalmanJacobianConfig {
            lambda: 0.3,
            process_noise,
            measurement_noise_px: sigma_px,
            initial_std: 200.0,
            min_motion: 1e-4,
            sigma_threshold: 5.0,
            mu_max: 20.0,
            joint_loop: joint_loop(),
        }
    }

    /// A true constant J (8 × 6, entries up to ±500 px/rad, the size of eth_cam2's), the prior
    /// J0 = J with every entry 30 % off, and `frames` frames of random joint motion
    /// (|Δq_j| ≤ 0.05 rad) with pixels y = J q + N(0, σ²).
    fn drive(
        seed: u64,
        frames: usize,
        sigma_px: f64,
    ) -> (DMatrix<f64>, DMatrix<f64>, Vec<FrameRecord>) {
        let mut rng = Rng(seed);
        let truth = DMatrix::from_fn(8, 6, |_, _| 1000.0 * (rng.uniform() - 0.5));
        let j0 = truth.map(|v| v * (1.0 + 0.6 * (rng.uniform() - 0.5)));
        let mut q = DVector::from_fn(6, |_, _| rng.uniform());
        let mut seq = Vec::new();
        for _ in 0..frames {
            let y = &truth * &q;
            let px = (0..4)
                .map(|i| {
                    Some([
                        y[2 * i] + sigma_px * rng.normal(),
                        y[2 * i + 1] + sigma_px * rng.normal(),
                    ])
                })
                .collect();
            seq.push((px, q.iter().copied().collect()));
            q += DVector::from_fn(6, |_, _| 0.1 * (rng.uniform() - 0.5));
        }
        (truth, j0, seq)
    }

    /// P is symmetric positive definite (Cholesky succeeds) up to rounding.
    fn assert_spd(p: &DMatrix<f64>, frame: usize) {
        let asym = (p - p.transpose()).norm();
        assert!(
            asym <= 1e-12 * p.norm(),
            "frame {frame}: ‖P − Pᵀ‖ = {asym:e}"
        );
        assert!(
            p.clone().cholesky().is_some(),
            "frame {frame}: P is not positive definite: {p}"
        );
    }

    #[test]
    fn the_jacobian_converges_to_the_truth_and_p_stays_symmetric_positive_definite() {
        let sigma = 0.5;
        let (truth, j0, seq) = drive(0x5eed_0021, 201, sigma);
        let mut est = KalmanJacobianEstimator::new(j0.clone(), &config(1e-2, sigma)).unwrap();
        for (k, (px, q)) in seq.iter().enumerate() {
            est.observe(px, q);
            for i in 0..4 {
                assert_spd(est.covariance(i), k);
            }
        }
        let rel = |j: &DMatrix<f64>| (j - &truth).norm() / truth.norm();
        println!(
            "‖J − J_true‖_F / ‖J_true‖_F: {:.4} at J0, {:.5} after 200 frames (σ = {sigma} px)",
            rel(&j0),
            rel(est.jacobian())
        );
        assert!(rel(&j0) > 0.1);
        assert!(rel(est.jacobian()) < 0.02, "{}", rel(est.jacobian()));
        assert_eq!(est.skipped(), 0);
    }

    #[test]
    fn with_a_large_measurement_noise_it_moves_less_than_broyden() {
        let (_, j0, seq) = drive(0x5eed_0022, 20, 0.5);
        let model = RobotModel::from_urdf_file(concat!(
            env!("CARGO_MANIFEST_DIR"),
            "/../../assets/robots/mico/m1n6s200.urdf"
        ))
        .unwrap();
        let theta = DVector::zeros(vs_robot::PARAMS_PER_LINK * model.dof());
        let broyden_cfg = BroydenConfig {
            lambda: 0.3,
            beta: 0.2,
            min_motion: 1e-4,
            sigma_threshold: 5.0,
            mu_max: 20.0,
            joint_loop: joint_loop(),
        };
        let mut broyden = BroydenIbvs::new(model, broyden_cfg, j0.clone(), theta).unwrap();
        let mut sure = KalmanJacobianEstimator::new(j0.clone(), &config(1e-2, 0.5)).unwrap();
        let mut doubtful = KalmanJacobianEstimator::new(j0.clone(), &config(1e-2, 1e4)).unwrap();
        for (px, q) in &seq {
            broyden.broyden_update(px, q);
            sure.observe(px, q);
            doubtful.observe(px, q);
        }
        let moved = |j: &DMatrix<f64>| (j - &j0).norm();
        let (b, s, d) = (
            moved(&broyden.jacobian),
            moved(sure.jacobian()),
            moved(doubtful.jacobian()),
        );
        println!(
            "‖J − J0‖_F after 20 frames: Broyden β = 0.2 {b:.2}, Kalman σ = 0.5 px {s:.2}, σ = 1e4 px {d:.4}"
        );
        assert!(d < 0.01 * b, "R → ∞ should freeze J: {d} vs Broyden {b}");
        assert!(d < 0.01 * s);
    }

    #[test]
    fn a_hidden_feature_keeps_its_rows_and_a_non_finite_step_is_skipped() {
        let (_, j0, seq) = drive(0x5eed_0023, 3, 0.5);
        let mut est = KalmanJacobianEstimator::new(j0.clone(), &config(1e-2, 0.5)).unwrap();
        let p0 = est.covariance(1).clone();
        est.observe(&seq[0].0, &seq[0].1);
        let mut px = seq[1].0.clone();
        px[1] = None;
        px[2] = Some([f64::NAN, 0.0]);
        let step = est.observe(&px, &seq[1].1);
        assert_eq!(
            step,
            KalmanStep::Updated {
                corrected: 2,
                skipped: 1
            }
        );
        let j = est.jacobian();
        assert!(j.iter().all(|v| v.is_finite()));
        assert_eq!(
            j.rows(2, 4),
            j0.rows(2, 4),
            "hidden and refused rows keep J0"
        );
        assert_ne!(j.rows(0, 2), j0.rows(0, 2));
        // The hidden feature's covariance grew by q·I, the refused one kept P(0).
        assert_eq!(est.covariance(1), &(&p0 + DMatrix::identity(6, 6) * 1e-2));
        assert_eq!(est.covariance(2), &p0);
        assert_eq!(est.skipped(), 1);
        // Too little motion: no step, the motion accumulates.
        assert_eq!(est.observe(&px, &seq[1].1), KalmanStep::TooLittleMotion);
    }

    #[test]
    fn bad_numbers_are_refused_naming_the_field() {
        for (field, edit) in [
            (
                "process_noise",
                (|c: &mut KalmanJacobianConfig| c.process_noise = -1.0) as fn(&mut _),
            ),
            ("measurement_noise_px", |c| c.measurement_noise_px = 0.0),
            ("initial_std", |c| c.initial_std = f64::NAN),
            ("min_motion", |c| c.min_motion = 0.0),
            ("lambda", |c| c.lambda = f64::INFINITY),
        ] {
            let mut c = config(1e-2, 0.5);
            edit(&mut c);
            match c.check() {
                Err(ControlError::BadConfig { field: f, .. }) => assert_eq!(f, field),
                other => panic!("{field}: {other:?}"),
            }
        }
    }
}
