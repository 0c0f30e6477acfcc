//! The damped least-squares pseudo-inverse used for the tall stacked Q̂ (NOTES §2).

use nalgebra::DMatrix;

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
    let damping = if smin >= sigma_threshold {
        0.0
    } else {
        (1.0 - (smin / sigma_threshold).powi(2)) * mu_max * mu_max
    };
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
