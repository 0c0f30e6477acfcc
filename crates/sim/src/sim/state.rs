//! What never changes in a run ([`Models`]) and what does ([`SimState`]), after MuJoCo's
//! model/data split: a state can be cloned to fork, checkpoint or roll out a run.

use std::collections::{BTreeMap, VecDeque};
use std::path::PathBuf;
use std::sync::Arc;

use anyhow::Result;
use vs_control::{Controller, DesiredSample};
use vs_plant::Plant;
use vs_robot::RobotModel;
use vs_scenario::{DriverSpec, FaultSpec, RecordingSpec, WatchdogSpec};
use vs_vision::{BoxObstacle, CameraSensor, OcclusionScene, Rig, Visibility};

pub use super::driver::DriverState;
pub use super::hold::Rates;
use crate::chatter::ChatterMeter;
use crate::controllers::Scheme;
use crate::faults::{EnergyLedger, FaultLog, FaultedCamera, FaultedPlant};
use crate::period2::Period2Detector;
use crate::rendered::RenderedCamera;
use crate::setup::{ControllerPrior, Truth};
use crate::trajectory::CircleTrajectory;
use crate::watchdog::{Watchdog, WatchdogTrip, mechanical_energy};

/// What never changes in a run, compiled once from a scenario by [`Models::build`]: the
/// plant's truth (the arm as built, its physics, the true camera and board), the controller's
/// prior and scheme, the desired trajectory, the rates, the faults and the watchdog's
/// thresholds. Shared by every state forked from it; nothing in the loop reads the scenario.
#[derive(Clone)]
pub struct Models {
    /// Scenario name (file stem).
    pub name: String,
    /// The scenario file it was compiled from.
    pub scenario_file: PathBuf,
    /// Duration of the run (s).
    pub duration: f64,
    /// The plant's true robot model: the URDF as built (`plant.as_built`: link masses, bodies
    /// mounted on the tool). Its kinematics are the URDF's, which the controller reads; its
    /// inertials are the truth, which it never does.
    pub model: RobotModel,
    /// The URDF file (the viewer's meshes are resolved against it).
    pub urdf: PathBuf,
    /// Reflected rotor inertia per joint (kg·m²): the plant's, for the energy and (52).
    pub armature: Vec<f64>,
    /// The rapier multibody at its initial state.
    pub plant: Plant,
    /// The true rig (camera, board, mounting) with its occluders.
    pub scene: OcclusionScene,
    /// The scenario's static boxes (also in `scene`), for the viewer.
    pub obstacles: Vec<BoxObstacle>,
    /// The camera sensor at the start (frame clock, latency, noise, its seeded stream).
    pub sensor: CameraSensor,
    /// The rendered camera at the start, with `sensor.kind = "rendered"`.
    pub rendered: Option<RenderedCamera>,
    /// What the controller knows: its kinematic model, mounting, prior rig and θ̂_d(0).
    pub prior: ControllerPrior,
    /// q(0) (rad): the controller's first encoder reading, where a scheme may evaluate its
    /// prior image Jacobian.
    pub initial_q: Vec<f64>,
    /// The controller's scheme, parsed once by the controller registry (units resolved from
    /// the prior).
    pub scheme: Arc<dyn Scheme>,
    /// The scheme's controller as built from the prior, before its first update (every run
    /// starts from a clone: [`Self::controller`]).
    pub initial_controller: Box<dyn Controller>,
    /// Plant truth for evaluation (θ_k, θ_z; θ_d before any payload): never the controller's.
    pub truth: Truth,
    /// Desired trajectory.
    pub trajectory: CircleTrajectory,
    /// Time base.
    pub rates: Rates,
    /// The faults injected, checked against the robot and the board.
    pub faults: Vec<FaultSpec>,
    /// The watchdog's thresholds.
    pub watchdog: WatchdogSpec,
    /// Logging rates of the viewer.
    pub recording: RecordingSpec,
    /// The arm's driver and base (`[controller.driver]`: gravity compensation, timeout).
    pub driver: DriverSpec,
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
        self.rates.step_at(t)
    }

    /// The scenario's controller at the start: a clone of the one its scheme built from the
    /// prior when the scenario was compiled.
    pub fn controller(&self) -> Box<dyn Controller> {
        self.initial_controller.clone()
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
    /// The joint positions the encoders report to the controller at t (q plus any
    /// `encoder_bias`).
    pub reported_q: Vec<f64>,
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
    /// Time of the last control update (s); in the split loop, of its last image stage.
    pub last_update_t: Option<f64>,
    /// Split loop: whether this step runs the image stage (a frame delivered, or t = 0).
    pub image_due: bool,
    /// Split loop: the image stage's `dt` at its last run (the time since the one before).
    pub image_dt: f64,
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
    /// Control updates so far (in the split loop, every joint stage).
    pub updates: u64,
    /// Split loop: image stages so far (where the controller's warnings come from).
    pub image_stages: u64,
    /// The Lyapunov check.
    pub lyapunov: LyapunovTrack,
    /// Why the run stopped before its end.
    pub stopped_early: Option<String>,
    /// The user stopped it.
    pub interrupted: bool,
    /// The watchdog's diagnosis.
    pub watchdog: Option<WatchdogTrip>,
    /// Period-2 cycles of the commands ([`crate::period2`]): at every command, and (split loop)
    /// at every image stage.
    pub period2: Vec<Period2Detector>,
    /// The commands' chatter figures so far ([`crate::chatter`]), at every command.
    pub chatter: ChatterMeter,
}

/// Everything that changes in a run: clone it to fork or checkpoint.
#[derive(Clone)]
pub struct SimState {
    /// Physics steps taken.
    pub step: u64,
    /// The rapier multibody with the plant faults, its true θ_d and the energy put in.
    pub plant: FaultedPlant,
    /// The camera sensor (with `sensor.kind = "rendered"` the renderer, the tracker and the
    /// last frame, whose centroids it delivers) with the camera faults.
    pub camera: FaultedCamera,
    /// The controller and its estimates.
    pub controller: Box<dyn Controller>,
    /// How the run went around each fault.
    pub fault_log: FaultLog,
    /// The numerical watchdog.
    pub watchdog: Watchdog,
    /// The current step's signals.
    pub signals: Signals,
    /// The summary's running measures.
    pub metrics: Metrics,
    /// The arm's driver: the last command and when it came (`[controller.driver]`).
    pub driver: DriverState,
}

impl SimState {
    /// The state at t = 0 of a run of `models` with `controller` (the scenario's own from
    /// [`Models::controller`], or any other): the initial plant and camera with the faults,
    /// and the watchdog of that controller (E(0) where it checks the energy).
    pub fn initial(models: &Models, controller: Box<dyn Controller>) -> Result<Self> {
        let n = models.model.dof();
        let nf = models.feature_count();
        let plant0 = &models.plant;
        let initial_energy = if Watchdog::checks_energy(&models.watchdog) {
            let (kin, pot) = mechanical_energy(
                &models.model,
                &models.truth.theta_d,
                &models.armature,
                &plant0.q(),
                &plant0.dq(),
            )?;
            Some(kin + pot)
        } else {
            None
        };
        let depth_range = models.scheme.depth_limits();
        let watchdog = Watchdog::new(
            &models.watchdog,
            depth_range,
            controller.as_ref(),
            initial_energy,
        );
        let ledger = initial_energy.map(|e0| EnergyLedger::new(models.armature.clone(), e0));
        Ok(Self {
            step: 0,
            plant: FaultedPlant::new(
                plant0.clone(),
                &models.faults,
                models.truth.theta_d.clone(),
                ledger,
            ),
            camera: FaultedCamera::new(
                models.sensor.clone(),
                (models.rates.continuous_camera).then_some(models.rates.steps_per_control),
                models.rendered.clone(),
                &models.faults,
            ),
            controller,
            fault_log: FaultLog::new(&models.faults),
            watchdog,
            signals: Signals {
                pixels: vec![None; nf],
                desired: models.trajectory.sample(models.rig(), 0.0),
                true_px: vec![None; nf],
                depths: vec![f64::NAN; nf],
                err_avg: f64::NAN,
                ..Signals::default()
            },
            metrics: Metrics {
                peak_torque: vec![0.0; n],
                period2: std::iter::once("update")
                    .chain(models.rates.split_loop.then_some("frame"))
                    .map(|s| Period2Detector::new(n, s))
                    .collect(),
                chatter: ChatterMeter::new(n),
                ..Metrics::default()
            },
            driver: DriverState::default(),
        })
    }

    /// Simulated time (s).
    pub fn time(&self, models: &Models) -> f64 {
        self.step as f64 * models.rates.dt
    }

    /// Whether the run was stopped (by the watchdog, a failure or the user).
    pub fn stopped(&self) -> bool {
        self.metrics.stopped_early.is_some()
    }
}
