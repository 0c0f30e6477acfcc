//! The unified kinematic regressors of the paper (Properties 1-3, (26)-(28), (40)-(43)).
//!
//! The unified model (20), Table 1: z [y; 1] = M̄ T(q) [x; 1] with M̄ = Ω[R_c | P_c] (3 × 4),
//! written M̄ = [M | m̄₄], so z [y; 1] = M (R(q) x + P(q)) + m̄₄. T(q) = (R, P) is the robot's
//! forward kinematics (eye-to-hand: tool → base; eye-in-hand: base → tool), known to the
//! controller; M, m̄₄ and x are not.
//!
//! Per feature the unknowns enter linearly through
//! - θ_k ∈ R³⁶ (p1 = 36): the 9 entries m_ra of M (index 3r + a) and their 27 products m_ra x_b
//!   (index 9 + 9r + 3a + b), so that m_rᵀ(A x + b) = φ_r(A, b) θ_k for any 3 × 3 A and 3-vector b;
//! - θ_z ∈ R¹³ (p2 = 13): m_3a x_b (index 3a + b), m_3a (index 9 + a) and m̄₃₄ (index 12), so that
//!   z = Y_z(q) θ_z (28) with Y_z(q) = [vec R, P, 1].
//!
//! With A(η) = Σ_j η_j ∂R/∂q_j and b(η) = Σ_j η_j ∂P/∂q_j (the bracket of (23) times η):
//! D η = Y_k1 θ_k (26) with Y_k1 = [φ₁ − u φ₃; φ₂ − v φ₃]; dᵀη = Y_k2 θ_k (27) with Y_k2 = φ₃.

use nalgebra::{DMatrix, DVector, Matrix3, Matrix3x4, RowSVector, SMatrix, SVector, Vector3};
use vs_robot::PoseDerivatives;

/// Kinematic parameters per feature (p1 of Property 1).
pub const P1: usize = 36;
/// Depth parameters per feature (p2 of Property 3).
pub const P2: usize = 13;

/// θ_k of one feature (Property 1) from M̄ and the feature position x (in the frame T(q) acts on).
pub fn kinematic_parameters(m_bar: &Matrix3x4<f64>, x: &Vector3<f64>) -> SVector<f64, P1> {
    let mut th = SVector::<f64, P1>::zeros();
    for r in 0..3 {
        for a in 0..3 {
            th[3 * r + a] = m_bar[(r, a)];
            for b in 0..3 {
                th[9 + 9 * r + 3 * a + b] = m_bar[(r, a)] * x[b];
            }
        }
    }
    th
}

/// θ_z of one feature (Property 3).
pub fn depth_parameters(m_bar: &Matrix3x4<f64>, x: &Vector3<f64>) -> SVector<f64, P2> {
    let mut th = SVector::<f64, P2>::zeros();
    for a in 0..3 {
        for b in 0..3 {
            th[3 * a + b] = m_bar[(2, a)] * x[b];
        }
        th[9 + a] = m_bar[(2, a)];
    }
    th[12] = m_bar[(2, 3)];
    th
}

/// A(η) = Σ η_j ∂R/∂q_j and b(η) = Σ η_j ∂P/∂q_j.
pub fn directional(t: &PoseDerivatives, eta: &[f64]) -> (Matrix3<f64>, Vector3<f64>) {
    let mut a = Matrix3::zeros();
    let mut b = Vector3::zeros();
    for (j, &e) in eta.iter().enumerate() {
        a += t.dr[j] * e;
        b += t.dp[j] * e;
    }
    (a, b)
}

/// φ_r(A, b) with φ_r θ_k = m_rᵀ(A x + b).
fn phi(r: usize, a: &Matrix3<f64>, b: &Vector3<f64>) -> RowSVector<f64, P1> {
    let mut row = RowSVector::<f64, P1>::zeros();
    for i in 0..3 {
        row[3 * r + i] = b[i];
        for k in 0..3 {
            row[9 + 9 * r + 3 * i + k] = a[(i, k)];
        }
    }
    row
}

/// Y_k1(y, q, η) of (26): D η = Y_k1 θ_k, at pixel (u, v).
pub fn y_k1(pixel: [f64; 2], a: &Matrix3<f64>, b: &Vector3<f64>) -> SMatrix<f64, 2, P1> {
    let p3 = phi(2, a, b);
    let mut y = SMatrix::<f64, 2, P1>::zeros();
    y.set_row(0, &(phi(0, a, b) - p3 * pixel[0]));
    y.set_row(1, &(phi(1, a, b) - p3 * pixel[1]));
    y
}

/// Y_k2(q, η) of (27): dᵀη = Y_k2 θ_k.
pub fn y_k2(a: &Matrix3<f64>, b: &Vector3<f64>) -> RowSVector<f64, P1> {
    phi(2, a, b)
}

/// Y_k of (40): Q̂η = Y_k θ̂_k with Q = D + Δy dᵀ/(1 + α1) (32), at η = A, b's joint vector.
pub fn y_k(
    pixel: [f64; 2],
    error: [f64; 2],
    alpha1: f64,
    a: &Matrix3<f64>,
    b: &Vector3<f64>,
) -> SMatrix<f64, 2, P1> {
    let k2 = y_k2(a, b) / (1.0 + alpha1);
    let mut y = y_k1(pixel, a, b);
    for r in 0..2 {
        let row = y.row(r) + k2 * error[r];
        y.set_row(r, &row);
    }
    y
}

/// Y_kᵀ w (the direction of the kinematic law (45) for weights w = K_y sig(Δy)^α1), without
/// forming Y_k: φ_r(A, b) is non-zero only in block r, so Y_kᵀ w = Σ_r c_r φ_rᵀ with
/// c₁ = w₁, c₂ = w₂ and c₃ = −(w₁u + w₂v) + (w₁Δu + w₂Δv)/(1 + α1).
pub fn y_k_transpose_times(
    pixel: [f64; 2],
    error: [f64; 2],
    alpha1: f64,
    a: &Matrix3<f64>,
    b: &Vector3<f64>,
    w: [f64; 2],
) -> SVector<f64, P1> {
    let c = [
        w[0],
        w[1],
        -(w[0] * pixel[0] + w[1] * pixel[1]) + (w[0] * error[0] + w[1] * error[1]) / (1.0 + alpha1),
    ];
    let mut g = SVector::<f64, P1>::zeros();
    for (r, &cr) in c.iter().enumerate() {
        for i in 0..3 {
            g[3 * r + i] = cr * b[i];
            for k in 0..3 {
                g[9 + 9 * r + 3 * i + k] = cr * a[(i, k)];
            }
        }
    }
    g
}

/// Y_zᵀ w of (42) for the law (46): (w₁ẏ_r1 + w₂ẏ_r2) [vec R, P, 1]ᵀ.
pub fn y_z_transpose_times(
    dy_r: [f64; 2],
    r: &Matrix3<f64>,
    p: &Vector3<f64>,
    w: [f64; 2],
) -> SVector<f64, P2> {
    depth_row(r, p).transpose() * (w[0] * dy_r[0] + w[1] * dy_r[1])
}

/// Y_z(q) of (28): z = Y_z θ_z, the row [vec R, P, 1].
pub fn depth_row(r: &Matrix3<f64>, p: &Vector3<f64>) -> RowSVector<f64, P2> {
    let mut row = RowSVector::<f64, P2>::zeros();
    for a in 0..3 {
        for b in 0..3 {
            row[3 * a + b] = r[(a, b)];
        }
        row[9 + a] = p[a];
    }
    row[12] = 1.0;
    row
}

/// Y_z of (42): ẑ ẏ_r = Y_z θ̂_z, i.e. ẏ_r ⊗ [vec R, P, 1] (2 × 13).
pub fn y_z(dy_r: [f64; 2], r: &Matrix3<f64>, p: &Vector3<f64>) -> SMatrix<f64, 2, P2> {
    let row = depth_row(r, p);
    let mut y = SMatrix::<f64, 2, P2>::zeros();
    y.set_row(0, &(row * dy_r[0]));
    y.set_row(1, &(row * dy_r[1]));
    y
}

/// φ_r(A, b) θ_k = m_rᵀ(A x + b) without forming φ_r (12 products).
fn phi_theta(r: usize, a: &Matrix3<f64>, b: &Vector3<f64>, theta_k: &SVector<f64, P1>) -> f64 {
    let mut acc = 0.0;
    for i in 0..3 {
        acc += b[i] * theta_k[3 * r + i];
        for k in 0..3 {
            acc += a[(i, k)] * theta_k[9 + 9 * r + 3 * i + k];
        }
    }
    acc
}

/// The pixel-free parts of one feature's image Jacobian, per joint j: [m₁ᵀ, m₂ᵀ, m₃ᵀ] applied to
/// (∂R/∂q_j x + ∂P/∂q_j). D(y) = [p₁ − u p₃; p₂ − v p₃] (26) is affine in the pixel y and
/// dᵀ = p₃ (27) does not depend on it, so one evaluation serves every pixel.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct JacobianParts {
    /// Per joint, [φ₁θ_k, φ₂θ_k, φ₃θ_k].
    pub per_joint: Vec<[f64; 3]>,
}

impl JacobianParts {
    /// The parts for pose derivatives `t` and kinematic parameters `theta_k`.
    pub fn new(t: &PoseDerivatives, theta_k: &SVector<f64, P1>) -> Self {
        let mut parts = Self {
            per_joint: Vec::with_capacity(t.dr.len()),
        };
        parts.recompute(t, theta_k);
        parts
    }

    /// [`Self::new`] into this value's buffer (no allocation once it has the capacity).
    pub fn recompute(&mut self, t: &PoseDerivatives, theta_k: &SVector<f64, P1>) {
        self.per_joint.clear();
        self.per_joint.extend(
            t.dr.iter()
                .zip(&t.dp)
                .map(|(a, b)| std::array::from_fn(|r| phi_theta(r, a, b, theta_k))),
        );
    }

    /// D (2 × n, (23)/(26)) at `pixel`.
    pub fn d_at(&self, pixel: [f64; 2]) -> DMatrix<f64> {
        DMatrix::from_fn(2, self.per_joint.len(), |r, j| {
            let p = &self.per_joint[j];
            p[r] - pixel[r] * p[2]
        })
    }

    /// dᵀ (n, (25)/(27)).
    pub fn d_vec(&self) -> DVector<f64> {
        DVector::from_iterator(self.per_joint.len(), self.per_joint.iter().map(|p| p[2]))
    }
}

/// The image Jacobian blocks of one feature from θ_k: D (2 × n, (23)) and dᵀ (1 × n, (25)), one
/// column per joint (η = e_j).
pub fn jacobians(
    t: &PoseDerivatives,
    pixel: [f64; 2],
    theta_k: &SVector<f64, P1>,
) -> (DMatrix<f64>, DVector<f64>) {
    let parts = JacobianParts::new(t, theta_k);
    (parts.d_at(pixel), parts.d_vec())
}

/// The image Jacobian ∂y/∂q = D(y)/z of (22) for several features, stacked (2 rows per feature,
/// one column per joint): feature i at `pixels[i]` with kinematic parameters `theta_k[i]` and
/// depth z_i = Y_z(q)θ_z,i (28). With θ_k in pixels (as [`kinematic_parameters`] gives them)
/// the result is in pixels per radian. With the true θ_k, θ_z (the testbed's truth) and the
/// true pixels it is the true Jacobian; with a controller's estimates, its belief.
pub fn image_jacobian(
    t: &PoseDerivatives,
    pixels: &[[f64; 2]],
    theta_k: &[SVector<f64, P1>],
    theta_z: &[SVector<f64, P2>],
) -> DMatrix<f64> {
    let n = t.dr.len();
    let row = depth_row(&t.r, &t.p);
    let mut j = DMatrix::zeros(2 * pixels.len(), n);
    for (i, ((px, tk), tz)) in pixels.iter().zip(theta_k).zip(theta_z).enumerate() {
        let z = (row * tz)[0];
        let d = JacobianParts::new(t, tk).d_at(*px);
        j.view_mut((2 * i, 0), (2, n)).copy_from(&(d / z));
    }
    j
}
