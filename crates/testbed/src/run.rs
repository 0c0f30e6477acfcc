//! The run loop: physics at its dt, the controller at its rate with torques held between updates
//! (zero-order hold), the camera at its frame rate with its latency. Deterministic for a seed.
//!
//! Issue 7's robustness machinery enters the loop through small hooks, each marked in the code:
//! "fault hook" ([`crate::faults`]: occlusion on the captured visibility, freeze and drop on the
//! delivered frame, encoder bias on the controller's q, disturbance and payload on the plant
//! before its step, the error around each fault at every update) and "watchdog hook"
//! ([`crate::watchdog`]: q and q̇ every step, pixels every frame, τ every update, controller
//! signals, estimates and the energy balance at its check rate, the work before each step). A
//! watchdog trip stops the loop like any early stop: the trace keeps every row written so far
//! and gets its final name, and the summary says `complete: false` with the diagnosis.

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::Arc;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use anyhow::{Context, Result};
use nalgebra::{Point2, Point3};
use serde::Serialize;
use vs_control::{ControlInput, DesiredSample, LyapunovTruth, WarningKind};
use vs_recorder::{
    BoardGeometry, CameraGeometry, FeatureView, LinkShapes, Primitive, RerunRecorder, RerunSink,
    SceneFrame, SeriesFrame, StaticScene, TraceWriter,
};
use vs_robot::CollisionShape;
use vs_vision::Visibility;

use crate::faults::{FaultReport, Faults};
use crate::setup::World;
use crate::watchdog::{EnergyBalance, Watchdog, WatchdogTrip};

/// Convergence threshold of the paper: average pixel error of the four features below 10 px.
pub const CONVERGENCE_PX: f64 = 10.0;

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
        }
    }
}

/// The end-of-run summary.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct Summary {
    /// Scenario name.
    pub scenario: String,
    /// Controller name.
    pub controller: String,
    /// Simulated time reached (s).
    pub simulated_s: f64,
    /// First time the average error fell below the threshold (the paper's convergent time).
    pub convergent_time_s: Option<f64>,
    /// Time after which the average error stayed below the threshold to the end.
    pub settled_time_s: Option<f64>,
    /// Threshold used (px).
    pub threshold_px: f64,
    /// Average error at t = 0 (px).
    pub initial_error_px: f64,
    /// Average error at the end (px).
    pub final_error_px: f64,
    /// RMS of the average error over the run (px).
    pub rms_error_px: f64,
    /// RMS over the last 10 s (or the whole run if shorter) (px).
    pub rms_error_last_10s_px: f64,
    /// Largest |τ_j| applied, per joint (N·m).
    pub peak_torque: Vec<f64>,
    /// Joint-steps with a clamped torque.
    pub clamp_events: u64,
    /// Fraction of joint-steps clamped.
    pub clamp_fraction: f64,
    /// Feature-frames in which a feature was not visible.
    pub features_lost: u64,
    /// Frames delivered to the controller.
    pub frames: u64,
    /// Frames dropped by the sensor.
    pub frames_dropped: u64,
    /// Frames delivered with a frozen image (a `camera_freeze` fault).
    pub frames_frozen: u64,
    /// Frames withheld by a `camera_drop` fault (not counted in `frames`).
    pub frames_withheld: u64,
    /// Warnings raised by the controller, by kind (control updates with that warning).
    pub warnings: BTreeMap<String, u64>,
    /// Largest increase of V between control updates (Lyapunov check), if evaluated.
    pub lyapunov_max_increase: Option<f64>,
    /// V at the start and the end.
    pub lyapunov_start_end: Option<(f64, f64)>,
    /// Why the run stopped before its duration, if it did.
    pub stopped_early: Option<String>,
    /// Whether the run reached its duration: false when it was stopped early (by the watchdog, a
    /// controller or plant failure, or the user).
    pub complete: bool,
    /// Whether the user stopped it ([`RunOptions::stop`], Ctrl-C in the CLI).
    pub interrupted: bool,
    /// The watchdog's diagnosis, when it stopped the run.
    pub watchdog: Option<WatchdogTrip>,
    /// The energy balance the watchdog kept, when it checked it.
    pub energy_balance: Option<EnergyBalance>,
    /// How the controller coped with each fault of the scenario's `[[faults]]`.
    pub faults: Vec<FaultReport>,
    /// What the joints did against their URDF limits (the plant's [`vs_plant::LimitReport`]).
    pub limits: LimitSummary,
    /// Wall-clock time of the loop (s).
    pub wall_s: f64,
    /// Simulated seconds per wall second.
    pub real_time_factor: f64,
    /// Physics steps taken.
    pub steps: u64,
    /// Path of the trace, if written.
    pub trace: Option<String>,
    /// Path of the `.rrd`, if saved.
    pub rrd: Option<String>,
    /// Notes from setting up (re-orthonormalised rotations, viewer fallback).
    pub notes: Vec<String>,
}

/// The plant's [`vs_plant::LimitReport`] in the summary.
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct LimitSummary {
    /// Whether rapier enforced the position limits.
    pub position_limits_enforced: bool,
    /// Physics steps observed.
    pub steps: u64,
    /// Per joint.
    pub joints: Vec<JointLimitSummary>,
}

/// One joint's [`vs_plant::JointLimitReport`].
#[derive(Clone, Debug, Default, Serialize, PartialEq)]
pub struct JointLimitSummary {
    /// URDF joint name.
    pub name: String,
    /// Position limits [lower, upper] (rad); `None` for a continuous joint.
    pub position_limits: Option<[f64; 2]>,
    /// Velocity limit (rad/s).
    pub velocity_limit: f64,
    /// Steps that ended at (or past) a position limit.
    pub steps_at_position_limit: u64,
    /// When the first did (s).
    pub first_at_position_limit_s: Option<f64>,
    /// Largest excursion past a position limit (rad).
    pub max_position_excess_rad: f64,
    /// Steps that ended over the velocity limit.
    pub steps_over_velocity_limit: u64,
    /// When the first did (s).
    pub first_over_velocity_limit_s: Option<f64>,
    /// Largest |q̇| (rad/s).
    pub max_abs_velocity: f64,
}

impl LimitSummary {
    /// Lines for [`Summary::render`]: the joints that met a limit, or one line saying none did.
    pub fn render(&self) -> String {
        let enforced = if self.position_limits_enforced {
            "enforced"
        } else {
            "not enforced"
        };
        let hit: Vec<&JointLimitSummary> = self
            .joints
            .iter()
            .filter(|j| j.steps_at_position_limit > 0 || j.steps_over_velocity_limit > 0)
            .collect();
        if hit.is_empty() {
            return format!(
                "  joint limits: none reached (position limits {enforced}, velocity limits monitored) in {} steps\n",
                self.steps
            );
        }
        let mut s = format!("  joint limits (position limits {enforced}):\n");
        let t = |v: Option<f64>| v.map_or("—".to_string(), |v| format!("{v:.3} s"));
        for j in hit {
            let mut parts = Vec::new();
            if j.steps_at_position_limit > 0 {
                parts.push(format!(
                    "{} steps at a position limit {:?} rad (first {}, max excess {:.1e} rad)",
                    j.steps_at_position_limit,
                    j.position_limits.unwrap_or([f64::NAN; 2]),
                    t(j.first_at_position_limit_s),
                    j.max_position_excess_rad
                ));
            }
            if j.steps_over_velocity_limit > 0 {
                parts.push(format!(
                    "{} steps over {} rad/s (first {}, peak {:.3} rad/s)",
                    j.steps_over_velocity_limit,
                    j.velocity_limit,
                    t(j.first_over_velocity_limit_s),
                    j.max_abs_velocity
                ));
            }
            s += &format!("    {}: {}\n", j.name, parts.join("; "));
        }
        s
    }
}

impl From<&vs_plant::LimitReport> for LimitSummary {
    fn from(r: &vs_plant::LimitReport) -> Self {
        Self {
            position_limits_enforced: r.position_limits_enforced,
            steps: r.steps,
            joints: r
                .joints
                .iter()
                .map(|j| JointLimitSummary {
                    name: j.name.clone(),
                    position_limits: j.position_limits,
                    velocity_limit: j.velocity_limit,
                    steps_at_position_limit: j.steps_at_position_limit,
                    first_at_position_limit_s: j.first_at_position_limit,
                    max_position_excess_rad: j.max_position_excess,
                    steps_over_velocity_limit: j.steps_over_velocity_limit,
                    first_over_velocity_limit_s: j.first_over_velocity_limit,
                    max_abs_velocity: j.max_abs_velocity,
                })
                .collect(),
        }
    }
}

/// One sample of the run at a control update, kept in memory for tests and studies.
#[derive(Clone, Debug, Default)]
pub struct Sample {
    /// Time (s).
    pub t: f64,
    /// Average true pixel error (px).
    pub err_avg_px: f64,
    /// Joint positions.
    pub q: Vec<f64>,
    /// Camera position in the base frame.
    pub camera_position: Point3<f64>,
    /// Tool position in the base frame.
    pub tool_position: Point3<f64>,
    /// V of (52), if evaluated.
    pub lyapunov: Option<f64>,
}

/// A finished run: its summary and its control-rate samples.
pub struct RunResult {
    /// Summary.
    pub summary: Summary,
    /// One sample per control update.
    pub samples: Vec<Sample>,
    /// Time per stage, when [`RunOptions::profile`] is set.
    pub stages: Option<StageTimes>,
    /// Every controller input, when [`RunOptions::record_inputs`] is set.
    pub inputs: Vec<RecordedInput>,
}

/// One control input, owned, recorded from a closed-loop run.
#[derive(Clone, Debug)]
pub struct RecordedInput {
    /// Time (s).
    pub t: f64,
    /// Time since the previous update (s).
    pub dt: f64,
    /// q.
    pub q: Vec<f64>,
    /// q̇.
    pub dq: Vec<f64>,
    /// Measured pixels.
    pub pixels: Vec<Option<[f64; 2]>>,
    /// Age of the pixels (s).
    pub pixel_age: f64,
    /// New frame since the previous update.
    pub new_frame: bool,
    /// Desired trajectory.
    pub desired: DesiredSample,
}

impl RecordedInput {
    /// As the controller sees it.
    pub fn input(&self) -> ControlInput<'_> {
        ControlInput {
            t: self.t,
            dt: self.dt,
            q: &self.q,
            dq: &self.dq,
            pixels: &self.pixels,
            pixel_age: self.pixel_age,
            new_frame: self.new_frame,
            desired: &self.desired,
        }
    }
}

/// Stages of a physics step of [`run`], in [`StageTimes::ns`] order.
pub const STAGES: [&str; 10] = [
    "plant state read (q, q̇)",
    "camera: occlusion rays + sensor, poll",
    "truth: y_d(t) + true projection",
    "controller update",
    "torque apply + clamp",
    "Lyapunov check (52)",
    "samples (camera, tool FK)",
    "recorder (trace, Rerun)",
    "plant step (rapier)",
    "other (loop, bookkeeping)",
];

/// Index of the plant step in [`STAGES`].
pub const PLANT_STAGE: usize = 8;

/// Time spent per stage over a profiled run.
#[derive(Clone, Debug, Default)]
pub struct StageTimes {
    /// Nanoseconds per stage (see [`STAGES`]); the last is the rest of the wall time.
    pub ns: [f64; 10],
    /// Calls per stage.
    pub calls: [u64; 10],
    /// Physics steps.
    pub steps: u64,
    /// Simulated time (s).
    pub simulated_s: f64,
    /// Wall time of the loop (s).
    pub wall_s: f64,
}

impl StageTimes {
    /// Adds another run's times.
    pub fn add(&mut self, other: &StageTimes) {
        for k in 0..STAGES.len() {
            self.ns[k] += other.ns[k];
            self.calls[k] += other.calls[k];
        }
        self.steps += other.steps;
        self.simulated_s += other.simulated_s;
        self.wall_s += other.wall_s;
    }
}

/// Stage timer of [`run`]: does nothing (no clock read) unless profiling.
struct StageClock {
    times: Option<(Instant, StageTimes)>,
}

impl StageClock {
    fn new(on: bool) -> Self {
        Self {
            times: on.then(|| (Instant::now(), StageTimes::default())),
        }
    }
    /// Restarts the mark without charging anyone.
    fn mark(&mut self) {
        if let Some((m, _)) = &mut self.times {
            *m = Instant::now();
        }
    }
    /// Charges the time since the mark to stage `k` (a call if `count`).
    fn lap(&mut self, k: usize, count: bool) {
        if let Some((m, st)) = &mut self.times {
            let now = Instant::now();
            st.ns[k] += (now - *m).as_nanos() as f64;
            st.calls[k] += u64::from(count);
            *m = now;
        }
    }
}

/// The trace's column names for `nf` features (README, "Trace columns").
pub fn trace_columns(nf: usize) -> Vec<String> {
    let mut c = vec!["t".to_string()];
    for p in ["q", "dq", "tau", "tau_dist", "qlim", "vlim"] {
        for j in 1..=6 {
            c.push(format!("{p}{j}"));
        }
    }
    for i in 1..=nf {
        for (a, b) in [
            ("u", ""),
            ("v", ""),
            ("u", "_true"),
            ("v", "_true"),
            ("u", "_des"),
            ("v", "_des"),
            ("z", ""),
            ("z", "_hat"),
            ("visible", ""),
        ] {
            c.push(format!("{a}{i}{b}"));
        }
    }
    c.push("err_avg_px".into());
    c
}

fn average_error(true_px: &[Option<[f64; 2]>], desired: &DesiredSample) -> f64 {
    let n = true_px.len().max(1) as f64;
    true_px
        .iter()
        .zip(&desired.y)
        .map(|(p, d)| match p {
            Some(p) => ((p[0] - d[0]).powi(2) + (p[1] - d[1]).powi(2)).sqrt(),
            None => f64::NAN,
        })
        .sum::<f64>()
        / n
}

fn static_scene(world: &World) -> StaticScene {
    let link_shapes = world
        .model
        .links
        .iter()
        .map(|l| LinkShapes {
            name: l.name.clone(),
            primitives: l
                .collision
                .iter()
                .map(|s| match *s {
                    CollisionShape::Capsule { a, b, radius } => Primitive::Capsule { a, b, radius },
                    CollisionShape::Cuboid {
                        link_from_shape,
                        half_extents,
                    } => Primitive::Box {
                        half_extents,
                        pose: link_from_shape,
                    },
                    CollisionShape::Cylinder {
                        link_from_shape,
                        half_height,
                        radius,
                    } => Primitive::Capsule {
                        a: link_from_shape.transform_point(&Point3::new(0.0, 0.0, -half_height)),
                        b: link_from_shape.transform_point(&Point3::new(0.0, 0.0, half_height)),
                        radius,
                    },
                    CollisionShape::Ball { center, radius } => Primitive::Sphere { center, radius },
                })
                .collect(),
        })
        .collect();
    let rig = world.rig();
    let board = rig.board();
    let cam = rig.camera();
    // Desired image paths: one period of the circle, sampled.
    let period = world.loaded.scenario.trajectory.period;
    let samples: Vec<DesiredSample> = (0..120)
        .map(|k| world.trajectory.sample(rig, period * k as f64 / 120.0))
        .collect();
    let desired_image_paths = (0..board.features.len())
        .map(|i| {
            samples
                .iter()
                .map(|s| Point2::new(s.y[i][0], s.y[i][1]))
                .collect()
        })
        .collect();
    StaticScene {
        link_shapes,
        board: BoardGeometry {
            half_extents: board.body.half_extents(),
            box_pose_in_board: board.body.board_from_box(),
            features: board
                .features
                .iter()
                .map(|f| (f.position, f.colour))
                .collect(),
        },
        camera: CameraGeometry {
            fx: cam.fx,
            fy: cam.fy,
            u0: cam.u0,
            v0: cam.v0,
            width: cam.width,
            height: cam.height,
        },
        desired_image_paths,
        obstacles: world
            .loaded
            .scenario
            .obstacles
            .iter()
            .map(|o| {
                let t = &o.pose;
                let m = nalgebra::Matrix3::from_fn(|i, j| t[i][j]);
                let rot = nalgebra::Rotation3::from_matrix(&m);
                (
                    nalgebra::Isometry3::from_parts(
                        nalgebra::Translation3::new(t[0][3], t[1][3], t[2][3]),
                        nalgebra::UnitQuaternion::from_rotation_matrix(&rot),
                    ),
                    nalgebra::Vector3::from(o.half_extents),
                )
            })
            .collect(),
    }
}

/// Runs a world to its end (or until `options.stop` is set), recording as asked.
pub fn run(mut world: World, options: &RunOptions) -> Result<RunResult> {
    let sc = world.loaded.scenario.clone();
    let dt = sc.plant.dt;
    let duration = options.duration.unwrap_or(sc.duration);
    let n_steps = (duration / dt).round() as u64;
    let nf = world.rig().feature_count();
    let n = world.model.dof();
    let every_control = world.steps_per_control as u64;
    let mut notes = world.notes.clone();

    // Recorders.
    let mut trace = match &options.trace {
        Some(path) => {
            if let Some(dir) = path.parent().filter(|d| !d.as_os_str().is_empty()) {
                std::fs::create_dir_all(dir)
                    .with_context(|| format!("creating {}", dir.display()))?;
            }
            let json_path = path.with_extension("json");
            vs_recorder::write_json_atomic(&json_path, &world.resolved)?;
            Some(TraceWriter::create(path, trace_columns(nf))?)
        }
        None => None,
    };
    let (mut rec, notice) = RerunRecorder::new(
        options.rerun.clone(),
        &format!("ibuvs_testbed/{}", world.name),
        &options.rerun_fallback,
    )?;
    if let Some(n) = notice {
        eprintln!("{n}");
        notes.push(n);
    }
    let scene_every = ((1.0 / sc.recording.scene_hz) / dt).round().max(1.0) as u64;
    let series_every = ((1.0 / sc.recording.series_hz) / dt).round().max(1.0) as u64;
    if rec.is_enabled() {
        rec.log_static(&static_scene(&world))?;
    }

    let mut summary = Summary {
        scenario: world.name.clone(),
        controller: world.controller.name().to_string(),
        threshold_px: CONVERGENCE_PX,
        peak_torque: vec![0.0; n],
        ..Summary::default()
    };
    let mut samples = Vec::with_capacity(if options.keep_samples {
        (n_steps / every_control + 1) as usize
    } else {
        0
    });
    let mut pixels: Vec<Option<[f64; 2]>> = vec![None; nf];
    let mut pixel_time = 0.0;
    let mut new_frame = false;
    let mut last_vis: Vec<Visibility> = Vec::new();
    let mut desired = world.trajectory.sample(world.rig(), 0.0);
    let mut err_avg = f64::NAN;
    let mut true_px: Vec<Option<[f64; 2]>> = vec![None; nf];
    let mut depths = vec![f64::NAN; nf];
    let mut sum_sq = 0.0;
    let mut count = 0u64;
    // (t, e²) of the last 10 s, for the RMS over the end of the run (samples may be off).
    let mut tail: std::collections::VecDeque<(f64, f64)> = std::collections::VecDeque::new();
    let mut below_since: Option<f64> = None;
    let mut prev_v: Option<f64> = None;
    let mut v_start = None;
    let mut max_increase = f64::NEG_INFINITY;
    let mut inputs = Vec::new();
    let mut updates = 0u64;
    let lyapunov_every = match options.lyapunov_every {
        0 => (series_every / every_control).max(1),
        k => k,
    };
    // Issue 7: the scenario's faults and the numerical watchdog (hooks marked "fault hook" and
    // "watchdog hook" below).
    let mut faults =
        Faults::new(&sc.faults, n, nf).with_context(|| world.loaded.path.display().to_string())?;
    let mut watchdog = Watchdog::new(&world)?;
    let mut clock = StageClock::new(options.profile);
    let start = Instant::now();
    let mut step = 0u64;
    while step < n_steps {
        clock.mark();
        if options.stop.load(Ordering::Relaxed) {
            summary.stopped_early = Some(format!(
                "stopped by the user at t = {:.3} s",
                step as f64 * dt
            ));
            summary.interrupted = true;
            break;
        }
        let t = step as f64 * dt;
        let q = world.plant.q();
        let dq = world.plant.dq();
        // Watchdog hook: the plant's state, and the energy balance at its check rate.
        if let Err(trip) = watchdog
            .check_state(t, &q, &dq)
            .and_then(|()| watchdog.check_energy(t, &world.model, &world.truth.theta_d, &q, &dq))
        {
            summary.stopped_early = Some(trip.to_string());
            summary.watchdog = Some(trip);
            break;
        }
        clock.lap(0, true);
        let control_due = step.is_multiple_of(every_control);
        // Camera: ray checks only when a frame is taken.
        let frame_due = if world.continuous_camera {
            control_due
        } else {
            world.sensor.due(t)
        };
        if frame_due {
            last_vis = world
                .scene
                .visibility(&q)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            // Fault hook: occluded features are captured as not visible.
            faults.occlude(t, &mut last_vis);
            world
                .sensor
                .capture(t, world.scene.rig().camera(), &last_vis);
            summary.features_lost += last_vis.iter().filter(|v| !v.visible).count() as u64;
        }
        // Fault hook: a camera drop withholds the frame, a freeze repeats the last image.
        if let Some(frame) = faults.deliver(t, world.sensor.poll(t)) {
            // Watchdog hook: the delivered pixels.
            if let Err(trip) = watchdog.check_pixels(t, &frame.pixels) {
                summary.stopped_early = Some(trip.to_string());
                summary.watchdog = Some(trip);
                break;
            }
            pixels = frame.pixels;
            pixel_time = frame.t_capture;
            new_frame = true;
            summary.frames += 1;
        }
        clock.lap(1, frame_due);
        let need_truth = control_due
            || trace
                .as_ref()
                .is_some_and(|_| step.is_multiple_of(options.trace_every as u64));
        if need_truth {
            desired = world.trajectory.sample(world.rig(), t);
            let proj = world
                .rig()
                .project(&q)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            for (i, p) in proj.iter().enumerate() {
                true_px[i] = p.in_front.then_some([p.pixel.x, p.pixel.y]);
                depths[i] = p.depth;
            }
            err_avg = average_error(&true_px, &desired);
            clock.lap(2, true);
        }
        if control_due {
            // Fault hook: the encoders the controller reads (an encoder bias).
            let q_read = faults.encoders(t, &q);
            let input = ControlInput {
                t,
                dt: dt * every_control as f64,
                q: q_read,
                dq: &dq,
                pixels: &pixels,
                pixel_age: t - pixel_time,
                new_frame,
                desired: &desired,
            };
            if options.record_inputs {
                inputs.push(RecordedInput {
                    t,
                    dt: input.dt,
                    q: q_read.to_vec(),
                    dq: dq.clone(),
                    pixels: pixels.clone(),
                    pixel_age: input.pixel_age,
                    new_frame,
                    desired: desired.clone(),
                });
            }
            new_frame = false;
            clock.mark();
            let out = match world.controller.update(&input) {
                Ok(o) => o,
                Err(e) => {
                    summary.stopped_early = Some(format!("controller failure: {e}"));
                    break;
                }
            };
            // Watchdog hook: the torque, and the controller's signals and estimates at the
            // check rate.
            if let Err(trip) = watchdog
                .check_torque(t, &out.tau)
                .and_then(|()| watchdog.check_controller(t, world.controller.as_ref()))
            {
                summary.stopped_early = Some(trip.to_string());
                summary.watchdog = Some(trip);
                break;
            }
            clock.lap(3, true);
            let mut kinds: Vec<WarningKind> = out.warnings.iter().map(|w| w.kind).collect();
            kinds.dedup();
            for k in kinds {
                *summary.warnings.entry(format!("{k:?}")).or_default() += 1;
            }
            let report = match world.plant.apply_torque(&out.tau) {
                Ok(r) => r,
                Err(e) => {
                    summary.stopped_early = Some(format!("plant refused the torque: {e}"));
                    break;
                }
            };
            for (p, a) in summary.peak_torque.iter_mut().zip(&report.applied) {
                *p = p.max(a.abs());
            }
            clock.lap(4, true);
            // Lyapunov function (52) with the plant's truth.
            let mut v = None;
            if options.lyapunov && updates.is_multiple_of(lyapunov_every) {
                // H(q)s by one Newton-Euler pass of the true model, plus the armature.
                let model = &world.model;
                let theta = &world.truth.theta_d;
                let mass_times = |v: &[f64]| {
                    let mut hv = model.mass_matrix_times(&q, v, theta).ok()?;
                    for (h, (a, x)) in hv.iter_mut().zip(sc.plant.armature.iter().zip(v)) {
                        *h += a * x;
                    }
                    Some(hv)
                };
                let truth = LyapunovTruth {
                    mass_times: &mass_times,
                    theta_d: &world.truth.theta_d,
                    theta_k: &world.truth.theta_k,
                    theta_z: &world.truth.theta_z,
                    depths: &depths,
                };
                v = world.controller.lyapunov(&truth);
                if let Some(v) = v {
                    if let Some(p) = prev_v {
                        max_increase = max_increase.max(v - p);
                    }
                    v_start.get_or_insert(v);
                    prev_v = Some(v);
                }
                clock.lap(5, true);
            }
            updates += 1;
            if step == 0 {
                summary.initial_error_px = err_avg;
            }
            if err_avg.is_finite() {
                sum_sq += err_avg * err_avg;
                count += 1;
                tail.push_back((t, err_avg * err_avg));
                while tail.front().is_some_and(|&(t0, _)| t0 < t - 10.0) {
                    tail.pop_front();
                }
            }
            // Fault hook: the error around each fault.
            faults.observe_error(t, err_avg, CONVERGENCE_PX);
            if err_avg < CONVERGENCE_PX {
                summary.convergent_time_s.get_or_insert(t);
                below_since.get_or_insert(t);
            } else {
                below_since = None;
            }
            if options.keep_samples {
                // One forward kinematics for both positions.
                let tool = world.model.tool_pose(&q)?;
                let cam = world.rig().base_from_camera_at_tool(&tool);
                samples.push(Sample {
                    t,
                    err_avg_px: err_avg,
                    q: q.clone(),
                    camera_position: Point3::from(cam.translation.vector),
                    tool_position: Point3::from(tool.translation.vector),
                    lyapunov: v,
                });
                clock.lap(6, true);
            }
            if rec.is_enabled() && step.is_multiple_of(series_every) {
                let tel = world.controller.telemetry();
                let per: Vec<f64> = true_px
                    .iter()
                    .zip(&desired.y)
                    .map(|(p, d)| {
                        p.map_or(f64::NAN, |p| {
                            ((p[0] - d[0]).powi(2) + (p[1] - d[1]).powi(2)).sqrt()
                        })
                    })
                    .collect();
                let arr = |v: &[f64]| -> [f64; 6] {
                    std::array::from_fn(|j| v.get(j).copied().unwrap_or(0.0))
                };
                rec.log_series(&SeriesFrame {
                    t,
                    feature_error_px: per,
                    avg_error_px: Some(err_avg),
                    q: arr(&q),
                    dq: arr(&dq),
                    tau: arr(&report.applied),
                    depth_true: depths.clone(),
                    depth_estimated: tel.depth_estimates.clone(),
                    theta_d_norm: tel.theta_d_norm,
                    theta_k_norm: tel.theta_k_norm,
                    theta_z_norm: tel.theta_z_norm,
                    lyapunov: v,
                    extra: vec![
                        ("lambda".into(), tel.lambda),
                        (
                            "jacobian_inverse_condition".into(),
                            tel.jacobian_inverse_condition,
                        ),
                        ("pinv_residual".into(), tel.residual),
                    ],
                })?;
            }
        }
        // Fault hook: disturbance torque and payloads on the plant for the step from t, set
        // before the trace row that shows them (a payload also changes the truth that the
        // Lyapunov check and the energy balance use).
        match faults.before_plant_step(t, &mut world.plant, &world.model) {
            Ok(Some(theta)) => {
                watchdog.rebase_energy(&world.model, &world.truth.theta_d, &theta, &q, &dq)?;
                world.truth.theta_d = theta;
            }
            Ok(None) => {}
            Err(e) => {
                summary.stopped_early = Some(format!("fault injection failed: {e:#}"));
                break;
            }
        }
        if rec.is_enabled() && step.is_multiple_of(scene_every) {
            let link_poses = world.plant.link_poses();
            let cam = world
                .rig()
                .base_from_camera(&q)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            let board = world
                .rig()
                .base_from_board(&q)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            let feats = world
                .rig()
                .features_in_base(&q)
                .map_err(|e| anyhow::anyhow!("{e}"))?;
            let features = (0..nf)
                .map(|i| FeatureView {
                    measured_px: pixels[i].map(|p| Point2::new(p[0], p[1])),
                    true_px: true_px[i].map(|p| Point2::new(p[0], p[1])),
                    desired_px: Point2::new(desired.y[i][0], desired.y[i][1]),
                    visible: last_vis.get(i).is_some_and(|v| v.visible),
                    p_in_world: feats[i],
                })
                .collect();
            rec.log_scene(&SceneFrame {
                t,
                link_poses,
                world_from_camera: cam,
                world_from_board: board,
                features,
            })?;
        }
        if let Some(tw) = trace
            .as_mut()
            .filter(|_| step.is_multiple_of(options.trace_every as u64))
        {
            let tel = world.controller.telemetry();
            let mut row: Vec<Option<f64>> = Vec::with_capacity(tw.num_columns());
            row.push(Some(t));
            row.extend(q.iter().map(|v| Some(*v)));
            row.extend(dq.iter().map(|v| Some(*v)));
            row.extend(world.plant.applied_torque().iter().map(|v| Some(*v)));
            row.extend(world.plant.disturbance().iter().map(|v| Some(*v)));
            let limits = world.plant.limit_state();
            row.extend(limits.iter().map(|l| Some(f64::from(l.position.sign()))));
            row.extend(
                limits
                    .iter()
                    .map(|l| Some(if l.over_velocity { 1.0 } else { 0.0 })),
            );
            for i in 0..nf {
                row.push(pixels[i].map(|p| p[0]));
                row.push(pixels[i].map(|p| p[1]));
                row.push(true_px[i].map(|p| p[0]));
                row.push(true_px[i].map(|p| p[1]));
                row.push(Some(desired.y[i][0]));
                row.push(Some(desired.y[i][1]));
                row.push(Some(depths[i]));
                row.push(tel.depth_estimates.get(i).copied());
                row.push(Some(if pixels[i].is_some() { 1.0 } else { 0.0 }));
            }
            row.push(Some(err_avg));
            tw.write_row(&row)?;
        }
        clock.lap(7, true);
        // Watchdog hook: the work of the torque held over this step.
        watchdog.add_work(
            &dq,
            world.plant.applied_torque(),
            world.plant.disturbance(),
            dt,
        );
        if let Err(e) = world.plant.step() {
            summary.stopped_early = Some(format!("plant failure: {e}"));
            step += 1;
            break;
        }
        clock.lap(PLANT_STAGE, true);
        step += 1;
    }
    let wall = start.elapsed().as_secs_f64();
    let stages = clock.times.map(|(_, mut st)| {
        st.wall_s = wall;
        st.steps = step;
        st.simulated_s = step as f64 * dt;
        let staged: f64 = st.ns[..9].iter().sum();
        st.ns[9] = (wall * 1e9 - staged).max(0.0);
        st.calls[9] = step;
        st
    });
    summary.simulated_s = step as f64 * dt;
    summary.final_error_px = err_avg;
    summary.rms_error_px = if count > 0 {
        (sum_sq / count as f64).sqrt()
    } else {
        f64::NAN
    };
    // Over the last 10 s actually run (a run stopped early included).
    let tail_start = summary.simulated_s - 10.0;
    let (sum, k) = tail
        .iter()
        .filter(|&&(t, _)| t >= tail_start)
        .fold((0.0, 0u64), |(s, k), &(_, e2)| (s + e2, k + 1));
    summary.rms_error_last_10s_px = if k > 0 {
        (sum / k as f64).sqrt()
    } else {
        f64::NAN
    };
    summary.settled_time_s = below_since;
    summary.clamp_events = world.plant.clamp_events();
    summary.clamp_fraction = summary.clamp_events as f64 / (step.max(1) * n as u64) as f64;
    summary.frames_dropped = world.sensor.dropped_frames();
    summary.lyapunov_max_increase = max_increase.is_finite().then_some(max_increase);
    summary.lyapunov_start_end = v_start.zip(prev_v);
    summary.wall_s = wall;
    summary.real_time_factor = summary.simulated_s / wall.max(1e-9);
    summary.steps = step;
    summary.rrd = rec.rrd_path().map(|p| p.display().to_string());
    summary.complete = summary.stopped_early.is_none() && step >= n_steps;
    summary.energy_balance = watchdog.energy_balance();
    summary.faults = faults.reports(summary.simulated_s);
    (summary.frames_frozen, summary.frames_withheld) = faults.frame_counts();
    summary.limits = LimitSummary::from(world.plant.limit_report());
    if let Some(tw) = trace {
        let path = tw.finish(summary.complete)?;
        summary.trace = Some(path.display().to_string());
    }
    rec.finish()?;
    summary.notes = notes;
    Ok(RunResult {
        summary,
        samples,
        stages,
        inputs,
    })
}

impl Summary {
    /// A human-readable block for stdout.
    pub fn render(&self) -> String {
        let f = |v: Option<f64>| v.map_or("never".to_string(), |v| format!("{v:.3} s"));
        let mut s = String::new();
        s += &format!(
            "scenario {}  controller {}\n",
            self.scenario, self.controller
        );
        s += &format!(
            "  convergent time (avg error < {} px): {}   stays below from: {}\n",
            self.threshold_px,
            f(self.convergent_time_s),
            f(self.settled_time_s)
        );
        s += &format!(
            "  error: initial {:.2} px, final {:.4} px, RMS {:.3} px, RMS last 10 s {:.4} px\n",
            self.initial_error_px,
            self.final_error_px,
            self.rms_error_px,
            self.rms_error_last_10s_px
        );
        s += &format!(
            "  peak |τ| per joint (N·m): {}   clamped joint-steps: {} ({:.3} %)\n",
            self.peak_torque
                .iter()
                .map(|v| format!("{v:.2}"))
                .collect::<Vec<_>>()
                .join(" "),
            self.clamp_events,
            100.0 * self.clamp_fraction
        );
        s += &format!(
            "  frames {} (dropped {}), feature-frames not visible: {}\n",
            self.frames, self.frames_dropped, self.features_lost
        );
        if self.frames_frozen + self.frames_withheld > 0 {
            s += &format!(
                "  camera faults: {} frames frozen, {} withheld\n",
                self.frames_frozen, self.frames_withheld
            );
        }
        if !self.warnings.is_empty() {
            s += &format!("  controller warnings (updates): {:?}\n", self.warnings);
        }
        s += &self.limits.render();
        for f in &self.faults {
            s += &format!("  fault {}: {}\n", f.index, f.render());
        }
        if let Some(e) = &self.energy_balance {
            s += &format!(
                "  energy balance: E(0) {:.3} J, largest E − E(0) − W⁺ {:.3e} J at {:.2} s ({} checks; {:.1} J put in, {:.1} J through the joints)\n",
                e.initial_j,
                e.max_excess_j,
                e.max_excess_t,
                e.checks,
                e.energy_in_j,
                e.energy_through_joints_j
            );
        }
        if let (Some(inc), Some((a, b))) = (self.lyapunov_max_increase, self.lyapunov_start_end) {
            s +=
                &format!("  Lyapunov V (52): {a:.4e} → {b:.4e}, largest step increase {inc:.3e}\n");
        }
        s += &format!(
            "  simulated {:.3} s in {:.2} s wall (real-time factor {:.1}), {} physics steps\n",
            self.simulated_s, self.wall_s, self.real_time_factor, self.steps
        );
        if let Some(t) = &self.trace {
            s += &format!("  trace: {t}\n");
        }
        if let Some(r) = &self.rrd {
            s += &format!("  rerun recording: {r}\n");
        }
        if let Some(e) = &self.stopped_early {
            s += &format!(
                "  STOPPED EARLY{}: {e}\n",
                if self.interrupted {
                    " (interrupted)"
                } else {
                    ""
                }
            );
        }
        s += &format!(
            "  complete: {}   interrupted: {}\n",
            self.complete, self.interrupted
        );
        for n in &self.notes {
            s += &format!("  note: {n}\n");
        }
        s
    }
}
