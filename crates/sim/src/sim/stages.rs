//! The stages of one physics step, in the order they run (see the module doc of [`super`]).
//! Each stage is a function of the parts of the state it reads and writes, as its arguments
//! say; a stage that stops the run returns the reason ([`Stop`]).

use anyhow::{Result, anyhow};
use vs_control::{
    ControlError, ControlInput, ControlOutput, Controller, DesiredSample, LyapunovTruth,
    WarningKind,
};

use super::profile::{Stage, StageClock};
use super::state::{Metrics, Models, Signals, SimState};
use super::{CONVERGENCE_PX, Observer, StepEvent};
use crate::faults::{FaultLog, FaultedCamera, FaultedPlant};
use crate::watchdog::{StepCheck, WatchdogTrip};

/// Why a stage stopped the run.
pub(super) enum Stop {
    /// The watchdog's diagnosis.
    Trip(WatchdogTrip),
    /// Any other reason (a controller or plant failure, the user).
    Other(String),
}

/// How a step ended early: the run stopped, or the testbed itself failed.
pub(super) enum Halt {
    /// A stage stopped the run.
    Stop(Stop),
    /// A failure of the testbed (an observer's I/O, a geometry query).
    Fail(anyhow::Error),
}

impl From<Stop> for Halt {
    fn from(s: Stop) -> Self {
        Self::Stop(s)
    }
}

impl From<anyhow::Error> for Halt {
    fn from(e: anyhow::Error) -> Self {
        Self::Fail(e)
    }
}

/// How the run is evaluated, beside what it simulates.
pub(super) struct Evaluation {
    /// Evaluate the Lyapunov function (52) every this many updates (`None`: never).
    pub lyapunov_every: Option<u64>,
}

/// Average true pixel error of the features (NaN when one is behind the camera).
pub(crate) fn average_error(true_px: &[Option<[f64; 2]>], desired: &DesiredSample) -> f64 {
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

/// One physics step of `state` through the stages.
pub(super) fn step(
    m: &Models,
    st: &mut SimState,
    observers: &mut [Box<dyn Observer>],
    eval: &Evaluation,
    clock: &mut StageClock,
) -> Result<(), Halt> {
    let (step, t) = (st.step, st.step as f64 * m.rates.dt);
    sense_encoders(&st.plant, &mut st.signals, t);
    clock.lap(Stage::Encoders, true);
    let (captured, delivered) =
        sense_camera(m, &mut st.camera, &mut st.signals, &mut st.metrics, step, t)?;
    clock.lap(Stage::Camera, captured);
    let control_due = m.rates.control_tick(step, delivered, t, &mut st.signals);
    let truth_fresh = control_due || observers.iter().any(|o| o.wants_truth(step));
    if truth_fresh {
        truth(m, &mut st.signals, t)?;
        clock.lap(Stage::Truth, true);
    }
    let split = m.rates.split_loop;
    let out = control_due.then(|| control(&mut st.controller, &mut st.signals, t, split));
    clock.lap(Stage::Control, control_due);
    let command = check(m, st, delivered, out, t)?;
    clock.lap(Stage::Check, true);
    if let Some(out) = &command {
        count_warnings(&mut st.metrics, out);
        let frame = !split || st.signals.image_due;
        st.metrics.image_stages += u64::from(split && st.signals.image_due);
        for d in &mut st.metrics.period2 {
            if frame || d.sampled() == "update" {
                d.push(t, &out.tau);
            }
        }
        st.metrics.chatter.push(t, &out.tau);
        if let Some(every) = eval.lyapunov_every
            && st.metrics.updates.is_multiple_of(every)
        {
            evaluate_lyapunov(m, st);
            clock.lap(Stage::Lyapunov, true);
        } else {
            st.signals.lyapunov = None;
        }
        update_measures(&mut st.metrics, &mut st.fault_log, &st.signals, step, t);
    }
    actuate(m, st, command.as_ref(), t)?;
    clock.lap(Stage::Actuate, true);
    let event = StepEvent {
        step,
        t,
        control_updated: control_due,
        truth_fresh,
        frame_captured: captured,
    };
    for o in observers.iter_mut() {
        o.observe(m, st, &event)?;
    }
    clock.lap(Stage::Record, true);
    let r = st.plant.integrate(&st.signals.dq, m.rates.dt);
    st.step += 1;
    clock.lap(Stage::Integrate, true);
    r.map_err(|e| Stop::Other(format!("plant failure: {e}")))?;
    Ok(())
}

/// Sense: the plant's q and q̇ at t, and what its encoders report to the controller.
fn sense_encoders(plant: &FaultedPlant, s: &mut Signals, t: f64) {
    s.t = t;
    plant.sense(t, &mut s.q, &mut s.dq, &mut s.reported_q);
}

/// Sense: the camera ([`FaultedCamera::sense`]) at the plant's q: a frame when one is due (the
/// occlusion rays only then), and the frame delivered, whose pixels the controller holds from
/// now. Gives whether a frame was taken and whether one was delivered.
fn sense_camera(
    m: &Models,
    camera: &mut FaultedCamera,
    signals: &mut Signals,
    metrics: &mut Metrics,
    step: u64,
    t: f64,
) -> Result<(bool, bool)> {
    let sensed = camera.sense((step, t), &m.scene, &signals.q, &mut signals.visibility)?;
    metrics.features_lost += sensed.lost;
    let captured = sensed.captured;
    let delivered = sensed.frame.map(|frame| {
        signals.pixels = frame.pixels;
        signals.pixel_time = frame.t_capture;
        signals.new_frame = true;
        metrics.frames += 1;
    });
    Ok((captured, delivered.is_some()))
}

/// Truth: y_d(t), the true projection and the average error (evaluation only).
fn truth(m: &Models, sig: &mut Signals, t: f64) -> Result<()> {
    m.trajectory.sample_into(m.scene.rig(), t, &mut sig.desired);
    let (true_px, depths) = (&mut sig.true_px, &mut sig.depths);
    m.scene
        .rig()
        .project_each(&sig.q, |i, p| {
            true_px[i] = p.in_front.then_some([p.pixel.x, p.pixel.y]);
            depths[i] = p.depth;
        })
        .map_err(|e| anyhow!("{e}"))?;
    sig.err_avg = average_error(&sig.true_px, &sig.desired);
    Ok(())
}

/// Control: the controller's update on what a real controller sees: the encoders (as they
/// report, encoder faults included), the held pixels, their age and y_d. In the split loop
/// (`split`): the image stage when one is due ([`Signals::image_due`], its `dt` the time since
/// the last), then the joint stage (its `dt` the physics step), their warnings together.
fn control(
    controller: &mut Box<dyn Controller>,
    sig: &mut Signals,
    t: f64,
    split: bool,
) -> Result<ControlOutput, ControlError> {
    sig.control_q.clone_from(&sig.reported_q);
    let mut input = ControlInput {
        t,
        dt: sig.control_dt,
        q: &sig.control_q,
        dq: &sig.dq,
        pixels: &sig.pixels,
        pixel_age: sig.control_pixel_age,
        new_frame: sig.new_frame,
        desired: &sig.desired,
    };
    if !split {
        let out = controller.update(&input);
        sig.new_frame = false;
        return out;
    }
    let mut warnings = Vec::new();
    if sig.image_due {
        input.dt = sig.image_dt;
        warnings = controller.image_update(&input)?;
        input.dt = sig.control_dt;
    }
    input.new_frame = false;
    let mut out = controller.joint_update(&input);
    if sig.image_due {
        sig.new_frame = false;
    }
    if let Ok(o) = &mut out {
        warnings.append(&mut o.warnings);
        o.warnings = warnings;
    }
    out
}

/// Check: the watchdog's one check of the step ([`Watchdog::check_step`]) on what it sensed and
/// commanded, before the plant gets the command; a failed update stops the run after the
/// sensed state's checks and before the command's. Gives the command of an update.
fn check(
    m: &Models,
    st: &mut SimState,
    delivered: bool,
    out: Option<Result<ControlOutput, ControlError>>,
    t: f64,
) -> Result<Option<ControlOutput>, Stop> {
    let (q, dq) = (&st.signals.q[..], &st.signals.dq[..]);
    let mut c = StepCheck {
        q,
        dq,
        model: &m.model,
        theta_d: st.plant.theta_d(),
        energy: st.plant.energy(),
        pixels: delivered.then_some(&st.signals.pixels[..]),
        command: None,
    };
    let out = match out {
        None => None,
        Some(Ok(o)) => Some(o),
        Some(Err(e)) => {
            st.watchdog.check_step(t, &c).map_err(Stop::Trip)?;
            return Err(Stop::Other(format!("controller failure: {e}")));
        }
    };
    c.command = out.as_ref().map(|o| (&o.tau[..], st.controller.as_ref()));
    st.watchdog.check_step(t, &c).map_err(Stop::Trip)?;
    Ok(out)
}

/// The kinds of warning of an update, counted once each.
fn count_warnings(metrics: &mut Metrics, out: &ControlOutput) {
    let mut kinds: Vec<WarningKind> = out.warnings.iter().map(|w| w.kind).collect();
    kinds.dedup();
    for k in kinds {
        *metrics.warnings.entry(format!("{k:?}")).or_default() += 1;
    }
}

/// Actuate: the command of an update to the plant (clamped; its peaks into the measures) and
/// the plant faults for the coming step ([`FaultedPlant::actuate`]).
fn actuate(
    m: &Models,
    st: &mut SimState,
    command: Option<&ControlOutput>,
    t: f64,
) -> Result<(), Stop> {
    let (q, dq) = (&st.signals.q[..], &st.signals.dq[..]);
    let mut tau = command.map(|o| &o.tau[..]);
    // The driver and base of `[controller.driver]`, on the encoders' q (off: the command as is).
    let driven = if m.driver.is_off() {
        None
    } else {
        let at = (t, &st.signals.reported_q[..]);
        st.driver
            .torque(&m.driver, &m.prior, at, tau)
            .map_err(Stop::Other)?
    };
    if driven.is_some() {
        tau = driven.as_deref();
    }
    let report = st
        .plant
        .actuate(t, tau, &m.model, (q, dq))
        .map_err(Stop::Other)?;
    if let Some(report) = report {
        for (p, a) in st.metrics.peak_torque.iter_mut().zip(&report.applied) {
            *p = p.max(a.abs());
        }
    }
    Ok(())
}

/// Evaluate: the Lyapunov function (52) with the plant's truth.
fn evaluate_lyapunov(m: &Models, st: &mut SimState) {
    let v = lyapunov(m, st);
    if let Some(v) = v {
        let track = &mut st.metrics.lyapunov;
        if let Some(p) = track.last {
            track.max_increase = track.max_increase.max(v - p);
        }
        track.start.get_or_insert(v);
        track.last = Some(v);
    }
    st.signals.lyapunov = v;
}

/// V of (52): the controller's terms with H(q)s by one Newton-Euler pass of the true model
/// (plus the armature) and the true θ's.
fn lyapunov(m: &Models, st: &SimState) -> Option<f64> {
    let (q, theta) = (&st.signals.q, st.plant.theta_d());
    let mass_times = |v: &[f64]| {
        let mut hv = m.model.mass_matrix_times(q, v, theta).ok()?;
        for (h, (a, x)) in hv.iter_mut().zip(m.armature.iter().zip(v)) {
            *h += a * x;
        }
        Some(hv)
    };
    st.controller.lyapunov(&LyapunovTruth {
        mass_times: &mass_times,
        theta_d: theta,
        theta_k: &m.truth.theta_k,
        theta_z: &m.truth.theta_z,
        depths: &st.signals.depths,
    })
}

/// The summary's running measures at a control update.
fn update_measures(m: &mut Metrics, log: &mut FaultLog, signals: &Signals, step: u64, t: f64) {
    let err = signals.err_avg;
    m.updates += 1;
    if step == 0 {
        m.initial_error_px = err;
    }
    if err.is_finite() {
        m.sum_sq += err * err;
        m.count += 1;
        m.tail.push_back((t, err * err));
        while m.tail.front().is_some_and(|&(t0, _)| t0 < t - 10.0) {
            m.tail.pop_front();
        }
    }
    // Faults: the error around each fault.
    log.observe_error(t, err, CONVERGENCE_PX);
    if err < CONVERGENCE_PX {
        m.convergent_time_s.get_or_insert(t);
        m.below_since.get_or_insert(t);
    } else {
        m.below_since = None;
    }
}
