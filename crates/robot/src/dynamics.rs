//! Rigid-body dynamics of the chain (29)-(30): recursive Newton-Euler, mass matrix, the
//! Christoffel-consistent Coriolis matrix and the Slotine-Li regressor of (30)/(37).
//!
//! Parameters θ_d: for each moving link, in its own frame, the 10 standard inertial parameters
//! [m, m·c_x, m·c_y, m·c_z, I_xx, I_xy, I_xz, I_yy, I_yz, I_zz] with the inertia about the link
//! origin (not the centre of mass), so that the dynamics are linear in θ_d.
//!
//! The paper's (29) writes H q̈ + (½Ḣ + C) q̇ + g with C skew-symmetric; "½Ḣ + C" is the usual
//! Coriolis matrix built from the Christoffel symbols, which is what [`RobotModel::coriolis_matrix`]
//! returns. Its product with a second velocity follows from polarisation of the velocity-product
//! term c(q, v) = C(q, v)v, because the Christoffel symbols are symmetric in their two velocity
//! indices: C(q, q̇) q̇_r = [c(q, q̇ + q̇_r) − c(q, q̇ − q̇_r)] / 4.

use nalgebra::{DMatrix, DVector, Isometry3, Matrix3, SMatrix, Vector3};

use crate::model::{LinkInertial, shift_inertia};
use crate::{RobotModel, RobotModelError};

/// Standard inertial parameters per link.
pub const PARAMS_PER_LINK: usize = 10;

/// The 10 standard parameters of one link (see the module doc for the order).
pub fn inertial_parameters_of(i: &LinkInertial) -> [f64; PARAMS_PER_LINK] {
    let io = shift_inertia(&i.inertia_com, i.mass, &i.com.coords);
    let h = i.com.coords * i.mass;
    [
        i.mass,
        h.x,
        h.y,
        h.z,
        io[(0, 0)],
        io[(0, 1)],
        io[(0, 2)],
        io[(1, 1)],
        io[(1, 2)],
        io[(2, 2)],
    ]
}

/// Angular velocity, angular acceleration and linear acceleration of a link origin (base frame).
#[derive(Clone, Copy, Default)]
struct LinkMotion {
    w: Vector3<f64>,
    dw: Vector3<f64>,
    a: Vector3<f64>,
}

/// Link kinematics needed by the Newton-Euler passes.
struct ChainState {
    /// base_from_link for the moving links 1..=n.
    rot: Vec<Matrix3<f64>>,
    origin: Vec<Vector3<f64>>,
    axis: Vec<Vector3<f64>>,
}

type Wrench6x10 = SMatrix<f64, 6, PARAMS_PER_LINK>;

/// One link of the forward recursion: the motion of a link from its parent's, with r the
/// parent-origin → origin vector and z the joint axis (base frame).
fn motion_step(
    prev: &LinkMotion,
    r: &Vector3<f64>,
    z: &Vector3<f64>,
    dq: f64,
    ddq: f64,
) -> LinkMotion {
    LinkMotion {
        w: prev.w + z * dq,
        dw: prev.dw + z * ddq + prev.w.cross(z) * dq,
        a: prev.a + prev.dw.cross(r) + prev.w.cross(&prev.w.cross(r)),
    }
}

/// E_k x for the symmetric basis E_k of the inertia entries (xx, xy, xz, yy, yz, zz).
fn sym_apply(k: usize, x: &Vector3<f64>) -> Vector3<f64> {
    match k {
        0 => Vector3::new(x[0], 0.0, 0.0),
        1 => Vector3::new(x[1], x[0], 0.0),
        2 => Vector3::new(x[2], 0.0, x[0]),
        3 => Vector3::new(0.0, x[1], 0.0),
        4 => Vector3::new(0.0, x[2], x[1]),
        _ => Vector3::new(0.0, 0.0, x[2]),
    }
}

impl RobotModel {
    /// θ_d of the model's own inertials, 10 per moving link.
    pub fn inertial_parameters(&self) -> DVector<f64> {
        DVector::from_iterator(
            PARAMS_PER_LINK * self.dof(),
            self.links[1..]
                .iter()
                .flat_map(|l| inertial_parameters_of(&l.inertial)),
        )
    }

    fn chain_state(&self, q: &[f64]) -> Result<ChainState, RobotModelError> {
        let poses: Vec<Isometry3<f64>> = self.link_poses(q)?;
        let moving = &poses[1..];
        Ok(ChainState {
            rot: moving
                .iter()
                .map(|t| *t.rotation.to_rotation_matrix().matrix())
                .collect(),
            origin: moving.iter().map(|t| t.translation.vector).collect(),
            axis: moving
                .iter()
                .zip(&self.joints)
                .map(|(t, j)| t.rotation * j.axis.into_inner())
                .collect(),
        })
    }

    /// Forward recursion of ω, ω̇ and the origin acceleration; gravity enters as a base
    /// acceleration −g.
    fn motion(&self, s: &ChainState, dq: &[f64], ddq: &[f64], gravity: bool) -> Vec<LinkMotion> {
        let mut out = Vec::with_capacity(self.dof());
        let mut prev = self.base_motion(gravity);
        let mut prev_origin = Vector3::zeros();
        for i in 0..self.dof() {
            prev = motion_step(
                &prev,
                &(s.origin[i] - prev_origin),
                &s.axis[i],
                dq[i],
                ddq[i],
            );
            out.push(prev);
            prev_origin = s.origin[i];
        }
        out
    }

    fn base_motion(&self, gravity: bool) -> LinkMotion {
        LinkMotion {
            a: if gravity {
                -self.gravity
            } else {
                Vector3::zeros()
            },
            ..Default::default()
        }
    }

    /// Joint torques from per-link wrenches by the backward recursion.
    fn project_wrenches(
        &self,
        s: &ChainState,
        f: &[Vector3<f64>],
        n: &[Vector3<f64>],
    ) -> DVector<f64> {
        let dof = self.dof();
        let mut tau = DVector::zeros(dof);
        let mut force = Vector3::zeros();
        let mut moment = Vector3::zeros();
        for i in (0..dof).rev() {
            let lever = if i + 1 < dof {
                s.origin[i + 1] - s.origin[i]
            } else {
                Vector3::zeros()
            };
            moment = n[i] + moment + lever.cross(&force);
            force += f[i];
            tau[i] = s.axis[i].dot(&moment);
        }
        tau
    }

    fn rnea_with(
        &self,
        s: &ChainState,
        theta: &DVector<f64>,
        dq: &[f64],
        ddq: &[f64],
        gravity: bool,
    ) -> DVector<f64> {
        let motion = self.motion(s, dq, ddq, gravity);
        let mut f = Vec::with_capacity(self.dof());
        let mut n = Vec::with_capacity(self.dof());
        for (i, m) in motion.iter().enumerate() {
            let th = theta.fixed_rows::<PARAMS_PER_LINK>(PARAMS_PER_LINK * i);
            // W(m) θ evaluated directly (what wrench_regressor's columns add up to): the first
            // moment h = m·c and the inertia about the origin, in the link frame.
            let rot = &s.rot[i];
            let h = rot * Vector3::new(th[1], th[2], th[3]);
            let inertia = Matrix3::new(
                th[4], th[5], th[6], th[5], th[7], th[8], th[6], th[8], th[9],
            );
            let (wl, dwl) = (rot.transpose() * m.w, rot.transpose() * m.dw);
            f.push(m.a * th[0] + m.dw.cross(&h) + m.w.cross(&m.w.cross(&h)));
            n.push(h.cross(&m.a) + rot * (inertia * dwl + wl.cross(&(inertia * wl))));
        }
        self.project_wrenches(s, &f, &n)
    }

    fn check_theta(&self, theta: &DVector<f64>) -> Result<(), RobotModelError> {
        if theta.len() == PARAMS_PER_LINK * self.dof() {
            Ok(())
        } else {
            Err(RobotModelError::DofMismatch {
                what: "theta_d",
                expected: PARAMS_PER_LINK * self.dof(),
                got: theta.len(),
            })
        }
    }

    /// Inverse dynamics τ = H(q)q̈ + C(q, q̇)q̇ + g(q) by recursive Newton-Euler, for parameters θ.
    pub fn inverse_dynamics(
        &self,
        q: &[f64],
        dq: &[f64],
        ddq: &[f64],
        theta: &DVector<f64>,
    ) -> Result<DVector<f64>, RobotModelError> {
        self.check_len("dq", dq.len())?;
        self.check_len("ddq", ddq.len())?;
        self.check_theta(theta)?;
        let s = self.chain_state(q)?;
        Ok(self.rnea_with(&s, theta, dq, ddq, true))
    }

    /// Gravity torques g(q).
    pub fn gravity_torques(
        &self,
        q: &[f64],
        theta: &DVector<f64>,
    ) -> Result<DVector<f64>, RobotModelError> {
        let z = vec![0.0; self.dof()];
        self.inverse_dynamics(q, &z, &z, theta)
    }

    /// Mass matrix H(q) (columns: RNEA with unit accelerations, no velocity, no gravity).
    pub fn mass_matrix(
        &self,
        q: &[f64],
        theta: &DVector<f64>,
    ) -> Result<DMatrix<f64>, RobotModelError> {
        self.check_theta(theta)?;
        let s = self.chain_state(q)?;
        let n = self.dof();
        let zero = vec![0.0; n];
        let mut h = DMatrix::zeros(n, n);
        let mut e = vec![0.0; n];
        for j in 0..n {
            e[j] = 1.0;
            h.set_column(j, &self.rnea_with(&s, theta, &zero, &e, false));
            e[j] = 0.0;
        }
        // Symmetric by construction up to rounding; make it exactly so for the Cholesky solve.
        Ok((&h + h.transpose()) * 0.5)
    }

    /// H(q) v by one Newton-Euler pass (v as the acceleration, no velocity, no gravity): the
    /// kinetic energy ½ q̇ᵀH q̇ without forming H.
    pub fn mass_matrix_times(
        &self,
        q: &[f64],
        v: &[f64],
        theta: &DVector<f64>,
    ) -> Result<DVector<f64>, RobotModelError> {
        self.check_len("v", v.len())?;
        self.check_theta(theta)?;
        let s = self.chain_state(q)?;
        let zero = vec![0.0; self.dof()];
        Ok(self.rnea_with(&s, theta, &zero, v, false))
    }

    /// Velocity-product torques c(q, v) = C(q, v)v.
    fn velocity_product(&self, s: &ChainState, theta: &DVector<f64>, v: &[f64]) -> DVector<f64> {
        let zero = vec![0.0; self.dof()];
        self.rnea_with(s, theta, v, &zero, false)
    }

    /// The Christoffel Coriolis matrix C(q, q̇) ("½Ḣ + C" of (29)), so that Ḣ − 2C is skew.
    pub fn coriolis_matrix(
        &self,
        q: &[f64],
        dq: &[f64],
        theta: &DVector<f64>,
    ) -> Result<DMatrix<f64>, RobotModelError> {
        self.check_len("dq", dq.len())?;
        self.check_theta(theta)?;
        let s = self.chain_state(q)?;
        let n = self.dof();
        let mut c = DMatrix::zeros(n, n);
        for j in 0..n {
            let mut plus = dq.to_vec();
            let mut minus = dq.to_vec();
            plus[j] += 1.0;
            minus[j] -= 1.0;
            let col = (self.velocity_product(&s, theta, &plus)
                - self.velocity_product(&s, theta, &minus))
                * 0.25;
            c.set_column(j, &col);
        }
        Ok(c)
    }

    /// Forward dynamics q̈ = H⁻¹(τ − C q̇ − g); `None` if H is not positive definite.
    pub fn forward_dynamics(
        &self,
        q: &[f64],
        dq: &[f64],
        tau: &[f64],
        theta: &DVector<f64>,
    ) -> Result<Option<DVector<f64>>, RobotModelError> {
        self.check_len("tau", tau.len())?;
        let h = self.mass_matrix(q, theta)?;
        let z = vec![0.0; self.dof()];
        let bias = self.inverse_dynamics(q, dq, &z, theta)?;
        let rhs = DVector::from_column_slice(tau) - bias;
        Ok(h.cholesky().map(|c| c.solve(&rhs)))
    }

    /// Per-link Slotine-Li wrench regressors W_l (6 × 10, base frame) with
    /// W_l θ_l = the link's share of H q̈_r + C(q, q̇) q̇_r + g, and the chain's kinematics.
    ///
    /// W is linear in a link's origin acceleration a and angular acceleration ω̇ and quadratic in
    /// its angular velocity ω, so the polarisation C(q, q̇)q̇_r = [c(q̇ + q̇_r) − c(q̇ − q̇_r)]/4 of the
    /// module doc needs one W per link: the linear parts add, and the quadratic part of the two
    /// passes is the symmetrised bilinear form in u = ω(q̇), v = ω(q̇_r).
    fn slotine_li_wrenches(
        &self,
        q: &[f64],
        dq: &[f64],
        dq_r: &[f64],
        ddq_r: &[f64],
        gravity: bool,
    ) -> Result<(ChainState, Vec<Wrench6x10>), RobotModelError> {
        self.check_len("dq", dq.len())?;
        self.check_len("dq_r", dq_r.len())?;
        self.check_len("ddq_r", ddq_r.len())?;
        let n = self.dof();
        let s = self.chain_state(q)?;
        // The three passes (q̈_r with gravity: H q̈_r and g share one pass, being linear in the
        // accelerations; q̇ ± q̇_r) side by side, one link at a time.
        let mut acc = self.base_motion(gravity);
        let mut plus = self.base_motion(false);
        let mut minus = plus;
        let mut prev_origin = Vector3::zeros();
        let mut w = Vec::with_capacity(n);
        for l in 0..n {
            let (r, z) = (s.origin[l] - prev_origin, s.axis[l]);
            acc = motion_step(&acc, &r, &z, 0.0, ddq_r[l]);
            plus = motion_step(&plus, &r, &z, dq[l] + dq_r[l], 0.0);
            minus = motion_step(&minus, &r, &z, dq[l] - dq_r[l], 0.0);
            prev_origin = s.origin[l];
            let a = acc.a + (plus.a - minus.a) * 0.25;
            let dw = acc.dw + (plus.dw - minus.dw) * 0.25;
            let u = (plus.w + minus.w) * 0.5;
            let v = (plus.w - minus.w) * 0.5;
            w.push(Self::wrench_regressor_bilinear(&s.rot[l], &a, &dw, &u, &v));
        }
        Ok((s, w))
    }

    /// Newton-Euler wrench (force; moment about the link origin, base frame) of a link as a
    /// linear map of its 10 parameters (rows 0-2 force, 3-5 moment), with the ω-quadratic terms
    /// as the symmetrised bilinear form ½[B(u, v) + B(v, u)] (the plain wrench for u = v = ω).
    fn wrench_regressor_bilinear(
        rot: &Matrix3<f64>,
        a: &Vector3<f64>,
        dw: &Vector3<f64>,
        u: &Vector3<f64>,
        v: &Vector3<f64>,
    ) -> Wrench6x10 {
        let mut w = Wrench6x10::zeros();
        w.fixed_view_mut::<3, 1>(0, 0).copy_from(a);
        for k in 0..3 {
            let rk = rot.column(k).into_owned();
            let f = dw.cross(&rk) + (u.cross(&v.cross(&rk)) + v.cross(&u.cross(&rk))) * 0.5;
            let n = rk.cross(a);
            w.fixed_view_mut::<3, 1>(0, 1 + k).copy_from(&f);
            w.fixed_view_mut::<3, 1>(3, 1 + k).copy_from(&n);
        }
        let rt = rot.transpose();
        let (ul, vl, dwl) = (rt * u, rt * v, rt * dw);
        // Columns 4..10 in the link frame, rotated to the base frame in one product.
        let mut local = SMatrix::<f64, 3, 6>::zeros();
        for k in 0..6 {
            let n = sym_apply(k, &dwl)
                + (ul.cross(&sym_apply(k, &vl)) + vl.cross(&sym_apply(k, &ul))) * 0.5;
            local.set_column(k, &n);
        }
        w.fixed_view_mut::<3, 6>(3, 4).copy_from(&(rot * local));
        w
    }

    /// The Slotine-Li regressor Y_d(q, q̇, q̇_r, q̈_r) of (30)/(37), n × 10n, with
    /// Y_d θ = H q̈_r + C(q, q̇) q̇_r + g for every θ. The controllers use
    /// [`Self::slotine_li_products`], which gives Y_d θ̂ and Y_dᵀ s without forming it.
    pub fn dynamics_regressor(
        &self,
        q: &[f64],
        dq: &[f64],
        dq_r: &[f64],
        ddq_r: &[f64],
    ) -> Result<DMatrix<f64>, RobotModelError> {
        let n = self.dof();
        let (s, w) = self.slotine_li_wrenches(q, dq, dq_r, ddq_r, true)?;
        let mut y = DMatrix::zeros(n, PARAMS_PER_LINK * n);
        for (l, w) in w.iter().enumerate() {
            let wf = w.fixed_rows::<3>(0);
            let wn = w.fixed_rows::<3>(3);
            for k in 0..=l {
                let lever = s.origin[l] - s.origin[k];
                let z = s.axis[k];
                // τ_k gets z·(n + lever × f) = z·n − (lever × z)·f from link l's wrench.
                let zl = lever.cross(&z);
                for c in 0..PARAMS_PER_LINK {
                    y[(k, PARAMS_PER_LINK * l + c)] = z.dot(&wn.column(c)) - zl.dot(&wf.column(c));
                }
            }
        }
        Ok(y)
    }

    /// Y_d θ (the dynamics term of (36)) and Y_dᵀ s (the adaptive law (44)) of the Slotine-Li
    /// regressor, in O(n) without forming the n × 10n matrix: Y_d θ by projecting the links'
    /// wrenches W_l θ_l onto the joints (the backward Newton-Euler pass), and Y_dᵀ s link by link
    /// as W_lᵀ [v_l; ω_l], with (v_l, ω_l) the velocity of link l's origin when the joints move
    /// at s (sᵀ Y_d θ is the power of the wrenches at that velocity).
    pub fn slotine_li_products(
        &self,
        q: &[f64],
        dq: &[f64],
        dq_r: &[f64],
        ddq_r: &[f64],
        theta: &DVector<f64>,
        s_vec: &[f64],
    ) -> Result<(DVector<f64>, DVector<f64>), RobotModelError> {
        self.slotine_li_products_with(q, (dq, dq_r, ddq_r), theta, s_vec, true)
    }

    /// [`Self::slotine_li_products`] with the gravity term g in Y_d (`gravity`) or without it
    /// (Y_d θ = H q̈_r + C(q, q̇) q̇_r: for a controller whose arm's base compensates gravity).
    pub fn slotine_li_products_with(
        &self,
        q: &[f64],
        (dq, dq_r, ddq_r): (&[f64], &[f64], &[f64]),
        theta: &DVector<f64>,
        s_vec: &[f64],
        gravity: bool,
    ) -> Result<(DVector<f64>, DVector<f64>), RobotModelError> {
        self.check_theta(theta)?;
        self.check_len("s", s_vec.len())?;
        let n = self.dof();
        let (s, w) = self.slotine_li_wrenches(q, dq, dq_r, ddq_r, gravity)?;
        let mut f = Vec::with_capacity(n);
        let mut m = Vec::with_capacity(n);
        let mut grad = DVector::zeros(PARAMS_PER_LINK * n);
        let mut omega = Vector3::zeros();
        let mut vel = Vector3::zeros();
        for (l, w) in w.iter().enumerate() {
            let th = theta.fixed_rows::<PARAMS_PER_LINK>(PARAMS_PER_LINK * l);
            let wrench = w * th;
            f.push(wrench.fixed_rows::<3>(0).into_owned());
            m.push(wrench.fixed_rows::<3>(3).into_owned());
            if l > 0 {
                vel += omega.cross(&(s.origin[l] - s.origin[l - 1]));
            }
            omega += s.axis[l] * s_vec[l];
            let g =
                w.fixed_rows::<3>(0).transpose() * vel + w.fixed_rows::<3>(3).transpose() * omega;
            grad.fixed_rows_mut::<PARAMS_PER_LINK>(PARAMS_PER_LINK * l)
                .copy_from(&g);
        }
        Ok((self.project_wrenches(&s, &f, &m), grad))
    }
}
