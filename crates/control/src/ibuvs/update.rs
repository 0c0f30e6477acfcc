//! One update of the IBUVS family: the feature rows of Q̂ (28), (32), the reference velocity
//! (31), (33)-(34), the torque (36) and the adaptive laws (44)-(46).

use nalgebra::{DMatrix, DVector, Matrix3, RowSVector, SMatrix, Vector3};
use vs_robot::PoseDerivatives;

use super::config::project_ball;
use super::{
    AdaptOn, AdaptPixel, Discretization, GainArgument, Ibuvs, LawMode, MAX_DOF, ReferenceForm, Row,
    inverse_condition,
};
use crate::regressor::{self, P2};
use crate::{
    ControlError, ControlInput, ControlOutput, PinvDamping, Warning, WarningKind, sig,
    sig_implicit, sig_scalar,
};

/// T(q) of the update and what the laws derive from it once: A = Σ ∂R/∂q_j q̇_j,
/// b = Σ ∂p/∂q_j q̇_j and the depth row Y_z(q) of (28).
struct Pose {
    t_q: PoseDerivatives,
    a_dq: Matrix3<f64>,
    b_dq: Vector3<f64>,
    depth_row: RowSVector<f64, P2>,
}

/// ŷ̇ = D̂(y) q̇ / ẑ (22) of a feature at `y` (controller units/s), from the columns of D̂ in
/// `parts`.
fn image_velocity(
    parts: &regressor::JacobianParts,
    y: [f64; 2],
    dq: &[f64],
    z_hat: f64,
) -> [f64; 2] {
    let (mut du, mut dv) = (0.0, 0.0);
    for (pj, &w) in parts.per_joint.iter().zip(dq) {
        du += (pj[0] - y[0] * pj[2]) * w;
        dv += (pj[1] - y[1] * pj[2]) * w;
    }
    [du / z_hat, dv / z_hat]
}

/// The Δy term of (31) for an error in controller units: Δy as printed, sig(Δy)^α1 for the
/// fractional reading ([`ReferenceForm`]).
fn reference_term(form: ReferenceForm, a1: f64, err: [f64; 2]) -> [f64; 2] {
    match form {
        ReferenceForm::Printed => err,
        ReferenceForm::Fractional => [sig_scalar(err[0], a1), sig_scalar(err[1], a1)],
    }
}

/// ‖Δy‖∞ in pixels over the features that have a pixel, the argument of the gain (66).
fn largest_pixel_error(input: &ControlInput<'_>) -> f64 {
    let mut err_inf_px = 0.0_f64;
    for i in 0..input.pixels.len() {
        if let (Some(p), yd) = (input.pixels[i], input.desired.y[i]) {
            err_inf_px = err_inf_px
                .max((p[0] - yd[0]).abs())
                .max((p[1] - yd[1]).abs());
        }
    }
    err_inf_px
}

impl Ibuvs {
    fn bad_input(&self, reason: String) -> ControlError {
        ControlError::BadInput {
            controller: self.cfg.name.clone(),
            reason,
        }
    }

    /// Refuses an input whose sizes do not match the robot and the features, or a bad dt.
    pub(super) fn check_input(&self, input: &ControlInput<'_>) -> Result<(), ControlError> {
        let n = self.model.dof();
        let nf = self.n_features;
        if input.q.len() != n || input.dq.len() != n {
            return Err(self.bad_input(format!("expected {n} joint positions and velocities")));
        }
        if input.pixels.len() != nf || input.desired.y.len() != nf || input.desired.dy.len() != nf {
            return Err(self.bad_input(format!(
                "expected {nf} features in pixels and desired trajectory"
            )));
        }
        if !(input.dt.is_finite() && input.dt > 0.0) {
            return Err(self.bad_input(format!("dt must be positive, got {}", input.dt)));
        }
        Ok(())
    }

    /// One control update: τ of (36) for `input`, and one step of the adaptive laws (44)-(46):
    /// the image stage and the joint stage of the split loop in one call, on the same input.
    pub(super) fn control_step(
        &mut self,
        input: &ControlInput<'_>,
    ) -> Result<ControlOutput, ControlError> {
        self.check_input(input)?;
        let mut warnings = Vec::new();
        self.image_stage(input, &mut warnings)?;
        let tau = self.joint_stage(input)?;
        Ok(ControlOutput { tau, warnings })
    }

    /// The image stage: ẑ (28), Q̂ (32), ẏ_r (31), q̇_r (33)-(34), q̈_r (its filtered finite
    /// difference over `input.dt`), the image torque Q̂ᵀK_y sig(Δy)^α1 of (36) and one step of
    /// (45)-(46), kept in [`super::ImageStage`] for the joint stage.
    pub(super) fn image_stage(
        &mut self,
        input: &ControlInput<'_>,
        warnings: &mut Vec<Warning>,
    ) -> Result<(), ControlError> {
        let n = self.model.dof();
        let a1 = self.cfg.alpha1;
        let dt = input.dt;
        self.adapt_elapsed += dt;

        let t_q = self
            .model
            .unified_transform(input.q, self.mounting)
            .map_err(|e| self.bad_input(e.to_string()))?;
        let (a_dq, b_dq) = regressor::directional(&t_q, input.dq);
        let depth_row = regressor::depth_row(&t_q.r, &t_q.p);
        let pose = Pose {
            t_q,
            a_dq,
            b_dq,
            depth_row,
        };

        // Per visible feature (see [`Row`]). The buffers are the controller's, reused: no
        // allocation per update once sized.
        let mut rows = std::mem::take(&mut self.rows);
        rows.clear();
        let mut parts = std::mem::take(&mut self.parts);
        // λ of (31) or (66); x = ‖Q̂⁺ẐΔy‖∞ needs Q̂, so that reading sets λ after the rows.
        let joint_x = self.cfg.gain_argument == GainArgument::JointReference;
        let mut lambda = if joint_x {
            0.0
        } else {
            self.cfg.gain.lambda(largest_pixel_error(input))
        };
        let stale = input.pixel_age > self.cfg.max_pixel_age;
        if stale {
            warnings.push(Warning::with_values(
                WarningKind::StalePixels,
                None,
                [input.pixel_age, self.cfg.max_pixel_age, 0.0],
            ));
        }
        self.feature_rows(input, &pose, lambda, stale, &mut rows, &mut parts, warnings);
        if self.cfg.law == LawMode::Square {
            self.select_square_law(&mut rows);
        }

        let mut q_stack = std::mem::take(&mut self.last_q_stack);
        let mut rhs = std::mem::take(&mut self.rhs);
        let mut err_stack = std::mem::take(&mut self.err_stack);
        stack_law_rows(&rows, n, &mut q_stack, &mut rhs, &mut err_stack);
        if joint_x && q_stack.nrows() > 0 {
            lambda = self.joint_reference_lambda(input.t, &rows, &q_stack, &mut rhs)?;
            self.apply_lambda(&mut rows, lambda);
        }
        let m = q_stack.nrows();
        let (dq_r, rho) = self.reference_velocity(input.t, &q_stack, &rhs, warnings)?;
        let residual = if m == 0 { 0.0 } else { rho.norm() };
        self.filter_ddq_r(&dq_r, dt);

        let sig_e = DVector::from_vec(sig(err_stack.as_slice(), a1));
        let inertia = self.prior_inertia(input.q, warnings);
        // Q̂ᵀ K_y sig(Δy)^α1 of (36), subtracted from the torque by the joint stage; sampled
        // at Δy⁺ of the image channel's implicit step where configured.
        let image_tau = if m == 0 {
            DVector::zeros(n)
        } else if let (Some((_, chol)), true) = (&inertia, a1 < 1.0) {
            let w = implicit_image_term(&q_stack, chol, &err_stack, &rows, self.cfg.k_y, a1, dt);
            q_stack.transpose() * w
        } else {
            q_stack.transpose() * (&sig_e * self.cfg.k_y)
        };
        self.adapt_image(input, &rows, &pose, &sig_e);
        let estimates_finite = self.theta_k.iter().all(|t| t.iter().all(|v| v.is_finite()))
            && self.theta_z.iter().all(|t| t.iter().all(|v| v.is_finite()));
        if !estimates_finite {
            return Err(self.fail(input.t, "θ̂", "an adaptive law diverged".into()));
        }

        self.write_telemetry(&rows, &pose.depth_row, (residual, lambda), &rho, &sig_e);
        self.last_q.clear();
        self.last_q.extend_from_slice(input.q);
        self.last_q_stack = q_stack;
        self.rhs = rhs;
        self.err_stack = err_stack;
        self.rows = rows;
        self.parts = parts;
        self.image = Some(super::ImageStage {
            dq_r,
            image_tau,
            joint_inertia: inertia.map(|(d, _)| d),
        });
        Ok(())
    }

    /// [`Discretization::Implicit`]'s prior inertia Ĥ = H(q; θ̂_d(0)) + diag(prior_armature):
    /// each joint's effective inertia 1/(Ĥ⁻¹)_jj and the Cholesky factor. `None` for the explicit law, and (with an
    /// [`WarningKind::ImplicitFallback`] warning) where Ĥ is not finite and positive definite.
    /// (n Newton-Euler passes; at the image stage's rate.)
    fn prior_inertia(
        &self,
        q: &[f64],
        warnings: &mut Vec<Warning>,
    ) -> Option<(DVector<f64>, nalgebra::Cholesky<f64, nalgebra::Dyn>)> {
        if self.cfg.discretization != Discretization::Implicit {
            return None;
        }
        let h = self.model.mass_matrix(q, &self.theta_d0).ok().map(|mut h| {
            for (j, a) in self.cfg.prior_armature.iter().enumerate() {
                h[(j, j)] += a;
            }
            h
        });
        let valid = h.filter(|h| h.iter().all(|v| v.is_finite()));
        // Joint j's own response: Δs_j = h (Ĥ⁻¹)_jj τ_j, the inertia 1/(Ĥ⁻¹)_jj ≤ Ĥ_jj that
        // joint j's torque meets with the other joints free (the couplings of the arm included).
        let out = valid.and_then(|h| h.cholesky()).and_then(|c| {
            let n = c.l_dirty().nrows();
            let inv = c.inverse();
            let d = DVector::from_fn(n, |j, _| 1.0 / inv[(j, j)]);
            d.iter()
                .all(|v| v.is_finite() && *v > 0.0)
                .then_some((d, c))
        });
        if out.is_none() {
            warnings.push(Warning::new(WarningKind::ImplicitFallback, None));
        }
        out
    }

    /// The joint stage on the encoders of `input` with the last image stage's outputs held:
    /// s_q = q̇ − q̇_r, τ = Y_d(q, q̇, q̇_r, q̈_r) θ̂_d − Q̂ᵀK_y sig(Δy)^α1 − K_s sig(s_q)^α2 (36)
    /// and one step of (44) over `input.dt`.
    pub(super) fn joint_stage(
        &mut self,
        input: &ControlInput<'_>,
    ) -> Result<Vec<f64>, ControlError> {
        let Some(image) = self.image.take() else {
            return Err(self.bad_input("the joint stage ran before any image stage".into()));
        };
        let dq = DVector::from_column_slice(input.dq);
        let s_q = &dq - &image.dq_r;
        // Y_d θ̂_d for (36) and Y_dᵀ s_q for (44), without forming Y_d.
        let products = self
            .model
            .slotine_li_products_with(
                input.q,
                (input.dq, image.dq_r.as_slice(), self.ddq_r.as_slice()),
                &self.theta_d,
                s_q.as_slice(),
                self.cfg.regressor_gravity,
            )
            .map_err(|e| self.bad_input(e.to_string()));
        let torque = products.and_then(|(y_d_theta, y_d_t_s)| {
            let inertia = image.joint_inertia.as_ref();
            let tau = self.torque(
                input.t,
                input.dt,
                y_d_theta,
                &image.image_tau,
                &s_q,
                inertia,
            )?;
            Ok((tau, y_d_t_s))
        });
        let (tau, y_d_t_s) = match torque {
            Ok(v) => v,
            Err(e) => {
                self.image = Some(image);
                return Err(e);
            }
        };
        self.adapt_dynamics(input.dt, &s_q, y_d_t_s);
        if !self.theta_d.iter().all(|v| v.is_finite()) {
            self.image = Some(image);
            return Err(self.fail(input.t, "θ̂", "an adaptive law diverged".into()));
        }
        let tel = &mut self.telemetry;
        tel.theta_d_norm = Some(self.theta_d.norm());
        tel.s_q.clear();
        tel.s_q.extend(s_q.iter());
        tel.dq_r.clear();
        tel.dq_r.extend(image.dq_r.iter());
        self.image = Some(image);
        Ok(tau.iter().copied().collect())
    }

    /// [`reference_term`] with this controller's reading and α1.
    fn reference_term(&self, err: [f64; 2]) -> [f64; 2] {
        reference_term(self.cfg.reference, self.cfg.alpha1, err)
    }

    /// λ of (66) at x = ‖Q̂⁺ẐΔy‖∞ ([`GainArgument::JointReference`], ViSP's ‖L⁺e‖∞), with the
    /// law's damped solve (34); `rhs` (built with λ = 0, Ẑẏ_d) gets −λẐ·(Δy term) added.
    fn joint_reference_lambda(
        &mut self,
        t: f64,
        rows: &[Row],
        q_stack: &DMatrix<f64>,
        rhs: &mut DVector<f64>,
    ) -> Result<f64, ControlError> {
        let mut z_err = DVector::zeros(rhs.len());
        for (k, r) in rows.iter().filter(|r| r.in_law).enumerate() {
            let e = self.reference_term(r.err);
            z_err[2 * k] = r.z_hat * e[0];
            z_err[2 * k + 1] = r.z_hat * e[1];
        }
        let sol = self
            .solver
            .solve(q_stack, &z_err, self.cfg.sigma_threshold, self.cfg.mu_max)
            .ok_or_else(|| self.fail(t, "Q̂", "eigen decomposition failed (66)".into()))?;
        let x = sol.x.amax();
        let lambda = self.cfg.gain.lambda_of_x(x);
        rhs.axpy(-lambda, &z_err, 1.0);
        Ok(lambda)
    }

    /// Subtracts λ·(Δy term) from every row's ẏ_r (the rows were built with λ = 0).
    fn apply_lambda(&self, rows: &mut [Row], lambda: f64) {
        for r in rows.iter_mut() {
            let e = self.reference_term(r.err);
            r.dy_r = [r.dy_r[0] - lambda * e[0], r.dy_r[1] - lambda * e[1]];
            if let Some(a) = &mut r.adapt {
                let e = self.reference_term(a.err);
                a.dy_r = [a.dy_r[0] - lambda * e[0], a.dy_r[1] - lambda * e[1]];
            }
        }
    }

    /// The [`Row`] of every visible feature (none when the pixels are stale): ẑ (28), the pixel
    /// (extrapolated with (22) when predicting), Δy, ẏ_r (31) and Q̂ (32). Hidden features
    /// leave the law.
    #[allow(clippy::too_many_arguments)]
    fn feature_rows(
        &mut self,
        input: &ControlInput<'_>,
        pose: &Pose,
        lambda: f64,
        stale: bool,
        rows: &mut Vec<Row>,
        parts: &mut regressor::JacobianParts,
        warnings: &mut Vec<Warning>,
    ) {
        let s = self.cfg.image_scale;
        let a1 = self.cfg.alpha1;
        let form = self.cfg.reference;
        for i in 0..self.n_features {
            let pixel = if stale { None } else { input.pixels[i] };
            let Some(p) = pixel else {
                self.visible[i] = false;
                self.error_units[i] = [0.0; 2];
                if let Some(f) = &mut self.pixel_filter {
                    f.lose(i);
                }
                warnings.push(Warning::new(WarningKind::FeatureLost, Some(i)));
                continue;
            };
            self.visible[i] = true;
            let z_hat = self.bounded_depth(i, &pose.depth_row, warnings);
            let mut y = [p[0] / s, p[1] / s];
            parts.recompute(&pose.t_q, &self.theta_k[i]);
            let predict = self.cfg.predict_pixels && input.pixel_age > 0.0;
            // ŷ̇ = D̂(y) q̇ / ẑ (22) at the measured pixel, for the extrapolation and the filter.
            let v = if predict || self.pixel_filter.is_some() {
                image_velocity(parts, y, input.dq, z_hat)
            } else {
                [0.0; 2]
            };
            if predict {
                y = [y[0] + v[0] * input.pixel_age, y[1] + v[1] * input.pixel_age];
            }
            let yd = input.desired.y[i];
            let dyd = input.desired.dy[i];
            let error_of = |y: [f64; 2]| {
                let err = [y[0] - yd[0] / s, y[1] - yd[1] / s];
                let e = reference_term(form, a1, err);
                (
                    err,
                    [dyd[0] / s - lambda * e[0], dyd[1] / s - lambda * e[1]],
                )
            };
            // With the pixel filter the law sees the filtered pixel, (45)-(46) the measured one.
            let (y, adapt) = match self.filtered_pixel(i, p, v, input) {
                None => (y, None),
                Some(filtered) => {
                    let (err, dy_r) = error_of(y);
                    (filtered, Some(AdaptPixel { y, err, dy_r }))
                }
            };
            let (err, dy_r) = error_of(y);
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
                adapt,
            });
        }
    }

    /// The law's pixel of feature `i` (controller units) from the pixel filter, `None` without
    /// one: a new frame's pixel `p` (px) corrects the filter at its capture time
    /// t − pixel_age, with the image velocity `v` (controller units/s) of (22); with
    /// `predict_pixels` the estimate is extrapolated from its time to now, as the measured pixel
    /// is without the filter.
    fn filtered_pixel(
        &mut self,
        i: usize,
        p: [f64; 2],
        v: [f64; 2],
        input: &ControlInput<'_>,
    ) -> Option<[f64; 2]> {
        let s = self.cfg.image_scale;
        let f = self.pixel_filter.as_mut()?;
        if input.new_frame || !f.tracking(i) {
            let t_c = input.t - input.pixel_age;
            f.correct(i, p, t_c, [v[0] * s, v[1] * s]);
        }
        let (y, t_f) = f.estimate(i)?;
        let ahead = if self.cfg.predict_pixels {
            (input.t - t_f).max(0.0)
        } else {
            0.0
        };
        Some([y[0] / s + v[0] * ahead, y[1] / s + v[1] * ahead])
    }

    /// Depth estimate (28) of feature `i` with projection onto [z_min, z_max].
    fn bounded_depth(
        &mut self,
        i: usize,
        depth_row: &RowSVector<f64, P2>,
        warnings: &mut Vec<Warning>,
    ) -> f64 {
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
        z_hat
    }

    /// [`LawMode::Square`]: n/2 features in the law, by preference; the others are monitored
    /// only.
    fn select_square_law(&mut self, rows: &mut [Row]) {
        let k = self.model.dof() / 2;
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

    /// (33)-(34): q̇_r = Q̂⁺ Ẑ ẏ_r over the features in the law, and ρ = Q̂q̇_r − Ẑẏ_r.
    fn reference_velocity(
        &mut self,
        t: f64,
        q_stack: &DMatrix<f64>,
        rhs: &DVector<f64>,
        warnings: &mut Vec<Warning>,
    ) -> Result<(DVector<f64>, DVector<f64>), ControlError> {
        let (m, n) = q_stack.shape();
        let mut mu2 = 0.0;
        let (dq_r, rho) = if m == 0 {
            warnings.push(Warning::new(WarningKind::NoFeatures, None));
            (DVector::zeros(n), DVector::zeros(0))
        } else {
            let sol = self
                .solver
                .solve(q_stack, rhs, self.cfg.sigma_threshold, self.cfg.mu_max)
                .ok_or_else(|| {
                    self.fail(
                        t,
                        "Q̂",
                        format!("eigen decomposition failed; ‖Q̂‖ = {:.3e}", q_stack.norm()),
                    )
                })?;
            let mut dq_r = sol.x;
            mu2 = sol.damping;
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
                if let Some(x) = q_stack.clone().lu().solve(rhs)
                    && x.iter().all(|v| v.is_finite())
                {
                    dq_r = x;
                }
            }
            // ρ = Q̂q̇_r − Ẑẏ_r: zero where (33)-(34) hold exactly.
            let rho = q_stack * &dq_r - rhs;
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
        self.telemetry.pinv = Some(PinvDamping {
            mu2,
            sigma_threshold: self.cfg.sigma_threshold,
            mu_max: self.cfg.mu_max,
        });
        if dq_r.iter().any(|v| !v.is_finite()) {
            return Err(self.fail(
                t,
                "q̇_r",
                format!(
                    "‖Ẑẏ_r‖ = {:.3e}, 1/cond(Q̂) = {:.3e}",
                    rhs.norm(),
                    inverse_condition(q_stack)
                ),
            ));
        }
        Ok((dq_r, rho))
    }

    /// q̈_r by a filtered finite difference of q̇_r.
    fn filter_ddq_r(&mut self, dq_r: &DVector<f64>, dt: f64) {
        if let Some(prev) = &self.prev_dq_r {
            let raw = (dq_r - prev) / dt;
            let w = if self.cfg.ddq_r_filter_tau > 0.0 {
                dt / (self.cfg.ddq_r_filter_tau + dt)
            } else {
                1.0
            };
            self.ddq_r = &self.ddq_r + (raw - &self.ddq_r) * w;
        }
        self.prev_dq_r = Some(dq_r.clone());
    }

    /// (36): τ = Y_d θ̂_d − Q̂ᵀ K_y sig(Δy)^α1 − K_s sig(s_q)^α2 (the image term `image_tau`
    /// from the image stage), refused if not finite. With `inertia` ([`Discretization::Implicit`]'s
    /// effective joint inertias ĥ_j = 1/(Ĥ⁻¹)_jj) and α2 < 1, the
    /// joint term is sampled at s⁺ of ĥ_j (s⁺ − s) = −h K_s,j sig(s⁺)^α2 over this stage's
    /// period h.
    fn torque(
        &self,
        t: f64,
        h: f64,
        y_d_theta: DVector<f64>,
        image_tau: &DVector<f64>,
        s_q: &DVector<f64>,
        inertia: Option<&DVector<f64>>,
    ) -> Result<DVector<f64>, ControlError> {
        let n = self.model.dof();
        let a2 = self.cfg.alpha2();
        let speed_unit = self.cfg.joint_speed_unit.per_rad_s();
        let implicit = inertia.filter(|_| a2 < 1.0);
        let mut tau = y_d_theta;
        tau -= image_tau;
        for j in 0..n {
            // s_q in the declared unit ([`JointSpeedUnit`]): for α2 < 1 it changes the law; in
            // that unit ĥ σ̇ / unit = −k sig(σ)^α2, hence c = h k unit / ĥ.
            let (k, sigma) = (self.cfg.k_s[j], s_q[j] * speed_unit);
            let term = match implicit {
                Some(d) => sig_implicit(sigma, h * k * speed_unit / d[j], a2),
                None => sig_scalar(sigma, a2),
            };
            tau[j] -= k * term;
        }
        if let Some(j) = tau.iter().position(|v| !v.is_finite()) {
            return Err(self.fail(
                t,
                "τ",
                format!(
                    "joint {j}; ‖Δy‖ = {:.3e}, ‖s_q‖ = {:.3e}, ‖θ̂_d‖ = {:.3e}, 1/cond(Q̂) = {:.3e}",
                    self.err_stack.norm(),
                    s_q.norm(),
                    self.theta_d.norm(),
                    inverse_condition(&self.last_q_stack)
                ),
            ));
        }
        Ok(tau)
    }

    /// The dynamics law (44), explicit Euler over `dt` (the joint stage's period); the robust
    /// leakage from the estimate before the step only when configured.
    fn adapt_dynamics(&mut self, dt: f64, s_q: &DVector<f64>, y_d_t_s: DVector<f64>) {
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
    }

    /// The image laws (45)-(46), explicit Euler over the image stage's period (or, with
    /// [`AdaptOn::Frames`], the time since the last frame).
    fn adapt_image(
        &mut self,
        input: &ControlInput<'_>,
        rows: &[Row],
        pose: &Pose,
        sig_e: &DVector<f64>,
    ) {
        let h_image = match self.cfg.adapt_on {
            AdaptOn::EveryUpdate => Some(input.dt),
            AdaptOn::Frames if input.new_frame => {
                Some(self.adapt_elapsed.min(self.cfg.max_pixel_age))
            }
            AdaptOn::Frames => None,
        };
        if let Some(h) = h_image {
            if self.cfg.adapt_on == AdaptOn::Frames {
                self.adapt_elapsed = 0.0;
            }
            self.adapt_image_estimates(rows, pose, sig_e, h);
        }
    }

    /// (45)-(46) over a step `h` for the features in the law.
    fn adapt_image_estimates(&mut self, rows: &[Row], pose: &Pose, sig_e: &DVector<f64>, h: f64) {
        let a1 = self.cfg.alpha1;
        let robust = &self.cfg.robust;
        for (k, r) in rows.iter().filter(|r| r.in_law).enumerate() {
            // The measured pixel's Δy, y and ẏ_r where the law's pixel is filtered.
            let (y, err, dy_r, ky_sig) = match r.adapt {
                None => (
                    r.y,
                    r.err,
                    r.dy_r,
                    [self.cfg.k_y * sig_e[2 * k], self.cfg.k_y * sig_e[2 * k + 1]],
                ),
                Some(m) => (
                    m.y,
                    m.err,
                    m.dy_r,
                    [
                        self.cfg.k_y * sig_scalar(m.err[0], a1),
                        self.cfg.k_y * sig_scalar(m.err[1], a1),
                    ],
                ),
            };
            let w_norm = || (ky_sig[0] * ky_sig[0] + ky_sig[1] * ky_sig[1]).sqrt();
            if self.cfg.psi_k_inv > 0.0 {
                let leak = robust.leak_k().then(|| {
                    let nu = robust.sigma_k + robust.e_mod_k * w_norm();
                    (self.theta_k[r.i] - self.theta_k0[r.i]) * (nu * h)
                });
                let g = regressor::y_k_transpose_times(y, err, a1, &pose.a_dq, &pose.b_dq, ky_sig);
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
                let g = regressor::y_z_transpose_times(dy_r, &pose.t_q.r, &pose.t_q.p, ky_sig);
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

    /// The image stage's telemetry in place (the joint stage writes s_q, q̇_r and ‖θ̂_d‖): its
    /// buffers keep their allocations between updates. `residual_lambda` is ‖ρ‖ and λ.
    fn write_telemetry(
        &mut self,
        rows: &[Row],
        depth_row: &RowSVector<f64, P2>,
        (residual, lambda): (f64, f64),
        rho: &DVector<f64>,
        sig_e: &DVector<f64>,
    ) {
        let nf = self.n_features;
        let s = self.cfg.image_scale;
        let tel = &mut self.telemetry;
        tel.image_error.clear();
        tel.image_error.resize(2 * nf, 0.0);
        tel.depth_estimates.clear();
        tel.depth_estimates.resize(nf, f64::NAN);
        for r in rows {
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
        tel.theta_k_norm = Some(norm(&mut self.theta_k.iter().map(|t| t.norm_squared())));
        tel.theta_z_norm = Some(norm(&mut self.theta_z.iter().map(|t| t.norm_squared())));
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
    }
}

/// K_y sig(Δy⁺)^α1 per coordinate of the law's stacked error (the image term of (36) before
/// Q̂ᵀ) by [`Discretization::Implicit`]: Δy⁺ − Δy = −h² g_r K_y sig(Δy⁺)^α1 with
/// g_r = (Q̂Ĥ⁻¹Q̂ᵀ)_rr / ẑ, how far one period's torque K_y Q̂ᵀ e_r moves the coordinate through
/// the prior inertia (Δs = h Ĥ⁻¹ τ, then Δy = h Q̂ Δs / ẑ, (22)).
fn implicit_image_term(
    q_stack: &DMatrix<f64>,
    chol: &nalgebra::Cholesky<f64, nalgebra::Dyn>,
    err_stack: &DVector<f64>,
    rows: &[Row],
    k_y: f64,
    a1: f64,
    h: f64,
) -> DVector<f64> {
    let x = chol.solve(&q_stack.transpose());
    let z_hat: Vec<f64> = rows.iter().filter(|r| r.in_law).map(|r| r.z_hat).collect();
    DVector::from_fn(err_stack.len(), |r, _| {
        let g = q_stack.row(r).dot(&x.column(r).transpose()) / z_hat[r / 2];
        k_y * sig_implicit(err_stack[r], h * h * k_y * g, a1)
    })
}

/// Stacks the law's rows into Q̂, Ẑẏ_r and Δy of (33), reusing the buffers when their size
/// holds.
fn stack_law_rows(
    rows: &[Row],
    n: usize,
    q_stack: &mut DMatrix<f64>,
    rhs: &mut DVector<f64>,
    err_stack: &mut DVector<f64>,
) {
    let m = 2 * rows.iter().filter(|r| r.in_law).count();
    if q_stack.shape() != (m, n) {
        *q_stack = DMatrix::zeros(m, n);
        *rhs = DVector::zeros(m);
        *err_stack = DVector::zeros(m);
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
}
