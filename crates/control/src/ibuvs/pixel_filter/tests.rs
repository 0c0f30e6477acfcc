use super::*;

/// xorshift64* uniforms and Box-Muller normals: a sequence fixed by the seed.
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

/// A 30 Hz camera's frame period (s).
const T: f64 = 1.0 / 30.0;

fn kalman(sigma_px: f64, process_sigma: f64) -> PixelKalman {
    let cfg = PixelFilter::Kalman {
        measurement_sigma_px: sigma_px,
        process_sigma_px_per_sqrt_s: process_sigma,
        gate_sigma: 5.0,
    };
    cfg.check().unwrap();
    PixelKalman::new(&cfg, 1)
}

/// The corrected variance P⁺ of the scalar Riccati equation's fixed point for a random walk of
/// variance `q` per frame observed with variance `r`: P⁻ = P⁺ + q, P⁺ = P⁻r/(P⁻ + r).
fn riccati_posterior(q: f64, r: f64) -> f64 {
    let p_prior = (q + (q * q + 4.0 * q * r).sqrt()) / 2.0;
    p_prior - q
}

/// Runs `frames` frames of a feature at y(t) = y0 + v t (plus a random walk of `walk` px/√s)
/// seen with noise σ, the filter (√q_c = 1 px/√s) given the image velocity `model_v`; returns
/// the errors ŷ − y at the frames after the first 200.
fn errors(
    frames: usize,
    sigma: f64,
    (v, walk): ([f64; 2], f64),
    model_v: [f64; 2],
    seed: u64,
) -> Vec<[f64; 2]> {
    let mut rng = Rng(seed);
    let mut f = kalman(sigma, 1.0);
    let mut drift = [0.0; 2];
    let mut out = Vec::new();
    for k in 0..frames {
        let t = k as f64 * T;
        let truth = [320.0 + v[0] * t + drift[0], 240.0 + v[1] * t + drift[1]];
        let z = [
            truth[0] + sigma * rng.normal(),
            truth[1] + sigma * rng.normal(),
        ];
        let c = f.correct(0, z, t, model_v);
        assert_ne!(c, Correction::Gated, "frame {k}: gated");
        let (y, at) = f.estimate(0).unwrap();
        assert_eq!(at, t);
        if k >= 200 {
            out.push([y[0] - truth[0], y[1] - truth[1]]);
        }
        for d in &mut drift {
            *d += walk * T.sqrt() * rng.normal();
        }
    }
    out
}

fn mean_and_var(e: &[[f64; 2]], c: usize) -> (f64, f64) {
    let n = e.len() as f64;
    let mean = e.iter().map(|x| x[c]).sum::<f64>() / n;
    let var = e.iter().map(|x| (x[c] - mean).powi(2)).sum::<f64>() / n;
    (mean, var)
}

#[test]
fn a_static_feature_with_1px_noise_is_filtered_well_below_1px() {
    let (sigma, process) = (1.0, 1.0);
    let r = sigma * sigma;
    // The filter's own steady state: P⁺ of the Riccati equation, gain K = P⁻/(P⁻ + R).
    let q = process * process * T;
    let p_plus = riccati_posterior(q, r);
    let k = (p_plus + q) / (p_plus + q + r);
    let mut f = kalman(sigma, process);
    for j in 0..400 {
        f.correct(0, [0.0, 0.0], j as f64 * T, [0.0; 2]);
    }
    let own = f.variance(0).unwrap();
    // A feature that does not wander: e⁺ = (1 − K)e⁺ + Kn, variance K²R/(1 − (1 − K)²) =
    // KR/(2 − K), below P⁺ (the filter allows for a drift that is not there).
    let still = k * r / (2.0 - k);
    let e = errors(20_000, sigma, ([0.0; 2], 0.0), [0.0; 2], 0x00f1_17e2);
    // A feature that wanders as the model says (√q_c = 1 px/√s): the variance is P⁺.
    let w = errors(20_000, sigma, ([0.0; 2], process), [0.0; 2], 0x00f1_17e5);
    for c in 0..2 {
        assert!((own[c] / p_plus - 1.0).abs() < 1e-9, "P → P⁺");
        let (mean, var) = mean_and_var(&e, c);
        let (_, var_w) = mean_and_var(&w, c);
        println!(
            "coordinate {c}: static error std {:.4} px (KR/(2 − K) → {:.4} px; raw σ = {sigma} px), mean {mean:.4} px; \
             wandering {:.4} px (Riccati √P⁺ = {:.4} px)",
            var.sqrt(),
            still.sqrt(),
            var_w.sqrt(),
            p_plus.sqrt()
        );
        // About 1800 independent samples each: the variances are within a few per cent.
        assert!((var / still - 1.0).abs() < 0.1, "{var} vs {still}");
        assert!((var_w / p_plus - 1.0).abs() < 0.1, "{var_w} vs {p_plus}");
        assert!(var.sqrt() < 0.35 * sigma && var_w.sqrt() < 0.45 * sigma);
        assert!(mean.abs() < 0.05);
    }
}

#[test]
fn a_moving_feature_with_the_right_velocity_has_no_bias_and_the_wrong_one_lags() {
    let v = [40.0, -25.0];
    let e = errors(20_000, 1.0, (v, 0.0), v, 0x00f1_17e3);
    for c in 0..2 {
        let (mean, var) = mean_and_var(&e, c);
        println!(
            "v = {} px/s, model right: mean error {mean:.4} px, std {:.4} px",
            v[c],
            var.sqrt()
        );
        // The mean of ~1800 independent errors of std 0.41 px: 4 of its σ are 0.04 px.
        assert!(mean.abs() < 0.04, "bias {mean} px");
    }
    // Without the velocity the filter lags by (1 − K)vT/K at steady state: the test can fail.
    let slow = [4.0, -2.5];
    let e = errors(20_000, 1.0, (slow, 0.0), [0.0; 2], 0x00f1_17e4);
    let p_plus = riccati_posterior(T, 1.0);
    let k = (p_plus + T) / (p_plus + T + 1.0);
    for c in 0..2 {
        let (mean, _) = mean_and_var(&e, c);
        let lag = -(1.0 - k) * slow[c] * T / k;
        println!(
            "v = {} px/s, model v = 0: mean error {mean:.4} px (predicted lag {lag:.4} px)",
            slow[c]
        );
        assert!((mean - lag).abs() < 0.1 * lag.abs(), "{mean} vs {lag}");
    }
}

#[test]
fn a_relocked_or_reappearing_feature_restarts_instead_of_dragging() {
    let mut f = kalman(1.0, 1.0);
    assert!(!f.tracking(0));
    assert_eq!(
        f.correct(0, [100.0, 50.0], 0.0, [0.0; 2]),
        Correction::Started
    );
    for k in 1..100 {
        assert_eq!(
            f.correct(0, [100.0, 50.0], k as f64 * T, [0.0; 2]),
            Correction::Corrected
        );
    }
    // A relock 60 px away: beyond 5 σ of the innovation, taken as measured at once.
    assert_eq!(
        f.correct(0, [160.0, 50.0], 100.0 * T, [0.0; 2]),
        Correction::Gated
    );
    assert_eq!(f.estimate(0), Some(([160.0, 50.0], 100.0 * T)));
    // Lost, then back elsewhere: a fresh start, not a correction from the old estimate.
    f.lose(0);
    assert!(f.estimate(0).is_none());
    assert_eq!(
        f.correct(0, [300.0, 20.0], 101.0 * T, [0.0; 2]),
        Correction::Started
    );
    assert_eq!(f.estimate(0), Some(([300.0, 20.0], 101.0 * T)));
    // A small step inside the gate is a correction: part of the way.
    assert_eq!(
        f.correct(0, [301.0, 20.0], 102.0 * T, [0.0; 2]),
        Correction::Corrected
    );
    let (y, _) = f.estimate(0).unwrap();
    assert!(y[0] > 300.0 && y[0] < 301.0, "{y:?}");
    // A non-finite pixel drops the filter, it never holds a NaN.
    assert_eq!(
        f.correct(0, [f64::NAN, 20.0], 103.0 * T, [0.0; 2]),
        Correction::Refused
    );
    assert!(!f.tracking(0));
}

#[test]
fn bad_numbers_name_the_pixel_filter_field() {
    let ok = PixelFilter::Kalman {
        measurement_sigma_px: 1.0,
        process_sigma_px_per_sqrt_s: 5.0,
        gate_sigma: 5.0,
    };
    assert!(ok.check().is_ok());
    let cases = [
        ("measurement_sigma_px", [0.0, 5.0, 5.0]),
        ("process_sigma_px_per_sqrt_s", [1.0, -1.0, 5.0]),
        ("gate_sigma", [1.0, 5.0, f64::NAN]),
    ];
    for (field, [m, p, g]) in cases {
        let bad = PixelFilter::Kalman {
            measurement_sigma_px: m,
            process_sigma_px_per_sqrt_s: p,
            gate_sigma: g,
        };
        match bad.check() {
            Err(ControlError::BadConfig { field: f, .. }) => {
                assert_eq!(f, format!("pixel_filter.{field}"))
            }
            other => panic!("{field}: {other:?}"),
        }
    }
}
