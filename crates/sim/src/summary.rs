//! The end-of-run summary: what the CLI prints, `--summary-json` writes, the studies tabulate
//! and Python's `summary()` returns.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::faults::FaultReport;
use crate::watchdog::{EnergyBalance, WatchdogTrip};

/// The end-of-run summary.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct Summary {
    /// Scenario name.
    pub scenario: String,
    /// Controller name.
    pub controller: String,
    /// Simulated time reached (s).
    pub simulated_s: f64,
    /// First time the average error fell below the threshold (the paper's convergent time).
    pub convergent_time_s: Option<f64>,
    /// Time after which the average error stayed below the threshold to the end.
    pub settled_time_s: Option<f64>,
    /// Threshold used (px).
    pub threshold_px: f64,
    /// Average error at t = 0 (px).
    pub initial_error_px: f64,
    /// Average error at the end (px).
    pub final_error_px: f64,
    /// RMS of the average error over the run (px).
    pub rms_error_px: f64,
    /// RMS over the last 10 s (or the whole run if shorter) (px).
    pub rms_error_last_10s_px: f64,
    /// Largest |τ_j| applied, per joint (N·m).
    pub peak_torque: Vec<f64>,
    /// Joint-steps with a clamped torque.
    pub clamp_events: u64,
    /// Fraction of joint-steps clamped.
    pub clamp_fraction: f64,
    /// Feature-frames in which a feature was not visible.
    pub features_lost: u64,
    /// Frames delivered to the controller.
    pub frames: u64,
    /// Frames dropped by the sensor.
    pub frames_dropped: u64,
    /// Frames delivered with a frozen image (a `camera_freeze` fault).
    pub frames_frozen: u64,
    /// Frames withheld by a `camera_drop` fault (not counted in `frames`).
    pub frames_withheld: u64,
    /// Warnings raised by the controller, by kind (control updates with that warning).
    pub warnings: BTreeMap<String, u64>,
    /// Largest increase of V between control updates (Lyapunov check), if evaluated.
    pub lyapunov_max_increase: Option<f64>,
    /// V at the start and the end.
    pub lyapunov_start_end: Option<(f64, f64)>,
    /// Why the run stopped before its duration, if it did.
    pub stopped_early: Option<String>,
    /// Whether the run reached its duration: false when it was stopped early (by the watchdog, a
    /// controller or plant failure, or the user).
    pub complete: bool,
    /// Whether the user stopped it ([`crate::SimOptions::stop`], Ctrl-C in the CLI).
    pub interrupted: bool,
    /// The watchdog's diagnosis, when it stopped the run.
    pub watchdog: Option<WatchdogTrip>,
    /// The energy balance the watchdog kept, when it checked it.
    pub energy_balance: Option<EnergyBalance>,
    /// How the controller coped with each fault of the scenario's `[[faults]]`.
    pub faults: Vec<FaultReport>,
    /// What the joints did against their URDF limits (the plant's [`vs_plant::LimitReport`]).
    pub limits: LimitSummary,
    /// Wall-clock time of the loop (s).
    pub wall_s: f64,
    /// Simulated seconds per wall second.
    pub real_time_factor: f64,
    /// Physics steps taken.
    pub steps: u64,
    /// Path of the trace, if written.
    pub trace: Option<String>,
    /// Path of the `.rrd`, if saved.
    pub rrd: Option<String>,
    /// Notes from setting up (re-orthonormalised rotations, viewer fallback).
    pub notes: Vec<String>,
    /// What the controller's numerical safeguards did: the telemetry kinds of `warnings` with
    /// their fractions of the updates, and the damping settings.
    pub telemetry: RunTelemetry,
    /// Period-2 torque cycles of the commands ([`crate::period2`]), per joint and sampling.
    #[serde(skip_serializing_if = "Vec::is_empty")]
    pub period2_cycles: Vec<crate::period2::Period2Cycle>,
    /// The commands' chatter figures ([`crate::chatter`]), per joint.
    pub chatter: crate::chatter::Chatter,
    /// Physics steps at which `[controller.driver].command_timeout` dropped the command.
    #[serde(skip_serializing_if = "is_zero")]
    pub command_timeout_steps: u64,
}

fn is_zero(v: &u64) -> bool {
    *v == 0
}

impl Summary {
    /// The controller's warnings: one line each for what changes the run's figures (kind,
    /// updates, one sentence of why and what to do), then the telemetry kinds, marked as such
    /// ([`vs_control::WarningKind::changes_figures`]).
    fn render_warnings(&self) -> String {
        let telemetry = Some(&self.telemetry).filter(|t| t.control_updates > 0);
        let mut s = String::new();
        let kind = |name: &str| vs_control::WarningKind::from_name(name);
        for (name, n) in &self.warnings {
            if kind(name).is_none_or(|k| k.changes_figures()) {
                let advice = kind(name).map_or("", |k| k.advice());
                s += &format!("  warning: {name} on {n} control updates: {advice}\n");
            }
        }
        for (name, n) in &self.warnings {
            let Some(k) = kind(name).filter(|k| !k.changes_figures()) else {
                continue;
            };
            let share = telemetry.map_or(String::new(), |t| {
                format!(
                    " of {} ({:.1} %)",
                    t.control_updates,
                    100.0 * *n as f64 / t.control_updates.max(1) as f64
                )
            });
            let settings = match (k, telemetry.and_then(|t| t.pinv)) {
                (vs_control::WarningKind::NearSingularJacobian, Some(p)) => format!(
                    " (sigma_threshold = {:.3e}, mu_max = {:.3e}; viewer: series/extra/{PINV_SERIES})",
                    p.sigma_threshold, p.mu_max
                ),
                _ => String::new(),
            };
            s += &format!(
                "  telemetry, not a warning: {name} on {n}{share} control updates{settings}: {}\n",
                k.advice()
            );
        }
        s
    }
}

/// The viewer's series of the pseudo-inverse's damping μ (`series/extra/NAME`).
pub const PINV_SERIES: &str = "pinv_damping_mu";

/// What the controller's numerical safeguards did over a run: telemetry, not warnings
/// ([`vs_control::WarningKind::changes_figures`]); `--summary-json` writes it as `telemetry`
/// ([`Summary::telemetry`]), the viewer plots the damping as `series/extra/pinv_damping_mu`.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct RunTelemetry {
    /// Control updates in the run.
    pub control_updates: u64,
    /// Per telemetry kind of [`Summary::warnings`] (NearSingularJacobian, LargeResidual): the
    /// updates that raised it and their fraction of `control_updates`.
    pub counts: BTreeMap<String, TelemetryCount>,
    /// The damping settings of the controller's pseudo-inverse, for a scheme that damps one.
    pub pinv: Option<PinvSettings>,
}

/// Updates with one telemetry kind.
#[derive(Clone, Copy, Debug, Default, Serialize, PartialEq)]
pub struct TelemetryCount {
    /// Control updates that raised it.
    pub updates: u64,
    /// Their fraction of the run's control updates.
    pub fraction: f64,
}

/// The damping schedule of a pseudo-inverse: μ² = (1 − (σ_min/sigma_threshold)²)·mu_max² while
/// σ_min < sigma_threshold (the controller's unit: image unit · m/rad for IBUVS).
#[derive(Clone, Copy, Debug, Default, Serialize, PartialEq)]
pub struct PinvSettings {
    /// The threshold on σ_min.
    pub sigma_threshold: f64,
    /// The largest damping factor μ.
    pub mu_max: f64,
}

impl RunTelemetry {
    /// The telemetry of a run of `control_updates` updates whose updates raised `warnings`
    /// (updates per kind), the controller's last `pinv` telemetry giving its damping settings.
    pub fn of(
        warnings: &BTreeMap<String, u64>,
        control_updates: u64,
        pinv: Option<vs_control::PinvDamping>,
    ) -> Self {
        let counts = warnings
            .iter()
            .filter(|(name, _)| {
                vs_control::WarningKind::from_name(name).is_some_and(|k| !k.changes_figures())
            })
            .map(|(name, &updates)| {
                let fraction = updates as f64 / control_updates.max(1) as f64;
                (name.clone(), TelemetryCount { updates, fraction })
            })
            .collect();
        Self {
            control_updates,
            counts,
            pinv: pinv.map(|p| PinvSettings {
                sigma_threshold: p.sigma_threshold,
                mu_max: p.mu_max,
            }),
        }
    }
}

/// The plant's [`vs_plant::LimitReport`] in the summary.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct LimitSummary {
    /// Whether rapier enforced the position limits.
    pub position_limits_enforced: bool,
    /// Physics steps observed.
    pub steps: u64,
    /// Per joint.
    pub joints: Vec<JointLimitSummary>,
}

/// One joint's [`vs_plant::JointLimitReport`].
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct JointLimitSummary {
    /// URDF joint name.
    pub name: String,
    /// Position limits [lower, upper] (rad); `None` for a continuous joint.
    pub position_limits: Option<[f64; 2]>,
    /// Velocity limit (rad/s).
    pub velocity_limit: f64,
    /// Steps that ended at (or past) a position limit.
    pub steps_at_position_limit: u64,
    /// When the first did (s).
    pub first_at_position_limit_s: Option<f64>,
    /// Largest excursion past a position limit (rad).
    pub max_position_excess_rad: f64,
    /// Steps that ended over the velocity limit.
    pub steps_over_velocity_limit: u64,
    /// When the first did (s).
    pub first_over_velocity_limit_s: Option<f64>,
    /// Largest |q̇| (rad/s).
    pub max_abs_velocity: f64,
}

impl LimitSummary {
    /// Lines for [`Summary::render`]: the joints that met a limit, or one line saying none did.
    pub fn render(&self) -> String {
        let enforced = if self.position_limits_enforced {
            "enforced"
        } else {
            "not enforced"
        };
        let hit: Vec<&JointLimitSummary> = self
            .joints
            .iter()
            .filter(|j| j.steps_at_position_limit > 0 || j.steps_over_velocity_limit > 0)
            .collect();
        if hit.is_empty() {
            return format!(
                "  joint limits: none reached (position limits {enforced}, velocity limits monitored) in {} steps\n",
                self.steps
            );
        }
        let mut s = format!("  joint limits (position limits {enforced}):\n");
        let t = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{v:.3} s"));
        for j in hit {
            let mut parts = Vec::new();
            if j.steps_at_position_limit > 0 {
                parts.push(format!(
                    "{} steps at a position limit {:?} rad (first {}, max excess {:.1e} rad)",
                    j.steps_at_position_limit,
                    j.position_limits.unwrap_or([f64::NAN; 2]),
                    t(j.first_at_position_limit_s),
                    j.max_position_excess_rad
                ));
            }
            if j.steps_over_velocity_limit > 0 {
                parts.push(format!(
                    "{} steps over {} rad/s (first {}, peak {:.3} rad/s)",
                    j.steps_over_velocity_limit,
                    j.velocity_limit,
                    t(j.first_over_velocity_limit_s),
                    j.max_abs_velocity
                ));
            }
            s += &format!("    {}: {}\n", j.name, parts.join("; "));
        }
        s
    }
}

impl From<&vs_plant::LimitReport> for LimitSummary {
    fn from(r: &vs_plant::LimitReport) -> Self {
        Self {
            position_limits_enforced: r.position_limits_enforced,
            steps: r.steps,
            joints: r
                .joints
                .iter()
                .map(|j| JointLimitSummary {
                    name: j.name.clone(),
                    position_limits: j.position_limits,
                    velocity_limit: j.velocity_limit,
                    steps_at_position_limit: j.steps_at_position_limit,
                    first_at_position_limit_s: j.first_at_position_limit,
                    max_position_excess_rad: j.max_position_excess,
                    steps_over_velocity_limit: j.steps_over_velocity_limit,
                    first_over_velocity_limit_s: j.first_over_velocity_limit,
                    max_abs_velocity: j.max_abs_velocity,
                })
                .collect(),
        }
    }
}

impl Summary {
    /// A human-readable block for stdout.
    pub fn render(&self) -> String {
        let f = |v: Option<f64>| v.map_or("never".to_string(), |v| format!("{v:.3} s"));
        let mut s = String::new();
        s += &format!(
            "scenario {}  controller {}\n",
            self.scenario, self.controller
        );
        s += &format!(
            "  convergent time (avg error < {} px): {}   stays below from: {}\n",
            self.threshold_px,
            f(self.convergent_time_s),
            f(self.settled_time_s)
        );
        s += &format!(
            "  error: initial {:.2} px, final {:.4} px, RMS {:.3} px, RMS last 10 s {:.4} px\n",
            self.initial_error_px,
            self.final_error_px,
            self.rms_error_px,
            self.rms_error_last_10s_px
        );
        s += &format!(
            "  peak |τ| per joint (N·m): {}   clamped joint-steps: {} ({:.3} %)\n",
            self.peak_torque
                .iter()
                .map(|v| format!("{v:.2}"))
                .collect::<Vec<_>>()
                .join(" "),
            self.clamp_events,
            100.0 * self.clamp_fraction
        );
        s += &format!(
            "  frames {} (dropped {}), feature-frames not visible: {}\n",
            self.frames, self.frames_dropped, self.features_lost
        );
        if self.frames_frozen + self.frames_withheld > 0 {
            s += &format!(
                "  camera faults: {} frames frozen, {} withheld\n",
                self.frames_frozen, self.frames_withheld
            );
        }
        s += &self.render_warnings();
        for c in &self.period2_cycles {
            s += &format!("  warning: {}\n", c.render());
        }
        s += &self.chatter.render();
        if self.command_timeout_steps > 0 {
            s += &format!(
                "  warning: the driver's command timeout dropped the command on {} physics steps\n",
                self.command_timeout_steps
            );
        }
        s += &self.limits.render();
        for f in &self.faults {
            s += &format!("  fault {}: {}\n", f.index, f.render());
        }
        if let Some(e) = &self.energy_balance {
            s += &format!(
                "  energy balance: E(0) {:.3} J, largest E − E(0) − W⁺ {:.3e} J at {:.2} s ({} checks; {:.1} J put in, {:.1} J through the joints)\n",
                e.initial_j,
                e.max_excess_j,
                e.max_excess_t,
                e.checks,
                e.energy_in_j,
                e.energy_through_joints_j
            );
        }
        if let (Some(inc), Some((a, b))) = (self.lyapunov_max_increase, self.lyapunov_start_end) {
            s +=
                &format!("  Lyapunov V (52): {a:.4e} → {b:.4e}, largest step increase {inc:.3e}\n");
        }
        s += &format!(
            "  simulated {:.3} s in {:.2} s wall (real-time factor {:.1}), {} physics steps\n",
            self.simulated_s, self.wall_s, self.real_time_factor, self.steps
        );
        if let Some(t) = &self.trace {
            s += &format!("  trace: {t}\n");
        }
        if let Some(r) = &self.rrd {
            s += &format!("  rerun recording: {r}\n");
        }
        if let Some(e) = &self.stopped_early {
            s += &format!(
                "  STOPPED EARLY{}: {e}\n",
                if self.interrupted {
                    " (interrupted)"
                } else {
                    ""
                }
            );
        }
        s += &format!(
            "  complete: {}   interrupted: {}\n",
            self.complete, self.interrupted
        );
        for n in &self.notes {
            s += &format!("  note: {n}\n");
        }
        s
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn only_what_changes_the_figures_is_a_warning() {
        let mut summary = Summary::default();
        summary
            .warnings
            .insert("NearSingularJacobian".into(), 28_683);
        summary.warnings.insert("FeatureLost".into(), 3);
        let pinv = vs_control::PinvDamping {
            mu2: 0.0,
            sigma_threshold: 0.0014,
            mu_max: 0.007,
        };
        summary.telemetry = RunTelemetry::of(&summary.warnings, 49_500, Some(pinv));
        let telemetry = &summary.telemetry;
        assert_eq!(telemetry.counts.len(), 1);
        assert!((telemetry.counts["NearSingularJacobian"].fraction - 0.579_454).abs() < 1e-6);
        let text = summary.render();
        let lines: Vec<&str> = text.lines().collect();
        let warnings: Vec<&&str> = lines
            .iter()
            .filter(|l| l.starts_with("  warning:"))
            .collect();
        assert_eq!(warnings.len(), 1, "{text}");
        assert!(warnings[0].contains("FeatureLost on 3 control updates: a feature"));
        let damping = lines
            .iter()
            .find(|l| l.contains("NearSingularJacobian"))
            .unwrap();
        assert!(
            damping.starts_with("  telemetry, not a warning:"),
            "{damping}"
        );
        for part in [
            "28683 of 49500 (57.9 %)",
            "sigma_threshold = 1.400e-3",
            "mu_max = 7.000e-3",
            "lower sigma_threshold or mu_max",
        ] {
            assert!(damping.contains(part), "{part} missing: {damping}");
        }
        // The JSON keeps the summary's fields and adds the structured telemetry.
        let json = serde_json::to_value(&summary).unwrap();
        assert_eq!(json["warnings"]["NearSingularJacobian"], 28_683);
        assert_eq!(json["telemetry"]["control_updates"], 49_500);
        assert_eq!(json["telemetry"]["pinv"]["sigma_threshold"], 0.0014);
    }

    #[test]
    fn every_kind_has_a_name_and_advice() {
        for k in vs_control::WarningKind::ALL {
            assert_eq!(k.name(), format!("{k:?}"));
            assert_eq!(vs_control::WarningKind::from_name(k.name()), Some(k));
            assert!(
                k.advice().contains("; "),
                "{k:?}: what to do after the reason"
            );
        }
    }
}
