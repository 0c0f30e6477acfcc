//! `ibuvs.BatchSimulation`: N runs of one scenario stepped together, the Rust half of the
//! Gymnasium vector environment (`ibuvs.gym.IbuvsVectorEnv`, issue 22).
//!
//! Each environment is a [`testbed::Simulation`] of its own (its own scenario seed), driven by
//! an [`ExternalDrive`] holding its command, made exactly as `ibuvs.Simulation(scenario,
//! controller="external", external=...)` makes its run ([`crate::sim::simulation_of`]). One
//! Python call steps the whole batch: it sets the N commands from the actions, steps the N
//! simulations `frame_skip` physics steps each in parallel (rayon, with the GIL released), and
//! writes the observations, rewards, terminations, truncations and infos into NumPy arrays the
//! caller owns (preallocated once, written in place, no Python object per environment). The
//! action → command map, the observation, the reward and the termination are
//! `ibuvs.gym.IbuvsEnv`'s, computed with the same floating-point operations in the same order
//! (NumPy's `clip`, `nan_to_num`, `remainder` and `mean`), so that a vector environment gives
//! the single environments' trajectories bit for bit (crates/python/tests/test_vector.py).

use std::path::PathBuf;
use std::sync::{Arc, Mutex};
use std::time::Instant;

use numpy::{PyReadonlyArray1, PyReadonlyArray2, PyReadwriteArrayDyn, PyUntypedArrayMethods};
use pyo3::exceptions::{PyIndexError, PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use rayon::prelude::*;
use testbed::run::{CliRun, RerunMode, StageTimes};
use testbed::{Models, StepStatus};
use vs_scenario::LoadedScenario;

use crate::camera_image::FrameRenderer;
use crate::controller::{DriveMode, ExternalDrive};
use crate::overrides::{self, Override};
use crate::sim::{cli_run, external_drive, prepare_external, simulation_of};
use crate::to_py_err;

mod methods;
mod numpy_ops;

use numpy_ops::{np_clip, np_remainder, np_sum};

/// Error assumed when the true error cannot be evaluated, px (`ibuvs.gym.MISSING_ERROR_PX`).
pub const MISSING_ERROR_PX: f64 = 1000.0;

/// One environment of the batch.
struct Env {
    /// Its scenario (its seed the last reset's).
    loaded: LoadedScenario,
    /// The run, from the first reset on.
    sim: Option<testbed::Simulation>,
    /// The drive's held command (N·m, or rad/s for the joint-velocity drive).
    command: Arc<Mutex<Vec<f64>>>,
    /// The true camera's renderer, made at the first image (kept across resets, as
    /// `ibuvs.Simulation.camera_image` keeps its own).
    renderer: Option<FrameRenderer>,
    /// Where its time went, when the batch profiles.
    prof: EnvProfile,
}

/// One environment's time, when the batch profiles (`BatchSimulation(profile=True)`).
#[derive(Clone, Debug, Default)]
struct EnvProfile {
    /// The stage times of its runs before the current one.
    stages: StageTimes,
    /// The current run's stage times when the profile was last zeroed (not counted).
    offset: StageTimes,
    /// Stepping its simulation (`frame_skip` physics steps: the stages and the loop), ns.
    step_ns: f64,
    /// The command from the action and the rows written (observation, reward, info), ns.
    write_ns: f64,
    /// The image observation (render, resize, copy), ns.
    image_ns: f64,
    /// Resets (the models compiled, the run built), ns.
    reset_ns: f64,
    /// Steps and resets.
    env_steps: u64,
    resets: u64,
}

/// `now` − `then`: the stage times of a run since `then`.
fn since(now: &StageTimes, then: &StageTimes) -> StageTimes {
    let mut d = now.clone();
    for k in 0..d.ns.len() {
        d.ns[k] -= then.ns[k];
        d.calls[k] -= then.calls[k];
    }
    d.steps -= then.steps;
    d.simulated_s -= then.simulated_s;
    d.wall_s -= then.wall_s;
    d
}

/// `t0`'s elapsed ns, if timing.
fn lap(t0: Option<Instant>) -> f64 {
    t0.map_or(0.0, |t| t.elapsed().as_nanos() as f64)
}

/// What the batch does to one environment in a call.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
enum Todo {
    /// Nothing (a reset with a mask leaving it out): its rows are not written.
    Skip,
    /// Reset with this scenario seed, then write its reset observation (reward 0, neither
    /// terminated nor truncated).
    Reset(u64),
    /// Set its command from its action and step it `frame_skip` physics steps.
    Step,
}

/// The per-environment constants of the map from action to command, reward and termination:
/// `ibuvs.gym.IbuvsEnv`'s.
#[derive(Clone, Debug)]
struct Spec {
    n: usize,
    nf: usize,
    frame_skip: u64,
    dt: f64,
    low: Vec<f64>,
    high: Vec<f64>,
    scale: Vec<f64>,
    half_width: Vec<f64>,
    torque_penalty: f64,
    convergence_px: f64,
    max_duration: Option<f64>,
    /// The camera's (width, height), px.
    camera_size: (u32, u32),
    /// The image observation's (width, height), px.
    image_size: (u32, u32),
    /// ±10 × the URDF velocity limits (rad/s).
    vmax: Vec<f64>,
}

/// One environment's rows of the output arrays (each `None` where the caller gave no array).
#[derive(Default)]
struct Rows<'a> {
    pixels: Option<&'a mut [f64]>,
    visible: Option<&'a mut [i8]>,
    desired: Option<&'a mut [f64]>,
    q: Option<&'a mut [f64]>,
    dq: Option<&'a mut [f64]>,
    image: Option<&'a mut [u8]>,
    reward: Option<&'a mut [f64]>,
    terminated: Option<&'a mut [bool]>,
    truncated: Option<&'a mut [bool]>,
    t: Option<&'a mut [f64]>,
    err_avg_px: Option<&'a mut [f64]>,
    true_pixels: Option<&'a mut [f64]>,
}

/// The output arrays the caller passes (the keys of `out`), borrowed writable.
struct Outputs<'py> {
    pixels: Option<PyReadwriteArrayDyn<'py, f64>>,
    visible: Option<PyReadwriteArrayDyn<'py, i8>>,
    desired: Option<PyReadwriteArrayDyn<'py, f64>>,
    q: Option<PyReadwriteArrayDyn<'py, f64>>,
    dq: Option<PyReadwriteArrayDyn<'py, f64>>,
    image: Option<PyReadwriteArrayDyn<'py, u8>>,
    reward: Option<PyReadwriteArrayDyn<'py, f64>>,
    terminated: Option<PyReadwriteArrayDyn<'py, bool>>,
    truncated: Option<PyReadwriteArrayDyn<'py, bool>>,
    t: Option<PyReadwriteArrayDyn<'py, f64>>,
    err_avg_px: Option<PyReadwriteArrayDyn<'py, f64>>,
    true_pixels: Option<PyReadwriteArrayDyn<'py, f64>>,
}

/// The output keys and the shape of one environment's row of each.
const OUTPUT_KEYS: [&str; 12] = [
    "pixels",
    "visible",
    "desired",
    "q",
    "dq",
    "image",
    "reward",
    "terminated",
    "truncated",
    "t",
    "err_avg_px",
    "true_pixels",
];

/// `out[key]`, a C-contiguous writable array of `T` of shape `(num_envs, *row)`, if given.
fn output<'py, T: numpy::Element>(
    out: &Bound<'py, PyDict>,
    key: &str,
    num_envs: usize,
    row: &[usize],
) -> PyResult<Option<PyReadwriteArrayDyn<'py, T>>> {
    let Some(obj) = out.get_item(key)? else {
        return Ok(None);
    };
    let a: PyReadwriteArrayDyn<'py, T> = obj.extract().map_err(|_| {
        PyValueError::new_err(format!(
            "out[{key:?}]: a writable NumPy array of {}",
            std::any::type_name::<T>()
        ))
    })?;
    let mut want = vec![num_envs];
    want.extend_from_slice(row);
    if a.shape() != want.as_slice() || !a.is_c_contiguous() {
        return Err(PyValueError::new_err(format!(
            "out[{key:?}]: a C-contiguous array of shape {want:?}, got shape {:?}",
            a.shape()
        )));
    }
    Ok(Some(a))
}

impl<'py> Outputs<'py> {
    fn of(out: &Bound<'py, PyDict>, spec: &Spec, num_envs: usize) -> PyResult<Self> {
        for key in out.keys() {
            let key: String = key.extract()?;
            if !OUTPUT_KEYS.contains(&key.as_str()) {
                return Err(PyValueError::new_err(format!(
                    "out: unknown key {key:?} (the keys are {OUTPUT_KEYS:?})"
                )));
            }
        }
        let (nf, n) = (spec.nf, spec.n);
        let (w, h) = spec.image_size;
        Ok(Self {
            pixels: output(out, "pixels", num_envs, &[2 * nf])?,
            visible: output(out, "visible", num_envs, &[nf])?,
            desired: output(out, "desired", num_envs, &[2 * nf])?,
            q: output(out, "q", num_envs, &[n])?,
            dq: output(out, "dq", num_envs, &[n])?,
            image: output(out, "image", num_envs, &[h as usize, w as usize, 3])?,
            reward: output(out, "reward", num_envs, &[])?,
            terminated: output(out, "terminated", num_envs, &[])?,
            truncated: output(out, "truncated", num_envs, &[])?,
            t: output(out, "t", num_envs, &[])?,
            err_avg_px: output(out, "err_avg_px", num_envs, &[])?,
            true_pixels: output(out, "true_pixels", num_envs, &[nf, 2])?,
        })
    }

    /// The rows of each environment.
    fn rows(&mut self, num_envs: usize) -> Vec<Rows<'_>> {
        fn split<'a, T: numpy::Element>(
            a: &'a mut Option<PyReadwriteArrayDyn<'_, T>>,
            num_envs: usize,
        ) -> Vec<Option<&'a mut [T]>> {
            match a {
                Some(a) => {
                    let s = a.as_slice_mut().expect("checked C-contiguous");
                    let len = s.len() / num_envs.max(1);
                    if len == 0 {
                        (0..num_envs).map(|_| Some(&mut [][..])).collect()
                    } else {
                        s.chunks_exact_mut(len).map(Some).collect()
                    }
                }
                None => (0..num_envs).map(|_| None).collect(),
            }
        }
        let mut rows: Vec<Rows<'_>> = (0..num_envs).map(|_| Rows::default()).collect();
        macro_rules! fill {
            ($($field:ident),*) => {
                $(
                    for (r, s) in rows.iter_mut().zip(split(&mut self.$field, num_envs)) {
                        r.$field = s;
                    }
                )*
            };
        }
        fill!(
            pixels,
            visible,
            desired,
            q,
            dq,
            image,
            reward,
            terminated,
            truncated,
            t,
            err_avg_px,
            true_pixels
        );
        rows
    }
}

/// The status of `sim` as `ibuvs.Simulation.step` reports it before stepping.
fn status_of(sim: &testbed::Simulation) -> StepStatus {
    if !sim.done() {
        StepStatus::Running
    } else if sim.state().stopped() {
        StepStatus::Stopped
    } else {
        StepStatus::Finished
    }
}

/// What building an environment's run needs (shared by the batch).
struct Build<'a> {
    root: &'a std::path::Path,
    cli: &'a CliRun,
    mode: DriveMode,
    velocity_gain: &'a [f64],
    profile: bool,
}

impl Env {
    /// A fresh run with scenario seed `seed`, as `ibuvs.Simulation.reset(seed)` makes it: the
    /// command zeroed, the models compiled anew, the drive and observers as at construction.
    fn reset(&mut self, seed: u64, b: &Build<'_>) -> PyResult<()> {
        let t0 = b.profile.then(Instant::now);
        if let Some(st) = self.sim.as_ref().and_then(|s| s.stage_times()) {
            self.prof.stages.add(&since(&st, &self.prof.offset));
            self.prof.offset = StageTimes::default();
        }
        self.loaded.scenario.seed = seed;
        if let Ok(mut u) = self.command.lock() {
            u.iter_mut().for_each(|x| *x = 0.0);
        }
        self.sim = None;
        let models = Models::build(&self.loaded).map_err(to_py_err)?;
        let drive = ExternalDrive::new(
            b.mode,
            self.command.clone(),
            Arc::new(models.prior.clone()),
            b.velocity_gain.to_vec(),
            models.controller(),
        );
        self.sim = Some(simulation_of(
            models,
            Box::new(drive),
            b.root,
            b.cli,
            b.profile,
        )?);
        self.prof.reset_ns += lap(t0);
        self.prof.resets += u64::from(b.profile);
        Ok(())
    }

    fn sim(&self) -> PyResult<&testbed::Simulation> {
        self.sim
            .as_ref()
            .ok_or_else(|| PyRuntimeError::new_err("BatchSimulation: reset before stepping"))
    }

    /// `IbuvsEnv.command_of` then `set_command` and `step(frame_skip)`: the status and the
    /// action in units of the Box's half-width.
    fn step(
        &mut self,
        spec: &Spec,
        action: &[f64],
        profile: bool,
    ) -> PyResult<(StepStatus, Vec<f64>)> {
        let t0 = profile.then(Instant::now);
        let mut command = Vec::with_capacity(spec.n);
        let mut a_n = Vec::with_capacity(spec.n);
        for (j, &x) in action.iter().enumerate().take(spec.n) {
            let a = np_clip(x, spec.low[j], spec.high[j]);
            command.push(a * spec.scale[j]);
            a_n.push(a / spec.half_width[j]);
        }
        *self
            .command
            .lock()
            .map_err(|_| PyRuntimeError::new_err("poisoned command lock"))? = command;
        let sim = self
            .sim
            .as_mut()
            .ok_or_else(|| PyRuntimeError::new_err("BatchSimulation: reset before stepping"))?;
        self.prof.write_ns += lap(t0);
        let t0 = profile.then(Instant::now);
        let target = (sim.state().step.saturating_add(spec.frame_skip)).min(sim.end_step());
        let mut status = status_of(sim);
        while status == StepStatus::Running && sim.state().step < target {
            status = sim.step().map_err(to_py_err)?;
        }
        self.prof.step_ns += lap(t0);
        self.prof.env_steps += u64::from(profile);
        Ok((status, a_n))
    }

    /// The true camera's image at the current state, resized to `size` (`None`: the camera's),
    /// with the features marked when asked: `ibuvs.Simulation.camera_image`.
    fn image(
        &mut self,
        size: (Option<u32>, Option<u32>),
        mark_features: bool,
    ) -> PyResult<image::RgbImage> {
        let sim = self
            .sim
            .as_ref()
            .ok_or_else(|| PyRuntimeError::new_err("BatchSimulation: reset before rendering"))?;
        if self.renderer.is_none() {
            self.renderer = Some(FrameRenderer::new(sim.models()).map_err(to_py_err)?);
        }
        let r = self.renderer.as_ref().expect("made above");
        let st = sim.state();
        let marks = mark_features.then_some((&st.signals.desired.y[..], &st.signals.pixels[..]));
        r.render(
            sim.models(),
            &st.plant.q(),
            (self.loaded.scenario.seed, st.step),
            size,
            marks,
        )
        .map_err(to_py_err)
    }

    /// Writes the environment's rows: its observation and info, and, after a step, its reward,
    /// termination and truncation (`IbuvsEnv.step`); after a reset 0, false, false (the
    /// NEXT_STEP autoreset of Gymnasium's vector environments). Returns `stopped_early`.
    fn write(
        &mut self,
        spec: &Spec,
        stepped: Option<(StepStatus, &[f64])>,
        rows: &mut Rows<'_>,
        profile: bool,
    ) -> PyResult<Option<String>> {
        let t0 = profile.then(Instant::now);
        let sim = self.sim()?;
        let st = sim.state();
        let sig = &st.signals;
        let t = sim.time();
        let (w, h) = (f64::from(spec.camera_size.0), f64::from(spec.camera_size.1));
        let hi = [w, h];
        if let Some(px) = rows.pixels.as_deref_mut() {
            for (i, p) in sig.pixels.iter().enumerate() {
                for k in 0..2 {
                    // np.where(vis, clip(nan_to_num(p, nan=-1), 0, hi), -1)
                    px[2 * i + k] = match p {
                        Some(p) => {
                            let v = p[k];
                            let v = if v.is_nan() {
                                -1.0
                            } else if v == f64::INFINITY {
                                f64::MAX
                            } else if v == f64::NEG_INFINITY {
                                f64::MIN
                            } else {
                                v
                            };
                            np_clip(v, 0.0, hi[k])
                        }
                        None => -1.0,
                    };
                }
            }
        }
        if let Some(vis) = rows.visible.as_deref_mut() {
            for (v, p) in vis.iter_mut().zip(&sig.pixels) {
                *v = i8::from(p.is_some());
            }
        }
        if let Some(d) = rows.desired.as_deref_mut() {
            for (i, y) in sig.desired.y.iter().enumerate() {
                for k in 0..2 {
                    d[2 * i + k] = np_clip(y[k], -hi[k], 2.0 * hi[k]);
                }
            }
        }
        if rows.q.is_some() || rows.dq.is_some() {
            let (q, dq) = (st.plant.q(), st.plant.dq());
            if let Some(out) = rows.q.as_deref_mut() {
                let four_pi = 4.0 * std::f64::consts::PI;
                let two_pi = 2.0 * std::f64::consts::PI;
                for (o, &x) in out.iter_mut().zip(&q) {
                    *o = if x.abs() > four_pi {
                        np_remainder(x + std::f64::consts::PI, two_pi) - std::f64::consts::PI
                    } else {
                        x
                    };
                }
            }
            if let Some(out) = rows.dq.as_deref_mut() {
                for ((o, &x), &v) in out.iter_mut().zip(&dq).zip(&spec.vmax) {
                    *o = np_clip(x, -v, v);
                }
            }
        }
        if let Some(tp) = rows.true_pixels.as_deref_mut() {
            for (i, p) in sig.true_px.iter().enumerate() {
                let p = p.unwrap_or([f64::NAN; 2]);
                tp[2 * i] = p[0];
                tp[2 * i + 1] = p[1];
            }
        }
        if let Some(x) = rows.t.as_deref_mut() {
            x[0] = t;
        }
        if let Some(x) = rows.err_avg_px.as_deref_mut() {
            x[0] = sig.err_avg;
        }
        let (reward, terminated, truncated) = match stepped {
            None => (0.0, false, false),
            Some((status, a_n)) => {
                let err = sig.err_avg;
                // Python's `MISSING if not isfinite(e) else min(e, MISSING)`.
                let err = if !err.is_finite() || MISSING_ERROR_PX < err {
                    MISSING_ERROR_PX
                } else {
                    err
                };
                let sq: Vec<f64> = a_n.iter().map(|x| x * x).collect();
                let mean = np_sum(&sq) / sq.len() as f64;
                let reward = -err / 100.0 - spec.torque_penalty * mean;
                let terminated = status == StepStatus::Stopped || err < spec.convergence_px;
                let over = spec.max_duration.is_some_and(|d| t >= d - 0.5 * spec.dt);
                let truncated = !terminated && (status == StepStatus::Finished || over);
                (reward, terminated, truncated)
            }
        };
        if let Some(x) = rows.reward.as_deref_mut() {
            x[0] = reward;
        }
        if let Some(x) = rows.terminated.as_deref_mut() {
            x[0] = terminated;
        }
        if let Some(x) = rows.truncated.as_deref_mut() {
            x[0] = truncated;
        }
        let stopped_early = st.metrics.stopped_early.clone();
        self.prof.write_ns += lap(t0);
        if let Some(out) = rows.image.as_deref_mut() {
            let t0 = profile.then(Instant::now);
            let (iw, ih) = spec.image_size;
            let image = self.image((Some(iw), Some(ih)), false)?;
            out.copy_from_slice(image.as_raw());
            self.prof.image_ns += lap(t0);
        }
        Ok(stopped_early)
    }
}

/// N runs of a scenario with an external drive, stepped together (see the Python stub
/// `ibuvs/_ibuvs.pyi`).
#[pyclass(module = "ibuvs._ibuvs")]
pub struct BatchSimulation {
    /// The environments (a mutex so that the class is `Sync`; `&mut self` reaches it without
    /// locking).
    envs: Mutex<Vec<Env>>,
    spec: Spec,
    root: PathBuf,
    cli: CliRun,
    mode: DriveMode,
    velocity_gain: Vec<f64>,
    /// A pool of its own when `num_threads` was given, else rayon's global pool.
    pool: Option<rayon::ThreadPool>,
    /// The scenario's name.
    name: String,
    /// Whether it profiles (`profile()`).
    profile: bool,
    /// Its calls (`reset`, `step`), their wall time and that of their parallel part, ns.
    calls: u64,
    call_ns: f64,
    parallel_ns: f64,
}

impl BatchSimulation {
    /// Applies `todo` to every environment in parallel with the GIL released, writing the
    /// rows of `out`; the environments' `stopped_early` (`None` for a skipped one).
    fn run(
        &mut self,
        py: Python<'_>,
        todo: &[Todo],
        actions: Option<&[f64]>,
        out: &Bound<'_, PyDict>,
    ) -> PyResult<Vec<Option<String>>> {
        let t_call = self.profile.then(Instant::now);
        let num_envs = todo.len();
        let mut outputs = Outputs::of(out, &self.spec, num_envs)?;
        let rows = outputs.rows(num_envs);
        let spec = &self.spec;
        let build = Build {
            root: &self.root,
            cli: &self.cli,
            mode: self.mode,
            velocity_gain: &self.velocity_gain,
            profile: self.profile,
        };
        let profile = self.profile;
        let threads = self.num_threads();
        let envs = self
            .envs
            .get_mut()
            .map_err(|_| PyRuntimeError::new_err("poisoned batch"))?;
        let pool = self.pool.as_ref();
        let one = |(i, (env, mut rows)): (usize, (&mut Env, Rows<'_>))| match todo[i] {
            Todo::Skip => Ok(None),
            Todo::Reset(seed) => {
                env.reset(seed, &build)?;
                env.write(spec, None, &mut rows, profile)
            }
            Todo::Step => {
                let a = &actions.expect("actions with a step")[i * spec.n..][..spec.n];
                let (status, a_n) = env.step(spec, a, profile)?;
                env.write(spec, Some((status, &a_n)), &mut rows, profile)
            }
        };
        let t_par = profile.then(Instant::now);
        let results: Vec<PyResult<Option<String>>> = py.detach(|| {
            if num_envs == 1 || threads == 1 {
                // One environment or one worker: on this thread, without waking a worker.
                envs.iter_mut().zip(rows).enumerate().map(one).collect()
            } else {
                let work = || envs.par_iter_mut().zip(rows).enumerate().map(one).collect();
                match pool {
                    Some(p) => p.install(work),
                    None => work(),
                }
            }
        });
        self.parallel_ns += lap(t_par);
        let results = results.into_iter().collect();
        self.call_ns += lap(t_call);
        self.calls += u64::from(profile);
        results
    }

    fn env_mut(&mut self, i: usize) -> PyResult<&mut Env> {
        let envs = self
            .envs
            .get_mut()
            .map_err(|_| PyRuntimeError::new_err("poisoned batch"))?;
        let n = envs.len();
        envs.get_mut(i)
            .ok_or_else(|| PyIndexError::new_err(format!("environment {i} of {n}")))
    }

    fn num(&mut self) -> usize {
        self.envs.get_mut().map_or(0, |e| e.len())
    }
}

/// `v` of length `n` (a float64 array or a sequence), or `default` when `None`.
fn per_joint(
    what: &str,
    v: Option<PyReadonlyArray1<'_, f64>>,
    n: usize,
    default: f64,
) -> PyResult<Vec<f64>> {
    match v {
        None => Ok(vec![default; n]),
        Some(a) => {
            let v = a.as_array().to_vec();
            if v.len() != n {
                return Err(PyValueError::new_err(format!(
                    "{what}: {n} values, got {}",
                    v.len()
                )));
            }
            Ok(v)
        }
    }
}
