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

/// The implicit (backward-Euler) fractional power: sig(x)^α where x solves
/// x + c·sig(x)^α = ξ, c ≥ 0 (Acary & Brogliato, Systems & Control Letters 59, 2010; Huber,
/// Acary, Brogliato & Plestan, CDC 2014, for the implicit discretization of sliding-mode and
/// finite-time laws).
///
/// A law ẋ = −k·sig(x)^α sampled every h and held gives, in backward Euler,
/// x_{k+1} = x_k − h·k·sig(x_{k+1})^α: with c = h·k the step's term is this function of x_k,
/// and the sampled loop then never overshoots (x_{k+1} has x_k's sign and |x_{k+1}| < |x_k|)
/// whatever k and h, where the explicit sig(x_k)^α, whose slope is infinite at 0, makes every
/// sampled loop cycle near 0. Near 0, |x_{k+1}| ≈ (|x_k|/c)^(1/α): faster than any geometric
/// rate, the continuous law's finite-time character. The result is odd in ξ, increasing in ξ,
/// decreasing in c, |result| ≤ |ξ|/c and |result| ≤ |ξ|^α (the explicit value), and exactly
/// 0 for ξ = 0.
///
/// Solved in u = |x|^α: g(u) = u^(1/α) + c·u − |ξ| is convex and increasing on u ≥ 0, so Newton's
/// method from the upper bound u₀ = min(|ξ|/c, |ξ|^α) decreases monotonically to the root; it
/// stops when a step no longer decreases u (rounding). α = 1 has the closed form ξ/(1 + c).
pub fn sig_implicit(xi: f64, c: f64, alpha: f64) -> f64 {
    let a = xi.abs();
    if xi == 0.0 {
        return 0.0;
    }
    if alpha == 1.0 {
        return xi / (1.0 + c);
    }
    if c == 0.0 {
        return sig_scalar(xi, alpha);
    }
    let p = 1.0 / alpha;
    let mut u = (a / c).min(a.powf(alpha));
    for _ in 0..100 {
        let up = u.powf(p);
        let g = up + c * u - a;
        if g <= 0.0 {
            break;
        }
        let dg = p * up / u + c;
        let next = u - g / dg;
        // Monotone from above: a step that no longer decreases u (or a NaN) is rounding.
        if next.partial_cmp(&u) != Some(std::cmp::Ordering::Less) || next <= 0.0 {
            break;
        }
        u = next;
    }
    u.copysign(xi)
}
