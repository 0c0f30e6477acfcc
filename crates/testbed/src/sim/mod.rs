//! The simulation as a library: immutable [`Models`], a cloneable [`SimState`], and a staged
//! [`Simulation::step`] watched by [`Observer`]s. The CLI, the studies, the bench and the tests
//! all drive this one loop.
//!
//! One physics step, in order (each stage a small function with its own timer, [`STAGES`]):
//! 1. **sense** the encoders (q, q̇ at t);
//! 2. **check**: the watchdog on q, q̇ and the energy balance;
//! 3. **sense** the camera when a frame is due (occlusion rays, faults' occlusion; with
//!    `sensor.kind = "rendered"` the rendered image of the true scene and the tracker's
//!    centroids; the sensor's noise and queue) and take what it delivers (faults' freeze and drop, the watchdog on the
//!    pixels);
//! 4. **truth**: y_d(t) and the true projection, at control updates and where an observer asks;
//! 5. **control** when an update is due (the torque is held in between, zero-order hold): the
//!    controller sees encoders (after encoder faults), pixels, their age and y_d, nothing else;
//!    the watchdog checks the torque and the controller's signals;
//! 6. **actuate**: the torque to the plant (clamped), the Lyapunov check (52) where asked, the
//!    running measures, then the faults' disturbance and payload for the coming step;
//! 7. **record**: every observer sees the step;
//! 8. **integrate**: the plant steps by dt.
//!
//! A stop (watchdog, controller or plant failure, the user's flag) ends the run at that point:
//! the observers' [`Observer::finish`] still runs, so a trace keeps every row written so far.
//!
//! The watchdog and the faults are stages, not observers: the watchdog must veto a non-finite
//! torque before it reaches the plant, and the faults change what the sensor and the plant do.
//!
//! ```
//! use testbed::sim::Simulation;
//! use vs_control::{ControlError, ControlInput, ControlOutput, Controller, Telemetry};
//!
//! /// A user's proportional image-space law: gravity from the dynamics prior, joint damping,
//! /// and the first feature's u error fed back to the base joint.
//! #[derive(Clone)]
//! struct Proportional { model: vs_robot::RobotModel, theta: nalgebra::DVector<f64>, k: f64 }
//!
//! impl Controller for Proportional {
//!     fn name(&self) -> &str { "user P" }
//!     fn update(&mut self, i: &ControlInput<'_>) -> Result<ControlOutput, ControlError> {
//!         let g = self.model.gravity_torques(i.q, &self.theta).unwrap();
//!         let e = i.pixels[0].map_or(0.0, |p| p[0] - i.desired.y[0][0]);
//!         let tau = (0..i.q.len())
//!             .map(|j| g[j] - 2.0 * i.dq[j] - if j == 0 { self.k * e } else { 0.0 })
//!             .collect();
//!         Ok(ControlOutput { tau, warnings: vec![] })
//!     }
//!     fn telemetry(&self) -> Telemetry { Telemetry::default() }
//! }
//!
//! let mut world = testbed::load_world("eth_cam2", &testbed::repo_root()).unwrap();
//! let theta = world.model.inertial_parameters() * 0.8; // the user's prior, not the truth
//! world.controller = Box::new(Proportional { model: world.model.clone(), theta, k: 1e-3 });
//! let mut sim = Simulation::new(world, Default::default()).unwrap();
//! sim.run_until(0.5).unwrap();
//! let s = sim.summary();
//! assert_eq!(s.controller, "user P");
//! assert!((s.simulated_s - 0.5).abs() < 1e-9 && s.final_error_px.is_finite());
//! ```

mod observe;
mod profile;
mod stages;
mod state;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result};

pub use observe::{Observer, StepEvent};
pub use profile::{PLANT_STAGE, STAGES, Stage, StageTimes};
pub use state::{LyapunovTrack, Metrics, Models, Rates, Signals, SimState};

use crate::faults::Faults;
use crate::rendered::RenderedCamera;
use crate::setup::World;
use crate::summary::{LimitSummary, Summary};
use crate::watchdog::Watchdog;
use profile::StageClock;

/// Convergence threshold of the paper: average pixel error of the four features below 10 px.
pub const CONVERGENCE_PX: f64 = 10.0;

/// How a simulation is evaluated (not what it simulates: that is the scenario).
#[derive(Clone, Debug)]
pub struct SimOptions {
    /// End of the run (s); `None`: the scenario's duration.
    pub duration: Option<f64>,
    /// Evaluate the Lyapunov function (52) (it needs H(q) of the plant: a diagnostic, not part
    /// of the loop a real controller runs).
    pub lyapunov: bool,
    /// Evaluate it every this many control updates (1: every update; 0: at the recording's
    /// series rate, as the CLI does).
    pub lyapunov_every: u64,
    /// Time each stage ([`STAGES`]).
    pub profile: bool,
    /// Set to stop the run at the end of the current step; the data so far is kept.
    pub stop: Arc<AtomicBool>,
}

impl Default for SimOptions {
    fn default() -> Self {
        Self {
            duration: None,
            lyapunov: true,
            lyapunov_every: 1,
            profile: false,
            stop: Arc::new(AtomicBool::new(false)),
        }
    }
}

/// Where a simulation stands after a step.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum StepStatus {
    /// More steps to go.
    Running,
    /// It reached its end.
    Finished,
    /// It was stopped (watchdog, failure, the user): [`Summary::stopped_early`] says why.
    Stopped,
}

/// A run in progress: shared models, its state, its observers.
pub struct Simulation {
    models: Arc<Models>,
    state: SimState,
    observers: Vec<Box<dyn Observer>>,
    started: bool,
    end_step: u64,
    lyapunov: bool,
    lyapunov_every: u64,
    stop: Arc<AtomicBool>,
    clock: StageClock,
    wall_s: f64,
    notes: Vec<String>,
}

impl Simulation {
    /// A simulation of a built world from its initial state.
    pub fn new(world: World, options: SimOptions) -> Result<Self> {
        let watchdog = Watchdog::new(&world)?;
        let World {
            name,
            loaded,
            model,
            plant,
            scene,
            obstacles,
            sensor,
            continuous_camera,
            controller,
            scheme: _,
            rendered_sensor,
            truth,
            trajectory,
            steps_per_control,
            resolved,
            notes,
        } = world;
        let sc = &loaded.scenario;
        let nf = scene.rig().feature_count();
        let n = model.dof();
        let faults =
            Faults::new(&sc.faults, n, nf).with_context(|| loaded.path.display().to_string())?;
        let rates = Rates {
            dt: sc.plant.dt,
            steps_per_control: steps_per_control as u64,
            continuous_camera,
            control_on_frames: sc.controller.update_on == vs_scenario::UpdateOn::Frame,
        };
        let desired = trajectory.sample(scene.rig(), 0.0);
        let mut resolved = resolved;
        let rendered = match rendered_sensor {
            None => None,
            Some(config) => {
                let camera = RenderedCamera::new(&config, scene.rig(), sc.seed)
                    .with_context(|| format!("{}: field `sensor`", loaded.path.display()))?;
                // The resolved scenario gains the rendered camera's every setting.
                if let Some(obj) = resolved.get_mut("sensor").and_then(|v| v.as_object_mut()) {
                    obj.insert("kind".into(), serde_json::json!("rendered"));
                    obj.insert("rendered".into(), serde_json::to_value(&config)?);
                    obj.insert(
                        "render_seed".into(),
                        serde_json::json!(sc.seed ^ crate::rendered::RENDER_STREAM),
                    );
                }
                Some(camera)
            }
        };
        let state = SimState {
            step: 0,
            theta_d: truth.theta_d.clone(),
            plant,
            sensor,
            rendered,
            controller,
            faults,
            watchdog,
            signals: Signals {
                pixels: vec![None; nf],
                desired,
                true_px: vec![None; nf],
                depths: vec![f64::NAN; nf],
                err_avg: f64::NAN,
                ..Signals::default()
            },
            metrics: Metrics {
                peak_torque: vec![0.0; n],
                ..Metrics::default()
            },
        };
        let models = Arc::new(Models {
            name,
            loaded,
            model,
            scene,
            obstacles,
            truth,
            trajectory,
            rates,
            resolved,
            notes,
        });
        Ok(Self::resume(models, state, options))
    }

    /// A simulation continuing from `state` (a fork or a checkpoint of a run of `models`).
    pub fn resume(models: Arc<Models>, state: SimState, options: SimOptions) -> Self {
        let duration = options.duration.unwrap_or(models.loaded.scenario.duration);
        let end_step = models.step_at(duration);
        let rec = &models.loaded.scenario.recording;
        let series_every = models.step_at(1.0 / rec.series_hz).max(1);
        let lyapunov_every = match options.lyapunov_every {
            0 => (series_every / models.rates.steps_per_control).max(1),
            k => k,
        };
        Self {
            notes: models.notes.clone(),
            models,
            state,
            observers: Vec::new(),
            started: false,
            end_step,
            lyapunov: options.lyapunov,
            lyapunov_every,
            stop: options.stop,
            clock: StageClock::new(options.profile),
            wall_s: 0.0,
        }
    }

    /// The shared models.
    pub fn models(&self) -> &Arc<Models> {
        &self.models
    }

    /// The current state (clone it to fork or checkpoint the run).
    pub fn state(&self) -> &SimState {
        &self.state
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.state.time(&self.models)
    }

    /// The step at which the run ends.
    pub fn end_step(&self) -> u64 {
        self.end_step
    }

    /// Attaches an observer (before or between steps).
    pub fn observe(&mut self, observer: impl Observer) {
        self.observers.push(Box::new(observer));
        self.started = false;
    }

    /// Detaches the first observer of type `O` and gives it back.
    pub fn take_observer<O: Observer>(&mut self) -> Option<O> {
        let k = self
            .observers
            .iter()
            .position(|o| (o.as_ref() as &dyn std::any::Any).is::<O>())?;
        let o: Box<dyn std::any::Any> = self.observers.remove(k);
        o.downcast::<O>().ok().map(|b| *b)
    }

    /// The first observer of type `O`.
    pub fn observer<O: Observer>(&self) -> Option<&O> {
        self.observers
            .iter()
            .find_map(|o| (o.as_ref() as &dyn std::any::Any).downcast_ref::<O>())
    }

    /// Adds a note to the summary.
    pub fn note(&mut self, note: String) {
        self.notes.push(note);
    }

    /// Whether the run has ended (reached its end or was stopped).
    pub fn done(&self) -> bool {
        self.state.stopped() || self.state.step >= self.end_step
    }

    /// Runs until simulated time `t` (rounded to a step), the end, or a stop.
    pub fn run_until(&mut self, t: f64) -> Result<StepStatus> {
        self.run_to_step(self.models.step_at(t))
    }

    /// Runs to the end (or a stop).
    pub fn run_to_end(&mut self) -> Result<StepStatus> {
        self.run_to_step(self.end_step)
    }

    /// Steps until step `target` (at most the end) or a stop.
    fn run_to_step(&mut self, target: u64) -> Result<StepStatus> {
        let target = target.min(self.end_step);
        let mut status = self.status();
        while self.state.step < target && status == StepStatus::Running {
            status = self.step()?;
        }
        Ok(status)
    }

    fn status(&self) -> StepStatus {
        if self.state.stopped() {
            StepStatus::Stopped
        } else if self.state.step >= self.end_step {
            StepStatus::Finished
        } else {
            StepStatus::Running
        }
    }

    /// One physics step through the stages (see the module doc). Errors are failures of the
    /// testbed itself (an observer's I/O, a geometry query); a stop of the run is a status.
    pub fn step(&mut self) -> Result<StepStatus> {
        let status = self.status();
        if status != StepStatus::Running {
            return Ok(status);
        }
        if !self.started {
            for o in &mut self.observers {
                o.start(&self.models, &self.state)?;
            }
            self.started = true;
        }
        let start = Instant::now();
        let r = self.staged_step();
        self.wall_s += start.elapsed().as_secs_f64();
        r?;
        Ok(self.status())
    }

    /// The summary of the run so far.
    pub fn summary(&self) -> Summary {
        let m = &self.state.metrics;
        let st = &self.state;
        let dt = self.models.rates.dt;
        let step = st.step;
        let n = self.models.model.dof();
        let simulated_s = step as f64 * dt;
        // Over the last 10 s actually run (a run stopped early included).
        let tail_start = simulated_s - 10.0;
        let (sum, k) = m
            .tail
            .iter()
            .filter(|&&(t, _)| t >= tail_start)
            .fold((0.0, 0u64), |(s, k), &(_, e2)| (s + e2, k + 1));
        let clamp_events = st.plant.clamp_events();
        let (frames_frozen, frames_withheld) = st.faults.frame_counts();
        Summary {
            scenario: self.models.name.clone(),
            controller: st.controller.name().to_string(),
            simulated_s,
            convergent_time_s: m.convergent_time_s,
            settled_time_s: m.below_since,
            threshold_px: CONVERGENCE_PX,
            initial_error_px: m.initial_error_px,
            final_error_px: st.signals.err_avg,
            rms_error_px: if m.count > 0 {
                (m.sum_sq / m.count as f64).sqrt()
            } else {
                f64::NAN
            },
            rms_error_last_10s_px: if k > 0 {
                (sum / k as f64).sqrt()
            } else {
                f64::NAN
            },
            peak_torque: m.peak_torque.clone(),
            clamp_events,
            clamp_fraction: clamp_events as f64 / (step.max(1) * n as u64) as f64,
            features_lost: m.features_lost,
            frames: m.frames,
            frames_dropped: st.sensor.dropped_frames(),
            frames_frozen,
            frames_withheld,
            warnings: m.warnings.clone(),
            lyapunov_max_increase: m
                .lyapunov
                .max_increase
                .is_finite()
                .then_some(m.lyapunov.max_increase),
            lyapunov_start_end: m.lyapunov.start.zip(m.lyapunov.last),
            stopped_early: m.stopped_early.clone(),
            complete: m.stopped_early.is_none() && step >= self.end_step,
            interrupted: m.interrupted,
            watchdog: m.watchdog.clone(),
            energy_balance: st.watchdog.energy_balance(),
            faults: st.faults.reports(simulated_s),
            limits: LimitSummary::from(st.plant.limit_report()),
            wall_s: self.wall_s,
            real_time_factor: simulated_s / self.wall_s.max(1e-9),
            steps: step,
            trace: None,
            rrd: None,
            notes: self.notes.clone(),
        }
    }

    /// The stage times so far, when profiling.
    pub fn stage_times(&self) -> Option<StageTimes> {
        self.clock.report(self.wall_s, self.state.step, self.time())
    }

    /// Ends the run: every observer's [`Observer::finish`], then the summary. Observers stay
    /// attached ([`Self::take_observer`] gets them back).
    pub fn finish(&mut self) -> Result<Summary> {
        let mut summary = self.summary();
        // Every observer finishes (a trace is renamed) even when an earlier one fails.
        let mut first_error = None;
        for o in &mut self.observers {
            if let Err(e) = o.finish(&self.models, &self.state, &mut summary) {
                first_error.get_or_insert(e);
            }
        }
        match first_error {
            Some(e) => Err(e),
            None => Ok(summary),
        }
    }

    /// Whether the user's stop flag is set.
    fn stop_requested(&self) -> bool {
        self.stop.load(Ordering::Relaxed)
    }
}
