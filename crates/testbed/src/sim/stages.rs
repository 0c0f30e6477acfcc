//! The stages of [`Simulation::step`], in the order they run (see the module doc of
//! [`super`]). Each returns `Ok(false)` when it stopped the run.

use anyhow::{Result, anyhow};
use vs_control::{ControlInput, DesiredSample, LyapunovTruth, WarningKind};

use super::profile::Stage;
use super::{CONVERGENCE_PX, Simulation, StepEvent};
use crate::watchdog::WatchdogTrip;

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

impl Simulation {
    /// The stages of one step; `Ok(())` also when a stage stopped the run.
    pub(super) fn staged_step(&mut self) -> Result<()> {
        self.clock.mark();
        if self.stop_requested() {
            let t = self.time();
            self.state.metrics.stopped_early = Some(format!("stopped by the user at t = {t:.3} s"));
            self.state.metrics.interrupted = true;
            return Ok(());
        }
        let step = self.state.step;
        let t = self.time();
        self.sense_encoders(t);
        if !self.check_state(t)? {
            return Ok(());
        }
        let rates = self.models.rates;
        let clock_due = step.is_multiple_of(rates.steps_per_control);
        let Some((frame_captured, delivered)) = self.sense_camera(t, clock_due)? else {
            return Ok(());
        };
        let control_due = if rates.control_on_frames {
            step == 0 || delivered
        } else {
            clock_due
        };
        let truth_fresh = control_due || self.observers.iter().any(|o| o.wants_truth(step));
        if truth_fresh {
            self.truth(t)?;
        }
        if control_due && !self.control(t)? {
            return Ok(());
        }
        if !self.prepare_plant_step(t)? {
            return Ok(());
        }
        let event = StepEvent {
            step,
            t,
            control_updated: control_due,
            truth_fresh,
            frame_captured,
        };
        self.record(&event)?;
        self.integrate();
        Ok(())
    }

    fn stop_with(&mut self, reason: String) {
        self.state.metrics.stopped_early = Some(reason);
    }

    fn trip(&mut self, trip: WatchdogTrip) {
        self.stop_with(trip.to_string());
        self.state.metrics.watchdog = Some(trip);
    }

    /// Sense: the plant's q and q̇ at t.
    fn sense_encoders(&mut self, t: f64) {
        let s = &mut self.state;
        s.signals.t = t;
        s.plant.read_encoders(&mut s.signals.q, &mut s.signals.dq);
    }

    /// Check: the watchdog on the plant's state, and the energy balance at its check rate.
    fn check_state(&mut self, t: f64) -> Result<bool> {
        let s = &mut self.state;
        let (q, dq) = (&s.signals.q, &s.signals.dq);
        let r = s.watchdog.check_state(t, q, dq).and_then(|()| {
            s.watchdog
                .check_energy(t, &self.models.model, &s.theta_d, q, dq)
        });
        self.clock.lap(Stage::Encoders, true);
        if let Err(trip) = r {
            self.trip(trip);
            return Ok(false);
        }
        self.clock.lap(Stage::Check, true);
        Ok(true)
    }

    /// Sense: a camera frame when one is due (ray checks only then), and what the sensor
    /// delivers. `None` when the watchdog stopped the run; else whether a frame was captured
    /// and whether one was delivered.
    fn sense_camera(&mut self, t: f64, control_due: bool) -> Result<Option<(bool, bool)>> {
        let m = &self.models;
        let s = &mut self.state;
        let frame_due = if m.rates.continuous_camera {
            control_due
        } else {
            s.sensor.due(t)
        };
        if frame_due {
            s.signals.visibility = m
                .scene
                .visibility(&s.signals.q)
                .map_err(|e| anyhow!("{e}"))?;
            if let Some(cam) = s.rendered.as_mut() {
                // Rendered: the tracker's centroids in the image of the true scene (the
                // analytic visibility stays in the signals for the viewer); a fault's
                // occlusion withholds the feature whatever the tracker saw.
                let mut pixels = cam.capture(m.rig(), &s.signals.q, t)?;
                let mut faulted = s.signals.visibility.clone();
                faulted.iter_mut().for_each(|v| v.visible = true);
                s.faults.occlude(t, &mut faulted);
                for (p, v) in pixels.iter_mut().zip(&faulted) {
                    if !v.visible {
                        *p = None;
                    }
                }
                s.sensor
                    .capture_measured(t, m.scene.rig().camera(), &pixels);
                s.metrics.features_lost += pixels.iter().filter(|p| p.is_none()).count() as u64;
            } else {
                // Faults: occluded features are captured as not visible.
                s.faults.occlude(t, &mut s.signals.visibility);
                s.sensor
                    .capture(t, m.scene.rig().camera(), &s.signals.visibility);
                s.metrics.features_lost +=
                    s.signals.visibility.iter().filter(|v| !v.visible).count() as u64;
            }
        }
        // Faults: a camera drop withholds the frame, a freeze repeats the last image.
        let mut delivered = false;
        if let Some(frame) = s.faults.deliver(t, s.sensor.poll(t)) {
            delivered = true;
            if let Err(trip) = s.watchdog.check_pixels(t, &frame.pixels) {
                self.trip(trip);
                return Ok(None);
            }
            s.signals.pixels = frame.pixels;
            s.signals.pixel_time = frame.t_capture;
            s.signals.new_frame = true;
            s.metrics.frames += 1;
        }
        self.clock.lap(Stage::Camera, frame_due);
        Ok(Some((frame_due, delivered)))
    }

    /// Truth: y_d(t), the true projection and the average error (evaluation only).
    fn truth(&mut self, t: f64) -> Result<()> {
        let m = &self.models;
        let sig = &mut self.state.signals;
        sig.desired = m.trajectory.sample(m.rig(), t);
        let proj = m.rig().project(&sig.q).map_err(|e| anyhow!("{e}"))?;
        for (i, p) in proj.iter().enumerate() {
            sig.true_px[i] = p.in_front.then_some([p.pixel.x, p.pixel.y]);
            sig.depths[i] = p.depth;
        }
        sig.err_avg = average_error(&sig.true_px, &sig.desired);
        self.clock.lap(Stage::Truth, true);
        Ok(())
    }

    /// Control: the controller's update, checked by the watchdog; then actuation: the torque
    /// to the plant, the Lyapunov check and the running measures.
    fn control(&mut self, t: f64) -> Result<bool> {
        let m = &self.models;
        let s = &mut self.state;
        // Faults: the encoders the controller reads (an encoder bias).
        let q_read = s.faults.encoders(t, &s.signals.q);
        let sig = &mut s.signals;
        sig.control_q.clear();
        sig.control_q.extend_from_slice(q_read);
        let period = m.rates.dt * m.rates.steps_per_control as f64;
        // On the clock, the period; on frames, the time since the last update (the frame
        // period at t = 0).
        sig.control_dt = match (m.rates.control_on_frames, sig.last_update_t) {
            (true, Some(t0)) => t - t0,
            _ => period,
        };
        sig.last_update_t = Some(t);
        sig.control_pixel_age = t - sig.pixel_time;
        sig.control_new_frame = sig.new_frame;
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
        let out = match s.controller.update(&input) {
            Ok(o) => o,
            Err(e) => {
                s.signals.new_frame = false;
                self.stop_with(format!("controller failure: {e}"));
                return Ok(false);
            }
        };
        s.signals.new_frame = false;
        let checked = s
            .watchdog
            .check_torque(t, &out.tau)
            .and_then(|()| s.watchdog.check_controller(t, s.controller.as_ref()));
        if let Err(trip) = checked {
            self.trip(trip);
            return Ok(false);
        }
        self.clock.lap(Stage::Control, true);
        let mut kinds: Vec<WarningKind> = out.warnings.iter().map(|w| w.kind).collect();
        kinds.dedup();
        for k in kinds {
            *s.metrics.warnings.entry(format!("{k:?}")).or_default() += 1;
        }
        let report = match s.plant.apply_torque(&out.tau) {
            Ok(r) => r,
            Err(e) => {
                self.stop_with(format!("plant refused the torque: {e}"));
                return Ok(false);
            }
        };
        for (p, a) in s.metrics.peak_torque.iter_mut().zip(&report.applied) {
            *p = p.max(a.abs());
        }
        self.clock.lap(Stage::Actuate, true);
        self.evaluate_lyapunov();
        self.update_measures(t);
        Ok(true)
    }

    /// The Lyapunov function (52) with the plant's truth, where asked.
    fn evaluate_lyapunov(&mut self) {
        let s = &mut self.state;
        s.signals.lyapunov = None;
        if !(self.lyapunov && s.metrics.updates.is_multiple_of(self.lyapunov_every)) {
            return;
        }
        let m = &self.models;
        let armature = &m.loaded.scenario.plant.armature;
        let (q, theta) = (&s.signals.q, &s.theta_d);
        // H(q)s by one Newton-Euler pass of the true model, plus the armature.
        let mass_times = |v: &[f64]| {
            let mut hv = m.model.mass_matrix_times(q, v, theta).ok()?;
            for (h, (a, x)) in hv.iter_mut().zip(armature.iter().zip(v)) {
                *h += a * x;
            }
            Some(hv)
        };
        let truth = LyapunovTruth {
            mass_times: &mass_times,
            theta_d: theta,
            theta_k: &m.truth.theta_k,
            theta_z: &m.truth.theta_z,
            depths: &s.signals.depths,
        };
        let v = s.controller.lyapunov(&truth);
        if let Some(v) = v {
            let track = &mut s.metrics.lyapunov;
            if let Some(p) = track.last {
                track.max_increase = track.max_increase.max(v - p);
            }
            track.start.get_or_insert(v);
            track.last = Some(v);
        }
        s.signals.lyapunov = v;
        self.clock.lap(Stage::Lyapunov, true);
    }

    /// The summary's running measures at a control update.
    fn update_measures(&mut self, t: f64) {
        let s = &mut self.state;
        let err = s.signals.err_avg;
        let m = &mut s.metrics;
        m.updates += 1;
        if s.step == 0 {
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
        s.faults.observe_error(t, err, CONVERGENCE_PX);
        if err < CONVERGENCE_PX {
            m.convergent_time_s.get_or_insert(t);
            m.below_since.get_or_insert(t);
        } else {
            m.below_since = None;
        }
    }

    /// Actuate: the faults' disturbance torque and payloads on the plant for the step from t,
    /// set before the observers see the step (a payload also changes the truth that the
    /// Lyapunov check and the energy balance use).
    fn prepare_plant_step(&mut self, t: f64) -> Result<bool> {
        let s = &mut self.state;
        match s
            .faults
            .before_plant_step(t, &mut s.plant, &self.models.model)
        {
            Ok(Some(theta)) => {
                s.watchdog.rebase_energy(
                    &self.models.model,
                    &s.theta_d,
                    &theta,
                    &s.signals.q,
                    &s.signals.dq,
                )?;
                s.theta_d = theta;
                Ok(true)
            }
            Ok(None) => Ok(true),
            Err(e) => {
                self.stop_with(format!("fault injection failed: {e:#}"));
                Ok(false)
            }
        }
    }

    /// Record: every observer sees the step.
    fn record(&mut self, event: &StepEvent) -> Result<()> {
        for o in &mut self.observers {
            o.observe(&self.models, &self.state, event)?;
        }
        self.clock.lap(Stage::Record, true);
        Ok(())
    }

    /// Integrate: the plant steps by dt with the held torque (its work counted first).
    fn integrate(&mut self) {
        let s = &mut self.state;
        s.watchdog.add_work(
            &s.signals.dq,
            s.plant.applied_torque(),
            s.plant.disturbance(),
            self.models.rates.dt,
        );
        let r = s.plant.step();
        s.step += 1;
        if let Err(e) = r {
            self.stop_with(format!("plant failure: {e}"));
        }
        self.clock.lap(Stage::Integrate, true);
    }
}
