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
    /// The split loop (`update_on = "split"`): the image stage when a frame is delivered (and
    /// at t = 0), the joint stage at every physics step.
    pub split_loop: bool,
}

impl Rates {
    /// Whether the controller updates at `step` (on a delivered frame, and at t = 0, with
    /// `update_on = "frame"`; else on the clock) and, when it does, the hold of that update
    /// at t into `signals`: the controller's `dt` (on the clock, the period; on frames, the
    /// time since the last update, the period at t = 0), the pixels' age and whether they are
    /// new.
    ///
    /// The split loop commands at every step (its joint stage, told the physics step as its
    /// `dt`); its image stage is due on a delivered frame and at t = 0
    /// ([`Signals::image_due`]), told the time since the last image stage.
    pub fn control_tick(&self, step: u64, delivered: bool, t: f64, signals: &mut Signals) -> bool {
        if self.split_loop {
            signals.image_due = step == 0 || delivered;
            if signals.image_due {
                signals.image_dt = signals.last_update_t.map_or(self.period(), |t0| t - t0);
                signals.last_update_t = Some(t);
                signals.control_pixel_age = t - signals.pixel_time;
                signals.control_new_frame = signals.new_frame;
            }
            signals.control_dt = self.dt;
            return true;
        }
        let due = if self.control_on_frames {
            step == 0 || delivered
        } else {
            step.is_multiple_of(self.steps_per_control)
        };
        if due {
            signals.control_dt = match (self.control_on_frames, signals.last_update_t) {
                (true, Some(t0)) => t - t0,
                _ => self.period(),
            };
            signals.last_update_t = Some(t);
            signals.control_pixel_age = t - signals.pixel_time;
            signals.control_new_frame = signals.new_frame;
        }
        due
    }

    /// The control period (s).
    pub fn period(&self) -> f64 {
        self.dt * self.steps_per_control as f64
    }

    /// The physics step at time `t` (s), rounded.
    pub fn step_at(&self, t: f64) -> u64 {
        (t / self.dt).round().max(0.0) as u64
    }
}
