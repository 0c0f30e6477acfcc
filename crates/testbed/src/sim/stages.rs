//! The stages of one physics step, in the order they run (see the module doc of [`super`]).
//! Each stage is a function of the parts of the state it reads and writes, as its arguments
//! say; a stage that stops the run returns the reason ([`Stop`]).

use anyhow::{Result, anyhow};
use vs_control::{
    ControlError, ControlInput, ControlOutput, Controller, DesiredSample, LyapunovTruth,
    WarningKind,
};
use vs_vision::{Frame, OcclusionScene};

use super::hold::Rates;
use super::profile::{Stage, StageClock};
use super::state::{Metrics, Models, Signals, SimState};
use super::{CONVERGENCE_PX, Observer, StepEvent};
use crate::faults::{FaultLog, FaultedCamera, FaultedPlant};
use crate::watchdog::{Watchdog, WatchdogTrip};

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
    let (step, t) = (st.step, st.time(m));
    sense_encoders(&st.plant, &mut st.signals, t);
    clock.lap(Stage::Encoders, true);
    check_state(m, &mut st.watchdog, &st.plant, &st.signals, t).map_err(Stop::Trip)?;
    clock.lap(Stage::Check, true);
    let frame_due = m.rates.frame_due(step, || st.camera.due(t));
    let frame = sense_camera(
        &m.scene,
        &mut st.camera,
        &mut st.signals,
        &mut st.metrics,
        t,
        frame_due,
    )?;
    let delivered = frame.is_some();
    if let Some(frame) = frame {
        check_frame(&st.watchdog, &frame, t).map_err(Stop::Trip)?;
        accept_frame(frame, &mut st.signals, &mut st.metrics);
    }
    clock.lap(Stage::Camera, frame_due);
    let control_due = m.rates.control_due(step, delivered);
    let truth_fresh = control_due || observers.iter().any(|o| o.wants_truth(step));
    if truth_fresh {
        truth(m, &mut st.signals, t)?;
        clock.lap(Stage::Truth, true);
    }
    if control_due {
        let out = control(
            &m.rates,
            &mut st.controller,
            &mut st.plant,
            &mut st.signals,
            t,
        );
        let tau = veto(&mut st.watchdog, out, st.controller.as_ref(), t)?;
        clock.lap(Stage::Control, true);
        actuate(&mut st.plant, &mut st.metrics, &tau)?;
        clock.lap(Stage::Actuate, true);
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
    let (q, dq) = (&st.signals.q, &st.signals.dq);
    st.plant
        .before_step(t, &m.model, q, dq)
        .map_err(|e| Stop::Other(format!("fault injection failed: {e:#}")))?;
    let event = StepEvent {
        step,
        t,
        control_updated: control_due,
        truth_fresh,
        frame_captured: frame_due,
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

/// Sense: the plant's q and q̇ at t.
fn sense_encoders(plant: &FaultedPlant, signals: &mut Signals, t: f64) {
    signals.t = t;
    plant.read_encoders(&mut signals.q, &mut signals.dq);
}

/// Check: the watchdog on the plant's state, and the energy balance at its check rate (before
/// anything uses q: a NaN must not reach the geometry queries).
fn check_state(
    m: &Models,
    watchdog: &mut Watchdog,
    plant: &FaultedPlant,
    signals: &Signals,
    t: f64,
) -> Result<(), WatchdogTrip> {
    let (q, dq) = (&signals.q[..], &signals.dq[..]);
    watchdog.check_state(t, q, dq)?;
    watchdog.check_energy(t, &m.model, plant.theta_d(), (q, dq), plant.energy())
}

/// Sense: a camera frame when one is due (the occlusion rays only then), and the frame the
/// camera delivers, if any.
fn sense_camera(
    scene: &OcclusionScene,
    camera: &mut FaultedCamera,
    signals: &mut Signals,
    metrics: &mut Metrics,
    t: f64,
    frame_due: bool,
) -> Result<Option<Frame>> {
    if frame_due {
        metrics.features_lost += camera.capture(t, scene, &signals.q, &mut signals.visibility)?;
    }
    Ok(camera.deliver(t))
}

/// Check: the watchdog on a delivered frame's pixels.
fn check_frame(watchdog: &Watchdog, frame: &Frame, t: f64) -> Result<(), WatchdogTrip> {
    watchdog.check_pixels(t, &frame.pixels)
}

/// The delivered frame becomes the pixels the controller holds until the next one.
fn accept_frame(frame: Frame, signals: &mut Signals, metrics: &mut Metrics) {
    signals.pixels = frame.pixels;
    signals.pixel_time = frame.t_capture;
    signals.new_frame = true;
    metrics.frames += 1;
}

/// Truth: y_d(t), the true projection and the average error (evaluation only).
fn truth(m: &Models, sig: &mut Signals, t: f64) -> Result<()> {
    sig.desired = m.trajectory.sample(m.rig(), t);
    let proj = m.rig().project(&sig.q).map_err(|e| anyhow!("{e}"))?;
    for (i, p) in proj.iter().enumerate() {
        sig.true_px[i] = p.in_front.then_some([p.pixel.x, p.pixel.y]);
        sig.depths[i] = p.depth;
    }
    sig.err_avg = average_error(&sig.true_px, &sig.desired);
    Ok(())
}

/// Control: the controller's update on what a real controller sees: the encoders (through the
/// plant's encoder faults), the held pixels, their age and y_d.
fn control(
    rates: &Rates,
    controller: &mut Box<dyn Controller>,
    plant: &mut FaultedPlant,
    sig: &mut Signals,
    t: f64,
) -> Result<ControlOutput, ControlError> {
    let q_read = plant.controller_encoders(t, &sig.q);
    sig.control_q.clear();
    sig.control_q.extend_from_slice(q_read);
    rates.hold(t, sig);
    let input = ControlInput {
        t,
        dt: sig.control_dt,
        q: &sig.control_q,
        dq: &sig.dq,
        pixels: &sig.pixels,
        pixel_age: sig.control_pixel_age,
        new_frame: sig.new_frame,
        desired: &sig.desired,
    };
    let out = controller.update(&input);
    sig.new_frame = false;
    out
}

/// Check: the watchdog on the controller's command before it reaches the plant (a failed
/// update, a non-finite τ, the controller's signals and estimates). Gives the torque.
fn veto(
    watchdog: &mut Watchdog,
    out: Result<ControlOutput, ControlError>,
    controller: &dyn Controller,
    t: f64,
) -> Result<ControlOutput, Stop> {
    let out = out.map_err(|e| Stop::Other(format!("controller failure: {e}")))?;
    watchdog
        .check_torque(t, &out.tau)
        .and_then(|()| watchdog.check_controller(t, controller))
        .map_err(Stop::Trip)?;
    Ok(out)
}

/// Actuate: the torque to the plant (clamped), its warnings and peaks into the measures.
fn actuate(
    plant: &mut FaultedPlant,
    metrics: &mut Metrics,
    out: &ControlOutput,
) -> Result<(), Stop> {
    let mut kinds: Vec<WarningKind> = out.warnings.iter().map(|w| w.kind).collect();
    kinds.dedup();
    for k in kinds {
        *metrics.warnings.entry(format!("{k:?}")).or_default() += 1;
    }
    let report = plant
        .apply_torque(&out.tau)
        .map_err(|e| Stop::Other(format!("plant refused the torque: {e}")))?;
    for (p, a) in metrics.peak_torque.iter_mut().zip(&report.applied) {
        *p = p.max(a.abs());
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
