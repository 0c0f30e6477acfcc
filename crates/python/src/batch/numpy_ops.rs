//! NumPy's float operations as NumPy computes them (the batch reproduces `ibuvs.gym.IbuvsEnv`
//! bit for bit).

/// NumPy's `clip(x, lo, hi)` for floats: `min(max(x, lo), hi)`, a NaN `x` kept, with NumPy's
/// comparisons (`x > lo ? x : lo`), so signed zeros come out as NumPy gives them.
pub(super) fn np_clip(x: f64, lo: f64, hi: f64) -> f64 {
    let m = if x.is_nan() || x > lo { x } else { lo };
    if m.is_nan() || m < hi { m } else { hi }
}

/// NumPy's `remainder(a, b)` for floats (Python's `%`: the sign of `b`).
pub(super) fn np_remainder(a: f64, b: f64) -> f64 {
    let m = a % b;
    if b == 0.0 {
        return m;
    }
    if m != 0.0 {
        if (b < 0.0) != (m < 0.0) { m + b } else { m }
    } else {
        0.0_f64.copysign(b)
    }
}

/// NumPy's `sum` of a contiguous float64 vector (its pairwise summation: a plain loop below 8
/// values, 8 accumulators up to 128, halves above).
pub(super) fn np_sum(a: &[f64]) -> f64 {
    let n = a.len();
    if n < 8 {
        let mut r = 0.0;
        for &x in a {
            r += x;
        }
        r
    } else if n <= 128 {
        let mut r = [0.0; 8];
        r.copy_from_slice(&a[..8]);
        let mut i = 8;
        while i < n - n % 8 {
            for (k, rk) in r.iter_mut().enumerate() {
                *rk += a[i + k];
            }
            i += 8;
        }
        let mut res = ((r[0] + r[1]) + (r[2] + r[3])) + ((r[4] + r[5]) + (r[6] + r[7]));
        for &x in &a[i..] {
            res += x;
        }
        res
    } else {
        let mut n2 = n / 2;
        n2 -= n2 % 8;
        np_sum(&a[..n2]) + np_sum(&a[n2..])
    }
}
