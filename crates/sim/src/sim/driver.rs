//! The arm's driver and base between the controller and the joints (`[controller.driver]`,
//! [`vs_scenario::DriverSpec`]; kinova-ros, the MICO in torque mode): the base's gravity
//! compensation with the controller's prior gravity model, added at every physics step, and the
//! driver's command timeout. Off (the default), the plant gets the controller's command as it
//! is and holds it between commands.

use vs_scenario::{BaseGravity, DriverSpec};

use crate::controllers::ControllerPrior;

/// Slack (s) on the timeout's comparison of step times.
const TIME_SLACK: f64 = 1e-9;

/// What the driver remembers: the last command and when it came.
#[derive(Clone, Debug, Default)]
pub struct DriverState {
    /// The last controller command (N·m).
    pub last_command: Vec<f64>,
    /// When it came (s); `None` before the first.
    pub last_command_t: Option<f64>,
    /// Physics steps at which the command was dropped for the timeout.
    pub timed_out_steps: u64,
}

impl DriverState {
    /// The torque the joints get at `t` with the encoders at `q`: `None` with the driver off
    /// and no new command (the plant holds the last); with the driver on, the last command (zero
    /// once `command_timeout` has passed without one) plus, with the base's compensation,
    /// g(q) of the prior ([`ControllerPrior::gravity`]: θ̂_d(0), never the plant's θ_d).
    pub fn torque(
        &mut self,
        spec: &DriverSpec,
        prior: &ControllerPrior,
        (t, q): (f64, &[f64]),
        command: Option<&[f64]>,
    ) -> Result<Option<Vec<f64>>, String> {
        if spec.is_off() {
            return Ok(command.map(<[f64]>::to_vec));
        }
        if let Some(c) = command {
            self.last_command.clear();
            self.last_command.extend_from_slice(c);
            self.last_command_t = Some(t);
        }
        let timed_out = spec.command_timeout.is_some_and(|limit| {
            self.last_command_t
                .is_none_or(|t0| t - t0 >= limit - TIME_SLACK)
        });
        let mut tau = if timed_out || self.last_command.len() != q.len() {
            vec![0.0; q.len()]
        } else {
            self.last_command.clone()
        };
        if timed_out {
            self.timed_out_steps += 1;
        }
        if spec.gravity_compensation == BaseGravity::Prior {
            let g = prior
                .gravity(q)
                .map_err(|e| format!("base gravity compensation: {e:#}"))?;
            for (a, b) in tau.iter_mut().zip(g.iter()) {
                *a += b;
            }
        }
        Ok(Some(tau))
    }
}
