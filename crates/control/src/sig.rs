//! The fractional power sig(ξ)^α of (38).

/// sig(ξ)^α = |ξ|^α sgn(ξ) for one number (38); α = 1 gives ξ itself, sig(0)^α = 0.
#[inline]
pub fn sig_scalar(xi: f64, alpha: f64) -> f64 {
    if alpha == 1.0 {
        xi
    } else if xi == 0.0 {
        0.0
    } else {
        xi.abs().powf(alpha).copysign(xi)
    }
}

/// sig(ξ)^α element-wise (38).
pub fn sig(xi: &[f64], alpha: f64) -> Vec<f64> {
    xi.iter().map(|&x| sig_scalar(x, alpha)).collect()
}
