//! What never changes in a run ([`Models`]) and what does ([`SimState`]), after MuJoCo's
//! model/data split: a state can be cloned to fork, checkpoint or roll out a run.

use std::collections::{BTreeMap, VecDeque};

use nalgebra::DVector;
use vs_control::{Controller, DesiredSample};
use vs_plant::Plant;
use vs_robot::RobotModel;
use vs_scenario::LoadedScenario;
use vs_vision::{BoxObstacle, CameraSensor, OcclusionScene, Rig, Visibility};

use crate::faults::Faults;
use crate::setup::Truth;
use crate::trajectory::CircleTrajectory;
use crate::watchdog::{Watchdog, WatchdogTrip};

/// The time base of a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rates {
    /// Physics step (s).
    pub dt: f64,
    /// Physics steps per control update (the torque is held in between).
    pub steps_per_control: u64,
    /// The camera observes at every control update instead of at its frame rate.
    pub continuous_camera: bool,
    /// The controller updates when a frame is delivered (and at t = 0), not on the clock.
    pub control_on_frames: bool,
}

/// The immutable part of a simulation, shared by every state forked from it.
#[derive(Clone)]
pub struct Models {
    /// Scenario name (file stem).
    pub name: String,
    /// The scenario as loaded.
    pub loaded: LoadedScenario,
    /// The robot model (URDF): the plant's truth and the controller's kinematic model.
    pub model: RobotModel,
    /// The true rig (camera, board, mounting) with its occluders.
    pub scene: OcclusionScene,
    /// The scenario's static boxes (also in `scene`), for the viewer.
    pub obstacles: Vec<BoxObstacle>,
    /// Plant truth for evaluation (θ_k, θ_z; θ_d before any payload): never the controller's.
    pub truth: Truth,
    /// Desired trajectory.
    pub trajectory: CircleTrajectory,
    /// Time base.
    pub rates: Rates,
    /// The fully resolved scenario, for the trace's JSON.
    pub resolved: serde_json::Value,
    /// Things done to the input worth saying (re-orthonormalised rotations).
    pub notes: Vec<String>,
}

impl Models {
    /// The true rig.
    pub fn rig(&self) -> &Rig {
        self.scene.rig()
    }

    /// Number of features.
    pub fn feature_count(&self) -> usize {
        self.rig().feature_count()
    }

    /// The physics step at time `t` (s), rounded.
    pub fn step_at(&self, t: f64) -> u64 {
        (t / self.rates.dt).round().max(0.0) as u64
    }
}

/// The signals of the current step, as the stages left them: what observers read.
#[derive(Clone, Debug, Default)]
pub struct Signals {
    /// Time of the step (s).
    pub t: f64,
    /// Plant q at t (true encoders; an `encoder_bias` fault changes only [`Self::control_q`]).
    pub q: Vec<f64>,
    /// Plant q̇ at t.
    pub dq: Vec<f64>,
    /// Last delivered pixel per feature (`None`: not visible).
    pub pixels: Vec<Option<[f64; 2]>>,
    /// Capture time of those pixels.
    pub pixel_time: f64,
    /// A frame arrived since the last control update.
    pub new_frame: bool,
    /// Visibility of the last captured frame.
    pub visibility: Vec<Visibility>,
    /// Desired trajectory at the last truth evaluation.
    pub desired: DesiredSample,
    /// True projection at the last truth evaluation (`None`: behind the camera).
    pub true_px: Vec<Option<[f64; 2]>>,
    /// True depths at the last truth evaluation (m).
    pub depths: Vec<f64>,
    /// Average true pixel error at the last truth evaluation (px).
    pub err_avg: f64,
    /// What the controller was given at the last update: q (after encoder faults).
    pub control_q: Vec<f64>,
    /// … its `dt`, `pixel_age` and `new_frame`.
    pub control_dt: f64,
    /// Age of the pixels at the last update (s).
    pub control_pixel_age: f64,
    /// Whether the last update's pixels were new.
    pub control_new_frame: bool,
    /// Time of the last control update (s).
    pub last_update_t: Option<f64>,
    /// V of (52) at this step's update, if evaluated.
    pub lyapunov: Option<f64>,
}

/// The Lyapunov check's running record.
#[derive(Clone, Copy, Debug)]
pub struct LyapunovTrack {
    /// V at the first evaluation.
    pub start: Option<f64>,
    /// V at the last evaluation.
    pub last: Option<f64>,
    /// Largest increase between evaluations (−∞ before the second).
    pub max_increase: f64,
}

impl Default for LyapunovTrack {
    fn default() -> Self {
        Self {
            start: None,
            last: None,
            max_increase: f64::NEG_INFINITY,
        }
    }
}

/// The running measures behind the summary.
#[derive(Clone, Debug, Default)]
pub struct Metrics {
    /// Average error at the first update (px).
    pub initial_error_px: f64,
    /// Σ e² and its count over the updates with a finite error.
    pub sum_sq: f64,
    /// Count of `sum_sq`.
    pub count: u64,
    /// (t, e²) of the last 10 s, for the RMS over the end of the run.
    pub tail: VecDeque<(f64, f64)>,
    /// First update with the error below the threshold.
    pub convergent_time_s: Option<f64>,
    /// Start of the current stretch below the threshold.
    pub below_since: Option<f64>,
    /// Largest |τ_j| applied.
    pub peak_torque: Vec<f64>,
    /// Feature-frames captured not visible.
    pub features_lost: u64,
    /// Frames delivered.
    pub frames: u64,
    /// Control updates with each warning kind.
    pub warnings: BTreeMap<String, u64>,
    /// Control updates so far.
    pub updates: u64,
    /// The Lyapunov check.
    pub lyapunov: LyapunovTrack,
    /// Why the run stopped before its end.
    pub stopped_early: Option<String>,
    /// The user stopped it.
    pub interrupted: bool,
    /// The watchdog's diagnosis.
    pub watchdog: Option<WatchdogTrip>,
}

/// Everything that changes in a run: clone it to fork or checkpoint.
#[derive(Clone)]
pub struct SimState {
    /// Physics steps taken.
    pub step: u64,
    /// The rapier multibody.
    pub plant: Plant,
    /// The camera's timing, noise and random stream.
    pub sensor: CameraSensor,
    /// With `sensor.kind = "rendered"`: the renderer, the tracker and the last frame, whose
    /// tracked centroids `sensor` delivers (issue 14). `None` for the analytic camera.
    pub rendered: Option<crate::rendered::RenderedCamera>,
    /// The controller and its estimates.
    pub controller: Box<dyn Controller>,
    /// The scenario's faults and their bookkeeping.
    pub faults: Faults,
    /// The numerical watchdog and its energy balance.
    pub watchdog: Watchdog,
    /// The plant's true θ_d (a payload changes it).
    pub theta_d: DVector<f64>,
    /// The current step's signals.
    pub signals: Signals,
    /// The summary's running measures.
    pub metrics: Metrics,
}

impl SimState {
    /// Simulated time (s).
    pub fn time(&self, models: &Models) -> f64 {
        self.step as f64 * models.rates.dt
    }

    /// Whether the run was stopped (by the watchdog, a failure or the user).
    pub fn stopped(&self) -> bool {
        self.metrics.stopped_early.is_some()
    }
}
