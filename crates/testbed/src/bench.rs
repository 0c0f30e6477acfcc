//! Benchmarks of the loop's parts on the eth_cam2 scenario: the fixtures here are shared by
//! `testbed bench` (a quick table timed with [`Instant`]) and the Criterion benches in
//! `benches/`. The stage shares come from [`crate::run()`] itself with its profiler on
//! ([`RunOptions::profile`]), so they measure the loop users run.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicU64, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow};
use vs_control::Controller;
use vs_plant::Plant;
use vs_recorder::{RerunSink, TraceWriter};
use vs_scenario::{LoadedScenario, Scenario, SchemeSpec};
use vs_vision::{CameraSensor, OcclusionScene};

pub use crate::run::{PLANT_STAGE, RecordedInput, STAGES, StageTimes};
use crate::run::{RunOptions, Summary, run};
use crate::sim::{Models, SimOptions, Simulation};

/// The scenario every benchmark runs.
pub const BENCH_SCENARIO: &str = "eth_cam2";

/// Loads the benchmark scenario.
pub fn base_scenario(root: &Path) -> Result<LoadedScenario> {
    let path = vs_scenario::resolve(BENCH_SCENARIO, root)?;
    Ok(vs_scenario::load(&path, root)?)
}

/// Compiles `loaded` after `edit` changes its scenario.
pub fn models_with(loaded: &LoadedScenario, edit: impl FnOnce(&mut Scenario)) -> Result<Models> {
    let mut l = loaded.clone();
    edit(&mut l.scenario);
    Models::build(&l)
}

/// Run options for a benchmark run: Rerun off, the trace where asked.
pub fn bench_run_options(duration: f64, trace: Option<PathBuf>, lyapunov: bool) -> RunOptions {
    RunOptions {
        trace,
        trace_every: 1,
        rerun: RerunSink::Disabled,
        rerun_fallback: std::env::temp_dir().join("ibuvs_bench_unused.rrd"),
        duration: Some(duration),
        lyapunov,
        lyapunov_every: 0,   // as the CLI: at the recording's series rate
        keep_samples: false, // as the CLI
        ..RunOptions::default()
    }
}

/// Runs `world` closed-loop for `duration` s with Rerun off.
pub fn closed_loop(
    world: Models,
    duration: f64,
    trace: Option<PathBuf>,
    lyapunov: bool,
) -> Result<Summary> {
    Ok(run(world, &bench_run_options(duration, trace, lyapunov))?.summary)
}

static TEMP_COUNTER: AtomicU64 = AtomicU64::new(0);

/// A fresh temporary CSV path (removed by [`remove_trace_files`]).
pub fn temp_trace_path() -> PathBuf {
    let k = TEMP_COUNTER.fetch_add(1, Ordering::Relaxed);
    std::env::temp_dir().join(format!("ibuvs_bench_{}_{k}.csv", std::process::id()))
}

/// Removes a trace, its partial file and its JSON.
pub fn remove_trace_files(path: &Path) {
    let _ = std::fs::remove_file(path);
    let _ = std::fs::remove_file(path.with_extension("json"));
    let mut partial = path.as_os_str().to_owned();
    partial.push(".partial");
    let _ = std::fs::remove_file(PathBuf::from(partial));
}

/// The first `seconds` of eth_cam2's closed loop, recorded (the inputs the controller benches
/// replay).
pub fn record_inputs(loaded: &LoadedScenario, seconds: f64) -> Result<Vec<RecordedInput>> {
    let world = Models::build(loaded)?;
    let options = RunOptions {
        record_inputs: true,
        ..bench_run_options(seconds, None, false)
    };
    Ok(run(world, &options)?.inputs)
}

/// `seconds` of `loaded`'s closed loop through [`run`] with its profiler on, trace and Rerun off,
/// the Lyapunov check as the CLI runs it (at the series rate) when `lyapunov`.
pub fn profiled_loop(loaded: &LoadedScenario, seconds: f64, lyapunov: bool) -> Result<StageTimes> {
    let world = Models::build(loaded)?;
    let options = RunOptions {
        profile: true,
        lyapunov_every: 0,
        ..bench_run_options(seconds, None, lyapunov)
    };
    run(world, &options)?
        .stages
        .ok_or_else(|| anyhow!("the profiler returned no stage times"))
}

// ---------------------------------------------------------------------------------------------
// Fixtures.

/// The plant alone under gravity compensation, reset to q(0) every 1000 steps.
pub struct PlantBench {
    plant: Plant,
    q0: Vec<f64>,
    dq0: Vec<f64>,
    tau: Vec<f64>,
    steps: u64,
}

impl PlantBench {
    /// The benchmark scenario's plant with `substeps`.
    pub fn new(loaded: &LoadedScenario, substeps: usize) -> Result<Self> {
        let world = models_with(loaded, |s| s.plant.substeps = substeps)?;
        let q0 = world.initial_q.clone();
        let dq0 = vec![0.0; q0.len()];
        let tau = world
            .model
            .gravity_torques(&q0, &world.truth.theta_d)?
            .iter()
            .copied()
            .collect();
        Ok(Self {
            plant: world.plant,
            q0,
            dq0,
            tau,
            steps: 0,
        })
    }

    /// One physics step (every 1000th also resets the state, a negligible share).
    pub fn step(&mut self) -> Result<()> {
        if self.steps.is_multiple_of(1000) {
            self.plant.set_state(&self.q0, &self.dq0)?;
            self.plant.apply_torque(&self.tau)?;
        }
        self.steps += 1;
        self.plant.step()?;
        Ok(())
    }
}

/// One camera frame: occlusion rays for every feature, then the sensor (noise, queue), at the
/// recorded joint angles.
pub struct CameraBench {
    scene: OcclusionScene,
    sensor: CameraSensor,
    qs: Vec<Vec<f64>>,
    i: usize,
    t: f64,
    period: f64,
}

impl CameraBench {
    /// The benchmark scenario's camera over the recorded configurations.
    pub fn new(loaded: &LoadedScenario, inputs: &[RecordedInput]) -> Result<Self> {
        let world = Models::build(loaded)?;
        let period = 1.0 / world.sensor.config().frame_rate_hz;
        let mut qs: Vec<Vec<f64>> = inputs.iter().map(|r| r.q.clone()).collect();
        if qs.is_empty() {
            qs.push(world.initial_q.clone());
        }
        Ok(Self {
            scene: world.scene,
            sensor: world.sensor,
            qs,
            i: 0,
            t: 0.0,
            period,
        })
    }

    /// One frame; returns the number of visible features.
    pub fn frame(&mut self) -> Result<usize> {
        let q = &self.qs[self.i];
        self.i = (self.i + 1) % self.qs.len();
        let vis = self.scene.visibility(q).map_err(|e| anyhow!("{e}"))?;
        self.sensor.capture(self.t, self.scene.rig().camera(), &vis);
        let frame = self.sensor.poll(self.t);
        self.t += self.period;
        Ok(frame.map_or(0, |f| f.pixels.iter().flatten().count()))
    }
}

/// The controllers the update bench times.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BenchController {
    /// The scenario's IBUVS-F.
    IbuvsF,
    /// The same with α1 = 1.
    IbuvsA,
    /// Calibrated IBVS baseline.
    Calibrated,
    /// Broyden baseline.
    Broyden,
}

impl BenchController {
    /// All, in table order.
    pub const ALL: [Self; 4] = [Self::IbuvsF, Self::IbuvsA, Self::Calibrated, Self::Broyden];

    /// Display name.
    pub fn name(self) -> &'static str {
        match self {
            Self::IbuvsF => "IBUVS-F",
            Self::IbuvsA => "IBUVS-A",
            Self::Calibrated => "calibrated IBVS",
            Self::Broyden => "Broyden IBVS",
        }
    }

    /// The benchmark scenario with this controller (the baselines get nominal gains: only
    /// their cost is measured here).
    pub fn scenario(self, base: &LoadedScenario) -> Result<LoadedScenario> {
        let mut l = base.clone();
        let scheme = &l.scenario.controller.scheme;
        let need = |key: &str| {
            scheme.params.get(key).cloned().ok_or_else(|| {
                anyhow!(
                    "{}: field `controller.scheme.{key}`: the benchmarks need an IBUVS scheme",
                    l.path.display()
                )
            })
        };
        let (k_s, tau) = (need("k_s")?, need("ddq_r_filter_tau")?);
        let tau = crate::study::number(&tau).unwrap_or(0.0).max(1e-3);
        let mut joint_loop = toml::Table::new();
        joint_loop.insert("k_v".into(), k_s);
        joint_loop.insert("ddq_filter_tau".into(), tau.into());
        let baseline = |kind: &str, gains: &[(&str, f64)]| {
            let mut params: toml::Table =
                gains.iter().map(|&(k, v)| (k.into(), v.into())).collect();
            params.insert("joint_loop".into(), joint_loop.clone().into());
            let kind = kind.into();
            SchemeSpec { kind, params }
        };
        let (lambda, sigma, mu) = (("lambda", 0.5), ("sigma_threshold", 5.0), ("mu_max", 20.0));
        let mut ibuvs = scheme.clone();
        l.scenario.controller.scheme = match self {
            Self::IbuvsF => ibuvs,
            Self::IbuvsA => {
                ibuvs.params.insert("name".into(), "IBUVS-A".into());
                ibuvs.params.insert("alpha1".into(), 1.0.into());
                ibuvs
            }
            Self::Calibrated => baseline(
                "calibrated_ibvs",
                &[lambda, ("depth_estimate", 0.9), sigma, mu],
            ),
            Self::Broyden => baseline(
                "broyden",
                &[lambda, ("beta", 0.1), ("min_motion", 1e-4), sigma, mu],
            ),
        };
        Ok(l)
    }
}

/// Replays recorded inputs to a controller; a fresh controller every time the inputs wrap.
pub struct ControllerBench {
    loaded: LoadedScenario,
    controller: Box<dyn Controller>,
    inputs: std::sync::Arc<Vec<RecordedInput>>,
    i: usize,
}

impl ControllerBench {
    /// A controller of `kind` over `inputs` (must not be empty).
    pub fn new(
        base: &LoadedScenario,
        kind: BenchController,
        inputs: std::sync::Arc<Vec<RecordedInput>>,
    ) -> Result<Self> {
        if inputs.is_empty() {
            return Err(anyhow!("no recorded inputs to replay"));
        }
        let loaded = kind.scenario(base)?;
        let controller = Models::build(&loaded)?.controller();
        Ok(Self {
            loaded,
            controller,
            inputs,
            i: 0,
        })
    }

    /// Whether the next update needs [`Self::restart`] first (the recording has wrapped).
    pub fn needs_restart(&self) -> bool {
        self.i >= self.inputs.len()
    }

    /// A fresh controller at the start of the recording (not part of the timed work).
    pub fn restart(&mut self) -> Result<()> {
        self.controller = Models::build(&self.loaded)?.controller();
        self.i = 0;
        Ok(())
    }

    /// One update with the next recorded input.
    pub fn update(&mut self) -> Result<()> {
        let out = self
            .controller
            .update(&self.inputs[self.i].input())
            .map_err(|e| anyhow!("{e}"))?;
        std::hint::black_box(out);
        self.i += 1;
        Ok(())
    }
}

/// One trace row as the trace observer writes it ([`crate::observers::trace_row`]: the
/// controller's telemetry, then the CSV line), from the state of a simulation stepped 1 s into
/// the benchmark scenario.
pub struct TraceBench {
    sim: Simulation,
    writer: Option<TraceWriter>,
    path: PathBuf,
    row: Vec<Option<f64>>,
}

impl TraceBench {
    /// A trace in a temporary file (removed on drop).
    pub fn new(loaded: &LoadedScenario) -> Result<Self> {
        let mut sim = Simulation::new(Models::build(loaded)?, SimOptions::default())?;
        sim.run_until(1.0)?;
        let cols = crate::observers::trace_columns_of(sim.models());
        let path = temp_trace_path();
        let writer = TraceWriter::create(&path, cols).context("creating the bench trace")?;
        Ok(Self {
            sim,
            writer: Some(writer),
            path,
            row: Vec::new(),
        })
    }

    /// Columns per row.
    pub fn columns(&self) -> usize {
        self.writer.as_ref().map_or(0, |w| w.num_columns())
    }

    /// Builds and writes one row.
    pub fn row(&mut self) -> Result<()> {
        let Some(tw) = self.writer.as_mut() else {
            return Ok(());
        };
        crate::observers::trace_row(self.sim.models(), self.sim.state(), &mut self.row);
        tw.write_row(&self.row)?;
        Ok(())
    }
}

impl Drop for TraceBench {
    fn drop(&mut self) {
        if let Some(w) = self.writer.take() {
            let _ = w.finish(false);
        }
        remove_trace_files(&self.path);
    }
}

// ---------------------------------------------------------------------------------------------
// `testbed bench`.

/// Calls `f` (which returns the time of its timed part) until `seconds` of wall time have
/// passed, at least `min_calls` times; returns (calls, timed total).
pub fn time_for(
    seconds: f64,
    min_calls: u64,
    mut f: impl FnMut() -> Result<Duration>,
) -> Result<(u64, Duration)> {
    let start = Instant::now();
    let mut n = 0;
    let mut total = Duration::ZERO;
    while n < min_calls || start.elapsed().as_secs_f64() < seconds {
        total += f()?;
        n += 1;
    }
    Ok((n, total))
}

/// CPU model and core count from /proc/cpuinfo.
pub fn machine_info() -> String {
    let text = std::fs::read_to_string("/proc/cpuinfo").unwrap_or_default();
    let model = text
        .lines()
        .find(|l| l.starts_with("model name"))
        .and_then(|l| l.split_once(':'))
        .map_or("unknown CPU".to_string(), |(_, m)| m.trim().to_string());
    let cores = text.lines().filter(|l| l.starts_with("processor")).count();
    let avail = std::thread::available_parallelism().map_or(0, |n| n.get());
    format!("{model}, {cores} logical cores in /proc/cpuinfo ({avail} available to this process)")
}

fn timed(f: impl FnOnce() -> Result<()>) -> Result<Duration> {
    let t0 = Instant::now();
    f()?;
    Ok(t0.elapsed())
}

/// Runs every measurement (or those whose name contains `only`) for about `seconds` of wall
/// time each and renders the table.
pub fn run_bench(root: &Path, seconds: f64, only: Option<&str>) -> Result<String> {
    Ok(run_bench_figures(root, seconds, only, &MujocoOptions::default())?.0)
}

/// How `testbed bench` runs the MuJoCo anchor (issue 32).
#[derive(Clone, Debug)]
pub struct MujocoOptions {
    /// Steps per MuJoCo run (the median of `repeats` runs is the anchor).
    pub steps: u64,
    pub repeats: u64,
}

impl Default for MujocoOptions {
    fn default() -> Self {
        Self {
            steps: 100_000,
            repeats: 5,
        }
    }
}

/// [`run_bench`], with every figure also returned by name (µs per call, real-time factors,
/// MuJoCo's µs per step and the ratios to it), for `--json`.
pub fn run_bench_figures(
    root: &Path,
    seconds: f64,
    only: Option<&str>,
    mujoco: &MujocoOptions,
) -> Result<(String, Vec<(String, f64)>)> {
    let want = |name: &str| only.is_none_or(|o| name.contains(o));
    let seconds = if seconds.is_finite() && seconds > 0.0 {
        seconds
    } else {
        return Err(anyhow!(
            "--seconds: must be a positive number, got {seconds}"
        ));
    };
    let base = base_scenario(root)?;
    let sc = &base.scenario;
    let mut out = String::new();
    let _ = writeln!(out, "machine: {}", machine_info());
    let _ = writeln!(
        out,
        "scenario {BENCH_SCENARIO}: physics {} Hz ({} substeps), control {} Hz, camera {} Hz, 4 features; ~{seconds} s per measurement",
        1.0 / sc.plant.dt,
        sc.plant.substeps,
        sc.controller.rate_hz,
        sc.sensor.frame_rate_hz
    );
    let mut figures = Vec::new();
    component_timings(&mut out, &base, seconds, &want, &mut figures)?;
    closed_loop_rates(&mut out, &base, seconds, &want, &mut figures)?;
    if want("mujoco") {
        mujoco_anchor(&mut out, root, mujoco, &mut figures)?;
    }
    if want("stage shares") {
        stage_shares(&mut out, &base, seconds)?;
    }
    Ok((out, figures))
}

/// The plant-step figure the MuJoCo ratios use.
pub const PLANT_STEP_FIGURE: &str = "plant step, substeps 1";
/// The closed-loop figure the MuJoCo ratios use (its real-time factor).
pub const CLOSED_LOOP_FIGURE: &str =
    "closed loop, eth_cam2, trace off, Lyapunov check on (CLI default)";

/// MuJoCo stepping the same MICO in this session (issue 32): `crates/python/bench/mujoco_anchor.py`
/// run by `$VS_PYTHON` (default `python3`), and the ratios of the plant step and of the closed
/// loop's cost per simulated ms to it. Skipped, saying so, where MuJoCo is not installed.
fn mujoco_anchor(
    out: &mut String,
    root: &Path,
    opts: &MujocoOptions,
    figures: &mut Vec<(String, f64)>,
) -> Result<()> {
    eprintln!("bench: MuJoCo anchor");
    let python = std::env::var("VS_PYTHON").unwrap_or_else(|_| "python3".to_string());
    let json = temp_trace_path().with_extension("mujoco.json");
    let status = std::process::Command::new(&python)
        .arg(root.join("crates/python/bench/mujoco_anchor.py"))
        .args(["--steps", &opts.steps.to_string()])
        .args(["--repeats", &opts.repeats.to_string()])
        .arg("--json")
        .arg(&json)
        .stdout(std::process::Stdio::null())
        .status();
    let _ = writeln!(out);
    let text = match status {
        Ok(s) if s.success() => std::fs::read_to_string(&json).ok(),
        _ => None,
    };
    let _ = std::fs::remove_file(&json);
    let Some(text) = text else {
        let _ = writeln!(
            out,
            "MuJoCo anchor: skipped ({python} crates/python/bench/mujoco_anchor.py failed; `pip install mujoco`, or set VS_PYTHON)"
        );
        return Ok(());
    };
    let v: serde_json::Value = serde_json::from_str(&text).context("mujoco_anchor.py's JSON")?;
    let get = |k: &str| {
        v[k].as_f64()
            .ok_or_else(|| anyhow!("mujoco_anchor.py: no `{k}`"))
    };
    let (py, c) = (get("python_us")?, get("c_us")?);
    let _ = writeln!(
        out,
        "{:<58} {:>12}",
        format!(
            "MuJoCo {} on the same MICO (dt 1 ms, contacts off; median of {} × {} steps)",
            v["mujoco"].as_str().unwrap_or("?"),
            opts.repeats,
            opts.steps
        ),
        "µs per step"
    );
    let _ = writeln!(
        out,
        "{:<58} {py:>12.2}",
        "mj_step from Python, qfrc_applied = qfrc_bias (anchor)"
    );
    let _ = writeln!(
        out,
        "{:<58} {c:>12.2}",
        "MuJoCo's C loop (mj_step nstep = 1000)"
    );
    figures.push(("mujoco, mj_step from Python".into(), py));
    figures.push(("mujoco, C loop".into(), c));
    let find = |name: &str| figures.iter().find(|(n, _)| n == name).map(|(_, x)| *x);
    let (plant, closed) = (find(PLANT_STEP_FIGURE), find(CLOSED_LOOP_FIGURE));
    if let Some(plant) = plant {
        let _ = writeln!(
            out,
            "{:<58} {:>12.2}",
            "ratio: plant step (substeps 1) / anchor (target ≤ 1.5)",
            plant / py
        );
        figures.push(("ratio, plant step / mujoco python".into(), plant / py));
    }
    if let Some(rtf) = closed {
        // µs of wall time per simulated ms (= per physics step at 1 kHz).
        let per_ms = 1e3 / rtf;
        let _ = writeln!(
            out,
            "{:<58} {:>12.2}",
            "ratio: closed loop per simulated ms / anchor (target ≤ 2.5)",
            per_ms / py
        );
        figures.push(("closed loop, µs per simulated ms".into(), per_ms));
        figures.push(("ratio, closed loop / mujoco python".into(), per_ms / py));
    }
    Ok(())
}

/// The rendered-camera variant of [`BENCH_SCENARIO`] (issue 14).
pub const RENDERED_BENCH_SCENARIO: &str = "rendered/eth_cam2";

/// Loads [`RENDERED_BENCH_SCENARIO`].
pub fn rendered_scenario(root: &Path) -> Result<LoadedScenario> {
    let path = vs_scenario::resolve(RENDERED_BENCH_SCENARIO, root)?;
    Ok(vs_scenario::load(&path, root)?)
}

/// µs per rendered frame and per tracking step of `loaded`'s rendered camera (its settings:
/// blur, noise, anti-aliasing) at the recorded closed-loop configurations (the arm's capsules
/// drawn), `frames` frames after an untimed pass ([`vs_render::time_frames`]).
pub fn rendered_frame_timing(
    loaded: &LoadedScenario,
    inputs: &[RecordedInput],
    frames: usize,
) -> Result<vs_render::FrameTiming> {
    let world = Models::build(loaded)?;
    let rig = world.rig();
    let config = world
        .rendered
        .as_ref()
        .map(|c| c.config().clone())
        .ok_or_else(|| {
            anyhow!(
                "{}: field `sensor.kind`: not \"rendered\"",
                loaded.path.display()
            )
        })?;
    let mut sensor = vs_render::RenderedSensor::from_rig(&config, rig, loaded.scenario.seed)
        .map_err(|e| anyhow!("{e}"))?;
    let mut scenes = Vec::new();
    for r in inputs.iter().step_by(33) {
        scenes.push(vs_render::SceneState::from_rig(rig, &r.q).map_err(|e| anyhow!("{e}"))?);
    }
    if scenes.is_empty() {
        let q = &loaded.scenario.robot.initial_q;
        scenes.push(vs_render::SceneState::from_rig(rig, q).map_err(|e| anyhow!("{e}"))?);
    }
    Ok(vs_render::time_frames(&mut sensor, &scenes, frames))
}

/// The per-call timings of the plant step, the camera frame, each controller's update and a
/// trace row.
fn component_timings(
    out: &mut String,
    base: &LoadedScenario,
    seconds: f64,
    want: &dyn Fn(&str) -> bool,
    figures: &mut Vec<(String, f64)>,
) -> Result<()> {
    let _ = writeln!(out, "{:<58} {:>12} {:>12}", "item", "µs per call", "calls");
    let mut line = |out: &mut String, name: &str, (n, d): (u64, Duration)| {
        let us = d.as_secs_f64() * 1e6 / n.max(1) as f64;
        figures.push((name.to_string(), us));
        let _ = writeln!(out, "{name:<58} {us:>12.2} {n:>12}");
    };
    eprintln!("bench: recording 1 s of closed-loop inputs");
    let inputs = std::sync::Arc::new(record_inputs(base, 1.0)?);
    for substeps in [1, 2, 4] {
        if !want(&format!("plant step, substeps {substeps}")) {
            continue;
        }
        eprintln!("bench: plant step, substeps {substeps}");
        let mut b = PlantBench::new(base, substeps)?;
        let r = time_for(seconds, 100, || timed(|| b.step()))?;
        line(out, &format!("plant step, substeps {substeps}"), r);
    }
    if want("camera frame") {
        eprintln!("bench: camera frame");
        let mut cam = CameraBench::new(base, &inputs)?;
        let r = time_for(seconds, 100, || timed(|| cam.frame().map(|_| ())))?;
        line(out, "camera frame with occlusion rays (4 features)", r);
    }
    for kind in BenchController::ALL {
        if !want(&format!("controller {}", kind.name())) {
            continue;
        }
        eprintln!("bench: controller {}", kind.name());
        let mut b = ControllerBench::new(base, kind, inputs.clone())?;
        let r = time_for(seconds, 100, || {
            if b.needs_restart() {
                b.restart()?;
            }
            timed(|| b.update())
        })?;
        line(
            out,
            &format!("controller update, {} (4 features)", kind.name()),
            r,
        );
    }
    if want("rendered frame") || want("tracking step") {
        eprintln!("bench: rendered frame and tracking step");
        let frames = (seconds * 100.0).clamp(30.0, 3000.0) as usize;
        let rendered = rendered_scenario(&base.root)?;
        let t = rendered_frame_timing(&rendered, &inputs, frames)?;
        let us = |v: f64| Duration::from_secs_f64(v * 1e-6 * t.frames as f64);
        line(
            out,
            &format!(
                "rendered frame, {RENDERED_BENCH_SCENARIO} at 640×480 (ROI {:.0} px)",
                t.roi_pixels
            ),
            (t.frames as u64, us(t.render_us)),
        );
        line(
            out,
            "tracking step, 4 squares in that frame",
            (t.frames as u64, us(t.track_us)),
        );
        line(
            out,
            "both as the loop takes them (drawn where tracked)",
            (t.frames as u64, us(t.measure_us)),
        );
        let cam = Models::build(&rendered)?;
        let b = vs_render::bench_trajectory(cam.rig().camera(), cam.rig().board(), frames)
            .map_err(|e| anyhow!("{e}"))?;
        let us = |v: f64| Duration::from_secs_f64(v * 1e-6 * b.frames as f64);
        line(
            out,
            &format!(
                "rendered frame, default settings, board 0.6-0.8 m (ROI {:.0} px)",
                b.roi_pixels
            ),
            (b.frames as u64, us(b.render_us)),
        );
        line(
            out,
            "tracking step, default settings",
            (b.frames as u64, us(b.track_us)),
        );
    }
    if want("trace row") {
        eprintln!("bench: trace row");
        let mut tb = TraceBench::new(base)?;
        let r = time_for(seconds, 100, || timed(|| tb.row()))?;
        line(
            out,
            &format!("trace row (telemetry + CSV line, {} columns)", tb.columns()),
            r,
        );
    }

    Ok(())
}

/// The real-time factor of closed loops through run() itself, trace and Lyapunov check on or
/// off.
fn closed_loop_rates(
    out: &mut String,
    base: &LoadedScenario,
    seconds: f64,
    want: &dyn Fn(&str) -> bool,
    figures: &mut Vec<(String, f64)>,
) -> Result<()> {
    // Closed loop through run() itself.
    let rendered = rendered_scenario(&base.root)?;
    let rtf = |trace: bool, lyapunov: bool, loaded: &LoadedScenario| -> Result<(f64, f64)> {
        let start = Instant::now();
        let (mut sim, mut wall) = (0.0, 0.0);
        while sim == 0.0 || start.elapsed().as_secs_f64() < seconds {
            let world = Models::build(loaded)?;
            let path = trace.then(temp_trace_path);
            let s = closed_loop(world, 1.0, path.clone(), lyapunov)?;
            if let Some(p) = &path {
                remove_trace_files(p);
            }
            sim += s.simulated_s;
            wall += s.wall_s;
        }
        Ok((sim / wall, sim))
    };
    let _ = writeln!(out);
    let _ = writeln!(
        out,
        "{:<58} {:>12} {:>12}",
        "closed loop through testbed::run (Rerun off)", "real-time ×", "sim. s"
    );
    for (name, trace, lyap, loaded) in [
        (
            "eth_cam2, trace off, Lyapunov check on (CLI default)",
            false,
            true,
            base,
        ),
        (
            "eth_cam2, trace off, Lyapunov check off (as studies run)",
            false,
            false,
            base,
        ),
        (
            "eth_cam2, trace every step, Lyapunov check on",
            true,
            true,
            base,
        ),
        (
            "rendered/eth_cam2 (rendered camera), trace off, Lyapunov on",
            false,
            true,
            &rendered,
        ),
    ] {
        if !want(&format!("closed loop, {name}")) {
            continue;
        }
        eprintln!("bench: closed loop, {name}");
        let (f, sim) = rtf(trace, lyap, loaded)?;
        figures.push((format!("closed loop, {name}"), f));
        let _ = writeln!(out, "{name:<58} {f:>12.2} {sim:>12.1}");
    }

    Ok(())
}

/// The share of each stage in a profiled closed-loop second.
fn stage_shares(out: &mut String, base: &LoadedScenario, seconds: f64) -> Result<()> {
    eprintln!("bench: stage shares");
    // 1 s chunks from a fresh world (the first second of eth_cam2, transient included) until
    // `seconds` of wall time have passed.
    let mut st = StageTimes::default();
    while st.wall_s < seconds {
        st.add(&profiled_loop(base, 1.0, true)?);
    }
    let _ = writeln!(out);
    let _ = writeln!(
        out,
        "share of a closed-loop second (testbed::run profiled, trace and Rerun off, Lyapunov check at 100 Hz; {:.1} s simulated in {:.2} s, real-time × {:.2})",
        st.simulated_s,
        st.wall_s,
        st.simulated_s / st.wall_s.max(1e-9)
    );
    let _ = writeln!(
        out,
        "{:<40} {:>10} {:>12} {:>14} {:>8}",
        "stage", "calls/s", "µs per call", "ms per sim. s", "share"
    );
    let total: f64 = st.ns.iter().sum();
    for k in 0..st.ns.len() {
        let name = StageTimes::name(k);
        let per_s = st.calls[k] as f64 / st.simulated_s;
        let _ = writeln!(
            out,
            "{name:<40} {per_s:>10.0} {:>12.2} {:>14.2} {:>7.1} %",
            st.ns[k] / 1e3 / st.calls[k].max(1) as f64,
            st.ns[k] / 1e6 / st.simulated_s,
            100.0 * st.ns[k] / total.max(1.0)
        );
    }
    let plant = st.ns[PLANT_STAGE];
    let _ = writeln!(
        out,
        "everything but the plant step / plant step: {:.3} (target ≤ 0.25)",
        (total - plant) / plant.max(1.0)
    );
    Ok(())
}
