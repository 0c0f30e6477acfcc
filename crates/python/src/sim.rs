//! `ibuvs.Simulation`: one run of a scenario driven from Python, made as the CLI makes its runs
//! ([`testbed::run::CliRun::options`], [`testbed::run::simulation`]), with the controller
//! optionally replaced by a Python one or by a command held from outside ([`ExternalDrive`]: a
//! torque, a torque on the prior's gravity, a joint velocity, a residual on the scenario's
//! controller), and the true camera's rendered image of the current state
//! ([`Simulation::camera_image`]).

use std::path::PathBuf;
use std::sync::atomic::AtomicBool;
use std::sync::{Arc, Mutex};

use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use testbed::run::{CliRun, RerunMode};
use testbed::{Models, StepStatus, Summary};
use vs_control::Controller;
use vs_scenario::LoadedScenario;

use crate::camera_image::{FrameRenderer, Resample};
use crate::controller::{
    DEFAULT_VELOCITY_GAIN, DriveMode, ExternalDrive, Kinematics, PyController, array1,
    matrix_array, pixels_array, points_array, vec_of,
};
use crate::overrides::{self, Override};
use crate::trace::TraceBuffer;
use crate::{to_py_err, to_python};

/// How many physics steps a long `run`/`step` takes between checks for Ctrl-C.
const SIGNAL_CHECK_STEPS: u64 = 2000;

/// Which controller drives the plant.
enum Drive {
    /// The scenario's own.
    Scenario,
    /// A Python object's `update` (or a factory called with the `Kinematics`).
    Python(Py<PyAny>),
    /// [`ExternalDrive`]: its mode, the command set by `set_command` / `set_torque`, K_v.
    External {
        /// What the command means.
        mode: DriveMode,
        /// The held command.
        command: Arc<Mutex<Vec<f64>>>,
        /// K_v of the joint-velocity drive.
        velocity_gain: Vec<f64>,
    },
}

/// A run of a scenario (see the Python stub `ibuvs/_ibuvs.pyi` for the whole API).
#[pyclass(unsendable, module = "ibuvs._ibuvs")]
pub struct Simulation {
    loaded: LoadedScenario,
    root: PathBuf,
    cli: CliRun,
    drive: Drive,
    trace_every: Option<usize>,
    kinematics: Py<Kinematics>,
    sim: testbed::Simulation,
    /// The summary with the observers' additions, once the run has ended.
    finished: Option<Summary>,
    controller_obj: Option<Py<PyAny>>,
    /// The true camera's renderer of [`Simulation::camera_image`], made on its first call.
    renderer: Option<FrameRenderer>,
}

fn status_name(s: StepStatus) -> &'static str {
    match s {
        StepStatus::Running => "running",
        StepStatus::Finished => "finished",
        StepStatus::Stopped => "stopped",
    }
}

impl Simulation {
    /// A fresh simulation of `models` with the drive and observers asked for: the scenario's
    /// controller comes from the testbed's controller factory, as in the CLI.
    fn build(
        py: Python<'_>,
        models: Models,
        root: &std::path::Path,
        cli: &CliRun,
        drive: &Drive,
        kinematics: &Py<Kinematics>,
        trace_every: Option<usize>,
    ) -> PyResult<(testbed::Simulation, Option<Py<PyAny>>)> {
        let mut obj = None;
        let controller: Box<dyn Controller> = match drive {
            Drive::Scenario => models.controller(),
            Drive::External {
                mode,
                command,
                velocity_gain,
            } => Box::new(ExternalDrive::new(
                *mode,
                command.clone(),
                Arc::new(models.prior.clone()),
                velocity_gain.clone(),
                models.controller(),
            )),
            Drive::Python(c) => {
                let c = c.bind(py);
                // An object with `update` is the controller; a class or anything else callable
                // is a factory given the Kinematics (a class taking it in __init__).
                let is_class = c.is_instance_of::<pyo3::types::PyType>();
                let controller = if !is_class && c.hasattr("update")? {
                    c.clone()
                } else if c.is_callable() {
                    c.call1((kinematics.clone_ref(py),))?
                } else {
                    return Err(pyo3::exceptions::PyTypeError::new_err(
                        "controller: expected an object with update(inp) -> tau, a callable taking the Kinematics and returning one, \"scenario\" or \"external\"",
                    ));
                };
                let wrapped = PyController::new(&controller)?;
                obj = Some(wrapped.object().clone_ref(py));
                Box::new(wrapped)
            }
        };
        let mut sim = simulation_of(models, controller, root, cli, false)?;
        if let Some(every) = trace_every {
            let buffer = TraceBuffer::new(every, sim.models());
            sim.observe(buffer);
        }
        Ok((sim, obj))
    }

    /// Ends the run once (the observers' `finish`: the Rerun recording flushed, the trace file
    /// renamed) and keeps the summary.
    fn finish_if_done(&mut self) -> PyResult<()> {
        if self.finished.is_none() && self.sim.done() {
            self.finished = Some(self.sim.finish().map_err(to_py_err)?);
        }
        Ok(())
    }

    /// Steps to physics step `target` (at most the end) or a stop, checking for Ctrl-C.
    fn run_to(&mut self, py: Python<'_>, target: u64) -> PyResult<StepStatus> {
        let target = target.min(self.sim.end_step());
        let mut status = if self.sim.done() {
            if self.sim.state().stopped() {
                StepStatus::Stopped
            } else {
                StepStatus::Finished
            }
        } else {
            StepStatus::Running
        };
        let mut k = 0u64;
        while status == StepStatus::Running && self.sim.state().step < target {
            status = self.sim.step().map_err(to_py_err)?;
            k += 1;
            if k.is_multiple_of(SIGNAL_CHECK_STEPS) {
                py.check_signals()?;
            }
        }
        self.finish_if_done()?;
        Ok(status)
    }

    fn current_summary(&self) -> Summary {
        self.finished.clone().unwrap_or_else(|| self.sim.summary())
    }

    /// The held command of an external drive, set to `values` (one per joint).
    fn hold(&self, what: &str, values: &Bound<'_, PyAny>) -> PyResult<()> {
        let Drive::External { command, .. } = &self.drive else {
            return Err(pyo3::exceptions::PyRuntimeError::new_err(format!(
                "{what}: only for a Simulation made with controller=\"external\""
            )));
        };
        let u = vec_of(values)?;
        let mut h = command
            .lock()
            .map_err(|_| pyo3::exceptions::PyRuntimeError::new_err("poisoned command lock"))?;
        if u.len() != h.len() {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "{what}: {} values for {} joints",
                u.len(),
                h.len()
            )));
        }
        *h = u;
        Ok(())
    }
}

/// The mode and K_v of an external drive: `external` (default "torque") and `velocity_gain`
/// (only for "joint_velocity"; default [`DEFAULT_VELOCITY_GAIN`] for 6 joints), for a scenario
/// of `n` joints.
pub(crate) fn external_drive(
    external: Option<&str>,
    velocity_gain: Option<Vec<f64>>,
    n: usize,
) -> PyResult<(DriveMode, Vec<f64>)> {
    let value_err = |m: String| pyo3::exceptions::PyValueError::new_err(m);
    let name = external.unwrap_or("torque");
    let mode = DriveMode::parse(name)
        .ok_or_else(|| value_err(format!("external `{name}`: one of {:?}", DriveMode::NAMES)))?;
    if velocity_gain.is_some() && mode != DriveMode::JointVelocity {
        return Err(value_err(
            "velocity_gain: only with external=\"joint_velocity\"".into(),
        ));
    }
    let velocity_gain = match velocity_gain {
        Some(k) if k.len() == n && k.iter().all(|k| k.is_finite() && *k >= 0.0) => k,
        Some(k) => {
            return Err(value_err(format!(
                "velocity_gain: {n} finite gains ≥ 0 (N·m per rad/s), got {k:?}"
            )));
        }
        None if n == DEFAULT_VELOCITY_GAIN.len() => DEFAULT_VELOCITY_GAIN.to_vec(),
        None if mode == DriveMode::JointVelocity => {
            return Err(value_err(format!(
                "velocity_gain: the default is for 6 joints; give {n} gains"
            )));
        }
        None => vec![0.0; n],
    };
    Ok((mode, velocity_gain))
}

/// Adapts `loaded` to an external drive of `mode`: a drive at the physics rate (the base's
/// low-level loop) makes the control slot's rate the physics rate (the scenario's controller is
/// not used by such a drive); refused with a continuous camera.
pub(crate) fn prepare_external(loaded: &mut LoadedScenario, mode: DriveMode) -> PyResult<()> {
    if !mode.at_physics_rate() {
        return Ok(());
    }
    let sc = &mut loaded.scenario;
    if sc.sensor.continuous {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "external=\"{}\" runs at the physics rate, and a continuous camera (sensor.continuous) observes at the control rate: not supported",
            mode.name()
        )));
    }
    sc.controller.rate_hz = 1.0 / sc.plant.dt;
    sc.controller.update_on = vs_scenario::UpdateOn::Clock;
    Ok(())
}

/// The CLI's run options of a run made from Python (Rerun as asked; the viewer's meshes from
/// `ROS_PACKAGE_PATH`, as the CLI without `--mesh-path`).
pub(crate) fn cli_run(
    rerun: RerunMode,
    connect_url: Option<String>,
    rrd: Option<PathBuf>,
) -> CliRun {
    CliRun {
        rerun,
        connect_url: connect_url.unwrap_or_else(|| "rerun+http://127.0.0.1:9876/proxy".to_string()),
        serve: vs_recorder::ServeOptions::default(),
        rrd,
        trace: None,
        trace_every: 1,
        duration: None,
        mesh_path: testbed::meshes::mesh_path(
            &[],
            std::env::var("ROS_PACKAGE_PATH").ok().as_deref(),
        ),
    }
}

/// A simulation of `models` driven by `controller`, with the observers the CLI's options of
/// `cli` ask for ([`CliRun::options`], [`testbed::run::simulation_with_controller`]); its stages
/// timed when `profile` (`Simulation::stage_times`: a clock read per stage, nothing else changes).
pub(crate) fn simulation_of(
    models: Models,
    controller: Box<dyn Controller>,
    root: &std::path::Path,
    cli: &CliRun,
    profile: bool,
) -> PyResult<testbed::Simulation> {
    let stop = Arc::new(AtomicBool::new(false));
    let mut options = cli.options(&models.name, root, stop).map_err(to_py_err)?;
    options.profile = profile;
    testbed::run::simulation_with_controller(models, controller, &options).map_err(to_py_err)
}

/// The drive of `controller` (and `external`, `velocity_gain`, which only an external one
/// takes), for a scenario of `n` joints.
fn drive_of(
    controller: Option<&Bound<'_, PyAny>>,
    external: Option<&str>,
    velocity_gain: Option<Vec<f64>>,
    n: usize,
) -> PyResult<Drive> {
    let value_err = |m: String| pyo3::exceptions::PyValueError::new_err(m);
    let is_external = controller
        .and_then(|c| c.extract::<String>().ok())
        .is_some_and(|s| s == "external");
    if !is_external && (external.is_some() || velocity_gain.is_some()) {
        return Err(value_err(
            "external and velocity_gain: only with controller=\"external\"".into(),
        ));
    }
    let Some(c) = controller else {
        return Ok(Drive::Scenario);
    };
    match c.extract::<String>() {
        Ok(s) if s == "scenario" => Ok(Drive::Scenario),
        Ok(s) if s == "external" => {
            let (mode, velocity_gain) = external_drive(external, velocity_gain, n)?;
            Ok(Drive::External {
                mode,
                command: Arc::new(Mutex::new(vec![0.0; n])),
                velocity_gain,
            })
        }
        Ok(s) => Err(value_err(format!(
            "controller `{s}`: the strings are \"scenario\" and \"external\"; else give an object with update(inp) -> tau"
        ))),
        Err(_) => Ok(Drive::Python(c.clone().unbind())),
    }
}

#[pymethods]
impl Simulation {
    #[new]
    #[pyo3(signature = (scenario, overrides=None, rerun="none", rrd=None, connect_url=None, controller=None, trace_every=None, seed=None, external=None, velocity_gain=None, serve_port=None, serve_bind=None, serve_memory_limit=None))]
    #[allow(clippy::too_many_arguments)] // the Python signature
    fn py_new(
        py: Python<'_>,
        scenario: &str,
        overrides: Option<&Bound<'_, PyDict>>,
        rerun: &str,
        rrd: Option<PathBuf>,
        connect_url: Option<String>,
        controller: Option<&Bound<'_, PyAny>>,
        trace_every: Option<usize>,
        seed: Option<u64>,
        external: Option<&str>,
        velocity_gain: Option<Vec<f64>>,
        serve_port: Option<u16>,
        serve_bind: Option<&str>,
        serve_memory_limit: Option<String>,
    ) -> PyResult<Self> {
        let ov: Vec<Override> = overrides::parse(overrides)?;
        let root = testbed::repo_root();
        let mut loaded = overrides::load(scenario, &root, &ov).map_err(to_py_err)?;
        if let Some(s) = seed {
            loaded.scenario.seed = s;
        }
        let defaults = vs_recorder::ServeOptions::default();
        let serve = vs_recorder::ServeOptions {
            bind: match serve_bind {
                None => defaults.bind,
                Some(ip) => ip.parse().map_err(|e| {
                    pyo3::exceptions::PyValueError::new_err(format!(
                        "serve_bind `{ip}`: an IP address such as \"0.0.0.0\" or \"127.0.0.1\" ({e})"
                    ))
                })?,
            },
            port: serve_port.unwrap_or(defaults.port),
            memory_limit: serve_memory_limit.unwrap_or(defaults.memory_limit),
        };
        let cli = CliRun {
            rerun: RerunMode::parse(rerun).map_err(to_py_err)?,
            connect_url: connect_url
                .unwrap_or_else(|| "rerun+http://127.0.0.1:9876/proxy".to_string()),
            serve,
            ..cli_run(RerunMode::None, None, rrd)
        };
        let n = loaded.scenario.robot.initial_q.len();
        let drive = drive_of(controller, external, velocity_gain, n)?;
        if let Drive::External { mode, .. } = &drive {
            prepare_external(&mut loaded, *mode)?;
        }
        let models = Models::build(&loaded).map_err(to_py_err)?;
        let kinematics = Py::new(py, Kinematics::new(models.prior.clone()))?;
        let (sim, controller_obj) =
            Self::build(py, models, &root, &cli, &drive, &kinematics, trace_every)?;
        Ok(Self {
            loaded,
            root,
            cli,
            drive,
            trace_every,
            kinematics,
            sim,
            finished: None,
            controller_obj,
            renderer: None,
        })
    }

    /// Starts again from t = 0 (a new world, a new controller state: a Python controller's
    /// `reset()` is called when it has one, a factory is called again), with scenario seed
    /// `seed` when given (it seeds the camera noise and frame drops).
    #[pyo3(signature = (seed=None))]
    fn reset(&mut self, py: Python<'_>, seed: Option<u64>) -> PyResult<()> {
        if let Some(s) = seed {
            self.loaded.scenario.seed = s;
        }
        if let (Drive::Python(c), Some(obj)) = (&self.drive, &self.controller_obj) {
            let obj = obj.bind(py);
            if c.bind(py).is(obj) && obj.hasattr("reset")? {
                obj.call_method0("reset")?;
            }
        }
        if let Drive::External { command, .. } = &self.drive
            && let Ok(mut u) = command.lock()
        {
            u.iter_mut().for_each(|x| *x = 0.0);
        }
        let models = Models::build(&self.loaded).map_err(to_py_err)?;
        let (sim, obj) = Self::build(
            py,
            models,
            &self.root,
            &self.cli,
            &self.drive,
            &self.kinematics,
            self.trace_every,
        )?;
        self.sim = sim;
        self.controller_obj = obj;
        self.finished = None;
        Ok(())
    }

    /// `n` physics steps (fewer at the end or a stop); returns "running", "finished" or
    /// "stopped".
    #[pyo3(signature = (n=1))]
    fn step(&mut self, py: Python<'_>, n: u64) -> PyResult<&'static str> {
        let target = self.sim.state().step.saturating_add(n);
        Ok(status_name(self.run_to(py, target)?))
    }

    /// Runs `duration` more simulated seconds (rounded to a step; `None`: to the end) or until a
    /// stop; returns the summary.
    #[pyo3(signature = (duration=None))]
    fn run<'py>(&mut self, py: Python<'py>, duration: Option<f64>) -> PyResult<Bound<'py, PyAny>> {
        let target = match duration {
            None => self.sim.end_step(),
            Some(d) if d.is_finite() && d >= 0.0 => {
                let dt = self.sim.models().rates.dt;
                self.sim.state().step + (d / dt).round() as u64
            }
            Some(d) => {
                return Err(pyo3::exceptions::PyValueError::new_err(format!(
                    "run(duration): a non-negative number of seconds, got {d}"
                )));
            }
        };
        self.run_to(py, target)?;
        self.summary(py)
    }

    /// The summary (the CLI's `--summary-json`, as a dict): of the run so far, or the final one
    /// once it has ended.
    fn summary<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &self.current_summary())
    }

    /// The summary's text, as the CLI prints it.
    fn render_summary(&self) -> String {
        self.current_summary().render()
    }

    /// Sets the held torque (N·m) of a simulation made with `controller="external"` whose
    /// command is a torque (`external` "torque", "gravity_compensated", "residual"): the drive
    /// uses it from the next control update on (the watchdog and the effort clamp apply as to
    /// any controller's).
    fn set_torque(&mut self, tau: &Bound<'_, PyAny>) -> PyResult<()> {
        if let Drive::External { mode, .. } = &self.drive
            && !mode.command_is_torque()
        {
            return Err(pyo3::exceptions::PyRuntimeError::new_err(format!(
                "set_torque: the command of external=\"{}\" is a joint velocity: set_command",
                mode.name()
            )));
        }
        self.hold("set_torque", tau)
    }

    /// Sets the held command of a simulation made with `controller="external"`, one value per
    /// joint: N·m for the torque drives, rad/s for "joint_velocity".
    fn set_command(&mut self, command: &Bound<'_, PyAny>) -> PyResult<()> {
        self.hold("set_command", command)
    }

    /// The external drive's mode ("torque", "gravity_compensated", "joint_velocity",
    /// "residual"), `None` for another controller.
    #[getter]
    fn external(&self) -> Option<&'static str> {
        match &self.drive {
            Drive::External { mode, .. } => Some(mode.name()),
            _ => None,
        }
    }

    /// K_v of the joint-velocity drive (N·m per rad/s), `None` for another controller.
    #[getter]
    fn velocity_gain(&self) -> Option<Vec<f64>> {
        match &self.drive {
            Drive::External {
                mode: DriveMode::JointVelocity,
                velocity_gain,
                ..
            } => Some(velocity_gain.clone()),
            _ => None,
        }
    }

    /// The TRUE camera's image of the current state, uint8 `height × width × 3`: what vs-render
    /// draws of the board, its squares and the link capsules at the plant's q (the scenario's
    /// `[sensor.render]` settings for a rendered sensor, the renderer's defaults otherwise; the
    /// image noise, if any, drawn from a stream of the scenario seed and the step). Resized
    /// from the camera's resolution to `width × height` when given (one of the two: the other
    /// keeps the aspect ratio) by the `image` crate (triangle filter). `mark_features`: a
    /// ring in each feature's colour at y_d and a white cross at each measured pixel.
    /// `oversample`: how a smaller image is made (`None`: rendered at its size, unless the
    /// settings have image noise; 0: rendered at the camera's resolution, then resized; k:
    /// rendered at k × its size, then resized).
    #[pyo3(signature = (width=None, height=None, mark_features=false, oversample=None))]
    fn camera_image<'py>(
        &mut self,
        py: Python<'py>,
        width: Option<u32>,
        height: Option<u32>,
        mark_features: bool,
        oversample: Option<u32>,
    ) -> PyResult<Bound<'py, numpy::PyArray3<u8>>> {
        let via = match oversample {
            None => Resample::Auto,
            Some(0) => Resample::Full,
            Some(k) => Resample::Times(k),
        };
        if self.renderer.is_none() {
            self.renderer = Some(FrameRenderer::new(self.sim.models()).map_err(to_py_err)?);
        }
        let r = self.renderer.as_ref().expect("made above");
        let st = self.sim.state();
        let marks = mark_features.then_some((&st.signals.desired.y[..], &st.signals.pixels[..]));
        let image = r
            .render_via(
                self.sim.models(),
                &st.plant.q(),
                (self.loaded.scenario.seed, st.step),
                (width, height),
                marks,
                via,
            )
            .map_err(to_py_err)?;
        let (w, h) = image.dimensions();
        numpy::PyArray1::from_vec(py, image.into_raw()).reshape([h as usize, w as usize, 3])
    }

    /// The state at the current step as NumPy arrays (see the stub for the keys): q, q̇ of the
    /// plant now, the rest as the last step's stages left it.
    fn state<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let st = self.sim.state();
        let sig = &st.signals;
        let d = PyDict::new(py);
        d.set_item("t", self.sim.time())?;
        d.set_item("step", st.step)?;
        d.set_item("signals_t", sig.t)?;
        d.set_item("q", array1(py, &st.plant.q()))?;
        d.set_item("dq", array1(py, &st.plant.dq()))?;
        d.set_item("tau", array1(py, st.plant.applied_torque()))?;
        d.set_item("pixels", pixels_array(py, &sig.pixels)?)?;
        let visible: Vec<bool> = sig.pixels.iter().map(|p| p.is_some()).collect();
        d.set_item("visible", PyArray1::from_vec(py, visible))?;
        d.set_item("pixel_time", sig.pixel_time)?;
        d.set_item("true_pixels", pixels_array(py, &sig.true_px)?)?;
        d.set_item("desired_pixels", points_array(py, &sig.desired.y)?)?;
        d.set_item("desired_velocity", points_array(py, &sig.desired.dy)?)?;
        d.set_item("depths", array1(py, &sig.depths))?;
        d.set_item("err_avg_px", sig.err_avg)?;
        let tel = st.controller.telemetry();
        d.set_item("depth_estimates", array1(py, &tel.depth_estimates))?;
        let (td, tk, tz) = st.controller.estimates();
        d.set_item("theta_d_hat", array1(py, &td))?;
        d.set_item("theta_k_hat", array1(py, &tk))?;
        d.set_item("theta_z_hat", array1(py, &tz))?;
        match st.controller.image_jacobian() {
            Some(j) => d.set_item("image_jacobian_hat", matrix_array(py, &j)?)?,
            None => d.set_item("image_jacobian_hat", py.None())?,
        }
        d.set_item("stopped_early", st.metrics.stopped_early.clone())?;
        d.set_item("done", self.sim.done())?;
        Ok(d)
    }

    /// The trace kept with `trace_every=N`: a dict of 1-D arrays, one per column of the CSV
    /// trace (`trace_columns`), NaN for an empty cell. Raises if the simulation keeps none.
    fn trace<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let Some(t) = self.sim.observer::<TraceBuffer>() else {
            return Err(pyo3::exceptions::PyRuntimeError::new_err(
                "trace: make the Simulation with trace_every=N to keep one",
            ));
        };
        let d = PyDict::new(py);
        for (k, name) in t.columns.iter().enumerate() {
            d.set_item(name, PyArray1::from_vec(py, t.column(k)))?;
        }
        Ok(d)
    }

    /// The trace's column names.
    #[getter]
    fn trace_columns(&self) -> Vec<String> {
        testbed::observers::trace_columns_of(self.sim.models())
    }

    /// The controller's prior (kinematic model, prior image Jacobian, dynamics prior's gravity).
    #[getter]
    fn kinematics(&self, py: Python<'_>) -> Py<Kinematics> {
        self.kinematics.clone_ref(py)
    }

    /// The Python controller object in use (the factory's product), if any.
    #[getter]
    fn controller(&self, py: Python<'_>) -> Option<Py<PyAny>> {
        self.controller_obj.as_ref().map(|o| o.clone_ref(py))
    }

    /// The controller's name as the summary gives it.
    #[getter]
    fn controller_name(&self) -> String {
        self.sim.state().controller.name().to_string()
    }

    /// The URL a viewer connects to with `rerun="serve"` (on this machine, or on one with the port
    /// forwarded); `None` in another mode.
    #[getter]
    fn serve_url(&self) -> Option<String> {
        (self.cli.rerun == RerunMode::Serve).then(|| self.cli.serve.connect_url())
    }

    /// The scenario's name (file stem).
    #[getter]
    fn name(&self) -> String {
        self.sim.models().name.clone()
    }

    /// Simulated time (s).
    #[getter]
    fn time(&self) -> f64 {
        self.sim.time()
    }

    /// Physics steps taken.
    #[getter]
    fn steps(&self) -> u64 {
        self.sim.state().step
    }

    /// Whether the run has ended (its end or a stop).
    #[getter]
    fn done(&self) -> bool {
        self.sim.done()
    }

    /// The time base: `dt` (s), `steps_per_control`, `control_rate_hz`, `frame_rate_hz`,
    /// `duration` (s), `end_step`, `seed`, `feature_count`, `image_size` [w, h].
    #[getter]
    fn rates<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let m = self.sim.models();
        let sc = &self.loaded.scenario;
        let d = PyDict::new(py);
        d.set_item("dt", m.rates.dt)?;
        d.set_item("steps_per_control", m.rates.steps_per_control)?;
        d.set_item("control_rate_hz", sc.controller.rate_hz)?;
        d.set_item("frame_rate_hz", sc.sensor.frame_rate_hz)?;
        d.set_item("duration", sc.duration)?;
        d.set_item("end_step", self.sim.end_step())?;
        d.set_item("seed", sc.seed)?;
        d.set_item("feature_count", m.feature_count())?;
        let cam = m.rig().camera();
        d.set_item("image_size", [cam.width, cam.height])?;
        Ok(d)
    }

    /// The fully resolved scenario (the JSON written beside a trace), as a dict.
    #[getter]
    fn resolved<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        to_python(py, &self.sim.models().resolved)
    }

    fn __repr__(&self) -> String {
        format!(
            "Simulation({}, controller={}, t={:.3} s of {:.3} s)",
            self.sim.models().name,
            self.sim.state().controller.name(),
            self.sim.time(),
            self.sim.end_step() as f64 * self.sim.models().rates.dt
        )
    }
}
