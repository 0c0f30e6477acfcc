//! Scoring: one task run through the one loop ([`crate::sim::Simulation`]) with a tally
//! observer, its figures and failure reason ([`score`]); a suite's tasks across a rayon pool
//! ([`run_suite`]).

use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::{Duration, Instant};

use anyhow::Result;
use serde::{Deserialize, Serialize};
use vs_control::Controller;
use vs_plant::PositionLimit;
use vs_vision::VisibilityStatus;

use super::contender::Contender;
use super::draw::{Factors, Task};
use super::metrics::{Failure, TaskMetrics};
use super::suite::{Suite, SuiteHeader};
use crate::sim::{Models, SimOptions, SimState, Simulation};
use crate::sim::{Observer, StepEvent};
use crate::study::FiniteGuard;

/// What the tally observer counts along a run.
struct Tally {
    threshold: f64,
    first_below: Option<f64>,
    since_below: Option<f64>,
    effort: f64,
    velocity_steps: u64,
    position_steps: u64,
    initial_error: Option<f64>,
}

impl Tally {
    fn new(threshold: f64) -> Self {
        Self {
            threshold,
            first_below: None,
            since_below: None,
            effort: 0.0,
            velocity_steps: 0,
            position_steps: 0,
            initial_error: None,
        }
    }
}

impl Observer for Tally {
    fn observe(&mut self, models: &Models, state: &SimState, event: &StepEvent) -> Result<()> {
        let dt = models.rates.dt;
        let tau = state.plant.applied_torque();
        self.effort += tau.iter().map(|t| t * t).sum::<f64>() * dt;
        let limits = state.plant.limit_state();
        if limits.iter().any(|l| l.over_velocity) {
            self.velocity_steps += 1;
        }
        if limits.iter().any(|l| l.position != PositionLimit::Inside) {
            self.position_steps += 1;
        }
        if event.truth_fresh {
            let e = state.signals.err_avg;
            self.initial_error.get_or_insert(e);
            if e.is_finite() && e < self.threshold {
                self.first_below.get_or_insert(event.t);
                self.since_below.get_or_insert(event.t);
            } else {
                self.since_below = None;
            }
        }
        Ok(())
    }
}

/// One scored task: the task's identity and factors beside the controller's figures.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct Scored {
    /// Task index.
    pub task: usize,
    /// Contender name.
    pub controller: String,
    /// The task's drawn factors.
    pub factors: Factors,
    /// Candidates rejected when the task was drawn.
    pub rejections: usize,
    /// The figures.
    pub metrics: TaskMetrics,
}

/// Why a failed run failed ([`Failure`]'s order), from the end state.
fn classify(state: &SimState, summary: &crate::Summary, timed_out: bool, t: &Tally) -> Failure {
    if summary.watchdog.is_some() {
        return Failure::Watchdog;
    }
    if timed_out || summary.interrupted {
        return Failure::Timeout;
    }
    if summary.stopped_early.is_some() {
        return Failure::ControllerFailure;
    }
    let vis = &state.signals.visibility;
    if vis.iter().any(|v| {
        matches!(
            v.status,
            VisibilityStatus::OutsideImage | VisibilityStatus::BehindCamera
        )
    }) {
        return Failure::LeftImage;
    }
    if vis
        .iter()
        .any(|v| matches!(v.status, VisibilityStatus::Occluded(_)))
    {
        return Failure::Occluded;
    }
    if state
        .plant
        .limit_state()
        .iter()
        .any(|l| l.position != PositionLimit::Inside)
    {
        return Failure::JointLimit;
    }
    match (t.first_below, t.since_below) {
        (_, Some(_)) => Failure::Late,
        (Some(_), None) => Failure::DidNotStay,
        (None, None) => Failure::DidNotConverge,
    }
}

/// Runs `models` with `controller` under the suite's criterion and scores it. The run is
/// stepped in half-second slices so that `wall_limit` (and `stop`) end it between slices; what
/// it produced until then is scored.
pub fn score(
    models: Models,
    controller: Box<dyn Controller>,
    header: &SuiteHeader,
    wall_limit: Option<Duration>,
    stop: Arc<AtomicBool>,
) -> Result<TaskMetrics> {
    let start = Instant::now();
    // The run's own flag: a timeout stops this run, the user's `stop` every run.
    let own_stop = Arc::new(AtomicBool::new(false));
    let options = SimOptions {
        stop: own_stop.clone(),
        ..SimOptions::default()
    };
    let guarded = Box::new(FiniteGuard::new(controller));
    let mut sim = Simulation::with_controller(models, guarded, options)?;
    sim.observe(Tally::new(header.threshold_px));
    let mut timed_out = false;
    loop {
        let status = sim.run_until(sim.time() + 0.5)?;
        if status != crate::StepStatus::Running || sim.done() {
            break;
        }
        timed_out = wall_limit.is_some_and(|l| start.elapsed() > l);
        if timed_out || stop.load(Ordering::Relaxed) {
            own_stop.store(true, Ordering::Relaxed);
            let _ = sim.step()?;
            break;
        }
    }
    let summary = sim.finish()?;
    let tally = sim
        .take_observer::<Tally>()
        .ok_or_else(|| anyhow::anyhow!("the tally observer went missing"))?;
    let success = summary.complete
        && tally.since_below.is_some_and(|s| s <= header.deadline_s)
        && summary.final_error_px < header.threshold_px;
    let failure = (!success).then(|| classify(sim.state(), &summary, timed_out, &tally));
    let detail = match failure {
        Some(Failure::Watchdog | Failure::ControllerFailure | Failure::Timeout) => {
            summary.stopped_early.clone().unwrap_or_default()
        }
        _ => String::new(),
    };
    let joints = &summary.limits.joints;
    let dt = sim.models().rates.dt;
    Ok(TaskMetrics {
        success,
        failure,
        detail,
        convergent_time_s: tally.first_below,
        settled_time_s: tally.since_below,
        initial_error_px: tally.initial_error.unwrap_or(summary.initial_error_px),
        final_error_px: summary.final_error_px,
        rms_error_px: summary.rms_error_px,
        effort: tally.effort,
        peak_speed_ratio: joints
            .iter()
            .map(|j| j.max_abs_velocity / j.velocity_limit)
            .fold(0.0, f64::max),
        velocity_excursion_s: tally.velocity_steps as f64 * dt,
        position_limit_s: tally.position_steps as f64 * dt,
        simulated_s: summary.simulated_s,
        wall_s: start.elapsed().as_secs_f64(),
        chatter_tv_per_s: summary.chatter.worst_tv_per_s(),
        chatter_hf_rms_nm: summary.chatter.worst_hf_rms_nm(),
    })
}

/// The metrics of a task that could not be run at all.
pub fn setup_failure(error: &anyhow::Error) -> TaskMetrics {
    TaskMetrics {
        failure: Some(Failure::SetupError),
        detail: format!("{error:#}"),
        final_error_px: f64::NAN,
        rms_error_px: f64::NAN,
        initial_error_px: f64::NAN,
        ..TaskMetrics::default()
    }
}

/// Scores `contender` on one task: builds the task's models with the contender's scheme and
/// runs them ([`score`]); a refused configuration or a panic is a [`Failure::SetupError`] or a
/// [`Failure::ControllerFailure`] of that task, not of the suite.
pub fn score_task(
    suite: &Suite,
    task: &Task,
    contender: &Contender,
    wall_limit: Option<Duration>,
    stop: Arc<AtomicBool>,
) -> Scored {
    let header = &suite.file.suite;
    let run = || -> Result<TaskMetrics> {
        let loaded = contender.apply(&task.scenario)?;
        let models = Models::build(&loaded)?;
        let controller = models.controller();
        score(models, controller, header, wall_limit, stop)
    };
    let metrics = match std::panic::catch_unwind(std::panic::AssertUnwindSafe(run)) {
        Ok(Ok(m)) => m,
        Ok(Err(e)) => setup_failure(&e),
        Err(p) => {
            let msg = p
                .downcast_ref::<String>()
                .cloned()
                .or_else(|| p.downcast_ref::<&str>().map(|s| (*s).to_owned()))
                .unwrap_or_else(|| "unknown panic".into());
            TaskMetrics {
                failure: Some(Failure::ControllerFailure),
                detail: format!("panicked: {msg}"),
                final_error_px: f64::NAN,
                rms_error_px: f64::NAN,
                initial_error_px: f64::NAN,
                ..TaskMetrics::default()
            }
        }
    };
    Scored {
        task: task.index,
        controller: contender.name.clone(),
        factors: task.factors.clone(),
        rejections: task.rejections,
        metrics,
    }
}

/// How [`run_suite`] runs.
#[derive(Clone, Debug)]
pub struct SuiteRunOptions {
    /// Worker threads (`None`: the available cores).
    pub threads: Option<usize>,
    /// Wall-clock limit per task.
    pub wall_limit: Option<Duration>,
    /// Progress bar on stderr.
    pub progress: bool,
    /// Set to stop (Ctrl-C): the tasks not yet started are not run, the running ones stop and
    /// are scored as they are.
    pub stop: Arc<AtomicBool>,
}

impl Default for SuiteRunOptions {
    fn default() -> Self {
        Self {
            threads: None,
            wall_limit: Some(Duration::from_secs(300)),
            progress: false,
            stop: Arc::new(AtomicBool::new(false)),
        }
    }
}

/// Scores `contender` on `tasks` in parallel; one [`Scored`] per task run, in task order (the
/// tasks skipped after a stop are left out), and the wall time (s).
pub fn run_suite(
    suite: &Suite,
    tasks: &[Task],
    contender: &Contender,
    opts: &SuiteRunOptions,
) -> Result<(Vec<Scored>, f64)> {
    use indicatif::{ProgressBar, ProgressDrawTarget, ProgressStyle};
    use rayon::prelude::*;
    let threads = crate::study::thread_count(opts.threads);
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .thread_name(|i| format!("bench-{i}"))
        .build()?;
    let bar = if opts.progress {
        let b = ProgressBar::with_draw_target(
            Some(tasks.len() as u64),
            ProgressDrawTarget::stderr_with_hz(4),
        );
        if let Ok(style) = ProgressStyle::with_template(
            "{bar:40.cyan/blue} {pos}/{len} tasks  {elapsed_precise} (eta {eta})  {msg}",
        ) {
            b.set_style(style);
        }
        b.set_message(contender.name.clone());
        b
    } else {
        ProgressBar::hidden()
    };
    let start = Instant::now();
    let scored: Vec<Option<Scored>> = pool.install(|| {
        tasks
            .par_iter()
            .map(|task| {
                if opts.stop.load(Ordering::Relaxed) {
                    return None;
                }
                let s = score_task(suite, task, contender, opts.wall_limit, opts.stop.clone());
                bar.inc(1);
                Some(s)
            })
            .collect()
    });
    bar.finish_and_clear();
    Ok((
        scored.into_iter().flatten().collect(),
        start.elapsed().as_secs_f64(),
    ))
}
