//! One run of a world to its end, as the CLI and the studies do it: a [`Simulation`] with the
//! observers [`RunOptions`] asks for. Physics at its dt, the controller at its rate with torques
//! held between updates (zero-order hold), the camera at its frame rate with its latency.
//! Deterministic for a seed. A stop (watchdog, failure, the user's flag) keeps every trace row
//! written so far, gives the trace its final name, and the summary says `complete: false` with
//! the diagnosis.

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::AtomicBool;

use anyhow::{Result, bail};
use vs_control::Controller;
use vs_recorder::{RerunSink, ServeOptions};

use crate::observers::{InputRecorder, RerunObserver, SampleObserver, TraceObserver};
pub use crate::observers::{RecordedInput, Sample, trace_columns};
pub use crate::sim::{CONVERGENCE_PX, PLANT_STAGE, STAGES, StageTimes};
use crate::sim::{Models, SimOptions, Simulation};
pub use crate::summary::{
    JointLimitSummary, LimitSummary, PinvSettings, RunTelemetry, Summary, TelemetryCount,
};

/// What to record and when to stop.
#[derive(Clone, Debug)]
pub struct RunOptions {
    /// CSV trace path (a JSON of the resolved scenario is written beside it).
    pub trace: Option<PathBuf>,
    /// Write one trace row every this many physics steps.
    pub trace_every: usize,
    /// Rerun sink.
    pub rerun: RerunSink,
    /// Where to save the `.rrd` if the viewer cannot be reached.
    pub rerun_fallback: PathBuf,
    /// Override of the scenario's duration (s).
    pub duration: Option<f64>,
    /// Set to stop the run early; the data so far is kept.
    pub stop: Arc<AtomicBool>,
    /// Evaluate the Lyapunov function (52) (it needs H(q) of the plant: a diagnostic, not part
    /// of the loop a real controller runs).
    pub lyapunov: bool,
    /// Evaluate it every this many control updates (1: every update; 0: at the recording's
    /// series rate, as the CLI does).
    pub lyapunov_every: u64,
    /// Time each stage of the loop ([`STAGES`]) into [`RunResult::stages`].
    pub profile: bool,
    /// Keep every controller input in [`RunResult::inputs`] (for replaying in benchmarks).
    pub record_inputs: bool,
    /// Keep [`RunResult::samples`] (tests and studies read them; the CLI does not).
    pub keep_samples: bool,
    /// Folders the URDF's `package://` visual meshes are looked for in, for the viewer only
    /// ([`crate::meshes`]); empty: the links are drawn as their capsules.
    pub mesh_path: Vec<PathBuf>,
}

impl Default for RunOptions {
    fn default() -> Self {
        Self {
            trace: None,
            trace_every: 1,
            rerun: RerunSink::Disabled,
            rerun_fallback: PathBuf::from("out/run.rrd"),
            duration: None,
            stop: Arc::new(AtomicBool::new(false)),
            lyapunov: true,
            lyapunov_every: 1,
            profile: false,
            record_inputs: false,
            keep_samples: true,
            mesh_path: Vec::new(),
        }
    }
}

impl RunOptions {
    /// The evaluation options of the simulation.
    pub fn sim_options(&self) -> SimOptions {
        SimOptions {
            duration: self.duration,
            lyapunov: self.lyapunov,
            lyapunov_every: self.lyapunov_every,
            profile: self.profile,
            stop: self.stop.clone(),
        }
    }
}

/// Where a run's Rerun data goes (the CLI's `--rerun`).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum RerunMode {
    /// Spawn a viewer (falls back to saving an .rrd when none can be started).
    Spawn,
    /// Connect to a running viewer.
    Connect,
    /// Host Rerun's gRPC server in this process for viewers to connect to (a headless server
    /// watched from a laptop through an SSH tunnel): [`CliRun::serve`].
    Serve,
    /// Save an .rrd file.
    Save,
    /// No Rerun output.
    None,
}

impl RerunMode {
    /// The mode of its name: `spawn`, `connect`, `serve`, `save` or `none`.
    pub fn parse(s: &str) -> Result<Self> {
        Ok(match s {
            "spawn" => Self::Spawn,
            "connect" => Self::Connect,
            "serve" => Self::Serve,
            "save" => Self::Save,
            "none" => Self::None,
            _ => bail!("rerun mode `{s}`: expected spawn, connect, serve, save or none"),
        })
    }
}

/// One run as the CLI asks for it (`testbed --scenario NAME` and its flags); the Python package
/// makes its runs through the same [`CliRun::options`].
#[derive(Clone, Debug)]
pub struct CliRun {
    /// `--rerun`.
    pub rerun: RerunMode,
    /// `--connect-url`, for [`RerunMode::Connect`].
    pub connect_url: String,
    /// `--serve-bind`, `--serve-port`, `--serve-memory-limit`, for [`RerunMode::Serve`].
    pub serve: ServeOptions,
    /// `--rrd`: the file of [`RerunMode::Save`] and the fallback (default `out/NAME.rrd` under
    /// the repository root).
    pub rrd: Option<PathBuf>,
    /// `--trace`.
    pub trace: Option<PathBuf>,
    /// `--trace-every`.
    pub trace_every: usize,
    /// `--duration`.
    pub duration: Option<f64>,
    /// `--mesh-path` (or `ROS_PACKAGE_PATH`, [`crate::meshes::mesh_path`]).
    pub mesh_path: Vec<PathBuf>,
}

impl CliRun {
    /// The run options of world `world_name` (the .rrd's directory is created): Rerun as asked,
    /// the Lyapunov check at the series rate, no samples kept (the CLI prints the summary).
    pub fn options(
        &self,
        world_name: &str,
        root: &Path,
        stop: Arc<AtomicBool>,
    ) -> Result<RunOptions> {
        let default_rrd = root.join("out").join(format!("{world_name}.rrd"));
        let rrd = self.rrd.clone().unwrap_or(default_rrd);
        let sink = match self.rerun {
            RerunMode::Spawn => RerunSink::Spawn,
            RerunMode::Connect => RerunSink::Connect {
                url: self.connect_url.clone(),
            },
            RerunMode::Serve => RerunSink::Serve(self.serve.clone()),
            RerunMode::Save => RerunSink::Save { path: rrd.clone() },
            RerunMode::None => RerunSink::Disabled,
        };
        if let Some(dir) = rrd.parent() {
            std::fs::create_dir_all(dir)?;
        }
        Ok(RunOptions {
            trace: self.trace.clone(),
            trace_every: self.trace_every.max(1),
            rerun: sink,
            rerun_fallback: rrd,
            duration: self.duration,
            stop,
            lyapunov: true,
            lyapunov_every: 0, // at the series rate (100 Hz): a check, not per-step work
            profile: false,
            record_inputs: false,
            keep_samples: false, // the CLI prints the summary; samples are for tests and studies
            mesh_path: self.mesh_path.clone(),
        })
    }
}

/// A finished run: its summary and what its observers kept.
pub struct RunResult {
    /// Summary.
    pub summary: Summary,
    /// One sample per control update (when [`RunOptions::keep_samples`]).
    pub samples: Vec<Sample>,
    /// Time per stage, when [`RunOptions::profile`] is set.
    pub stages: Option<StageTimes>,
    /// Every controller input, when [`RunOptions::record_inputs`] is set.
    pub inputs: Vec<RecordedInput>,
}

/// A simulation of `models` with the scenario's controller and the observers `options` asks
/// for attached.
pub fn simulation(models: Models, options: &RunOptions) -> Result<Simulation> {
    let controller = models.controller();
    simulation_with_controller(models, controller, options)
}

/// [`simulation`] with another controller.
pub fn simulation_with_controller(
    models: Models,
    controller: Box<dyn Controller>,
    options: &RunOptions,
) -> Result<Simulation> {
    let mut sim = Simulation::with_controller(models, controller, options.sim_options())?;
    let models = sim.models().clone();
    if let Some(path) = &options.trace {
        sim.observe(TraceObserver::create(path, options.trace_every, &models)?);
    }
    let (rerun, notices) = RerunObserver::open(
        options.rerun.clone(),
        &options.rerun_fallback,
        &models,
        &options.mesh_path,
    )?;
    for n in notices {
        eprintln!("{n}");
        sim.note(n);
    }
    // Before the run starts, so that a viewer can connect from its first step (once per server:
    // a later recording of the process on the same server says nothing).
    if let Some(text) = rerun.serve_instructions() {
        eprintln!("{text}");
    }
    sim.observe(rerun);
    if options.keep_samples {
        sim.observe(SampleObserver::default());
    }
    if options.record_inputs {
        sim.observe(InputRecorder::default());
    }
    Ok(sim)
}

/// Runs `models` with the scenario's controller to the end (or until `options.stop` is set),
/// recording as asked.
pub fn run(models: Models, options: &RunOptions) -> Result<RunResult> {
    let controller = models.controller();
    run_with_controller(models, controller, options)
}

/// [`run`] with another controller.
pub fn run_with_controller(
    models: Models,
    controller: Box<dyn Controller>,
    options: &RunOptions,
) -> Result<RunResult> {
    let mut sim = simulation_with_controller(models, controller, options)?;
    sim.run_to_end()?;
    finish_run(&mut sim)
}

/// Ends a run built by [`simulation_with_controller`], wherever it stopped: its summary and
/// what the recording observers kept.
pub fn finish_run(sim: &mut Simulation) -> Result<RunResult> {
    let summary = sim.finish()?;
    Ok(RunResult {
        summary,
        samples: sim
            .take_observer::<SampleObserver>()
            .map_or_else(Vec::new, |o| o.samples),
        stages: sim.stage_times(),
        inputs: sim
            .take_observer::<InputRecorder>()
            .map_or_else(Vec::new, |o| o.inputs),
    })
}
