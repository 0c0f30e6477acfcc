//! Studies: many runs of prepared scenarios in parallel.
//!
//! [`run_parallel`] is the one machinery: it takes a `Vec` of prepared scenarios ([`Job`]), runs
//! them on a rayon pool of N threads with a progress bar and Rerun off, and returns one
//! [`Outcome`] per job, in the jobs' order. Every run is seeded by its own scenario, so the
//! results do not depend on the number of threads or on the order the pool runs them in.
//! Table 5 ([`Table5`]) and sweeps ([`SweepSpec`]) only prepare scenarios and read outcomes.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use vs_control::{
    ControlError, ControlInput, ControlOutput, Controller, GainSchedule, IbuvsConfig,
};
use vs_scenario::{
    LoadedScenario, MountingKind, SchemeSpec, Table5Group, Table5Study, Transform3x4,
};

use crate::run::{CONVERGENCE_PX, RunOptions, Sample, Summary, run};
use crate::setup::World;

// ---------------------------------------------------------------------------------------------
// The parallel-run machinery.

/// One prepared run: a label for the progress bar and errors, and the scenario to run.
#[derive(Clone, Debug)]
pub struct Job {
    /// Human-readable name of the run ("group 3 IBUVS-F", "run 7").
    pub label: String,
    /// The scenario, with the study's changes applied.
    pub scenario: LoadedScenario,
}

/// How [`run_parallel`] runs its jobs.
#[derive(Clone, Debug)]
pub struct ParallelOptions {
    /// Worker threads; `None` takes the available cores.
    pub threads: Option<usize>,
    /// Override of every scenario's duration (s).
    pub duration: Option<f64>,
    /// Convergence threshold on the average pixel error (px).
    pub threshold_px: f64,
    /// Draw a progress bar on stderr (hidden anyway when stderr is not a terminal).
    pub progress: bool,
    /// Set to stop every run early (Ctrl-C); the data so far is kept.
    pub stop: Arc<AtomicBool>,
    /// Wall-clock limit per run. A run past it is asked to stop (its data so far is kept and
    /// marked); one that does not return within [`TIMEOUT_GRACE`] more (a controller stuck in
    /// one update) is abandoned as an error, its thread left running until the process exits.
    /// `None`: no limit.
    pub run_timeout: Option<Duration>,
}

/// How long a run past its timeout gets to return after being asked to stop.
pub const TIMEOUT_GRACE: Duration = Duration::from_secs(5);

impl Default for ParallelOptions {
    fn default() -> Self {
        Self {
            threads: None,
            duration: None,
            threshold_px: CONVERGENCE_PX,
            progress: false,
            stop: Arc::new(AtomicBool::new(false)),
            run_timeout: None,
        }
    }
}

/// What a finished run gives a study (its samples are not kept).
#[derive(Clone, Debug)]
pub struct RunStats {
    /// The run's summary (its own convergence fields use the run loop's 10 px).
    pub summary: Summary,
    /// First time the average error fell below the study's threshold.
    pub convergent_time_s: Option<f64>,
    /// Time after which the average error stayed below the study's threshold to the end.
    pub settled_time_s: Option<f64>,
    /// The threshold both times refer to (px).
    pub threshold_px: f64,
}

/// The outcome of one job: its statistics, or why it could not run.
#[derive(Clone, Debug)]
pub struct Outcome {
    /// The job's label.
    pub label: String,
    /// Statistics, or the error (world build failure, run failure, panic).
    pub result: Result<RunStats, String>,
}

impl Outcome {
    /// The convergent time, `None` if the run failed or never converged.
    pub fn convergent_time(&self) -> Option<f64> {
        self.result.as_ref().ok().and_then(|s| s.convergent_time_s)
    }

    /// Converged, ran to its end, and finished below the threshold.
    pub fn success(&self) -> bool {
        self.result.as_ref().is_ok_and(|s| {
            s.convergent_time_s.is_some()
                && s.summary.stopped_early.is_none()
                && s.summary.final_error_px < s.threshold_px
        })
    }
}

/// All the outcomes of a batch and how long it took.
#[derive(Clone, Debug)]
pub struct Batch {
    /// One per job, in the jobs' order.
    pub outcomes: Vec<Outcome>,
    /// Wall-clock time of the whole batch (s).
    pub wall_s: f64,
    /// Threads used.
    pub threads: usize,
}

impl Batch {
    /// Runs per wall-clock second.
    pub fn runs_per_second(&self) -> f64 {
        self.outcomes.len() as f64 / self.wall_s.max(1e-9)
    }
}

/// The number of worker threads for a request (`None` or 0: the available cores).
pub fn thread_count(requested: Option<usize>) -> usize {
    match requested {
        Some(n) if n > 0 => n,
        _ => std::thread::available_parallelism().map_or(1, |n| n.get()),
    }
}

/// Checks a modified scenario with the scenario crate's validator (the same field checks as a
/// file gets), by writing it back to TOML and parsing it: errors name the field.
pub fn check(scenario: &LoadedScenario) -> Result<()> {
    let text = toml::to_string(&scenario.scenario)
        .map_err(|e| anyhow!("{}: cannot re-serialise: {e}", scenario.path.display()))?;
    vs_scenario::parse(&text, &scenario.path, &scenario.root)?;
    Ok(())
}

/// First time `err < threshold`, and the start of the final stretch below it.
pub fn convergence(samples: &[Sample], threshold_px: f64) -> (Option<f64>, Option<f64>) {
    let mut first = None;
    let mut since = None;
    for s in samples {
        if s.err_avg_px < threshold_px {
            first.get_or_insert(s.t);
            since.get_or_insert(s.t);
        } else {
            since = None;
        }
    }
    (first, since)
}

/// Wraps a controller so that a run whose state has gone non-finite stops with an error instead
/// of reaching the next update: a NaN in Q̂ would otherwise enter an SVD (nalgebra's `svd` has
/// no iteration limit and does not return on NaN input), and a study would hang on that run.
/// Checks the inputs, the torque and the estimates θ̂ after every update.
pub struct FiniteGuard {
    inner: Box<dyn Controller>,
}

impl FiniteGuard {
    /// Guards `inner`.
    pub fn new(inner: Box<dyn Controller>) -> Self {
        Self { inner }
    }
}

impl Controller for FiniteGuard {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn update(&mut self, input: &ControlInput<'_>) -> Result<ControlOutput, ControlError> {
        let fail = |quantity: &'static str, t: f64, name: &str| ControlError::NotFinite {
            controller: name.to_string(),
            t,
            quantity,
            diagnosis: "stopped by the study's finiteness guard".into(),
        };
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        if !finite(input.q) || !finite(input.dq) {
            return Err(fail("q or q̇ (plant state)", input.t, self.inner.name()));
        }
        let out = self.inner.update(input)?;
        if !finite(&out.tau) {
            return Err(fail("τ", input.t, self.inner.name()));
        }
        let (d, k, z) = self.inner.estimates();
        if !(finite(&d) && finite(&k) && finite(&z)) {
            return Err(fail("θ̂ (estimates)", input.t, self.inner.name()));
        }
        Ok(out)
    }

    fn telemetry(&self) -> vs_control::Telemetry {
        self.inner.telemetry()
    }

    fn estimates(&self) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        self.inner.estimates()
    }

    fn lyapunov(&self, truth: &vs_control::LyapunovTruth<'_>) -> Option<f64> {
        self.inner.lyapunov(truth)
    }
}

fn simulate(job: Job, opts: &ParallelOptions, stop: Arc<AtomicBool>) -> Result<RunStats> {
    let mut world = World::build(job.scenario)?;
    let inner = std::mem::replace(&mut world.controller, Box::new(Placeholder));
    world.controller = Box::new(FiniteGuard::new(inner));
    let options = RunOptions {
        trace: None,
        trace_every: 1,
        rerun: vs_recorder::RerunSink::Disabled,
        rerun_fallback: std::env::temp_dir().join("ibuvs_study_unused.rrd"),
        duration: opts.duration,
        stop,
        lyapunov: false,
        ..RunOptions::default()
    };
    let result = run(world, &options)?;
    let (c, s) = convergence(&result.samples, opts.threshold_px);
    Ok(RunStats {
        summary: result.summary,
        convergent_time_s: c,
        settled_time_s: s,
        threshold_px: opts.threshold_px,
    })
}

fn catch(label: &str, work: impl FnOnce() -> Result<RunStats>) -> Result<RunStats, String> {
    match std::panic::catch_unwind(std::panic::AssertUnwindSafe(work)) {
        Ok(Ok(s)) => Ok(s),
        Ok(Err(e)) => Err(format!("{label}: {e:#}")),
        Err(p) => {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| s.to_string()))
                .unwrap_or_else(|| "unknown panic".into());
            Err(format!("{label}: panicked: {msg}"))
        }
    }
}

fn run_job(job: Job, opts: &ParallelOptions) -> Result<RunStats, String> {
    let label = job.label.clone();
    let Some(limit) = opts.run_timeout else {
        return catch(&label, || simulate(job, opts, opts.stop.clone()));
    };
    // Watchdog: the run goes on its own thread with its own stop flag, which this worker sets
    // on Ctrl-C or at the deadline.
    let stop = Arc::new(AtomicBool::new(false));
    let (tx, rx) = std::sync::mpsc::channel();
    let thread_opts = opts.clone();
    let thread_stop = stop.clone();
    let thread_label = label.clone();
    let spawned = std::thread::Builder::new()
        .name(format!("run {label}"))
        .spawn(move || {
            let r = catch(&thread_label, || simulate(job, &thread_opts, thread_stop));
            let _ = tx.send(r);
        });
    if let Err(e) = spawned {
        return Err(format!("{label}: cannot start its thread: {e}"));
    }
    let start = Instant::now();
    let mut timed_out = false;
    loop {
        match rx.recv_timeout(Duration::from_millis(100)) {
            Ok(mut r) => {
                if timed_out && let Ok(st) = &mut r {
                    st.summary.stopped_early = Some(format!(
                        "run timeout: {:.0} s of wall time (at t = {:.3} s)",
                        limit.as_secs_f64(),
                        st.summary.simulated_s
                    ));
                }
                return r;
            }
            Err(std::sync::mpsc::RecvTimeoutError::Disconnected) => {
                return Err(format!("{label}: its thread ended without a result"));
            }
            Err(std::sync::mpsc::RecvTimeoutError::Timeout) => {}
        }
        if opts.stop.load(Ordering::Relaxed) {
            stop.store(true, Ordering::Relaxed);
        }
        let elapsed = start.elapsed();
        if !timed_out && elapsed >= limit {
            timed_out = true;
            stop.store(true, Ordering::Relaxed);
        }
        if timed_out && elapsed >= limit + TIMEOUT_GRACE {
            return Err(format!(
                "{label}: no result {:.0} s after its {:.0} s run timeout: abandoned (stuck inside one step, e.g. a controller update that never returns; its thread keeps a core busy until the process exits)",
                TIMEOUT_GRACE.as_secs_f64(),
                limit.as_secs_f64()
            ));
        }
    }
}

/// Runs prepared scenarios in parallel on a pool of `opts.threads` threads, Rerun off, the
/// Lyapunov check off; returns one outcome per job in the jobs' order. A job that fails becomes
/// an error outcome; the others still run.
pub fn run_parallel(jobs: Vec<Job>, opts: &ParallelOptions) -> Result<Batch> {
    let threads = thread_count(opts.threads);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(|i| format!("study-{i}"))
        .build()
        .context("starting the worker threads")?;
    let bar = if opts.progress {
        let b = ProgressBar::with_draw_target(
            Some(jobs.len() as u64),
            ProgressDrawTarget::stderr_with_hz(4),
        );
        let style = ProgressStyle::with_template(
            "{bar:40.cyan/blue} {pos}/{len} runs  {elapsed_precise} (eta {eta})  {msg}",
        )
        .unwrap_or_else(|_| ProgressStyle::default_bar());
        b.set_style(style);
        b.set_message(format!("{threads} threads"));
        b.tick();
        b
    } else {
        ProgressBar::hidden()
    };
    let start = Instant::now();
    let outcomes = pool.install(|| {
        use rayon::prelude::*;
        jobs.into_par_iter()
            .map(|job| {
                let label = job.label.clone();
                let result = run_job(job, opts);
                bar.inc(1);
                bar.set_message(format!("done: {label}"));
                Outcome { label, result }
            })
            .collect::<Vec<_>>()
    });
    bar.finish_and_clear();
    Ok(Batch {
        outcomes,
        wall_s: start.elapsed().as_secs_f64(),
        threads,
    })
}

/// Stands in for a controller while it is being wrapped.
struct Placeholder;

impl Controller for Placeholder {
    fn name(&self) -> &str {
        "placeholder"
    }
    fn update(&mut self, _: &ControlInput<'_>) -> Result<ControlOutput, ControlError> {
        Err(ControlError::BadInput {
            controller: "placeholder".into(),
            reason: "not a controller".into(),
        })
    }
    fn telemetry(&self) -> vs_control::Telemetry {
        vs_control::Telemetry::default()
    }
}

// ---------------------------------------------------------------------------------------------
// Small helpers.

fn fmt_opt(v: Option<f64>, prec: usize) -> String {
    v.map_or("—".to_string(), |v| format!("{v:.prec$}"))
}

fn csv_num(v: Option<f64>) -> String {
    match v {
        Some(v) if v.is_finite() => format!("{v}"),
        _ => String::new(),
    }
}

fn csv_text(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Writes a file, creating its directory.
pub fn write_file(path: &Path, text: &str) -> Result<()> {
    if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
        std::fs::create_dir_all(dir).with_context(|| format!("creating {}", dir.display()))?;
    }
    std::fs::write(path, text).with_context(|| format!("writing {}", path.display()))
}

/// Median and quartiles (linear interpolation between order statistics).
pub fn quartiles(values: &[f64]) -> Option<[f64; 3]> {
    let mut v: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
    if v.is_empty() {
        return None;
    }
    v.sort_by(f64::total_cmp);
    let q = |p: f64| {
        let h = p * (v.len() - 1) as f64;
        let lo = h.floor() as usize;
        let hi = h.ceil() as usize;
        v[lo] + (h - lo as f64) * (v[hi] - v[lo])
    };
    Some([q(0.25), q(0.5), q(0.75)])
}

fn resolve_relative(name: &str, root: &Path, beside: &Path) -> Result<PathBuf> {
    match vs_scenario::resolve(name, root) {
        Ok(p) => Ok(p),
        Err(e) => {
            let alt = beside
                .parent()
                .map(|d| d.join(name))
                .filter(|p| p.is_file());
            alt.ok_or_else(|| anyhow!("{e}"))
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Table 5.

/// The three schemes of Table 5, in the paper's column order.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Table5Scheme {
    /// IBUVS-A, ref. [31].
    A,
    /// IBUVS-AAG, ref. [32].
    Aag,
    /// IBUVS-F.
    F,
}

impl Table5Scheme {
    /// In column order.
    pub const ALL: [Self; 3] = [Self::A, Self::Aag, Self::F];

    /// The paper's name.
    pub fn name(self) -> &'static str {
        match self {
            Self::A => "IBUVS-A",
            Self::Aag => "IBUVS-AAG",
            Self::F => "IBUVS-F",
        }
    }
}

/// A loaded Table 5 study: the file, its base scenario.
#[derive(Clone, Debug)]
pub struct Table5 {
    /// The study.
    pub study: Table5Study,
    /// Where it was read from.
    pub path: PathBuf,
    /// The base scenario.
    pub base: LoadedScenario,
    /// Shared gains of the templates that differ from the base scenario's scheme (the file
    /// copies them; the base may have been tuned since).
    pub notes: Vec<String>,
}

/// Notes for every field other than name, α1 and λ where `template` differs from `base`.
fn template_drift(
    field: &str,
    template: &IbuvsConfig,
    base: &IbuvsConfig,
    base_name: &str,
) -> Vec<String> {
    let mut out = Vec::new();
    let mut cmp = |name: &str, a: String, b: String| {
        if a != b {
            out.push(format!(
                "{field}.{name} = {a} differs from {base_name}'s controller.scheme.{name} = {b}"
            ));
        }
    };
    cmp("k_y", format!("{}", template.k_y), format!("{}", base.k_y));
    cmp(
        "k_s",
        format!("{:?}", template.k_s),
        format!("{:?}", base.k_s),
    );
    cmp(
        "psi_d_inv",
        format!("{}", template.psi_d_inv),
        format!("{}", base.psi_d_inv),
    );
    cmp(
        "psi_k_inv",
        format!("{}", template.psi_k_inv),
        format!("{}", base.psi_k_inv),
    );
    cmp(
        "psi_z_inv",
        format!("{}", template.psi_z_inv),
        format!("{}", base.psi_z_inv),
    );
    cmp(
        "image_scale",
        format!("{}", template.image_scale),
        format!("{}", base.image_scale),
    );
    cmp(
        "depth_min",
        format!("{}", template.depth_min),
        format!("{}", base.depth_min),
    );
    cmp(
        "depth_max",
        format!("{}", template.depth_max),
        format!("{}", base.depth_max),
    );
    cmp(
        "sigma_threshold",
        format!("{}", template.sigma_threshold),
        format!("{}", base.sigma_threshold),
    );
    cmp(
        "mu_max",
        format!("{}", template.mu_max),
        format!("{}", base.mu_max),
    );
    cmp(
        "ddq_r_filter_tau",
        format!("{}", template.ddq_r_filter_tau),
        format!("{}", base.ddq_r_filter_tau),
    );
    cmp(
        "predict_pixels",
        format!("{}", template.predict_pixels),
        format!("{}", base.predict_pixels),
    );
    cmp(
        "residual_warning",
        format!("{}", template.residual_warning),
        format!("{}", base.residual_warning),
    );
    cmp(
        "max_pixel_age",
        format!("{}", template.max_pixel_age),
        format!("{}", base.max_pixel_age),
    );
    out
}

impl Table5 {
    /// Loads and checks a study (`scenarios/NAME.toml` or a path); errors name the file and field.
    pub fn load(name_or_path: &str, root: &Path) -> Result<Self> {
        let path = vs_scenario::resolve(name_or_path, root)?;
        let file = path.display().to_string();
        let text = std::fs::read_to_string(&path).with_context(|| format!("reading {file}"))?;
        let study: Table5Study = toml::from_str(&text).map_err(|e| {
            let hint = if text.lines().any(|l| l.trim_start().starts_with("study")) {
                ""
            } else {
                " (not a study file: a Table 5 study starts with study = \"table5\")"
            };
            anyhow!("{file}{hint}: {e}")
        })?;
        let bad = |field: &str, reason: String| anyhow!("{file}: field `{field}`: {reason}");
        if study.study != "table5" {
            return Err(bad(
                "study",
                format!("must be \"table5\", got {:?}", study.study),
            ));
        }
        let positive = |field: &str, v: f64| {
            if v.is_finite() && v > 0.0 {
                Ok(())
            } else {
                Err(bad(field, format!("must be a positive number, got {v}")))
            }
        };
        positive("duration", study.duration)?;
        positive("threshold_px", study.threshold_px)?;
        if study.groups.is_empty() {
            return Err(bad("groups", "needs at least one [[groups]] entry".into()));
        }
        for (i, g) in study.groups.iter().enumerate() {
            let f = |name: &str| format!("groups[{i}].{name}");
            positive(&f("a_lambda"), g.a_lambda)?;
            positive(&f("f_lambda"), g.f_lambda)?;
            positive(&f("aag[0] (λ(∞))"), g.aag[0])?;
            positive(&f("aag[1] (λ(0))"), g.aag[1])?;
            if !(g.aag[2].is_finite() && g.aag[2] >= 0.0) {
                return Err(bad(
                    &f("aag[2] (λ'(0))"),
                    format!("must be a non-negative number, got {}", g.aag[2]),
                ));
            }
            if g.aag[1] < g.aag[0] {
                return Err(bad(
                    &f("aag"),
                    format!("λ(0) = {} is below λ(∞) = {} (66)", g.aag[1], g.aag[0]),
                ));
            }
            for (k, t) in g.paper_s.iter().enumerate() {
                positive(&f(&format!("paper_s[{k}]")), *t)?;
            }
        }
        if !matches!(study.ibuvs_aag.gain, GainSchedule::Adaptive { .. }) {
            return Err(bad(
                "ibuvs_aag.gain",
                "must be kind = \"adaptive\" (it supplies error_unit_px; the three gains are set per group)".into(),
            ));
        }
        let base_path = resolve_relative(&study.base, root, &path)
            .with_context(|| format!("{file}: field `base`"))?;
        let base =
            vs_scenario::load(&base_path, root).with_context(|| format!("{file}: field `base`"))?;
        let mut notes = Vec::new();
        if let SchemeSpec::Ibuvs(b) = &base.scenario.controller.scheme {
            for (field, tpl) in [
                ("ibuvs_a", &study.ibuvs_a),
                ("ibuvs_aag", &study.ibuvs_aag),
                ("ibuvs_f", &study.ibuvs_f),
            ] {
                notes.extend(template_drift(field, tpl, b, &study.base));
            }
        }
        let t = Self {
            study,
            path,
            base,
            notes,
        };
        // Every template must make a valid scenario.
        for (scheme, field) in [
            (Table5Scheme::A, "ibuvs_a"),
            (Table5Scheme::Aag, "ibuvs_aag"),
            (Table5Scheme::F, "ibuvs_f"),
        ] {
            let s = t.scenario(0, scheme);
            check(&s).with_context(|| {
                format!("{file}: field `{field}` (checked as `controller.scheme` of the base)")
            })?;
        }
        Ok(t)
    }

    /// The controller of group `g` (0-based) for `scheme`.
    pub fn config(&self, g: usize, scheme: Table5Scheme) -> IbuvsConfig {
        let grp: &Table5Group = &self.study.groups[g];
        match scheme {
            Table5Scheme::A => IbuvsConfig {
                gain: GainSchedule::Constant {
                    lambda: grp.a_lambda,
                },
                ..self.study.ibuvs_a.clone()
            },
            Table5Scheme::F => IbuvsConfig {
                gain: GainSchedule::Constant {
                    lambda: grp.f_lambda,
                },
                ..self.study.ibuvs_f.clone()
            },
            Table5Scheme::Aag => {
                let unit = match self.study.ibuvs_aag.gain {
                    GainSchedule::Adaptive { error_unit_px, .. } => error_unit_px,
                    GainSchedule::Constant { .. } => 1.0, // refused by `load`
                };
                IbuvsConfig {
                    gain: GainSchedule::Adaptive {
                        lambda_inf: grp.aag[0],
                        lambda_zero: grp.aag[1],
                        slope_zero: grp.aag[2],
                        error_unit_px: unit,
                    },
                    ..self.study.ibuvs_aag.clone()
                }
            }
        }
    }

    /// The base scenario with group `g`'s `scheme` and the study's duration.
    pub fn scenario(&self, g: usize, scheme: Table5Scheme) -> LoadedScenario {
        let mut s = self.base.clone();
        s.scenario.controller.scheme = SchemeSpec::Ibuvs(self.config(g, scheme));
        s.scenario.duration = self.study.duration;
        s
    }

    /// The 3 × groups jobs, group-major, schemes in column order.
    pub fn jobs(&self) -> Vec<Job> {
        let mut jobs = Vec::new();
        for g in 0..self.study.groups.len() {
            for scheme in Table5Scheme::ALL {
                jobs.push(Job {
                    label: format!("group {} {}", g + 1, scheme.name()),
                    scenario: self.scenario(g, scheme),
                });
            }
        }
        jobs
    }
}

/// One cell of the table.
#[derive(Clone, Debug)]
pub struct Table5Cell {
    /// Our convergent time (s), `None` if never.
    pub ours_s: Option<f64>,
    /// The paper's (s).
    pub paper_s: f64,
    /// The run's outcome.
    pub outcome: Outcome,
}

/// The table with the claims computed from it.
#[derive(Clone, Debug)]
pub struct Table5Report {
    /// The study.
    pub study: Table5Study,
    /// Duration each run was given (s).
    pub duration: f64,
    /// Per group, the cells of A, AAG, F.
    pub rows: Vec<[Table5Cell; 3]>,
}

/// A claim of the paper checked against numbers.
#[derive(Clone, Debug)]
pub struct Claim {
    /// Short statement.
    pub statement: String,
    /// Groups where it holds over groups considered, on our numbers.
    pub ours: (usize, usize),
    /// The same on the paper's numbers.
    pub paper: (usize, usize),
    /// Groups (1-based) where it fails here.
    pub failing_groups: Vec<usize>,
    /// Extra detail (fit results).
    pub detail: String,
}

impl Claim {
    /// Whether it holds in every group considered, here.
    pub fn holds(&self) -> bool {
        self.ours.0 == self.ours.1 && self.ours.1 > 0
    }
}

/// "—" for never, "fail" for a run that failed or stopped early, else the time.
fn cell_text(c: &Table5Cell) -> String {
    let ran = c
        .outcome
        .result
        .as_ref()
        .is_ok_and(|r| r.summary.stopped_early.is_none());
    if ran {
        fmt_opt(c.ours_s, 3)
    } else {
        "fail".into()
    }
}

/// Least-squares fit of y = c·x through the origin: (c, R² about the mean of y).
pub fn fit_through_origin(x: &[f64], y: &[f64]) -> Option<(f64, f64)> {
    let sxx: f64 = x.iter().map(|a| a * a).sum();
    if x.is_empty() || sxx <= 0.0 {
        return None;
    }
    let c = x.iter().zip(y).map(|(a, b)| a * b).sum::<f64>() / sxx;
    let mean = y.iter().sum::<f64>() / y.len() as f64;
    let ss_res: f64 = x.iter().zip(y).map(|(a, b)| (b - c * a).powi(2)).sum();
    let ss_tot: f64 = y.iter().map(|b| (b - mean).powi(2)).sum();
    let r2 = if ss_tot > 0.0 {
        1.0 - ss_res / ss_tot
    } else {
        f64::NAN
    };
    Some((c, r2))
}

/// Tolerance of claim (d): |t / (ln(e0/threshold)/λ) − 1| within this in every group.
pub const LOG_LAW_TOLERANCE: f64 = 0.25;

impl Table5Report {
    /// Reads the outcomes of [`Table5::jobs`] (same order).
    pub fn new(t: &Table5, duration: f64, outcomes: Vec<Outcome>) -> Self {
        let mut it = outcomes.into_iter();
        let rows = t
            .study
            .groups
            .iter()
            .map(|g| {
                std::array::from_fn(|k| {
                    let outcome = it.next().unwrap_or(Outcome {
                        label: "missing".into(),
                        result: Err("no outcome".into()),
                    });
                    // A run that failed or stopped early has no convergent time.
                    let ran = outcome
                        .result
                        .as_ref()
                        .is_ok_and(|r| r.summary.stopped_early.is_none());
                    Table5Cell {
                        ours_s: outcome.convergent_time().filter(|_| ran),
                        paper_s: g.paper_s[k],
                        outcome,
                    }
                })
            })
            .collect();
        Self {
            study: t.study.clone(),
            duration,
            rows,
        }
    }

    /// The table in the paper's layout, ours beside the paper's.
    pub fn render_table(&self) -> String {
        let mut s = String::new();
        let _ = writeln!(
            s,
            "Table 5 on {} ({} s per run, convergent time = first t with average error < {} px; — = never; fail = the run failed or stopped early, see below)",
            self.study.base, self.duration, self.study.threshold_px
        );
        let _ = writeln!(
            s,
            "{:>5} | {:>5} {:>8} {:>8} | {:>20} {:>8} {:>8} | {:>5} {:>8} {:>8} | {:>7}",
            "",
            "A: λ",
            "ours",
            "paper",
            "AAG: λ(∞),λ(0),λ'(0)",
            "ours",
            "paper",
            "F: λ",
            "ours",
            "paper",
            "e0 (px)"
        );
        let _ = writeln!(s, "{}", "-".repeat(112));
        for (i, (row, g)) in self.rows.iter().zip(&self.study.groups).enumerate() {
            let e0 = row
                .iter()
                .find_map(|c| c.outcome.result.as_ref().ok())
                .map_or(f64::NAN, |r| r.summary.initial_error_px);
            let _ = writeln!(
                s,
                "{:>5} | {:>5.2} {:>8} {:>8.3} | {:>20} {:>8} {:>8.3} | {:>5.2} {:>8} {:>8.3} | {:>7.1}",
                i + 1,
                g.a_lambda,
                cell_text(&row[0]),
                row[0].paper_s,
                format!("{:.2}, {:.2}, {:.2}", g.aag[0], g.aag[1], g.aag[2]),
                cell_text(&row[1]),
                row[1].paper_s,
                g.f_lambda,
                cell_text(&row[2]),
                row[2].paper_s,
                e0
            );
        }
        for cell in self.rows.iter().flatten() {
            match &cell.outcome.result {
                Err(e) => {
                    let _ = writeln!(s, "  FAILED {e}");
                }
                Ok(r) => {
                    if let Some(e) = &r.summary.stopped_early {
                        let _ = writeln!(s, "  stopped early {}: {e}", cell.outcome.label);
                    }
                }
            }
        }
        s
    }

    fn pairwise(&self, statement: &str, fast: usize, slow: usize, groups: &[usize]) -> Claim {
        let mut ours = (0, 0);
        let mut paper = (0, 0);
        let mut failing = Vec::new();
        for &g in groups {
            let row = &self.rows[g];
            ours.1 += 1;
            paper.1 += 1;
            match (row[fast].ours_s, row[slow].ours_s) {
                (Some(a), Some(b)) if a < b => ours.0 += 1,
                _ => failing.push(g + 1),
            }
            if row[fast].paper_s < row[slow].paper_s {
                paper.0 += 1;
            }
        }
        Claim {
            statement: statement.into(),
            ours,
            paper,
            failing_groups: failing,
            detail: String::new(),
        }
    }

    /// Claims (a)-(d) of the paper, on our numbers and on the paper's.
    pub fn claims(&self) -> Vec<Claim> {
        let all: Vec<usize> = (0..self.rows.len()).collect();
        let late: Vec<usize> = (2..self.rows.len()).collect();
        let mut claims = vec![
            self.pairwise(
                "(a) IBUVS-F converges faster than IBUVS-A in every group",
                2,
                0,
                &all,
            ),
            self.pairwise(
                "(b) IBUVS-AAG converges faster than IBUVS-A in every group",
                1,
                0,
                &all,
            ),
            self.pairwise(
                "(c) IBUVS-F converges faster than IBUVS-AAG in groups 3-7",
                2,
                1,
                &late,
            ),
        ];
        // (d) A's time ≈ ln(e0/threshold)/λ.
        let thr = self.study.threshold_px;
        let mut xs = Vec::new();
        let mut ys = Vec::new();
        let mut ours = (0, self.rows.len());
        let mut failing = Vec::new();
        let mut detail = String::new();
        let mut ratios = Vec::new();
        for (i, (row, g)) in self.rows.iter().zip(&self.study.groups).enumerate() {
            let e0 = row[0]
                .outcome
                .result
                .as_ref()
                .map_or(f64::NAN, |r| r.summary.initial_error_px);
            let pred = (e0 / thr).ln() / g.a_lambda;
            match row[0].ours_s {
                Some(t) if pred.is_finite() && pred > 0.0 => {
                    xs.push(pred);
                    ys.push(t);
                    let r = t / pred;
                    ratios.push(format!("{}: {r:.2}", i + 1));
                    if (r - 1.0).abs() <= LOG_LAW_TOLERANCE {
                        ours.0 += 1;
                    } else {
                        failing.push(i + 1);
                    }
                }
                _ => {
                    ratios.push(format!("{}: —", i + 1));
                    failing.push(i + 1);
                }
            }
        }
        match fit_through_origin(&xs, &ys) {
            Some((c, r2)) => {
                let _ = write!(
                    detail,
                    "fit t_A = c·ln(e0/{thr} px)/λ over {} converged groups: c = {c:.3}, R² = {r2:.3}; per-group t/prediction {}",
                    xs.len(),
                    ratios.join(", ")
                );
            }
            None => detail.push_str("no converged IBUVS-A run to fit"),
        }
        // The paper does not give e0: the e0 its times imply, 10 px·exp(λ t).
        let implied: Vec<f64> = self
            .rows
            .iter()
            .zip(&self.study.groups)
            .map(|(row, g)| thr * (g.a_lambda * row[0].paper_s).exp())
            .collect();
        let lo = implied.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = implied.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let _ = write!(
            detail,
            "; the paper's times imply e0 = {thr}·exp(λ·t) between {lo:.0} and {hi:.0} px ({})",
            implied
                .iter()
                .map(|v| format!("{v:.0}"))
                .collect::<Vec<_>>()
                .join(", ")
        );
        claims.push(Claim {
            statement: format!(
                "(d) IBUVS-A's time ≈ ln(e0/{thr} px)/λ (within ±{:.0} % in every group)",
                100.0 * LOG_LAW_TOLERANCE
            ),
            ours,
            paper: (0, 0),
            failing_groups: failing,
            detail,
        });
        claims
    }

    /// The claims, one paragraph each.
    pub fn render_claims(&self) -> String {
        let mut s = String::from("Claims of the paper, computed from the numbers above:\n");
        for c in self.claims() {
            let verdict = if c.holds() { "HOLDS" } else { "DOES NOT HOLD" };
            let _ = write!(
                s,
                "  {verdict:<13} {}\n                here: {}/{} groups",
                c.statement, c.ours.0, c.ours.1
            );
            if !c.failing_groups.is_empty() {
                let _ = write!(s, " (fails in {:?})", c.failing_groups);
            }
            if c.paper.1 > 0 {
                let _ = write!(s, "; on the paper's own times: {}/{}", c.paper.0, c.paper.1);
            }
            s.push('\n');
            if !c.detail.is_empty() {
                let _ = writeln!(s, "                {}", c.detail);
            }
        }
        s
    }

    /// One CSV row per group × scheme.
    pub fn csv(&self) -> String {
        let mut s = String::from(
            "group,scheme,lambda,lambda_inf,lambda_zero,slope_zero,error_unit_px,alpha1,paper_s,convergent_time_s,settled_time_s,threshold_px,initial_error_px,final_error_px,rms_error_px,clamp_events,features_lost,warnings,stopped_early,error,wall_s\n",
        );
        for (i, (row, g)) in self.rows.iter().zip(&self.study.groups).enumerate() {
            for (k, scheme) in Table5Scheme::ALL.iter().enumerate() {
                let cell = &row[k];
                let (lam, linf, lzero, slope, unit) = match scheme {
                    Table5Scheme::A => (Some(g.a_lambda), None, None, None, None),
                    Table5Scheme::F => (Some(g.f_lambda), None, None, None, None),
                    Table5Scheme::Aag => (
                        None,
                        Some(g.aag[0]),
                        Some(g.aag[1]),
                        Some(g.aag[2]),
                        match self.study.ibuvs_aag.gain {
                            GainSchedule::Adaptive { error_unit_px, .. } => Some(error_unit_px),
                            GainSchedule::Constant { .. } => None,
                        },
                    ),
                };
                let alpha1 = match scheme {
                    Table5Scheme::A => self.study.ibuvs_a.alpha1,
                    Table5Scheme::Aag => self.study.ibuvs_aag.alpha1,
                    Table5Scheme::F => self.study.ibuvs_f.alpha1,
                };
                let r = cell.outcome.result.as_ref().ok();
                let sm = r.map(|r| &r.summary);
                let _ = writeln!(
                    s,
                    "{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
                    i + 1,
                    scheme.name(),
                    csv_num(lam),
                    csv_num(linf),
                    csv_num(lzero),
                    csv_num(slope),
                    csv_num(unit),
                    alpha1,
                    cell.paper_s,
                    csv_num(cell.ours_s),
                    csv_num(r.and_then(|r| r.settled_time_s)),
                    self.study.threshold_px,
                    csv_num(sm.map(|s| s.initial_error_px)),
                    csv_num(sm.map(|s| s.final_error_px)),
                    csv_num(sm.map(|s| s.rms_error_px)),
                    sm.map_or(String::new(), |s| s.clamp_events.to_string()),
                    sm.map_or(String::new(), |s| s.features_lost.to_string()),
                    csv_text(&sm.map_or(String::new(), |s| {
                        s.warnings
                            .iter()
                            .map(|(k, v)| format!("{k}={v}"))
                            .collect::<Vec<_>>()
                            .join(";")
                    })),
                    csv_text(sm.and_then(|s| s.stopped_early.as_deref()).unwrap_or("")),
                    csv_text(
                        cell.outcome
                            .result
                            .as_ref()
                            .err()
                            .map_or("", |e| e.as_str())
                    ),
                    csv_num(sm.map(|s| s.wall_s)),
                );
            }
        }
        s
    }
}

// ---------------------------------------------------------------------------------------------
// Sweeps.

/// A scenario parameter a sweep can set.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ParamKey {
    /// λ of a constant gain (IBUVS) or of a baseline (`controller.scheme.gain.lambda` / `.lambda`).
    Lambda,
    /// K_y (`controller.scheme.k_y`).
    KY,
    /// Factor on every K_s entry (`controller.scheme.k_s`).
    KsScale,
    /// α1 (`controller.scheme.alpha1`).
    Alpha1,
    /// Pixel noise σ (`sensor.noise_sigma_px`).
    NoisePx,
    /// Frame latency (`sensor.latency_frames`), an integer.
    LatencyFrames,
    /// Frame drop probability (`sensor.drop_probability`).
    DropProbability,
    /// Ψ_k⁻¹ (`controller.scheme.psi_k_inv`).
    PsiKInv,
    /// Ψ_z⁻¹ (`controller.scheme.psi_z_inv`).
    PsiZInv,
    /// Ψ_d⁻¹ (`controller.scheme.psi_d_inv`).
    PsiDInv,
    /// Pixels per controller image unit (`controller.scheme.image_scale`).
    ImageScale,
    /// θ̂_d(0) scale (`controller.prior.dynamics_scale`).
    DynamicsScale,
    /// rapier substeps (`plant.substeps`), an integer.
    Substeps,
}

impl ParamKey {
    /// Every key with its command-line name.
    pub const ALL: [(Self, &'static str); 13] = [
        (Self::Lambda, "lambda"),
        (Self::KY, "k_y"),
        (Self::KsScale, "k_s_scale"),
        (Self::Alpha1, "alpha1"),
        (Self::NoisePx, "noise_px"),
        (Self::LatencyFrames, "latency_frames"),
        (Self::DropProbability, "drop_probability"),
        (Self::PsiKInv, "psi_k_inv"),
        (Self::PsiZInv, "psi_z_inv"),
        (Self::PsiDInv, "psi_d_inv"),
        (Self::ImageScale, "image_scale"),
        (Self::DynamicsScale, "dynamics_scale"),
        (Self::Substeps, "substeps"),
    ];

    /// The command-line name.
    pub fn name(self) -> &'static str {
        Self::ALL
            .iter()
            .find(|(k, _)| *k == self)
            .map_or("?", |(_, n)| n)
    }

    /// The key of a command-line name.
    pub fn parse(s: &str) -> Result<Self> {
        Self::ALL
            .iter()
            .find(|(_, n)| *n == s)
            .map(|(k, _)| *k)
            .ok_or_else(|| {
                anyhow!(
                    "unknown sweep parameter `{s}` (known: {})",
                    Self::ALL
                        .iter()
                        .map(|(_, n)| *n)
                        .collect::<Vec<_>>()
                        .join(", ")
                )
            })
    }

    fn integer(self) -> bool {
        matches!(self, Self::LatencyFrames | Self::Substeps)
    }

    /// Sets the parameter in a scenario; errors say which field does not take it.
    pub fn apply(self, s: &mut vs_scenario::Scenario, v: f64, file: &str) -> Result<()> {
        let name = self.name();
        if self.integer() && !(v.is_finite() && v >= 0.0 && v.fract() == 0.0) {
            bail!("sweep parameter `{name}`: must be a non-negative integer, got {v}");
        }
        let scheme = &mut s.controller.scheme;
        fn ibuvs_of<'a>(
            scheme: &'a mut SchemeSpec,
            name: &str,
            file: &str,
        ) -> Result<&'a mut IbuvsConfig> {
            let kind = match scheme {
                SchemeSpec::Ibuvs(c) => return Ok(c),
                SchemeSpec::CalibratedIbvs(_) => "calibrated_ibvs",
                SchemeSpec::Broyden(_) => "broyden",
            };
            Err(anyhow!(
                "sweep parameter `{name}`: {file}: field `controller.scheme.kind` is \"{kind}\", which has no {name} (IBUVS only)"
            ))
        }
        match self {
            Self::Lambda => match scheme {
                SchemeSpec::Ibuvs(c) => match &mut c.gain {
                    GainSchedule::Constant { lambda } => *lambda = v,
                    GainSchedule::Adaptive { .. } => bail!(
                        "sweep parameter `lambda`: {file}: field `controller.scheme.gain` is adaptive (66); lambda sets a constant gain"
                    ),
                },
                SchemeSpec::CalibratedIbvs(c) => c.lambda = v,
                SchemeSpec::Broyden(c) => c.lambda = v,
            },
            Self::KY => ibuvs_of(scheme, name, file)?.k_y = v,
            Self::KsScale => {
                for k in &mut ibuvs_of(scheme, name, file)?.k_s {
                    *k *= v;
                }
            }
            Self::Alpha1 => ibuvs_of(scheme, name, file)?.alpha1 = v,
            Self::PsiKInv => ibuvs_of(scheme, name, file)?.psi_k_inv = v,
            Self::PsiZInv => ibuvs_of(scheme, name, file)?.psi_z_inv = v,
            Self::PsiDInv => ibuvs_of(scheme, name, file)?.psi_d_inv = v,
            Self::ImageScale => ibuvs_of(scheme, name, file)?.image_scale = v,
            Self::NoisePx => s.sensor.noise_sigma_px = v,
            Self::LatencyFrames => s.sensor.latency_frames = v as usize,
            Self::DropProbability => s.sensor.drop_probability = v,
            Self::DynamicsScale => s.controller.prior.dynamics_scale = v,
            Self::Substeps => s.plant.substeps = v as usize,
        }
        Ok(())
    }
}

/// One `--param KEY=V1,V2,...`.
#[derive(Clone, Debug, PartialEq)]
pub struct GridParam {
    /// The key.
    pub key: ParamKey,
    /// Its values.
    pub values: Vec<f64>,
}

impl GridParam {
    /// Parses `KEY=V1,V2,...`.
    pub fn parse(s: &str) -> Result<Self> {
        let (k, vs) = s
            .split_once('=')
            .ok_or_else(|| anyhow!("--param `{s}`: expected KEY=V1,V2,..."))?;
        let key = ParamKey::parse(k.trim()).with_context(|| format!("--param `{s}`"))?;
        let mut values = Vec::new();
        for v in vs.split(',') {
            let v = v.trim();
            let x: f64 = v
                .parse()
                .map_err(|_| anyhow!("--param `{s}`: `{v}` is not a number"))?;
            if !x.is_finite() {
                bail!("--param `{s}`: `{v}` is not a finite number");
            }
            values.push(x);
        }
        if values.is_empty() {
            bail!("--param `{s}`: no values");
        }
        Ok(Self { key, values })
    }
}

/// Monte Carlo over the true camera pose.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct MonteCarlo {
    /// Runs per grid point.
    pub runs: usize,
    /// σ of each translation component of the camera position (m), in the mount frame (base
    /// frame eye-to-hand, tool frame eye-in-hand).
    pub camera_sigma_m: f64,
    /// σ of each component of a rotation vector about the camera's own axes (rad).
    pub camera_sigma_rad: f64,
}

/// A sweep: grid × Monte Carlo over one scenario.
#[derive(Clone, Debug, Default)]
pub struct SweepSpec {
    /// Grid parameters (Cartesian product).
    pub grid: Vec<GridParam>,
    /// Monte Carlo, if any.
    pub monte_carlo: Option<MonteCarlo>,
    /// Pixel noise σ for every run (px), overriding the scenario's.
    pub noise_px: Option<f64>,
    /// θ̂_d(0) = prior_scale × θ_d for every run, overriding `controller.prior.dynamics_scale`.
    pub prior_scale: Option<f64>,
}

/// The camera perturbation drawn for one Monte Carlo run.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Perturbation {
    /// Translation of the camera in the mount frame (m).
    pub translation_m: [f64; 3],
    /// Rotation vector about the camera's axes (rad).
    pub rotation_rad: [f64; 3],
}

/// One run of a sweep: where it sits in the grid, its seed and perturbation.
#[derive(Clone, Debug)]
pub struct SweepRun {
    /// Index in the sweep.
    pub index: usize,
    /// Index of its grid point.
    pub grid_point: usize,
    /// Index within the Monte Carlo (0 without one).
    pub mc_index: usize,
    /// Its scenario seed (scenario seed + Monte Carlo index).
    pub seed: u64,
    /// Grid values.
    pub params: Vec<(ParamKey, f64)>,
    /// Camera perturbation, if Monte Carlo.
    pub perturbation: Option<Perturbation>,
}

/// Stream of the Monte Carlo draws (the sensor uses stream 0 of the same seed).
const MC_STREAM: u64 = 0x1b0f5;

fn isometry_of(t: &Transform3x4, field: &str) -> Result<Isometry3<f64>> {
    let rows = [
        [t[0][0], t[0][1], t[0][2]],
        [t[1][0], t[1][1], t[1][2]],
        [t[2][0], t[2][1], t[2][2]],
    ];
    let (rot, _) =
        vs_vision::rotation_from_rows(rows).map_err(|e| anyhow!("field `{field}`: {e}"))?;
    Ok(Isometry3::from_parts(
        Translation3::new(t[0][3], t[1][3], t[2][3]),
        UnitQuaternion::from_rotation_matrix(&rot),
    ))
}

fn transform_of(iso: &Isometry3<f64>) -> Transform3x4 {
    let m = iso.to_homogeneous();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

/// Draws run `seed`'s camera perturbation.
pub fn draw_perturbation(mc: &MonteCarlo, seed: u64) -> Result<Perturbation> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(MC_STREAM);
    let nt = Normal::new(0.0, mc.camera_sigma_m)
        .map_err(|e| anyhow!("--camera-sigma-m {}: {e}", mc.camera_sigma_m))?;
    let nr = Normal::new(0.0, mc.camera_sigma_rad)
        .map_err(|e| anyhow!("--camera-sigma-rad {}: {e}", mc.camera_sigma_rad))?;
    Ok(Perturbation {
        translation_m: std::array::from_fn(|_| nt.sample(&mut rng)),
        rotation_rad: std::array::from_fn(|_| nr.sample(&mut rng)),
    })
}

/// Moves the TRUE camera of a scenario (mounting.camera_from_base or camera_from_tool): the
/// camera's position in the mount frame moves by `translation_m`, its orientation turns by
/// `rotation_rad` about its own axes. The controller's prior is left as it is.
pub fn perturb_camera(s: &mut vs_scenario::Scenario, p: &Perturbation, file: &str) -> Result<()> {
    let (slot, field) = match s.mounting.kind {
        MountingKind::EyeToHand => (
            &mut s.mounting.camera_from_base,
            "mounting.camera_from_base",
        ),
        MountingKind::EyeInHand => (
            &mut s.mounting.camera_from_tool,
            "mounting.camera_from_tool",
        ),
    };
    let t = slot
        .as_ref()
        .ok_or_else(|| anyhow!("{file}: field `{field}` missing"))?;
    let camera_from_mount = isometry_of(t, field).with_context(|| file.to_string())?;
    let mount_from_camera = Translation3::from(Vector3::from(p.translation_m))
        * camera_from_mount.inverse()
        * UnitQuaternion::from_scaled_axis(Vector3::from(p.rotation_rad));
    *slot = Some(transform_of(&mount_from_camera.inverse()));
    Ok(())
}

impl SweepSpec {
    /// The runs and their jobs over a base scenario; every modified scenario is checked.
    pub fn prepare(&self, base: &LoadedScenario) -> Result<(Vec<SweepRun>, Vec<Job>)> {
        let file = base.path.display().to_string();
        for (i, g) in self.grid.iter().enumerate() {
            if self.grid[..i].iter().any(|h| h.key == g.key) {
                bail!("--param {} given twice", g.key.name());
            }
            if g.key == ParamKey::NoisePx && self.noise_px.is_some() {
                bail!("give the noise either as --noise-px or as --param noise_px, not both");
            }
            if g.key == ParamKey::DynamicsScale && self.prior_scale.is_some() {
                bail!(
                    "give the dynamics prior either as --prior-scale or as --param dynamics_scale, not both"
                );
            }
        }
        if let Some(mc) = &self.monte_carlo {
            if mc.runs == 0 {
                bail!("--monte-carlo must be at least 1");
            }
            for (flag, v) in [
                ("--camera-sigma-m", mc.camera_sigma_m),
                ("--camera-sigma-rad", mc.camera_sigma_rad),
            ] {
                if !(v.is_finite() && v >= 0.0) {
                    bail!("{flag}: must be a non-negative number, got {v}");
                }
            }
        }
        // Grid points: Cartesian product, first parameter slowest.
        let mut points: Vec<Vec<(ParamKey, f64)>> = vec![Vec::new()];
        for g in &self.grid {
            let mut next = Vec::with_capacity(points.len() * g.values.len());
            for p in &points {
                for &v in &g.values {
                    let mut q = p.clone();
                    q.push((g.key, v));
                    next.push(q);
                }
            }
            points = next;
        }
        let n_mc = self.monte_carlo.map_or(1, |m| m.runs);
        let mut runs = Vec::new();
        let mut jobs = Vec::new();
        for (gp, params) in points.iter().enumerate() {
            for k in 0..n_mc {
                let index = runs.len();
                let mut s = base.clone();
                let sc = &mut s.scenario;
                let seed = sc.seed.wrapping_add(k as u64);
                sc.seed = seed;
                if let Some(p) = self.noise_px {
                    sc.sensor.noise_sigma_px = p;
                }
                if let Some(f) = self.prior_scale {
                    sc.controller.prior.dynamics_scale = f;
                }
                for (key, v) in params {
                    key.apply(sc, *v, &file)?;
                }
                let perturbation = match &self.monte_carlo {
                    Some(mc) => {
                        let p = draw_perturbation(mc, seed)?;
                        perturb_camera(sc, &p, &file)?;
                        Some(p)
                    }
                    None => None,
                };
                let label = if params.is_empty() {
                    format!("run {index}")
                } else {
                    format!(
                        "run {index} ({})",
                        params
                            .iter()
                            .map(|(k, v)| format!("{}={v}", k.name()))
                            .collect::<Vec<_>>()
                            .join(" ")
                    )
                };
                // Validate the first run of every grid point (the Monte Carlo only moves the
                // camera, which `check` would accept anyway within its rotation tolerance).
                if k == 0 {
                    check(&s).with_context(|| format!("sweep {label}"))?;
                }
                runs.push(SweepRun {
                    index,
                    grid_point: gp,
                    mc_index: k,
                    seed,
                    params: params.clone(),
                    perturbation,
                });
                jobs.push(Job { label, scenario: s });
            }
        }
        Ok((runs, jobs))
    }
}

/// Aggregate statistics of a set of outcomes.
#[derive(Clone, Debug, PartialEq)]
pub struct Aggregate {
    /// Runs.
    pub runs: usize,
    /// Runs that failed to run.
    pub errors: usize,
    /// Converged, ran to the end, final error below threshold.
    pub successes: usize,
    /// Runs that converged at some point.
    pub converged: usize,
    /// Runs that stopped before their duration (controller or plant failure, Ctrl-C).
    pub stopped_early: usize,
    /// Convergent time Q1, median, Q3 over converged runs (s).
    pub convergent_time_quartiles: Option<[f64; 3]>,
    /// Final error Q1, median, Q3 over runs that ran (px).
    pub final_error_quartiles: Option<[f64; 3]>,
}

impl Aggregate {
    /// Statistics of `outcomes`.
    pub fn of<'a>(outcomes: impl IntoIterator<Item = &'a Outcome>) -> Self {
        let mut a = Self {
            runs: 0,
            errors: 0,
            successes: 0,
            converged: 0,
            stopped_early: 0,
            convergent_time_quartiles: None,
            final_error_quartiles: None,
        };
        let mut times = Vec::new();
        let mut finals = Vec::new();
        for o in outcomes {
            a.runs += 1;
            match &o.result {
                Err(_) => a.errors += 1,
                Ok(r) => {
                    finals.push(r.summary.final_error_px);
                    a.stopped_early += usize::from(r.summary.stopped_early.is_some());
                    if let Some(t) = r.convergent_time_s {
                        times.push(t);
                        a.converged += 1;
                    }
                }
            }
            if o.success() {
                a.successes += 1;
            }
        }
        a.convergent_time_quartiles = quartiles(&times);
        a.final_error_quartiles = quartiles(&finals);
        a
    }

    /// One line.
    pub fn render(&self) -> String {
        let q = |v: Option<[f64; 3]>, unit: &str| {
            v.map_or("—".to_string(), |[a, m, b]| {
                format!("{m:.3} {unit} [{a:.3}, {b:.3}]")
            })
        };
        format!(
            "success {}/{} ({:.0} %), converged {}, stopped early {}, failed to run {}; convergent time median [Q1, Q3] {}; final error {}",
            self.successes,
            self.runs,
            100.0 * self.successes as f64 / self.runs.max(1) as f64,
            self.converged,
            self.stopped_early,
            self.errors,
            q(self.convergent_time_quartiles, "s"),
            q(self.final_error_quartiles, "px"),
        )
    }
}

/// The sweep's CSV: one row per run, its parameters then its summary.
pub fn sweep_csv(spec: &SweepSpec, runs: &[SweepRun], outcomes: &[Outcome]) -> String {
    let mut s = String::from("run,grid_point,mc_index,seed");
    for g in &spec.grid {
        s.push(',');
        s.push_str(g.key.name());
    }
    s.push_str(",noise_px,prior_scale,cam_dx_m,cam_dy_m,cam_dz_m,cam_rx_rad,cam_ry_rad,cam_rz_rad");
    s.push_str(",success,convergent_time_s,settled_time_s,threshold_px,initial_error_px,final_error_px,rms_error_px,rms_error_last_10s_px,clamp_events,clamp_fraction,features_lost,frames,frames_dropped,warnings,simulated_s,wall_s,real_time_factor,stopped_early,error\n");
    for (r, o) in runs.iter().zip(outcomes) {
        let _ = write!(s, "{},{},{},{}", r.index, r.grid_point, r.mc_index, r.seed);
        for (_, v) in &r.params {
            let _ = write!(s, ",{v}");
        }
        let p = r.perturbation;
        let _ = write!(
            s,
            ",{},{}",
            csv_num(spec.noise_px),
            csv_num(spec.prior_scale)
        );
        for k in 0..3 {
            let _ = write!(s, ",{}", csv_num(p.map(|p| p.translation_m[k])));
        }
        for k in 0..3 {
            let _ = write!(s, ",{}", csv_num(p.map(|p| p.rotation_rad[k])));
        }
        let st = o.result.as_ref().ok();
        let sm = st.map(|r| &r.summary);
        let _ = writeln!(
            s,
            ",{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{},{}",
            o.success(),
            csv_num(st.and_then(|r| r.convergent_time_s)),
            csv_num(st.and_then(|r| r.settled_time_s)),
            csv_num(st.map(|r| r.threshold_px)),
            csv_num(sm.map(|s| s.initial_error_px)),
            csv_num(sm.map(|s| s.final_error_px)),
            csv_num(sm.map(|s| s.rms_error_px)),
            csv_num(sm.map(|s| s.rms_error_last_10s_px)),
            sm.map_or(String::new(), |s| s.clamp_events.to_string()),
            csv_num(sm.map(|s| s.clamp_fraction)),
            sm.map_or(String::new(), |s| s.features_lost.to_string()),
            sm.map_or(String::new(), |s| s.frames.to_string()),
            sm.map_or(String::new(), |s| s.frames_dropped.to_string()),
            csv_text(&sm.map_or(String::new(), |s| {
                s.warnings
                    .iter()
                    .map(|(k, v)| format!("{k}={v}"))
                    .collect::<Vec<_>>()
                    .join(";")
            })),
            csv_num(sm.map(|s| s.simulated_s)),
            csv_num(sm.map(|s| s.wall_s)),
            csv_num(sm.map(|s| s.real_time_factor)),
            csv_text(sm.and_then(|s| s.stopped_early.as_deref()).unwrap_or("")),
            csv_text(o.result.as_ref().err().map_or("", |e| e.as_str())),
        );
    }
    s
}

/// The sweep's printed statistics: overall, and per grid point when there are several.
pub fn sweep_report(runs: &[SweepRun], outcomes: &[Outcome], batch: &Batch) -> String {
    let mut s = String::new();
    let points = runs.iter().map(|r| r.grid_point).max().map_or(0, |m| m + 1);
    if points > 1 {
        for gp in 0..points {
            let idx: Vec<usize> = runs
                .iter()
                .filter(|r| r.grid_point == gp)
                .map(|r| r.index)
                .collect();
            let label = runs[idx[0]]
                .params
                .iter()
                .map(|(k, v)| format!("{}={v}", k.name()))
                .collect::<Vec<_>>()
                .join(" ");
            let agg = Aggregate::of(idx.iter().map(|&i| &outcomes[i]));
            let _ = writeln!(s, "  {label:<32} {}", agg.render());
        }
    }
    let agg = Aggregate::of(outcomes);
    let _ = writeln!(s, "  {:<32} {}", "all runs", agg.render());
    for o in outcomes {
        match &o.result {
            Err(e) => {
                let _ = writeln!(s, "  FAILED {e}");
            }
            Ok(r) => {
                if let Some(e) = &r.summary.stopped_early {
                    let _ = writeln!(s, "  stopped early, {}: {e}", o.label);
                }
            }
        }
    }
    let _ = writeln!(
        s,
        "  {} runs in {:.2} s wall on {} threads: {:.3} runs/s",
        outcomes.len(),
        batch.wall_s,
        batch.threads,
        batch.runs_per_second()
    );
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    fn outcome(t: Option<f64>, e0: f64) -> Outcome {
        Outcome {
            label: "x".into(),
            result: Ok(RunStats {
                summary: Summary {
                    initial_error_px: e0,
                    final_error_px: 1.0,
                    ..Summary::default()
                },
                convergent_time_s: t,
                settled_time_s: t,
                threshold_px: 10.0,
            }),
        }
    }

    #[test]
    fn quartiles_interpolate() {
        assert_eq!(quartiles(&[]), None);
        assert_eq!(quartiles(&[2.0]), Some([2.0, 2.0, 2.0]));
        assert_eq!(quartiles(&[4.0, 1.0, 3.0, 2.0, 5.0]), Some([2.0, 3.0, 4.0]));
        assert_eq!(quartiles(&[1.0, 2.0]), Some([1.25, 1.5, 1.75]));
    }

    #[test]
    fn fit_through_origin_recovers_slope() {
        let x = [1.0, 2.0, 4.0];
        let y = [2.0, 4.0, 8.0];
        let (c, r2) = fit_through_origin(&x, &y).unwrap();
        assert!((c - 2.0).abs() < 1e-12 && (r2 - 1.0).abs() < 1e-12);
        assert!(fit_through_origin(&[], &[]).is_none());
    }

    #[test]
    fn grid_params_parse_and_refuse() {
        let g = GridParam::parse("lambda=0.1, 0.2,0.3").unwrap();
        assert_eq!(g.key, ParamKey::Lambda);
        assert_eq!(g.values, vec![0.1, 0.2, 0.3]);
        for bad in ["lambda", "nope=1", "k_y=", "k_y=1,x", "k_y=inf"] {
            let e = GridParam::parse(bad).unwrap_err().to_string();
            assert!(e.contains(bad), "{bad}: {e}");
        }
        let e = format!("{:#}", GridParam::parse("nope=1").unwrap_err());
        assert!(e.contains("psi_k_inv"), "{e}");
    }

    #[test]
    fn convergence_from_samples() {
        let s = |t: f64, e: f64| Sample {
            t,
            err_avg_px: e,
            ..Sample::default()
        };
        let samples = [
            s(0.0, 50.0),
            s(1.0, 9.0),
            s(2.0, 11.0),
            s(3.0, 8.0),
            s(4.0, f64::NAN),
        ];
        assert_eq!(convergence(&samples, 10.0), (Some(1.0), None));
        assert_eq!(convergence(&samples[..4], 10.0), (Some(1.0), Some(3.0)));
        assert_eq!(convergence(&samples[..1], 10.0), (None, None));
    }

    #[test]
    fn camera_perturbation_keeps_a_rotation() {
        let mc = MonteCarlo {
            runs: 1,
            camera_sigma_m: 0.01,
            camera_sigma_rad: 0.02,
        };
        let p = draw_perturbation(&mc, 7).unwrap();
        assert_eq!(p, draw_perturbation(&mc, 7).unwrap(), "deterministic");
        assert_ne!(p, draw_perturbation(&mc, 8).unwrap());
        let root = crate::repo_root();
        let path = vs_scenario::resolve("eth_cam2", &root).unwrap();
        let mut l = vs_scenario::load(&path, &root).unwrap();
        let before =
            isometry_of(l.scenario.mounting.camera_from_base.as_ref().unwrap(), "x").unwrap();
        perturb_camera(&mut l.scenario, &p, "eth_cam2").unwrap();
        let after =
            isometry_of(l.scenario.mounting.camera_from_base.as_ref().unwrap(), "x").unwrap();
        let moved = after.inverse().translation.vector - before.inverse().translation.vector;
        assert!((moved - Vector3::from(p.translation_m)).norm() < 1e-9);
        let angle = (before.rotation.inverse() * after.rotation).angle();
        assert!((angle - Vector3::from(p.rotation_rad).norm()).abs() < 1e-9);
        check(&l).unwrap();
    }

    #[test]
    fn table5_file_loads_and_claims_count() {
        let root = crate::repo_root();
        let t = Table5::load("table5", &root).unwrap();
        assert_eq!(t.study.groups.len(), 7);
        let jobs = t.jobs();
        assert_eq!(jobs.len(), 21);
        match &jobs[1].scenario.scenario.controller.scheme {
            SchemeSpec::Ibuvs(c) => assert!(matches!(
                c.gain,
                GainSchedule::Adaptive { lambda_inf, .. } if lambda_inf == 0.6
            )),
            _ => panic!("not IBUVS"),
        }
        // Synthetic outcomes: F fastest except in group 2 where it never converges.
        let mut outs = Vec::new();
        for (g, grp) in t.study.groups.iter().enumerate() {
            let ta = (100.0f64 / 10.0).ln() / grp.a_lambda;
            outs.push(outcome(Some(ta), 100.0));
            outs.push(outcome(Some(0.8 * ta), 100.0));
            outs.push(outcome((g != 1).then_some(0.5 * ta), 100.0));
        }
        let r = Table5Report::new(&t, 49.5, outs);
        let c = r.claims();
        assert_eq!(c[0].ours, (6, 7));
        assert_eq!(c[0].failing_groups, vec![2]);
        assert_eq!(
            c[0].paper,
            (6, 7),
            "the paper's own group 1 has F slower than A"
        );
        assert!(c[1].holds());
        assert_eq!(c[2].ours, (5, 5));
        assert!(c[3].holds(), "{}", c[3].detail);
        assert!(r.render_table().contains('—'));
        assert_eq!(r.csv().lines().count(), 22);
    }

    #[test]
    fn sweep_prepares_grid_times_monte_carlo_and_refuses_bad_input() {
        let root = crate::repo_root();
        let path = vs_scenario::resolve("eth_cam2", &root).unwrap();
        let base = vs_scenario::load(&path, &root).unwrap();
        let spec = SweepSpec {
            grid: vec![GridParam::parse("k_y=1e-3,2e-3").unwrap()],
            monte_carlo: Some(MonteCarlo {
                runs: 3,
                camera_sigma_m: 0.01,
                camera_sigma_rad: 0.01,
            }),
            noise_px: Some(0.5),
            prior_scale: None,
        };
        let (runs, jobs) = spec.prepare(&base).unwrap();
        assert_eq!(runs.len(), 6);
        assert_eq!(runs[4].grid_point, 1);
        assert_eq!(runs[4].seed, base.scenario.seed + 1);
        assert_eq!(
            runs[1].perturbation, runs[4].perturbation,
            "common random numbers"
        );
        assert_eq!(jobs[3].scenario.scenario.sensor.noise_sigma_px, 0.5);
        let bad = SweepSpec {
            grid: vec![GridParam::parse("k_y=-1").unwrap()],
            ..SweepSpec::default()
        };
        let e = format!("{:#}", bad.prepare(&base).unwrap_err());
        assert!(e.contains("controller.scheme.k_y"), "{e}");
        let bad = SweepSpec {
            grid: vec![GridParam::parse("substeps=1.5").unwrap()],
            ..SweepSpec::default()
        };
        assert!(format!("{:#}", bad.prepare(&base).unwrap_err()).contains("integer"));
    }

    #[test]
    fn parallel_runs_do_not_depend_on_thread_count() {
        let root = crate::repo_root();
        let path = vs_scenario::resolve("eth_cam2", &root).unwrap();
        let base = vs_scenario::load(&path, &root).unwrap();
        let spec = SweepSpec {
            monte_carlo: Some(MonteCarlo {
                runs: 3,
                camera_sigma_m: 0.01,
                camera_sigma_rad: 0.01,
            }),
            noise_px: Some(0.5),
            ..SweepSpec::default()
        };
        let (_, jobs) = spec.prepare(&base).unwrap();
        let opts = |threads| ParallelOptions {
            threads: Some(threads),
            duration: Some(0.05),
            ..ParallelOptions::default()
        };
        let a = run_parallel(jobs.clone(), &opts(1)).unwrap();
        let b = run_parallel(jobs, &opts(2)).unwrap();
        let key = |o: &Outcome| {
            let s = &o.result.as_ref().unwrap().summary;
            (s.steps, s.final_error_px.to_bits(), s.peak_torque.clone())
        };
        for (x, y) in a.outcomes.iter().zip(&b.outcomes) {
            assert_eq!(key(x), key(y));
        }
        assert_ne!(key(&a.outcomes[0]).1, key(&a.outcomes[1]).1, "runs differ");
    }
}
