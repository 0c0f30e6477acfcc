//! The damped least-squares pseudo-inverse used for the tall stacked Q̂ (NOTES §2).

use nalgebra::allocator::Allocator;
use nalgebra::{DMatrix, DVector, DefaultAllocator, Dim, OMatrix, OVector};

/// A pseudo-inverse with its diagnostics.
#[derive(Clone, Debug)]
pub struct DampedPseudoInverse {
    /// The n × m inverse.
    pub inverse: DMatrix<f64>,
    /// Singular values of the input, largest first.
    pub singular_values: Vec<f64>,
    /// Damping μ² actually used (0 when the matrix is well conditioned).
    pub damping: f64,
}

/// Damped least-squares pseudo-inverse A⁺ = V diag(σ/(σ² + μ²)) Uᵀ (Maciejewski-Klein): μ² = 0
/// while the smallest singular value is above `sigma_threshold`, rising smoothly to `mu_max²` as it
/// falls to zero. For a wide full-rank A with μ = 0 this is (34), Aᵀ(AAᵀ)⁻¹; for the tall stacked
/// Q̂ it is the least-squares solution, (AᵀA)⁻¹Aᵀ.
pub fn damped_pseudo_inverse(
    a: &DMatrix<f64>,
    sigma_threshold: f64,
    mu_max: f64,
) -> Option<DampedPseudoInverse> {
    // nalgebra's plain `svd` iterates without a limit and was seen to hang on finite inputs
    // (eth_cam2 with α1 = 1, λ = 0.6 at t ≈ 0.36 s): bound the iterations, report failure.
    if a.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let svd = a.clone().try_svd(true, true, f64::EPSILON, 500)?;
    let u = svd.u.as_ref()?;
    let v_t = svd.v_t.as_ref()?;
    let mut sv: Vec<f64> = svd.singular_values.iter().copied().collect();
    if sv.iter().any(|s| !s.is_finite()) {
        return None;
    }
    let smin = sv.iter().copied().fold(f64::INFINITY, f64::min);
    let damping = damping_for(smin, sigma_threshold, mu_max);
    let k = sv.len();
    let mut inverse = DMatrix::zeros(a.ncols(), a.nrows());
    for i in 0..k {
        let s = sv[i];
        let w = if s * s + damping > 0.0 {
            s / (s * s + damping)
        } else {
            0.0
        };
        if w == 0.0 {
            continue;
        }
        inverse += w * v_t.row(i).transpose() * u.column(i).transpose();
    }
    sv.sort_by(|a, b| b.total_cmp(a));
    Some(DampedPseudoInverse {
        inverse,
        singular_values: sv,
        damping,
    })
}

/// A damped least-squares solution.
#[derive(Clone, Debug)]
pub struct DampedSolve {
    /// x = A⁺ b with A⁺ of [`damped_pseudo_inverse`].
    pub x: DVector<f64>,
    /// Damping μ² actually used.
    pub damping: f64,
    /// σ_min(A), when it was needed (below the threshold); `None` when σ_min ≥ threshold was
    /// established without computing it.
    pub sigma_min: Option<f64>,
}

/// x = A⁺ b with the damping schedule of [`damped_pseudo_inverse`], from the smaller Gram matrix
/// G (AᵀA for a tall A, AAᵀ for a wide one) instead of an SVD.
///
/// σ_min ≥ threshold ⟺ G − threshold²·I is positive definite, so the common undamped case costs
/// two small Cholesky factorisations; only below the threshold is G decomposed (symmetric eigen)
/// for σ_min and the damped solve V diag(1/(σ² + μ²)) Vᵀ Aᵀ b (= V diag(σ/(σ² + μ²)) Uᵀ b).
/// Squaring σ costs accuracy only far below the threshold (σ_min/σ_max ≲ 1e-7), where μ > 0
/// dominates; directions with σ² below k·ε·σ_max² count as null when μ = 0.
pub fn damped_least_squares(
    a: &DMatrix<f64>,
    b: &DVector<f64>,
    sigma_threshold: f64,
    mu_max: f64,
) -> Option<DampedSolve> {
    if a.nrows() != b.len() || a.iter().chain(b.iter()).any(|v| !v.is_finite()) {
        return None;
    }
    let tall = a.nrows() >= a.ncols();
    if tall && a.ncols() == 6 {
        // The 6-joint arm's Gram matrix on the stack: the same algorithm, fixed-size.
        let (gram, rhs) = gram_6(a, b);
        if let Some(x) = undamped(&gram, &rhs, sigma_threshold) {
            return Some(DampedSolve::undamped(dvector(&x)));
        }
        let eig = nalgebra::SymmetricEigen::try_new(gram, f64::EPSILON, 500)?;
        let (x, smin, damping) = solve_in_eigenbasis(&eig, &rhs, sigma_threshold, mu_max)?;
        return Some(DampedSolve::damped(dvector(&x), damping, smin));
    }
    let gram = if tall { a.tr_mul(a) } else { a * a.transpose() };
    let rhs = if tall { a.tr_mul(b) } else { b.clone() };
    let back = |y: DVector<f64>| if tall { y } else { a.tr_mul(&y) };
    if let Some(x) = undamped(&gram, &rhs, sigma_threshold).map(back)
        && x.iter().all(|v| v.is_finite())
    {
        return Some(DampedSolve::undamped(x));
    }
    let eig = symmetric_eigen(gram)?;
    let (x, smin, damping) = solve_in_eigenbasis(&eig, &rhs, sigma_threshold, mu_max)?;
    Some(DampedSolve::damped(back(x), damping, smin))
}

/// The undamped solve G⁻¹ rhs when σ_min ≥ threshold, i.e. when G − threshold²·I is positive
/// definite (two Cholesky factorisations); `None` otherwise or when the solution is not finite.
fn undamped<D: Dim>(
    gram: &OMatrix<f64, D, D>,
    rhs: &OVector<f64, D>,
    sigma_threshold: f64,
) -> Option<OVector<f64, D>>
where
    DefaultAllocator: Allocator<D, D> + Allocator<D>,
{
    let mut shifted = gram.clone();
    for i in 0..gram.nrows() {
        shifted[(i, i)] -= sigma_threshold * sigma_threshold;
    }
    shifted.cholesky()?;
    let x = gram.clone().cholesky()?.solve(rhs);
    x.iter().all(|v| v.is_finite()).then_some(x)
}

/// The damped solve in the eigenbasis G = V diag(λ) Vᵀ: x = V diag(1/(λ + μ²)) Vᵀ rhs with μ² of
/// the schedule ([`damp_in_eigenbasis`]); returns (x, σ_min, μ²).
fn solve_in_eigenbasis<D: Dim>(
    eig: &nalgebra::SymmetricEigen<f64, D>,
    rhs: &OVector<f64, D>,
    sigma_threshold: f64,
    mu_max: f64,
) -> Option<(OVector<f64, D>, f64, f64)>
where
    DefaultAllocator: Allocator<D, D> + Allocator<D>,
{
    let mut c = eig.eigenvectors.tr_mul(rhs);
    let (smin, damping) = damp_in_eigenbasis(
        eig.eigenvalues.as_slice(),
        c.as_mut_slice(),
        sigma_threshold,
        mu_max,
    )?;
    Some((&eig.eigenvectors * c, smin, damping))
}

/// A fixed-size vector as a `DVector`.
fn dvector<D: Dim>(x: &OVector<f64, D>) -> DVector<f64>
where
    DefaultAllocator: Allocator<D>,
{
    DVector::from_column_slice(x.as_slice())
}

impl DampedSolve {
    /// An undamped solution (σ_min ≥ threshold, not computed).
    fn undamped(x: DVector<f64>) -> Self {
        Self {
            x,
            damping: 0.0,
            sigma_min: None,
        }
    }

    /// A solution damped by μ² = `damping` at σ_min = `sigma_min`.
    fn damped(x: DVector<f64>, damping: f64, sigma_min: f64) -> Self {
        Self {
            x,
            damping,
            sigma_min: Some(sigma_min),
        }
    }
}

/// The eigen-path weights shared by the solvers: σ_min from the eigenvalues λ of G, μ² of the
/// schedule, and c ← c / (λ + μ²) for c = Vᵀ rhs (0 on null directions: λ + μ² below
/// k·ε·λ_max). `None` if σ_min is not finite.
fn damp_in_eigenbasis(
    eigenvalues: &[f64],
    c: &mut [f64],
    sigma_threshold: f64,
    mu_max: f64,
) -> Option<(f64, f64)> {
    let lambda_max = eigenvalues.iter().copied().fold(0.0_f64, f64::max);
    let smin = eigenvalues
        .iter()
        .map(|l| l.max(0.0).sqrt())
        .fold(f64::INFINITY, f64::min);
    if !smin.is_finite() {
        return None;
    }
    let damping = damping_for(smin, sigma_threshold, mu_max);
    let null = eigenvalues.len() as f64 * f64::EPSILON * lambda_max;
    for (ci, &l) in c.iter_mut().zip(eigenvalues) {
        let den = l.max(0.0) + damping;
        *ci = if den > null && den > 0.0 {
            *ci / den
        } else {
            0.0
        };
    }
    Some((smin, damping))
}

/// Singular values of A, largest first, from the eigenvalues of its smaller Gram matrix (for
/// diagnostics: accurate to ε·σ_max²/σ).
pub fn singular_values_via_gram(a: &DMatrix<f64>) -> Option<Vec<f64>> {
    if a.is_empty() || a.iter().any(|v| !v.is_finite()) {
        return None;
    }
    let gram = if a.nrows() >= a.ncols() {
        a.tr_mul(a)
    } else {
        a * a.transpose()
    };
    let eig = symmetric_eigen(gram)?;
    let mut sv: Vec<f64> = eig.eigenvalues.iter().map(|l| l.max(0.0).sqrt()).collect();
    sv.sort_by(|a, b| b.total_cmp(a));
    Some(sv)
}

/// Symmetric eigen decomposition with bounded iterations (nalgebra's unbounded variants can
/// hang), on the stack for the 6 × 6 Gram matrix of a 6-joint arm.
fn symmetric_eigen(gram: DMatrix<f64>) -> Option<nalgebra::SymmetricEigen<f64, nalgebra::Dyn>> {
    if gram.nrows() == 6 {
        let fixed = nalgebra::Matrix6::from_iterator(gram.iter().copied());
        let e = nalgebra::SymmetricEigen::try_new(fixed, f64::EPSILON, 500)?;
        Some(nalgebra::SymmetricEigen {
            eigenvectors: DMatrix::from_iterator(6, 6, e.eigenvectors.iter().copied()),
            eigenvalues: DVector::from_iterator(6, e.eigenvalues.iter().copied()),
        })
    } else {
        nalgebra::SymmetricEigen::try_new(gram, f64::EPSILON, 500)
    }
}

/// μ² of the schedule of [`damped_pseudo_inverse`].
fn damping_for(smin: f64, sigma_threshold: f64, mu_max: f64) -> f64 {
    if smin >= sigma_threshold {
        0.0
    } else {
        (1.0 - (smin / sigma_threshold).powi(2)) * mu_max * mu_max
    }
}

/// [`damped_least_squares`] with memory, for a control loop where G = AᵀA changes little
/// between updates. The damping needs only λ_min(G): it comes from two steps of inverse iteration
/// (Cholesky of G) started from the last update's eigenvector of λ_min, accepted when the
/// eigen-residual ‖Gv − λv‖ is below 1e-9·‖G‖ (then |λ − λ_min| ≤ ‖r‖²/gap, rounding level), and
/// the damped solve is a Cholesky of G + μ²I. Every 64th damped update, and whenever the
/// iteration is not accepted, the full decomposition runs instead: a cyclic Jacobi iteration from
/// the last eigenvectors (one or two sweeps), which also re-seeds the eigenvector.
#[derive(Clone, Debug, Default)]
pub struct DampedSolver {
    basis: Option<nalgebra::Matrix6<f64>>,
    min_vec: Option<nalgebra::Vector6<f64>>,
    since_full: u32,
}

/// Damped updates between full decompositions in [`DampedSolver`].
const FULL_EVERY: u32 = 64;

impl DampedSolver {
    /// x = A⁺ b as [`damped_least_squares`].
    pub fn solve(
        &mut self,
        a: &DMatrix<f64>,
        b: &DVector<f64>,
        sigma_threshold: f64,
        mu_max: f64,
    ) -> Option<DampedSolve> {
        use nalgebra::Matrix6;
        if !(a.nrows() >= a.ncols()
            && a.ncols() == 6
            && a.nrows() == b.len()
            && a.iter().chain(b.iter()).all(|v| v.is_finite()))
        {
            return damped_least_squares(a, b, sigma_threshold, mu_max);
        }
        let (gram, rhs) = gram_6(a, b);
        if let Some(x) = undamped(&gram, &rhs, sigma_threshold) {
            return Some(DampedSolve::undamped(dvector(&x)));
        }
        if self.since_full < FULL_EVERY
            && let Some(v0) = self.min_vec
            && let Some(ch) = gram.cholesky()
        {
            let mut v = v0;
            for _ in 0..2 {
                v = ch.solve(&v);
                v.unscale_mut(v.norm());
            }
            let gv = gram * v;
            let lambda = v.dot(&gv).max(0.0);
            let accepted =
                (gv - v * lambda).norm() <= 1e-9 * gram.norm() && v.iter().all(|x| x.is_finite());
            if accepted {
                let smin = lambda.sqrt();
                let damping = damping_for(smin, sigma_threshold, mu_max);
                if let Some(x) = (gram + Matrix6::identity() * damping)
                    .cholesky()
                    .map(|c| c.solve(&rhs))
                    .filter(|x| x.iter().all(|v| v.is_finite()))
                {
                    self.min_vec = Some(v);
                    self.since_full += 1;
                    return Some(DampedSolve::damped(dvector(&x), damping, smin));
                }
            }
        }
        let basis = self.basis.get_or_insert_with(Matrix6::identity);
        let eig = nalgebra::SymmetricEigen {
            eigenvalues: jacobi_eigen_6(&gram, basis)?,
            eigenvectors: *basis,
        };
        let (x, smin, damping) = solve_in_eigenbasis(&eig, &rhs, sigma_threshold, mu_max)?;
        // Re-seed the inverse iteration with the eigenvector of the smallest eigenvalue.
        let values = basis.transpose() * gram * *basis;
        let k = (0..6)
            .min_by(|&i, &j| values[(i, i)].total_cmp(&values[(j, j)]))
            .unwrap_or(0);
        self.min_vec = Some(basis.column(k).into_owned());
        self.since_full = 0;
        Some(DampedSolve::damped(dvector(&x), damping, smin))
    }
}

/// Eigen decomposition G = V diag(λ) Vᵀ of a symmetric 6 × 6 matrix by cyclic Jacobi rotations,
/// started from the orthonormalised `basis` (rotated in place to the new eigenvectors).
/// `None` if it does not converge in 50 sweeps.
fn jacobi_eigen_6(
    gram: &nalgebra::Matrix6<f64>,
    basis: &mut nalgebra::Matrix6<f64>,
) -> Option<nalgebra::Vector6<f64>> {
    // Modified Gram-Schmidt keeps the carried basis orthonormal to rounding.
    for j in 0..6 {
        for k in 0..j {
            let d = basis.column(k).dot(&basis.column(j));
            let ck = basis.column(k).into_owned();
            basis.column_mut(j).axpy(-d, &ck, 1.0);
        }
        let nrm = basis.column(j).norm();
        if nrm.is_nan() || nrm <= 1e-8 {
            *basis = nalgebra::Matrix6::identity();
            return jacobi_eigen_6(gram, basis);
        }
        basis.column_mut(j).unscale_mut(nrm);
    }
    let mut a = basis.transpose() * gram * *basis;
    let scale = a.norm();
    for _sweep in 0..50 {
        let mut off = 0.0;
        for p in 0..6 {
            for q in p + 1..6 {
                off += a[(p, q)] * a[(p, q)];
            }
        }
        if off <= (f64::EPSILON * scale).powi(2) {
            return Some(a.diagonal());
        }
        for p in 0..6 {
            for q in p + 1..6 {
                let apq = a[(p, q)];
                if apq.abs() <= f64::EPSILON * 1e-3 * scale {
                    continue;
                }
                // Numerical Recipes' rotation: a'_pq = 0.
                let theta = (a[(q, q)] - a[(p, p)]) / (2.0 * apq);
                let t = theta.signum() / (theta.abs() + (theta * theta + 1.0).sqrt());
                let c = 1.0 / (t * t + 1.0).sqrt();
                let s = t * c;
                for k in 0..6 {
                    let (akp, akq) = (a[(k, p)], a[(k, q)]);
                    a[(k, p)] = c * akp - s * akq;
                    a[(k, q)] = s * akp + c * akq;
                }
                for k in 0..6 {
                    let (apk, aqk) = (a[(p, k)], a[(q, k)]);
                    a[(p, k)] = c * apk - s * aqk;
                    a[(q, k)] = s * apk + c * aqk;
                }
                for k in 0..6 {
                    let (vkp, vkq) = (basis[(k, p)], basis[(k, q)]);
                    basis[(k, p)] = c * vkp - s * vkq;
                    basis[(k, q)] = s * vkp + c * vkq;
                }
            }
        }
    }
    None
}

/// G = AᵀA and Aᵀb for a tall A with 6 columns, on the stack.
fn gram_6(a: &DMatrix<f64>, b: &DVector<f64>) -> (nalgebra::Matrix6<f64>, nalgebra::Vector6<f64>) {
    (
        nalgebra::Matrix6::from_fn(|i, j| a.column(i).dot(&a.column(j))),
        nalgebra::Vector6::from_fn(|i, _| a.column(i).dot(b)),
    )
}

/// How far apart two image Jacobians point (e.g. a controller's estimate
/// [`crate::Controller::image_jacobian`] and the true one [`crate::regressor::image_jacobian`]).
#[derive(Clone, Debug, PartialEq)]
pub struct JacobianAngles {
    /// The angle between the matrices as vectors (Frobenius inner product),
    /// arccos(⟨A, B⟩ / (‖A‖‖B‖)) ∈ [0, π] (rad): 0 when B = cA with c > 0 (a scale error, e.g. of
    /// the depth or the focal length, costs nothing), π/2 when orthogonal, π for B = −A. It also
    /// sees a change of the joint mapping within the same column space (B = AR).
    pub matrix_angle: f64,
    /// The principal angles between the column spaces (the image velocities the joints can
    /// produce) of the two, ascending (rad), one per dimension of the smaller space (ranks by
    /// σ > 1e-10·σ_max). 0 for B = AR with any invertible R, including a sign flip.
    pub principal_angles: Vec<f64>,
    /// The largest principal angle (rad), 0 for equal column spaces of equal rank; π/2 when some
    /// direction of one space is orthogonal to the other, or when the ranks differ (the larger
    /// space has a direction the smaller lacks).
    pub largest_principal_angle: f64,
}

/// An orthonormal basis of the column space of `a` (columns of U with σ > 1e-10·σ_max).
fn column_basis(a: &DMatrix<f64>) -> Option<DMatrix<f64>> {
    let svd = a.clone().try_svd(true, false, f64::EPSILON, 500)?;
    let u = svd.u?;
    let smax = svd.singular_values.iter().copied().fold(0.0, f64::max);
    let cols: Vec<usize> = (0..svd.singular_values.len())
        .filter(|&i| smax > 0.0 && svd.singular_values[i] > 1e-10 * smax)
        .collect();
    Some(DMatrix::from_fn(a.nrows(), cols.len(), |r, c| {
        u[(r, cols[c])]
    }))
}

/// The angles between two matrices of the same shape ([`JacobianAngles`]); `None` if the shapes
/// differ, either is zero or not finite, or an SVD does not converge.
pub fn jacobian_angles(a: &DMatrix<f64>, b: &DMatrix<f64>) -> Option<JacobianAngles> {
    if a.shape() != b.shape() || a.iter().chain(b.iter()).any(|v| !v.is_finite()) {
        return None;
    }
    let (na, nb) = (a.norm(), b.norm());
    if na == 0.0 || nb == 0.0 {
        return None;
    }
    let cos = (a.dot(b) / (na * nb)).clamp(-1.0, 1.0);
    let qa = column_basis(a)?;
    let qb = column_basis(b)?;
    let k = qa.ncols().min(qb.ncols());
    let sv = (qa.transpose() * &qb)
        .try_svd(false, false, f64::EPSILON, 500)?
        .singular_values;
    let mut principal: Vec<f64> = sv
        .iter()
        .take(k)
        .map(|c| c.clamp(0.0, 1.0).acos())
        .collect();
    principal.sort_by(f64::total_cmp);
    let largest = if qa.ncols() != qb.ncols() {
        std::f64::consts::FRAC_PI_2
    } else {
        principal.last().copied().unwrap_or(0.0)
    };
    Some(JacobianAngles {
        matrix_angle: cos.acos(),
        principal_angles: principal,
        largest_principal_angle: largest,
    })
}

#[cfg(test)]
mod angle_tests {
    use super::*;
    use std::f64::consts::FRAC_PI_2;

    fn sample() -> DMatrix<f64> {
        DMatrix::from_fn(8, 6, |r, c| {
            (((r * 13 + c * 7 + r * c * r) as f64) * 0.37).sin()
        })
    }

    #[test]
    fn identical_matrices_are_at_zero_angle() {
        let a = sample();
        let g = jacobian_angles(&a, &a).unwrap();
        assert!(g.matrix_angle.abs() < 1e-7, "{g:?}");
        assert!(g.largest_principal_angle < 1e-6, "{g:?}");
        assert_eq!(g.principal_angles.len(), 6);
    }

    #[test]
    fn a_scaled_matrix_is_at_zero_angle() {
        let a = sample();
        let g = jacobian_angles(&a, &(&a * 3.7)).unwrap();
        assert!(g.matrix_angle.abs() < 1e-7, "{g:?}");
        assert!(g.largest_principal_angle < 1e-6, "{g:?}");
        // A negative scale reverses the vector, not the column space.
        let g = jacobian_angles(&a, &(&a * -2.0)).unwrap();
        assert!(
            (g.matrix_angle - std::f64::consts::PI).abs() < 1e-7,
            "{g:?}"
        );
        assert!(g.largest_principal_angle < 1e-6, "{g:?}");
    }

    #[test]
    fn orthogonal_matrices_are_at_a_right_angle() {
        let mut a = DMatrix::zeros(8, 2);
        let mut b = DMatrix::zeros(8, 2);
        a[(0, 0)] = 1.0;
        a[(1, 1)] = 2.0;
        b[(2, 0)] = 1.0;
        b[(3, 1)] = -1.0;
        let g = jacobian_angles(&a, &b).unwrap();
        assert!((g.matrix_angle - FRAC_PI_2).abs() < 1e-12, "{g:?}");
        assert!(
            (g.largest_principal_angle - FRAC_PI_2).abs() < 1e-12,
            "{g:?}"
        );
        assert!(
            g.principal_angles
                .iter()
                .all(|t| (t - FRAC_PI_2).abs() < 1e-12)
        );
    }

    #[test]
    fn a_remixed_joint_mapping_keeps_the_column_space_but_not_the_vector_angle() {
        let a = sample();
        let r = DMatrix::from_fn(6, 6, |i, j| {
            if i == j {
                1.0
            } else {
                0.3 * ((i + 2 * j) as f64).cos()
            }
        });
        let g = jacobian_angles(&a, &(&a * r)).unwrap();
        assert!(g.largest_principal_angle < 1e-6, "{g:?}");
        assert!(g.matrix_angle > 0.05, "{g:?}");
    }

    #[test]
    fn one_rotated_direction_shows_as_its_angle() {
        // Column spaces span{e0, e1} and span{e0, cos t e1 + sin t e2}: principal angles 0, t.
        let t = 0.4_f64;
        let mut a = DMatrix::zeros(4, 2);
        let mut b = DMatrix::zeros(4, 2);
        a[(0, 0)] = 1.0;
        a[(1, 1)] = 1.0;
        b[(0, 0)] = 1.0;
        b[(1, 1)] = t.cos();
        b[(2, 1)] = t.sin();
        let g = jacobian_angles(&a, &b).unwrap();
        assert!((g.largest_principal_angle - t).abs() < 1e-12, "{g:?}");
        assert!(g.principal_angles[0].abs() < 1e-7, "{g:?}");
    }
}
