//! The parallel-run machinery: [`Job`]s in, one [`Outcome`] per job out, on a rayon pool with a
//! progress bar; per run a wall-clock timeout (its own thread and stop flag), panics caught, and
//! a [`FiniteGuard`] around the controller so that a non-finite state stops the run instead of
//! hanging it.

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc::{Receiver, RecvTimeoutError};
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow};
use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
use vs_control::{ControlError, ControlInput, ControlOutput, Controller};
use vs_scenario::LoadedScenario;

use crate::run::{CONVERGENCE_PX, RunOptions, Sample, Summary, run_with_controller};
use crate::sim::Models;

/// One prepared run: a label for the progress bar and errors, and the scenario to run.
#[derive(Clone, Debug)]
pub struct Job {
    /// Human-readable name of the run ("group 3 IBUVS-F", "run 7").
    pub label: String,
    /// The scenario, with the study's changes applied.
    pub scenario: LoadedScenario,
    /// A cap on this run's duration (s) below the study's (a search's pruning: `testbed table5
    /// --cap`); `None`: none.
    pub duration_cap: Option<f64>,
}

pub use vs_scenario::Criterion;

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
    /// Which error `threshold_px` applies to.
    pub criterion: Criterion,
    /// Stop each run at its convergent time (a search needs no more; the summary's figures are
    /// then those at that time).
    pub stop_at_convergence: bool,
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
            criterion: Criterion::Average,
            stop_at_convergence: false,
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
/// file gets), by writing it back to TOML and parsing it, and its scheme with the shipped
/// schemes' parsers: errors name the field.
pub fn check(scenario: &LoadedScenario) -> Result<()> {
    let text = toml::to_string(&scenario.scenario)
        .map_err(|e| anyhow!("{}: cannot re-serialise: {e}", scenario.path.display()))?;
    let loaded = vs_scenario::parse(&text, &scenario.path, &scenario.root)?;
    crate::controllers::parse_scheme(&crate::ControllerRegistry::shipped(), &loaded)?;
    Ok(())
}

/// First time the average error is below `threshold_px`, and the start of the final stretch
/// below it.
pub fn convergence(samples: &[Sample], threshold_px: f64) -> (Option<f64>, Option<f64>) {
    convergence_by(samples, threshold_px, Criterion::Average)
}

/// A sample's error as `criterion` reads it.
fn criterion_error(s: &Sample, criterion: Criterion) -> f64 {
    match criterion {
        Criterion::Average => s.err_avg_px,
        Criterion::Largest => s.err_max_px,
    }
}

/// [`convergence`] on the error `criterion` reads.
pub fn convergence_by(
    samples: &[Sample],
    threshold_px: f64,
    criterion: Criterion,
) -> (Option<f64>, Option<f64>) {
    let mut first = None;
    let mut since = None;
    for s in samples {
        if criterion_error(s, criterion) < threshold_px {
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
#[derive(Clone)]
pub struct FiniteGuard {
    inner: Box<dyn Controller>,
}

impl FiniteGuard {
    /// Guards `inner`.
    pub fn new(inner: Box<dyn Controller>) -> Self {
        Self { inner }
    }
}

impl FiniteGuard {
    /// `step` of the inner controller on `input`, with the inputs, the torque and the
    /// estimates checked.
    fn guarded(
        &mut self,
        input: &ControlInput<'_>,
        step: impl FnOnce(&mut dyn Controller, &ControlInput<'_>) -> Result<ControlOutput, ControlError>,
    ) -> Result<ControlOutput, ControlError> {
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
        let out = step(self.inner.as_mut(), input)?;
        if !finite(&out.tau) {
            return Err(fail("τ", input.t, self.inner.name()));
        }
        let (d, k, z) = self.inner.estimates();
        if !(finite(&d) && finite(&k) && finite(&z)) {
            return Err(fail("θ̂ (estimates)", input.t, self.inner.name()));
        }
        Ok(out)
    }
}

impl Controller for FiniteGuard {
    fn name(&self) -> &str {
        self.inner.name()
    }

    fn update(&mut self, input: &ControlInput<'_>) -> Result<ControlOutput, ControlError> {
        self.guarded(input, |c, i| c.update(i))
    }

    fn splits(&self) -> bool {
        self.inner.splits()
    }

    fn image_update(
        &mut self,
        input: &ControlInput<'_>,
    ) -> Result<Vec<vs_control::Warning>, ControlError> {
        let mut warnings = Vec::new();
        self.guarded(input, |c, i| {
            warnings = c.image_update(i)?;
            Ok(ControlOutput {
                tau: Vec::new(),
                warnings: Vec::new(),
            })
        })?;
        Ok(warnings)
    }

    fn joint_update(&mut self, input: &ControlInput<'_>) -> Result<ControlOutput, ControlError> {
        self.guarded(input, |c, i| c.joint_update(i))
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
    let models = Models::build(&job.scenario)?;
    let controller = Box::new(FiniteGuard::new(models.controller()));
    let options = RunOptions {
        trace: None,
        trace_every: 1,
        rerun: vs_recorder::RerunSink::Disabled,
        rerun_fallback: std::env::temp_dir().join("ibuvs_study_unused.rrd"),
        duration: match (opts.duration, job.duration_cap) {
            (d, None) => d,
            (d, Some(cap)) => Some(d.unwrap_or(job.scenario.scenario.duration).min(cap)),
        },
        stop,
        lyapunov: false,
        ..RunOptions::default()
    };
    let result = if opts.stop_at_convergence {
        run_to_convergence(models, controller, &options, opts)?
    } else {
        run_with_controller(models, controller, &options)?
    };
    let (c, s) = convergence_by(&result.samples, opts.threshold_px, opts.criterion);
    Ok(RunStats {
        summary: result.summary,
        convergent_time_s: c,
        settled_time_s: s,
        threshold_px: opts.threshold_px,
    })
}

/// Runs in slices of 0.1 s simulated until a sample meets the criterion (the run then stops
/// there: its convergent time is the same as a full run's) or the end.
fn run_to_convergence(
    models: Models,
    controller: Box<dyn Controller>,
    options: &RunOptions,
    opts: &ParallelOptions,
) -> Result<crate::run::RunResult> {
    let mut sim = crate::run::simulation_with_controller(models, controller, options)?;
    let mut seen = 0;
    while !sim.done() {
        let t = sim.state().signals.t + 0.1;
        sim.run_until(t)?;
        let samples = sim
            .observer::<crate::observers::SampleObserver>()
            .map_or(&[][..], |o| &o.samples[..]);
        let met = samples[seen..]
            .iter()
            .any(|s| criterion_error(s, opts.criterion) < opts.threshold_px);
        seen = samples.len();
        if met {
            break;
        }
    }
    crate::run::finish_run(&mut sim)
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
    let rx = spawn_run(job, opts, stop.clone())
        .map_err(|e| format!("{label}: cannot start its thread: {e}"))?;
    watch_run(&label, &rx, limit, &stop, &opts.stop)
}

/// The result channel of a run on its own thread.
type ResultChannel = Receiver<Result<RunStats, String>>;

/// Starts `job` on a thread of its own (named after it), stopped by `stop`; its result, panics
/// caught, comes on the returned channel.
fn spawn_run(
    job: Job,
    opts: &ParallelOptions,
    stop: Arc<AtomicBool>,
) -> std::io::Result<ResultChannel> {
    let (tx, rx) = std::sync::mpsc::channel();
    let thread_opts = opts.clone();
    let thread_label = job.label.clone();
    std::thread::Builder::new()
        .name(format!("run {}", job.label))
        .spawn(move || {
            let r = catch(&thread_label, || simulate(job, &thread_opts, stop));
            let _ = tx.send(r);
        })?;
    Ok(rx)
}

/// Waits for the result of a run started by [`spawn_run`], checking every 100 ms: passes a
/// Ctrl-C (`user_stop`) on to the run's `stop`, sets `stop` at `limit` (the result is then
/// marked as stopped by the timeout), and abandons the run [`TIMEOUT_GRACE`] after `limit`.
fn watch_run(
    label: &str,
    rx: &ResultChannel,
    limit: Duration,
    stop: &AtomicBool,
    user_stop: &AtomicBool,
) -> Result<RunStats, String> {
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
            Err(RecvTimeoutError::Disconnected) => {
                return Err(format!("{label}: its thread ended without a result"));
            }
            Err(RecvTimeoutError::Timeout) => {}
        }
        if user_stop.load(Ordering::Relaxed) {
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

/// Runs one job on the calling thread exactly as [`run_parallel`] runs each of its jobs (the
/// finiteness guard, the per-run timeout, panics caught): what a distributed backend runs per
/// task (the Python package's Ray sweep), so that its rows are the same as `testbed sweep`'s.
pub fn run_one(job: Job, opts: &ParallelOptions) -> Outcome {
    let label = job.label.clone();
    let result = run_job(job, opts);
    Outcome { label, result }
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
    let bar = progress_bar(opts.progress, jobs.len(), threads);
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

/// The batch's progress bar on stderr (4 Hz), or a hidden one when `show` is off.
fn progress_bar(show: bool, runs: usize, threads: usize) -> ProgressBar {
    if !show {
        return ProgressBar::hidden();
    }
    let b = ProgressBar::with_draw_target(Some(runs as u64), ProgressDrawTarget::stderr_with_hz(4));
    let style = ProgressStyle::with_template(
        "{bar:40.cyan/blue} {pos}/{len} runs  {elapsed_precise} (eta {eta})  {msg}",
    )
    .unwrap_or_else(|_| ProgressStyle::default_bar());
    b.set_style(style);
    b.set_message(format!("{threads} threads"));
    b.tick();
    b
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::study::{MonteCarlo, SweepSpec};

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
