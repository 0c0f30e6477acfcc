//! The simulation as a library: immutable [`Models`], a cloneable [`SimState`], and a staged
//! [`Simulation::step`] watched by [`Observer`]s. The CLI, the studies, the bench and the tests
//! all drive this one loop.
//!
//! One physics step, in order (`stages::step`; each stage a function of the parts of the
//! state it reads and writes, with its own timer, [`STAGES`]):
//! 1. **sense** the encoders: q, q̇ of the [`crate::faults::FaultedPlant`] at t;
//! 2. **check**: the watchdog on q, q̇ and the energy balance (before any geometry sees q);
//! 3. **sense** the camera: a frame of the true scene when one is due (occlusion rays, or the
//!    rendered image and the tracker's centroids) and the frame delivered, both through the
//!    [`crate::faults::FaultedCamera`] (occlusion, freeze, drop); the watchdog on its pixels;
//! 4. **truth**: y_d(t) and the true projection, at control updates and where an observer asks;
//! 5. **control** when an update is due ([`Rates`]: the control rate and the zero-order hold,
//!    the torque held in between): the controller sees the encoders (through the plant's
//!    encoder faults), the held pixels, their age and y_d, nothing else; the watchdog vetoes
//!    its command (a failed update, a non-finite τ, its signals) before the plant gets it;
//! 6. **actuate**: the torque to the plant (clamped), the Lyapunov check (52) where asked, the
//!    running measures, then the plant faults' disturbance and payload for the coming step;
//! 7. **record**: every observer sees the step;
//! 8. **integrate**: the plant steps by dt (its work into the energy ledger).
//!
//! A stop (watchdog, controller or plant failure, the user's flag) ends the run at that point:
//! the observers' [`Observer::finish`] still runs, so a trace keeps every row written so far.
//!
//! The watchdog and the faults are part of the loop, not observers: the watchdog must veto a
//! non-finite torque before it reaches the plant, and the faults change what the sensor and the
//! plant do.
//!
//! ```
//! use vs_sim::{Models, Simulation};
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
//! // The repository root: the scenarios and assets this crate's tests read.
//! let root = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("../..");
//! let models = Models::load("eth_cam2", &root).unwrap();
//! // The user's prior: the URDF the controller reads, its masses scaled, never the truth.
//! let model = models.prior.model.clone();
//! let theta = model.inertial_parameters() * 0.8;
//! let user = Box::new(Proportional { model, theta, k: 1e-3 });
//! let mut sim = Simulation::with_controller(models, user, Default::default()).unwrap();
//! sim.run_until(0.5).unwrap();
//! let s = sim.summary();
//! assert_eq!(s.controller, "user P");
//! assert!((s.simulated_s - 0.5).abs() < 1e-9 && s.final_error_px.is_finite());
//! ```

mod driver;
mod hold;
mod observe;
mod profile;
mod stages;
mod state;

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::Result;

pub use observe::{Observer, StepEvent};
pub use profile::{PLANT_STAGE, STAGES, Stage, StageTimes};
pub use state::{DriverState, LyapunovTrack, Metrics, Models, Rates, Signals, SimState};

use crate::summary::{LimitSummary, RunTelemetry, Summary};
use profile::StageClock;
use vs_control::Controller;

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
    /// A simulation of `models` from its initial state, with the scenario's controller (from
    /// the controller factory, [`Models::controller`]).
    pub fn new(models: impl Into<Arc<Models>>, options: SimOptions) -> Result<Self> {
        let models = models.into();
        let controller = models.controller();
        Self::with_controller(models, controller, options)
    }

    /// A simulation of `models` from its initial state with another controller (a user's, a
    /// Python one, a sabotaged one in a test).
    pub fn with_controller(
        models: impl Into<Arc<Models>>,
        controller: Box<dyn Controller>,
        options: SimOptions,
    ) -> Result<Self> {
        let models = models.into();
        if models.rates.split_loop && !controller.splits() {
            anyhow::bail!(
                "{}: field `controller.update_on`: \"split\" needs a controller with an image and a joint stage; `{}` has none",
                models.scenario_file.display(),
                controller.name()
            );
        }
        let state = SimState::initial(&models, controller)?;
        Ok(Self::resume(models, state, options))
    }

    /// A simulation continuing from `state` (a fork or a checkpoint of a run of `models`).
    pub fn resume(models: Arc<Models>, state: SimState, options: SimOptions) -> Self {
        let duration = options.duration.unwrap_or(models.duration);
        let end_step = models.step_at(duration);
        let rec = &models.recording;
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

    /// The stages of one step ([`stages::step`]); a stop becomes the state's `stopped_early`.
    fn staged_step(&mut self) -> Result<()> {
        self.clock.mark();
        let metrics = &mut self.state.metrics;
        if self.stop.load(Ordering::Relaxed) {
            let t = self.state.step as f64 * self.models.rates.dt;
            metrics.stopped_early = Some(format!("stopped by the user at t = {t:.3} s"));
            metrics.interrupted = true;
            return Ok(());
        }
        let eval = stages::Evaluation {
            lyapunov_every: self.lyapunov.then_some(self.lyapunov_every),
        };
        let r = stages::step(
            &self.models,
            &mut self.state,
            &mut self.observers,
            &eval,
            &mut self.clock,
        );
        let metrics = &mut self.state.metrics;
        match r {
            Ok(()) => Ok(()),
            Err(stages::Halt::Fail(e)) => Err(e),
            Err(stages::Halt::Stop(stages::Stop::Other(reason))) => {
                metrics.stopped_early = Some(reason);
                Ok(())
            }
            Err(stages::Halt::Stop(stages::Stop::Trip(trip))) => {
                metrics.stopped_early = Some(trip.to_string());
                metrics.watchdog = Some(trip);
                Ok(())
            }
        }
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
        let (frames_frozen, frames_withheld) = st.camera.frame_counts();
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
            frames_dropped: st.camera.sensor().dropped_frames(),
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
            energy_balance: st.watchdog.energy_balance(st.plant.energy()),
            faults: st.fault_log.reports(simulated_s, st.plant.payloads_fixed()),
            limits: LimitSummary::from(st.plant.limit_report()),
            wall_s: self.wall_s,
            real_time_factor: simulated_s / self.wall_s.max(1e-9),
            steps: step,
            trace: None,
            rrd: None,
            notes: self.notes.clone(),
            period2_cycles: m.period2.iter().flat_map(|d| d.cycles().cloned()).collect(),
            chatter: m.chatter.figures(),
            command_timeout_steps: st.driver.timed_out_steps,
            // The controller's warnings come with its updates, in the split loop its image stages.
            telemetry: RunTelemetry::of(
                &m.warnings,
                if self.models.rates.split_loop {
                    m.image_stages
                } else {
                    m.updates
                },
                st.controller.telemetry().pinv,
            ),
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
}
