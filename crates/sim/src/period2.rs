//! Period-2 cycle detection (discrete-time honesty): a sampled loop whose gain at the sampling
//! frequency exceeds one settles into a torque that alternates sign from one update to the
//! next instead of a constant (NOTES §2: sig(s_q)^α2's infinite slope at zero; under the 30 Hz
//! hold, IBUVS-F's K_s sig(s_q)^α2 on the wrist). Per joint, over a trailing window of
//! [`WINDOW`] commands, the detector counts the sign alternations of the command's
//! update-to-update change; where at least [`ALTERNATING_FRACTION`] of them alternate, the
//! joint is in a cycle of amplitude A = |Σ_k (−1)^k τ_k| / N (the window's component at half
//! the sampling rate: for τ_k = c + A(−1)^k it is A, half the peak-to-peak of the alternating
//! part; a linear trend adds nothing over an even window), reported from [`MIN_AMPLITUDE_NM`].

use std::collections::VecDeque;

use serde::Serialize;

/// Commands in the trailing window (even, so that the constant part cancels in A).
pub const WINDOW: usize = 32;

/// Share of the window's consecutive changes that must alternate in sign for a cycle.
pub const ALTERNATING_FRACTION: f64 = 0.9;

/// Smallest amplitude reported (N·m): below it an alternation is rounding in the law's
/// arithmetic (1e-11-1e-10 N·m measured on IBUVS-AAG's converged commands), not a cycle of the
/// loop; the MICO's effort limits are 20-80 N·m.
pub const MIN_AMPLITUDE_NM: f64 = 1e-6;

/// (share of consecutive changes that alternate in sign, amplitude A) of `values` (a window,
/// oldest first): A over the last even number of values. (0, 0) for fewer than 3 values.
pub fn alternation(values: &[f64]) -> (f64, f64) {
    if values.len() < 3 {
        return (0.0, 0.0);
    }
    (alternating_share(values), amplitude(values))
}

/// The share of [`alternation`] (`values` of at least 3).
fn alternating_share(values: &[f64]) -> f64 {
    // The changes one at a time (no buffer: this runs on every command of every joint).
    let mut flips = 0usize;
    let mut prev = values[1] - values[0];
    for w in values[1..].windows(2) {
        let d = w[1] - w[0];
        flips += usize::from(prev * d < 0.0);
        prev = d;
    }
    flips as f64 / (values.len() - 2) as f64
}

/// The amplitude A of [`alternation`].
fn amplitude(values: &[f64]) -> f64 {
    let even = &values[values.len() % 2..];
    let nyquist: f64 = even
        .iter()
        .enumerate()
        .map(|(k, v)| if k % 2 == 0 { *v } else { -*v })
        .sum();
    nyquist.abs() / even.len() as f64
}

/// A period-2 cycle found on one joint over a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Period2Cycle {
    /// Joint (1-based).
    pub joint: usize,
    /// What was sampled: `"update"` (every command) or `"frame"` (the split loop's command at
    /// each image stage).
    pub sampled: &'static str,
    /// First time the window alternated (s).
    pub first_t: f64,
    /// Samples at which the window alternated.
    pub samples: u64,
    /// Largest amplitude A seen while alternating (N·m).
    pub max_amplitude_nm: f64,
    /// A at the last sample, if the window still alternated then (N·m).
    pub final_amplitude_nm: Option<f64>,
}

impl Period2Cycle {
    /// One line for the run summary.
    pub fn render(&self) -> String {
        let last = self.final_amplitude_nm.map_or_else(
            || "gone by the end".to_string(),
            |a| format!("amplitude {a:.3e} N·m at the end"),
        );
        format!(
            "period-2 torque cycle on joint {} ({} samples): {last}, largest {:.3e} N·m, first at t = {:.2} s, on {} samples",
            self.joint, self.sampled, self.max_amplitude_nm, self.first_t, self.samples
        )
    }
}

/// The detector of one sampling: each joint's trailing window and its cycle so far.
#[derive(Clone, Debug)]
pub struct Period2Detector {
    sampled: &'static str,
    windows: Vec<VecDeque<f64>>,
    cycles: Vec<Period2Cycle>,
    buf: Vec<f64>,
}

impl Period2Detector {
    /// A detector of `dof` joints sampling `sampled` (`"update"` or `"frame"`).
    pub fn new(dof: usize, sampled: &'static str) -> Self {
        Self {
            sampled,
            windows: vec![VecDeque::with_capacity(WINDOW + 1); dof],
            cycles: (1..=dof)
                .map(|joint| Period2Cycle {
                    joint,
                    sampled,
                    ..Period2Cycle::default()
                })
                .collect(),
            buf: Vec::with_capacity(WINDOW),
        }
    }

    /// The command `tau` at time `t`.
    pub fn push(&mut self, t: f64, tau: &[f64]) {
        for ((w, c), &v) in self.windows.iter_mut().zip(&mut self.cycles).zip(tau) {
            w.push_back(v);
            if w.len() > WINDOW {
                w.pop_front();
            }
            if w.len() < WINDOW {
                continue;
            }
            let (a, b) = w.as_slices();
            self.buf.clear();
            self.buf.extend_from_slice(a);
            self.buf.extend_from_slice(b);
            // A only where the window alternates: the only place it is read.
            let alternates = alternating_share(&self.buf) >= ALTERNATING_FRACTION;
            let amplitude = if alternates {
                amplitude(&self.buf)
            } else {
                0.0
            };
            if alternates && amplitude >= MIN_AMPLITUDE_NM {
                if c.samples == 0 {
                    c.first_t = t;
                }
                c.samples += 1;
                c.max_amplitude_nm = c.max_amplitude_nm.max(amplitude);
                c.final_amplitude_nm = Some(amplitude);
            } else {
                c.final_amplitude_nm = None;
            }
        }
    }

    /// The joints that alternated at some point, in joint order.
    pub fn cycles(&self) -> impl Iterator<Item = &Period2Cycle> {
        self.cycles.iter().filter(|c| c.samples > 0)
    }

    /// What it samples.
    pub fn sampled(&self) -> &'static str {
        self.sampled
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn an_alternating_sequence_is_a_cycle_of_its_amplitude() {
        // τ_k = 0.3 + 0.0025·(−1)^k plus a slow drift: a cycle of amplitude 0.0025.
        let mut d = Period2Detector::new(2, "update");
        for k in 0..200 {
            let t = k as f64 / 30.0;
            let alt = if k % 2 == 0 { 0.0025 } else { -0.0025 };
            d.push(t, &[0.3 + alt + 1e-5 * t, 0.1 * (0.2 * t).sin()]);
        }
        let cycles: Vec<_> = d.cycles().collect();
        assert_eq!(cycles.len(), 1, "{cycles:?}");
        let c = cycles[0];
        assert_eq!(c.joint, 1);
        let a = c.final_amplitude_nm.unwrap();
        assert!((a - 0.0025).abs() < 1e-6, "{a}");
        assert!((c.max_amplitude_nm - 0.0025).abs() < 1e-6);
        assert_eq!(c.samples, 200 - WINDOW as u64 + 1);
    }

    #[test]
    fn a_smooth_sequence_is_not_a_cycle() {
        let mut d = Period2Detector::new(1, "update");
        for k in 0..500 {
            let t = k as f64 / 30.0;
            d.push(t, &[0.5 * (-t).exp() + 0.01 * (3.0 * t).sin()]);
        }
        assert_eq!(d.cycles().count(), 0);
        // Below the share: an alternation on every second pair only.
        let v: Vec<f64> = (0..32).map(|k| [0.0, 1.0, 1.5, 0.5][k % 4]).collect();
        let (share, _) = alternation(&v);
        assert!(share < ALTERNATING_FRACTION, "{share}");
    }
}
