//! Fault injection for the run loop (issue 7): the `[[faults]]` of a scenario
//! ([`vs_scenario::FaultSpec`]) applied at their times, and how the controller coped with each.
//!
//! Where each kind acts, all outside the controller, which is never told:
//!
//! - `occlusion`: on the visibility the camera captures (before the sensor's noise, drops and
//!   latency), so the frames taken in the window report the feature not visible;
//! - `camera_freeze`: on the delivered frames: they keep arriving, with the pixels of the last
//!   frame delivered before the freeze (a camera whose image stopped updating);
//! - `camera_drop`: on the delivered frames: none arrives in the window;
//! - `payload`: on the plant ([`vs_plant::Plant::add_payload`]) and on the truth the evaluation
//!   uses (θ_d of the Lyapunov function and the energy watchdog);
//! - `torque_disturbance`: on the plant ([`vs_plant::Plant::set_disturbance`]), added to the
//!   clamped motor torque; the trace's `tau{j}` stay the motor torque, `tau_dist{j}` hold this;
//! - `encoder_bias`: on the joint positions the controller receives; the plant, the camera and
//!   the trace keep the true q.
//!
//! The report per fault ([`FaultReport`]) is measured on the average pixel error at the control
//! updates: its peak during the fault and after it, and the recovery time, the time from the
//! fault's end (a window fault) or its onset (a step fault) until the error is back below the
//! convergence threshold.

mod camera;
mod plant;

use anyhow::{Result, bail};
use serde::Serialize;
use vs_scenario::FaultSpec;

pub use camera::{FaultedCamera, Sensed};
pub use plant::{EnergyLedger, FaultedPlant};

/// How one fault went, for the run summary.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct FaultReport {
    /// Position in the scenario's `[[faults]]` (0-based, as `faults[i]` in errors).
    pub index: usize,
    /// The fault's `kind`.
    pub kind: String,
    /// One line: what and when.
    pub description: String,
    /// Onset (s).
    pub start_s: f64,
    /// End of a window fault (s); `None` for a step fault (it lasts to the end of the run).
    pub end_s: Option<f64>,
    /// Whether the run reached its onset.
    pub applied: bool,
    /// Average error at the last control update before the onset (px).
    pub error_at_onset_px: Option<f64>,
    /// Peak average error while it acted: the window of a window fault, from the onset to the
    /// end of the run for a step fault (px).
    pub peak_error_during_px: Option<f64>,
    /// Peak average error from the end of a window fault to the end of the run (px); `None` for
    /// a step fault.
    pub peak_error_after_px: Option<f64>,
    /// Whether the average error went above the threshold at or after the onset.
    pub exceeded_threshold: bool,
    /// Time from the reference (the end of a window fault, the onset of a step fault) until the
    /// average error was back below the threshold: 0 when it never was above it from the
    /// reference on; otherwise until the first time below after it first went (or was) above;
    /// `None`: never.
    pub recovery_time_s: Option<f64>,
    /// Time from the reference after which the average error stayed below the threshold to the
    /// end of the run; `None`: it did not.
    pub settled_after_s: Option<f64>,
}

impl FaultReport {
    /// One line for the summary.
    pub fn render(&self) -> String {
        let px = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{v:.2} px"));
        let s = |v: Option<f64>| v.map_or("never".to_string(), |v| format!("{v:.3} s"));
        if !self.applied {
            return format!("{}: not reached", self.description);
        }
        let mut line = format!(
            "{}: error at onset {}, peak during {}",
            self.description,
            px(self.error_at_onset_px),
            px(self.peak_error_during_px)
        );
        if self.end_s.is_some() {
            line += &format!(", peak after {}", px(self.peak_error_after_px));
        }
        line += &format!(
            "; back below threshold {} after {}, stays below {} after",
            s(self.recovery_time_s),
            if self.end_s.is_some() {
                "its end"
            } else {
                "onset"
            },
            s(self.settled_after_s)
        );
        line
    }
}

/// Per-fault bookkeeping of the error.
#[derive(Clone, Debug, Default)]
struct Track {
    applied: bool,
    onset: Option<f64>,
    onset_error: Option<f64>,
    peak_during: Option<f64>,
    peak_after: Option<f64>,
    exceeded: bool,
    /// Above the threshold at or after the reference (before `recovered`).
    above_after_reference: bool,
    /// First time below the threshold after that.
    recovered: Option<f64>,
    below_since: Option<f64>,
}

fn max_opt(a: Option<f64>, v: f64) -> Option<f64> {
    Some(a.map_or(v, |a| a.max(v)))
}

/// Checks the faults against the robot (`dof` joints) and board (`features` features); an
/// error names the field as `faults[i].…`.
pub fn check(specs: &[FaultSpec], dof: usize, features: usize) -> Result<()> {
    for (i, f) in specs.iter().enumerate() {
        match *f {
            FaultSpec::Occlusion { feature, .. } if !(1..=features).contains(&feature) => {
                bail!(
                    "field `faults[{i}].feature`: the board has {features} features (numbered from 1), got {feature}"
                )
            }
            FaultSpec::TorqueDisturbance { joint, .. } | FaultSpec::EncoderBias { joint, .. }
                if !(1..=dof).contains(&joint) =>
            {
                bail!(
                    "field `faults[{i}].joint`: the robot has {dof} joints (numbered from 1), got {joint}"
                )
            }
            _ => {}
        }
    }
    Ok(())
}

/// How the run went around each fault: the error at the control updates, for the reports.
/// The faults themselves act through [`FaultedPlant`] and [`FaultedCamera`].
#[derive(Clone, Debug)]
pub struct FaultLog {
    specs: Vec<FaultSpec>,
    tracks: Vec<Track>,
    /// Error at the previous control update, for `error_at_onset_px`.
    last_error: Option<f64>,
}

impl FaultLog {
    /// The log of a run with these (checked) faults.
    pub fn new(specs: &[FaultSpec]) -> Self {
        Self {
            specs: specs.to_vec(),
            tracks: vec![Track::default(); specs.len()],
            last_error: None,
        }
    }

    /// Hook: the average pixel error at a control update at t.
    pub fn observe_error(&mut self, t: f64, err: f64, threshold: f64) {
        for (f, tr) in self.specs.iter().zip(&mut self.tracks) {
            let start = f.start();
            if t < start {
                continue;
            }
            if tr.onset.is_none() {
                tr.onset = Some(t);
                tr.applied = true;
                tr.onset_error = self.last_error.or(Some(err)).filter(|e| e.is_finite());
            }
            if !err.is_finite() {
                continue;
            }
            let in_window = f.end().is_none_or(|e| t < e);
            if in_window {
                tr.peak_during = max_opt(tr.peak_during, err);
            } else {
                tr.peak_after = max_opt(tr.peak_after, err);
            }
            if err >= threshold {
                tr.exceeded = true;
            }
            // Recovery is timed from the end of a window fault, from the onset of a step fault.
            let reference = f.end().unwrap_or(start);
            if t >= reference {
                if err < threshold {
                    if tr.above_after_reference {
                        tr.recovered.get_or_insert(t);
                    }
                    tr.below_since.get_or_insert(t);
                } else {
                    if tr.recovered.is_none() {
                        tr.above_after_reference = true;
                    }
                    tr.below_since = None;
                }
            }
        }
        self.last_error = Some(err);
    }

    /// The reports, at the end of a run that reached `t_end`; `payloads_fixed[i]`: fault i is a
    /// payload the plant picked up ([`FaultedPlant::payloads_fixed`]).
    pub fn reports(&self, t_end: f64, payloads_fixed: &[bool]) -> Vec<FaultReport> {
        self.specs
            .iter()
            .zip(&self.tracks)
            .zip(payloads_fixed)
            .enumerate()
            .map(|(index, ((f, tr), &fixed))| {
                let reference = f.end().unwrap_or(f.start());
                let rel = |t: Option<f64>| t.map(|t| (t - reference).max(0.0));
                let reached_reference = t_end >= reference;
                FaultReport {
                    index,
                    kind: f.kind().to_string(),
                    description: describe(f),
                    start_s: f.start(),
                    end_s: f.end(),
                    applied: tr.applied || fixed,
                    error_at_onset_px: tr.onset_error,
                    peak_error_during_px: tr.peak_during,
                    peak_error_after_px: if f.end().is_some() {
                        tr.peak_after
                    } else {
                        None
                    },
                    exceeded_threshold: tr.exceeded,
                    recovery_time_s: match (reached_reference, tr.above_after_reference) {
                        (false, _) => None,
                        (true, false) => Some(0.0),
                        (true, true) => rel(tr.recovered),
                    },
                    settled_after_s: if reached_reference {
                        rel(tr.below_since)
                    } else {
                        None
                    },
                }
            })
            .collect()
    }
}

/// One line: the fault and its times.
pub fn describe(f: &FaultSpec) -> String {
    match *f {
        FaultSpec::Occlusion {
            feature,
            start,
            end,
        } => format!("feature {feature} occluded {start:.3}-{end:.3} s"),
        FaultSpec::CameraFreeze { start, end } => format!("camera frozen {start:.3}-{end:.3} s"),
        FaultSpec::CameraDrop { start, end } => {
            format!("camera dropped out {start:.3}-{end:.3} s")
        }
        FaultSpec::Payload {
            start,
            mass_kg,
            offset_m,
        } => format!(
            "payload {mass_kg} kg at ({}, {}, {}) m in the tool frame from {start:.3} s",
            offset_m[0], offset_m[1], offset_m[2]
        ),
        FaultSpec::TorqueDisturbance {
            joint,
            torque_nm,
            start,
            end,
        } => format!("{torque_nm} N·m on joint {joint} {start:.3}-{end:.3} s"),
        FaultSpec::EncoderBias {
            joint,
            bias_rad,
            start,
        } => format!("encoder bias {bias_rad} rad on joint {joint} from {start:.3} s"),
    }
}
