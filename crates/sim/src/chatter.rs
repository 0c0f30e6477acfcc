//! Chattering measured, beside the period-2 detector ([`crate::period2`]): per joint, the
//! torque command's total variation per second and the share of its power above a quarter of
//! the command rate (half the Nyquist frequency), with the RMS torque there. A command that
//! converges quietly has a total variation that stops growing and almost no power up there; a
//! period-2 cycle of amplitude A puts all of its power in the Nyquist bin (RMS A).
//!
//! The spectrum is Welch's estimate (Welch, IEEE Trans. Audio Electroacoust. 15, 1967): the
//! commands in consecutive segments of [`SEGMENT`], each detrended by its mean and Hann
//! windowed, their one-sided periodograms summed; the samples after the last whole segment
//! count in the total variation only.

use std::sync::Arc;

use rustfft::num_complex::Complex;
use rustfft::{Fft, FftPlanner};
use serde::Serialize;

/// Commands per Welch segment (at 1 kHz 0.256 s, 3.9 Hz resolution; at 30 Hz 8.5 s).
pub const SEGMENT: usize = 256;

/// A joint's chatter figures over a run.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct ChatterFigures {
    /// Joint (1-based).
    pub joint: usize,
    /// Σ|τ_k − τ_{k−1}| over the commands, per second of the run (N·m/s).
    pub tv_per_s: f64,
    /// Share of the detrended command's power above `cutoff_hz`, over the whole segments;
    /// `None` before the first whole segment.
    pub hf_share: Option<f64>,
    /// RMS of the command above `cutoff_hz` (N·m), window-corrected; `None` as `hf_share`.
    pub hf_rms_nm: Option<f64>,
}

/// The chatter figures of a run's commands.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct Chatter {
    /// The command rate the figures assume (Hz): commands per second of the run.
    pub command_rate_hz: f64,
    /// The frequency above which power counts as chatter (Hz): a quarter of `command_rate_hz`.
    pub cutoff_hz: f64,
    /// Whole Welch segments of [`SEGMENT`] commands.
    pub segments: u64,
    /// Per joint.
    pub joints: Vec<ChatterFigures>,
}

impl Chatter {
    /// The largest `hf_rms_nm` over the joints (N·m): the leaderboard's `chatter` figure.
    pub fn worst_hf_rms_nm(&self) -> Option<f64> {
        self.joints
            .iter()
            .filter_map(|j| j.hf_rms_nm)
            .reduce(f64::max)
    }

    /// The summary's line: per joint TV/s, the power share and RMS above the cutoff.
    pub fn render(&self) -> String {
        if self.joints.is_empty() || self.command_rate_hz == 0.0 {
            return String::new();
        }
        let list = |f: &dyn Fn(&ChatterFigures) -> String| {
            self.joints.iter().map(f).collect::<Vec<_>>().join(" ")
        };
        let opt = |v: Option<f64>, p: usize| v.map_or("-".into(), |v| format!("{v:.p$e}"));
        format!(
            "  chatter per joint: torque variation (N·m/s) {}; above {:.1} Hz: power share {}, RMS (N·m) {}\n",
            list(&|j| format!("{:.3}", j.tv_per_s)),
            self.cutoff_hz,
            list(&|j| opt(j.hf_share, 1)),
            list(&|j| opt(j.hf_rms_nm, 2)),
        )
    }

    /// The largest `tv_per_s` over the joints (N·m/s).
    pub fn worst_tv_per_s(&self) -> f64 {
        self.joints.iter().map(|j| j.tv_per_s).fold(0.0, f64::max)
    }
}

/// The running measure: fed every command ([`Self::push`]).
#[derive(Clone)]
pub struct ChatterMeter {
    fft: Arc<dyn Fft<f64>>,
    window: Arc<[f64]>,
    /// Per joint: the current segment's commands.
    segment: Vec<Vec<f64>>,
    /// Per joint: Σ|Δτ| so far (N·m).
    tv: Vec<f64>,
    last: Vec<f64>,
    /// Per joint: summed one-sided periodogram above the cutoff, and at every bin k ≥ 1.
    hf_power: Vec<f64>,
    power: Vec<f64>,
    segments: u64,
    commands: u64,
    first_t: f64,
    last_t: f64,
    scratch: Vec<Complex<f64>>,
}

impl std::fmt::Debug for ChatterMeter {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("ChatterMeter")
            .field("commands", &self.commands)
            .field("segments", &self.segments)
            .field("tv", &self.tv)
            .finish_non_exhaustive()
    }
}

impl Default for ChatterMeter {
    fn default() -> Self {
        Self::new(0)
    }
}

impl ChatterMeter {
    /// A meter of `dof` joints.
    pub fn new(dof: usize) -> Self {
        let fft = FftPlanner::new().plan_fft_forward(SEGMENT);
        let window: Arc<[f64]> = (0..SEGMENT)
            .map(|n| {
                let x = std::f64::consts::PI * n as f64 / SEGMENT as f64;
                x.sin() * x.sin()
            })
            .collect();
        Self {
            fft,
            window,
            segment: vec![Vec::with_capacity(SEGMENT); dof],
            tv: vec![0.0; dof],
            last: vec![0.0; dof],
            hf_power: vec![0.0; dof],
            power: vec![0.0; dof],
            segments: 0,
            commands: 0,
            first_t: 0.0,
            last_t: 0.0,
            scratch: vec![Complex::default(); SEGMENT],
        }
    }

    /// The command `tau` at time `t`.
    pub fn push(&mut self, t: f64, tau: &[f64]) {
        if self.commands == 0 {
            self.first_t = t;
        } else {
            for ((tv, last), v) in self.tv.iter_mut().zip(&self.last).zip(tau) {
                *tv += (v - last).abs();
            }
        }
        self.commands += 1;
        self.last_t = t;
        self.last.clear();
        self.last.extend_from_slice(tau);
        for (s, v) in self.segment.iter_mut().zip(tau) {
            s.push(*v);
        }
        if self.segment.first().is_some_and(|s| s.len() == SEGMENT) {
            self.close_segment();
        }
    }

    /// Σ|Δτ| of joint `j` (0-based) so far (N·m): the trace's `tau_tv` columns.
    pub fn total_variation(&self, j: usize) -> f64 {
        self.tv.get(j).copied().unwrap_or(0.0)
    }

    fn close_segment(&mut self) {
        let cut = SEGMENT / 4;
        for j in 0..self.segment.len() {
            let seg = &mut self.segment[j];
            let mean = seg.iter().sum::<f64>() / SEGMENT as f64;
            for ((c, v), w) in self
                .scratch
                .iter_mut()
                .zip(seg.iter())
                .zip(self.window.iter())
            {
                *c = Complex::new((v - mean) * w, 0.0);
            }
            seg.clear();
            self.fft.process(&mut self.scratch);
            for k in 1..=SEGMENT / 2 {
                // One-sided: every bin but the Nyquist one stands for two.
                let weight = if k == SEGMENT / 2 { 1.0 } else { 2.0 };
                let p = weight * self.scratch[k].norm_sqr();
                self.power[j] += p;
                if k > cut {
                    self.hf_power[j] += p;
                }
            }
        }
        self.segments += 1;
    }

    /// The figures so far.
    pub fn figures(&self) -> Chatter {
        let span = self.last_t - self.first_t;
        let rate = if self.commands > 1 && span > 0.0 {
            (self.commands - 1) as f64 / span
        } else {
            0.0
        };
        // Parseval with the window: mean square = Σ P_k / (N Σ w²).
        let w2: f64 = self.window.iter().map(|w| w * w).sum();
        let joints = (0..self.tv.len())
            .map(|j| {
                let whole = self.segments > 0;
                ChatterFigures {
                    joint: j + 1,
                    tv_per_s: if span > 0.0 { self.tv[j] / span } else { 0.0 },
                    hf_share: whole.then(|| {
                        if self.power[j] > 0.0 {
                            self.hf_power[j] / self.power[j]
                        } else {
                            0.0
                        }
                    }),
                    hf_rms_nm: whole.then(|| {
                        (self.hf_power[j] / (SEGMENT as f64 * w2 * self.segments as f64)).sqrt()
                    }),
                }
            })
            .collect();
        Chatter {
            command_rate_hz: rate,
            cutoff_hz: rate / 4.0,
            segments: self.segments,
            joints,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A period-2 cycle of amplitude A on a constant: all of its power above the cutoff, RMS A,
    /// total variation 2A per command.
    #[test]
    fn a_period_2_cycle_is_all_chatter_of_its_amplitude() {
        let mut m = ChatterMeter::new(2);
        let a = 0.7;
        for k in 0..(4 * SEGMENT) {
            let t = k as f64 * 1e-3;
            let alt = if k % 2 == 0 { a } else { -a };
            m.push(
                t,
                &[
                    3.0 + alt,
                    3.0 + (2.0 * std::f64::consts::PI * 2.0 * t).sin(),
                ],
            );
        }
        let f = m.figures();
        assert_eq!(f.segments, 4);
        assert!((f.command_rate_hz - 1000.0).abs() < 1e-6);
        let cyc = &f.joints[0];
        assert!((cyc.hf_share.unwrap() - 1.0).abs() < 1e-12, "{cyc:?}");
        assert!((cyc.hf_rms_nm.unwrap() - a).abs() < 1e-9, "{cyc:?}");
        // 2A per command, 1000 commands per second.
        assert!((cyc.tv_per_s - 2.0 * a * 1000.0).abs() < 1e-6, "{cyc:?}");
        // A 2 Hz sine at 1 kHz: its power is far below the 250 Hz cutoff.
        let slow = &f.joints[1];
        assert!(slow.hf_share.unwrap() < 1e-6, "{slow:?}");
        assert!(slow.hf_rms_nm.unwrap() < 1e-3, "{slow:?}");
        assert_eq!(f.worst_hf_rms_nm(), cyc.hf_rms_nm);
    }

    /// A constant command has no variation and no chatter; before a whole segment the spectral
    /// figures are absent.
    #[test]
    fn a_constant_command_does_not_chatter() {
        let mut m = ChatterMeter::new(1);
        for k in 0..100 {
            m.push(k as f64 / 30.0, &[1.5]);
        }
        let f = m.figures();
        assert_eq!(f.joints[0].tv_per_s, 0.0);
        assert_eq!(f.joints[0].hf_share, None);
        for k in 100..600 {
            m.push(k as f64 / 30.0, &[1.5]);
        }
        let f = m.figures();
        assert_eq!(f.joints[0].hf_share, Some(0.0));
        assert_eq!(f.joints[0].hf_rms_nm, Some(0.0));
        assert!((f.cutoff_hz - 7.5).abs() < 1e-9);
    }
}
