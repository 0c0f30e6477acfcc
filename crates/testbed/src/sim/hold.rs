//! The control rate and the zero-order hold: when the controller updates, what period it is
//! told, and how old its pixels are. Between updates the plant holds the last torque.

use super::state::Signals;

/// The time base of a run.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Rates {
    /// Physics step (s).
    pub dt: f64,
    /// Physics steps per control update (the torque is held in between).
    pub steps_per_control: u64,
    /// The camera observes at every control update instead of at its frame rate.
    pub continuous_camera: bool,
    /// The controller updates when a frame is delivered (and at t = 0), not on the clock.
    pub control_on_frames: bool,
}

impl Rates {
    /// Whether the control clock ticks at `step`.
    pub fn clock_due(&self, step: u64) -> bool {
        step.is_multiple_of(self.steps_per_control)
    }

    /// Whether a camera frame is taken at `step`: on the clock for a continuous camera, else
    /// when the sensor's own frame clock (`sensor_due`) says so.
    pub fn frame_due(&self, step: u64, sensor_due: impl FnOnce() -> bool) -> bool {
        if self.continuous_camera {
            self.clock_due(step)
        } else {
            sensor_due()
        }
    }

    /// Whether the controller updates at `step`: on a delivered frame (and at t = 0) with
    /// `update_on = "frame"`, else on the clock.
    pub fn control_due(&self, step: u64, delivered: bool) -> bool {
        if self.control_on_frames {
            step == 0 || delivered
        } else {
            self.clock_due(step)
        }
    }

    /// The control period (s).
    pub fn period(&self) -> f64 {
        self.dt * self.steps_per_control as f64
    }

    /// The physics step at time `t` (s), rounded.
    pub fn step_at(&self, t: f64) -> u64 {
        (t / self.dt).round().max(0.0) as u64
    }

    /// An update at t: the controller's `dt` (on the clock, the period; on frames, the time
    /// since the last update, the period at t = 0), the pixels' age and whether they are new,
    /// into `signals`.
    pub fn hold(&self, t: f64, signals: &mut Signals) {
        signals.control_dt = match (self.control_on_frames, signals.last_update_t) {
            (true, Some(t0)) => t - t0,
            _ => self.period(),
        };
        signals.last_update_t = Some(t);
        signals.control_pixel_age = t - signals.pixel_time;
        signals.control_new_frame = signals.new_frame;
    }
}
