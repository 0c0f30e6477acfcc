//! What a task scores, why a failed task failed, and the statistics over many tasks: the
//! success rate with its Wilson score interval and the median with a percentile bootstrap
//! interval.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Deserializer, Serialize};

/// Why a task did not succeed. Every failure has exactly one, chosen in this order: the run
/// could not be built or crashed, the watchdog stopped it, the controller failed, the wall
/// clock ran out, a feature was not seen at the end (out of the image or occluded), a joint sat
/// on its position limit at the end, and otherwise how the error missed the criterion.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Failure {
    /// The task's scenario or controller was refused (a configuration error).
    SetupError,
    /// The numerical watchdog stopped the run (non-finite or unphysical state).
    Watchdog,
    /// The controller's update returned an error.
    ControllerFailure,
    /// The run exceeded its wall-clock limit.
    Timeout,
    /// A feature was outside the image (or behind the camera) at the end.
    LeftImage,
    /// A feature was hidden behind an obstacle or a link at the end.
    Occluded,
    /// A joint was on its position limit at the end.
    JointLimit,
    /// The error went below the threshold but not by the deadline.
    Late,
    /// The error went below the threshold but did not stay there.
    DidNotStay,
    /// The error never went below the threshold.
    DidNotConverge,
}

impl Failure {
    /// The name in the CSV (`snake_case`).
    pub fn name(self) -> &'static str {
        match self {
            Self::SetupError => "setup_error",
            Self::Watchdog => "watchdog",
            Self::ControllerFailure => "controller_failure",
            Self::Timeout => "timeout",
            Self::LeftImage => "left_image",
            Self::Occluded => "occluded",
            Self::JointLimit => "joint_limit",
            Self::Late => "late",
            Self::DidNotStay => "did_not_stay",
            Self::DidNotConverge => "did_not_converge",
        }
    }

    /// Every reason, in the classification order.
    pub const ALL: [Failure; 10] = [
        Self::SetupError,
        Self::Watchdog,
        Self::ControllerFailure,
        Self::Timeout,
        Self::LeftImage,
        Self::Occluded,
        Self::JointLimit,
        Self::Late,
        Self::DidNotStay,
        Self::DidNotConverge,
    ];
}

/// A number written as `null` when not finite (JSON has no NaN) read back as NaN.
fn nan_if_null<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
    Ok(Option::<f64>::deserialize(d)?.unwrap_or(f64::NAN))
}

/// The figures of one task run.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
pub struct TaskMetrics {
    /// Met the suite's criterion.
    pub success: bool,
    /// Why not, when it did not.
    pub failure: Option<Failure>,
    /// The failure's detail (the watchdog's or controller's message, the lost feature).
    pub detail: String,
    /// First time the average true error fell below the threshold (s).
    pub convergent_time_s: Option<f64>,
    /// Start of the final stretch below the threshold (s).
    pub settled_time_s: Option<f64>,
    /// Average true error at the start (px).
    #[serde(deserialize_with = "nan_if_null")]
    pub initial_error_px: f64,
    /// Average true error at the end (px).
    #[serde(deserialize_with = "nan_if_null")]
    pub final_error_px: f64,
    /// RMS of the average true error over the run (px).
    #[serde(deserialize_with = "nan_if_null")]
    pub rms_error_px: f64,
    /// ∫‖τ‖² dt of the applied torque (N²·m²·s).
    pub effort: f64,
    /// max over joints of max |q̇_j| / its velocity limit.
    pub peak_speed_ratio: f64,
    /// Time with some joint over its velocity limit (s).
    pub velocity_excursion_s: f64,
    /// Time with some joint on its position limit (s).
    pub position_limit_s: f64,
    /// Simulated time (s).
    pub simulated_s: f64,
    /// Wall-clock time of the run (s).
    pub wall_s: f64,
    /// The largest total variation per second of a joint's torque command (N·m/s,
    /// [`crate::chatter`]).
    #[serde(default)]
    pub chatter_tv_per_s: f64,
    /// The largest RMS of a joint's torque command above a quarter of the command rate (N·m,
    /// [`crate::chatter`]); `None` for a run shorter than one Welch segment.
    #[serde(default)]
    pub chatter_hf_rms_nm: Option<f64>,
}

/// A rate's Wilson score interval at 95 % (z = 1.959964): (estimate, low, high).
pub fn wilson(successes: usize, n: usize) -> (f64, f64, f64) {
    if n == 0 {
        return (f64::NAN, 0.0, 1.0);
    }
    let z = 1.959_963_984_540_054_f64;
    let (k, n) = (successes as f64, n as f64);
    let p = k / n;
    let denom = 1.0 + z * z / n;
    let centre = (p + z * z / (2.0 * n)) / denom;
    let half = z / denom * (p * (1.0 - p) / n + z * z / (4.0 * n * n)).sqrt();
    (p, (centre - half).max(0.0), (centre + half).min(1.0))
}

/// McNemar's exact test of two contenders on the same tasks: `b` tasks only the first
/// solved, `c` only the second; the two-sided p-value of the binomial test of b against
/// Binomial(b + c, ½) (1 when no task tells them apart).
pub fn mcnemar_exact(b: usize, c: usize) -> f64 {
    let n = b + c;
    if n == 0 {
        return 1.0;
    }
    // ln C(n, k) − n ln 2, summed over k ≤ min(b, c), in log space (n is at most a suite's tasks).
    let ln_fact = |m: usize| (1..=m).map(|i| (i as f64).ln()).sum::<f64>();
    let ln_n = ln_fact(n);
    let tail: f64 = (0..=b.min(c))
        .map(|k| (ln_n - ln_fact(k) - ln_fact(n - k) - n as f64 * std::f64::consts::LN_2).exp())
        .sum();
    (2.0 * tail).min(1.0)
}

/// The median of `values` (NaN-free), `None` when empty.
pub fn median(values: &[f64]) -> Option<f64> {
    if values.is_empty() {
        return None;
    }
    let mut v = values.to_vec();
    v.sort_by(f64::total_cmp);
    let n = v.len();
    Some(if n % 2 == 1 {
        v[n / 2]
    } else {
        0.5 * (v[n / 2 - 1] + v[n / 2])
    })
}

/// Resamples of [`bootstrap_median`].
pub const BOOTSTRAP_RESAMPLES: usize = 2000;

/// The median and its 95 % percentile bootstrap interval ([`BOOTSTRAP_RESAMPLES`] resamples,
/// seeded, so a report is reproducible): (median, low, high); `None` when empty.
pub fn bootstrap_median(values: &[f64], seed: u64) -> Option<(f64, f64, f64)> {
    let m = median(values)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let n = values.len();
    let mut medians = Vec::with_capacity(BOOTSTRAP_RESAMPLES);
    let mut buf = vec![0.0; n];
    for _ in 0..BOOTSTRAP_RESAMPLES {
        for b in buf.iter_mut() {
            *b = values[rng.random_range(0..n)];
        }
        medians.push(median(&buf).unwrap_or(m));
    }
    medians.sort_by(f64::total_cmp);
    let at = |q: f64| medians[((q * (BOOTSTRAP_RESAMPLES - 1) as f64).round()) as usize];
    Some((m, at(0.025), at(0.975)))
}

/// Rate, interval and median statistics of a group of task metrics.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct GroupStats {
    /// Tasks in the group.
    pub tasks: usize,
    /// Successes.
    pub successes: usize,
    /// Success rate.
    pub success_rate: f64,
    /// Wilson 95 % interval of the rate.
    pub success_ci: [f64; 2],
    /// Median convergent time of the successes (s) with its bootstrap 95 % interval.
    pub median_time_s: Option<[f64; 3]>,
    /// Median final error over all tasks (px) with its bootstrap 95 % interval.
    pub median_final_error_px: Option<[f64; 3]>,
    /// Median over the tasks of the largest joint RMS torque above a quarter of the command
    /// rate (N·m), with its bootstrap 95 % interval: the leaderboard's `chatter`.
    pub median_chatter_nm: Option<[f64; 3]>,
    /// Failures per reason.
    pub failures: Vec<(String, usize)>,
}

impl GroupStats {
    /// The statistics of `metrics`.
    pub fn of<'a>(metrics: impl IntoIterator<Item = &'a TaskMetrics>, seed: u64) -> Self {
        let m: Vec<&TaskMetrics> = metrics.into_iter().collect();
        let successes = m.iter().filter(|t| t.success).count();
        let (p, lo, hi) = wilson(successes, m.len());
        let times: Vec<f64> = m
            .iter()
            .filter(|t| t.success)
            .filter_map(|t| t.convergent_time_s)
            .collect();
        let finals: Vec<f64> = m
            .iter()
            .map(|t| t.final_error_px)
            .filter(|v| v.is_finite())
            .collect();
        let chatter: Vec<f64> = m.iter().filter_map(|t| t.chatter_hf_rms_nm).collect();
        let failures = Failure::ALL
            .iter()
            .map(|f| {
                (
                    f.name().to_string(),
                    m.iter().filter(|t| t.failure == Some(*f)).count(),
                )
            })
            .filter(|(_, n)| *n > 0)
            .collect();
        Self {
            tasks: m.len(),
            successes,
            success_rate: p,
            success_ci: [lo, hi],
            median_time_s: bootstrap_median(&times, seed).map(|(a, b, c)| [a, b, c]),
            median_final_error_px: bootstrap_median(&finals, seed ^ 0x5eed)
                .map(|(a, b, c)| [a, b, c]),
            median_chatter_nm: bootstrap_median(&chatter, seed ^ 0xc4a7).map(|(a, b, c)| [a, b, c]),
            failures,
        }
    }

    /// "71.2 % [67.1, 75.0]" for a table.
    pub fn rate_text(&self) -> String {
        format!(
            "{:.1} % [{:.1}, {:.1}]",
            100.0 * self.success_rate,
            100.0 * self.success_ci[0],
            100.0 * self.success_ci[1]
        )
    }

    /// "late 3, did_not_converge 2": the failures per reason, empty when none.
    pub fn failures_text(&self) -> String {
        let parts: Vec<String> = self
            .failures
            .iter()
            .map(|(k, n)| format!("{k} {n}"))
            .collect();
        parts.join(", ")
    }

    /// "2.31 s [2.10, 2.52]", or "—".
    pub fn time_text(&self) -> String {
        self.median_time_s.map_or("—".into(), |[m, a, b]| {
            format!("{m:.2} s [{a:.2}, {b:.2}]")
        })
    }

    /// "2.1e-3 N·m [1.8e-3, 2.4e-3]", or "—".
    pub fn chatter_text(&self) -> String {
        self.median_chatter_nm.map_or("—".into(), |[m, a, b]| {
            format!("{m:.1e} N·m [{a:.1e}, {b:.1e}]")
        })
    }

    /// "0.84 px [0.80, 0.90]", or "—".
    pub fn final_error_text(&self) -> String {
        self.median_final_error_px.map_or("—".into(), |[m, a, b]| {
            format!("{m:.2} px [{a:.2}, {b:.2}]")
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// McNemar's exact test against hand-computed binomial tails.
    #[test]
    fn mcnemar_exact_matches_the_binomial_tail() {
        assert_eq!(mcnemar_exact(0, 0), 1.0);
        // b = 0, c = 5: 2 · 0.5^5 = 0.0625.
        assert!((mcnemar_exact(0, 5) - 0.0625).abs() < 1e-12);
        assert_eq!(mcnemar_exact(0, 5), mcnemar_exact(5, 0));
        // b = 2, c = 8: 2 · (1 + 10 + 45) / 1024 = 0.109375.
        assert!((mcnemar_exact(2, 8) - 0.109_375).abs() < 1e-12);
        assert_eq!(mcnemar_exact(5, 5), 1.0);
        // 0 against 20: p ≈ 1.9e-6; large counts stay finite.
        assert!((mcnemar_exact(0, 20) - 2.0 * 0.5f64.powi(20)).abs() < 1e-15);
        let p = mcnemar_exact(200, 260);
        assert!(p > 0.0 && p < 0.01, "{p}");
    }

    #[test]
    fn wilson_matches_the_closed_form() {
        // 8/10: centre (0.8 + 0.192)/1.384 = 0.7167, half 0.2258 (Wilson 1927; Newcombe 1998).
        let (p, lo, hi) = wilson(8, 10);
        assert_eq!(p, 0.8);
        assert!((lo - 0.4902).abs() < 1e-3, "{lo}");
        assert!((hi - 0.9433).abs() < 1e-3, "{hi}");
        let (_, lo0, hi0) = wilson(0, 20);
        assert_eq!(lo0, 0.0);
        assert!((hi0 - 0.1611).abs() < 1e-3, "{hi0}");
        let (_, lo1, hi1) = wilson(20, 20);
        assert!((lo1 - 0.8389).abs() < 1e-3 && (hi1 - 1.0).abs() < 1e-12);
    }

    #[test]
    fn bootstrap_interval_brackets_the_median_and_narrows_with_n() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let small: Vec<f64> = (0..20).map(|_| rng.random_range(0.0..10.0)).collect();
        let large: Vec<f64> = (0..500).map(|_| rng.random_range(0.0..10.0)).collect();
        let (m, lo, hi) = bootstrap_median(&small, 1).unwrap();
        assert!(lo <= m && m <= hi);
        let (m2, lo2, hi2) = bootstrap_median(&large, 1).unwrap();
        assert!(lo2 <= m2 && m2 <= hi2);
        assert!(hi2 - lo2 < hi - lo, "{} vs {}", hi2 - lo2, hi - lo);
        assert!((m2 - 5.0).abs() < 0.8, "uniform [0, 10] median {m2}");
        assert_eq!(bootstrap_median(&small, 1), bootstrap_median(&small, 1));
        assert_eq!(median(&[3.0, 1.0, 2.0, 10.0]), Some(2.5));
    }
}
