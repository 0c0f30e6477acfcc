//! An image observer for IBUVS-F: a Kalman filter on each measured pixel, driven by the model's
//! own image velocity ŷ̇ = D̂q̇/ẑ (22). NOT in the paper: its conclusion names the limitation
//! ("the performance of the proposed IBUVS-F is limited under the noisy image space due to the
//! rapid response to image errors") and proposes an image observer as future work; this is one.
//!
//! Why it matters for (36): sig(Δy)^α1 with α1 < 1 has an unbounded slope at Δy = 0, so near
//! convergence pixel noise of σ reaches the torque amplified by α1|Δy|^(α1−1).
//!
//! Per feature and per image coordinate, a scalar Kalman filter (Kalman 1960; the continuous
//! random-walk model of Bar-Shalom, Li & Kirubarajan, "Estimation with Applications to Tracking
//! and Navigation", 2001, §6.2): y(t) = ∫ ŷ̇ dt + w, w a Wiener process of intensity q_c
//! (px²/s), each frame's pixel z = y(t_c) + v, v ~ N(0, R). At each new frame, captured at
//! t_c = t − pixel_age:
//! - prediction over Δt = t_c − t_f from the filter's last time t_f: ŷ += v̂Δt, P += q_c Δt, with
//!   v̂ the image velocity (22) at this update;
//! - correction: K = P/(P + R), ŷ += K(z − ŷ), P = (1 − K)P.
//!
//! A feature's filter starts (ŷ = z, P = R) at its first pixel and again after it was lost (or
//! the pixels were stale), and when an innovation exceeds `gate_sigma`·√(P + R) (a relocked or
//! swapped feature jumps: it must not drag). The static-feature steady state is the scalar
//! Riccati equation's: P⁻ = (Q + √(Q² + 4QR))/2, P⁺ = P⁻ − Q, Q = q_c·T for frame period T.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

use crate::ControlError;

/// `[controller.scheme.pixel_filter]`: the controller's own beliefs about its tracker (tuning,
/// never read from the true sensor).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum PixelFilter {
    /// The scalar Kalman filter of the module documentation.
    Kalman {
        /// σ of one measured pixel (px): R = σ².
        measurement_sigma_px: f64,
        /// √q_c (px/√s): how far the true pixel wanders from the model's ŷ̇ = D̂q̇/ẑ (22) per
        /// √s (the error of D̂, ẑ and q̇ the model makes); P grows by q_c per second.
        process_sigma_px_per_sqrt_s: f64,
        /// Innovations beyond this many σ of √(P + R) restart the feature's filter.
        gate_sigma: f64,
    },
}

impl PixelFilter {
    /// Every rule, fields named under the scheme table (`pixel_filter.FIELD`).
    pub(super) fn check(&self) -> Result<(), ControlError> {
        let Self::Kalman {
            measurement_sigma_px,
            process_sigma_px_per_sqrt_s,
            gate_sigma,
        } = *self;
        for (field, v) in [
            ("measurement_sigma_px", measurement_sigma_px),
            ("process_sigma_px_per_sqrt_s", process_sigma_px_per_sqrt_s),
            ("gate_sigma", gate_sigma),
        ] {
            if !(v.is_finite() && v > 0.0) {
                return Err(ControlError::BadConfig {
                    field: format!("pixel_filter.{field}"),
                    reason: format!("must be a positive number, got {v}"),
                });
            }
        }
        Ok(())
    }
}

/// One feature's filter: ŷ and P per coordinate, at time `t` (a capture time).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Track {
    y: [f64; 2],
    p: [f64; 2],
    t: f64,
}

/// What a frame did to a feature's filter.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) enum Correction {
    /// First pixel, or back after being lost: ŷ = z.
    Started,
    /// The innovation exceeded the gate: restarted at ŷ = z.
    Gated,
    /// A Kalman correction.
    Corrected,
    /// A non-finite pixel: the filter is dropped, the law gets the pixel as measured (and
    /// refuses it as it would without the filter).
    Refused,
}

/// The filters of every feature.
#[derive(Clone, Debug)]
pub(super) struct PixelKalman {
    r: f64,
    q_c: f64,
    gate: f64,
    tracks: Vec<Option<Track>>,
}

impl PixelKalman {
    pub(super) fn new(cfg: &PixelFilter, n_features: usize) -> Self {
        let PixelFilter::Kalman {
            measurement_sigma_px,
            process_sigma_px_per_sqrt_s,
            gate_sigma,
        } = *cfg;
        Self {
            r: measurement_sigma_px.powi(2),
            q_c: process_sigma_px_per_sqrt_s.powi(2),
            gate: gate_sigma,
            tracks: vec![None; n_features],
        }
    }

    /// Feature `i` is not visible (or the pixels are stale): its filter restarts when it returns.
    pub(super) fn lose(&mut self, i: usize) {
        self.tracks[i] = None;
    }

    /// Whether feature `i` has a running filter.
    pub(super) fn tracking(&self, i: usize) -> bool {
        self.tracks[i].is_some()
    }

    /// Feature `i`'s pixel `z` (px) captured at `t_c` (s), the image velocity `v` (px/s) of (22).
    pub(super) fn correct(&mut self, i: usize, z: [f64; 2], t_c: f64, v: [f64; 2]) -> Correction {
        if !(z.iter().all(|c| c.is_finite()) && t_c.is_finite()) {
            self.lose(i);
            return Correction::Refused;
        }
        let started = Track {
            y: z,
            p: [self.r; 2],
            t: t_c,
        };
        let Some(tr) = self.tracks[i] else {
            self.tracks[i] = Some(started);
            return Correction::Started;
        };
        let dt = (t_c - tr.t).max(0.0);
        let mut next = tr;
        next.t = t_c;
        for c in 0..2 {
            let y_prior = tr.y[c] + v[c] * dt;
            let p_prior = tr.p[c] + self.q_c * dt;
            let s = p_prior + self.r;
            let innovation = z[c] - y_prior;
            if innovation.is_nan() || innovation.abs() > self.gate * s.sqrt() {
                // Beyond the gate (or not finite): a jump the model cannot explain.
                self.tracks[i] = Some(started);
                return Correction::Gated;
            }
            let k = p_prior / s;
            next.y[c] = y_prior + k * innovation;
            next.p[c] = (1.0 - k) * p_prior;
        }
        self.tracks[i] = Some(next);
        Correction::Corrected
    }

    /// Feature `i`'s estimate (px) and the time it refers to, if tracking.
    pub(super) fn estimate(&self, i: usize) -> Option<([f64; 2], f64)> {
        self.tracks[i].map(|t| (t.y, t.t))
    }

    /// Feature `i`'s variance P (px²) per coordinate, if tracking.
    #[cfg(test)]
    fn variance(&self, i: usize) -> Option<[f64; 2]> {
        self.tracks[i].map(|t| t.p)
    }
}

#[cfg(test)]
mod tests;
