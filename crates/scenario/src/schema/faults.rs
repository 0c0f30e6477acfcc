//! `[[faults]]` and `[watchdog]`: what is injected into a run, and what stops one.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A fault injected into a run (`[[faults]]`, tagged by `kind`). Times are simulated seconds
/// from the start, within the scenario's duration. A window fault acts for `start ≤ t < end`; a
/// step fault (payload, encoder bias) acts from `start` to the end of the run. Joints and
/// features are numbered from 1, as in the trace columns (`tau1`…`tau6`, `u1`…`u4`) and the URDF
/// joint names. The controller is never told.
///
/// ```toml
/// [[faults]]
/// kind = "occlusion"   # feature 2 not visible for half a second
/// feature = 2
/// start = 3.0
/// end = 3.5
///
/// [[faults]]
/// kind = "payload"     # a 0.3 kg load picked up 5 cm in front of the tool at t = 4 s
/// start = 4.0
/// mass_kg = 0.3
/// offset_m = [0.0, 0.0, 0.05]
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum FaultSpec {
    /// Feature `feature` is lost: the sensor reports it not visible in the frames captured in
    /// the window (as an occluder would).
    Occlusion {
        /// Feature number, 1-based.
        feature: usize,
        /// Start (s).
        start: f64,
        /// End (s).
        end: f64,
    },
    /// The camera freezes: frames keep arriving on the frame clock, all with the image of the
    /// last frame delivered before `start` (the pixels stop updating).
    CameraFreeze {
        /// Start (s).
        start: f64,
        /// End (s).
        end: f64,
    },
    /// The camera drops out: no frame is delivered in the window (the controller keeps its last).
    CameraDrop {
        /// Start (s).
        start: f64,
        /// End (s).
        end: f64,
    },
    /// A point mass fixed to the end-effector at `start`: the plant's last link gains its mass,
    /// centre of mass and inertia; the controller's prior is unchanged.
    Payload {
        /// When it is picked up (s).
        start: f64,
        /// Mass (kg).
        mass_kg: f64,
        /// Its position in the tool frame (m).
        offset_m: [f64; 3],
    },
    /// An external torque on one joint in the window, added to the motor torque in the plant
    /// (after the effort clamp; the trace's `tau_dist` columns).
    TorqueDisturbance {
        /// Joint number, 1-based.
        joint: usize,
        /// Torque (N·m).
        torque_nm: f64,
        /// Start (s).
        start: f64,
        /// End (s).
        end: f64,
    },
    /// From `start` on, the controller reads joint `joint` as q + `bias_rad`; the plant, the
    /// camera and the trace keep the true q.
    EncoderBias {
        /// Joint number, 1-based.
        joint: usize,
        /// Offset added to the reading (rad).
        bias_rad: f64,
        /// Start (s).
        start: f64,
    },
}

impl FaultSpec {
    /// The `kind` as written in the file.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Occlusion { .. } => "occlusion",
            Self::CameraFreeze { .. } => "camera_freeze",
            Self::CameraDrop { .. } => "camera_drop",
            Self::Payload { .. } => "payload",
            Self::TorqueDisturbance { .. } => "torque_disturbance",
            Self::EncoderBias { .. } => "encoder_bias",
        }
    }

    /// When it starts (s).
    pub fn start(&self) -> f64 {
        match *self {
            Self::Occlusion { start, .. }
            | Self::CameraFreeze { start, .. }
            | Self::CameraDrop { start, .. }
            | Self::Payload { start, .. }
            | Self::TorqueDisturbance { start, .. }
            | Self::EncoderBias { start, .. } => start,
        }
    }

    /// When it ends (s); `None` for a step fault, which lasts to the end of the run.
    pub fn end(&self) -> Option<f64> {
        match *self {
            Self::Occlusion { end, .. }
            | Self::CameraFreeze { end, .. }
            | Self::CameraDrop { end, .. }
            | Self::TorqueDisturbance { end, .. } => Some(end),
            Self::Payload { .. } | Self::EncoderBias { .. } => None,
        }
    }

    /// Whether it acts at time t.
    pub fn active(&self, t: f64) -> bool {
        t >= self.start() && self.end().is_none_or(|e| t < e)
    }
}

/// The run loop's numerical watchdog (`[watchdog]`, every field optional). It stops a run with a
/// diagnosis naming the stage (plant, camera, controller, estimates, energy) and the time when:
/// q, q̇, a torque, a measured pixel or a controller signal is not finite; a depth estimate is
/// outside [depth_min, depth_max] by more than `depth_tolerance_m`; a parameter estimate's norm
/// exceeds `estimate_growth_factor` × its initial norm (plus 1); or the mechanical energy
/// (kinetic, with the armature, plus potential, of the true robot) exceeds its initial value plus
/// the energy the torques put in, ∫ max(τ·q̇, 0) dt with τ held and q̇ sampled at each physics
/// step, by more than `energy_margin_j` + `energy_margin_fraction` × that energy put in
/// (`crates/sim/src/watchdog.rs` says why energy taken out is not credited).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct WatchdogSpec {
    /// Whether the watchdog runs at all.
    pub enabled: bool,
    /// Rate of the costlier checks (estimates, controller signals, energy) (Hz); q, q̇, τ and
    /// pixels are checked whenever they are produced.
    pub check_hz: f64,
    /// A parameter estimate (θ̂_d, θ̂_k, θ̂_z) trips when its norm exceeds this factor times
    /// its initial norm, plus 1.
    pub estimate_growth_factor: f64,
    /// Slack on the controller's depth range (m).
    pub depth_tolerance_m: f64,
    /// Whether the energy balance is checked.
    pub energy: bool,
    /// Absolute slack of the energy balance (J).
    pub energy_margin_j: f64,
    /// Relative slack: a fraction of the energy put in, ∫ max(τ·q̇, 0) dt (the sampled work
    /// differs from the true work by O(K·dt/I) of it for a velocity gain K).
    pub energy_margin_fraction: f64,
}

impl Default for WatchdogSpec {
    fn default() -> Self {
        Self {
            enabled: true,
            check_hz: 100.0,
            estimate_growth_factor: 1e3,
            depth_tolerance_m: 1e-3,
            energy: true,
            energy_margin_j: 1.0,
            energy_margin_fraction: 0.1,
        }
    }
}
