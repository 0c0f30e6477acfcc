//! The run loop's numerical watchdog (issue 7): stops a run cleanly, with a diagnosis naming the
//! stage and the time, before a non-finite or unphysical state spreads (a NaN in Q̂ would reach
//! an SVD, a blown-up plant would write garbage rows). Thresholds: `[watchdog]` of the scenario
//! ([`vs_scenario::WatchdogSpec`]).
//!
//! | stage | checked | when |
//! |---|---|---|
//! | plant | q, q̇ finite | every physics step |
//! | camera | delivered pixels finite | every frame |
//! | controller | τ finite; s_q, q̇_r, Δy, λ, residual finite | every update; signals at `check_hz` |
//! | estimates | θ̂_d, θ̂_k, θ̂_z finite and ‖θ̂‖ ≤ factor·‖θ̂(0)‖ + 1; ẑ_i finite and in [depth_min, depth_max] ± tolerance | `check_hz` |
//! | energy | E(t) ≤ E(0) + W(t) + margin | `check_hz` |
//!
//! Energy: E = ½ q̇ᵀ(H(q) + armature)q̇ + P(q) of the true robot (the URDF's θ_d, with payloads
//! picked up by a fault) must stay below E(0) + W⁺ + margin, where W⁺ = Σ max(τ·q̇, 0) dt is the
//! energy put in, summed over the physics steps with the held torque (motor plus disturbance)
//! and q̇ sampled at the start of each step, as a continuous-time design accounts for it. Energy
//! taken out is not credited: damping, friction and the limit constraints only remove energy,
//! and the sampled sum overstates what the torques remove (a torque chattering at the step rate
//! looks dissipative to it while it does positive work), so crediting it would trip on bounded
//! chatter. What trips is the arm's energy itself rising past everything that was put in: a
//! sampled velocity feedback faster than the step allows (K > 2·I/dt, the armature-free wrist
//! of NOTES §7), which the sampled sum sees as dissipation while the arm's energy grows
//! geometrically, or a plant that creates energy. The margin is `energy_margin_j` plus
//! `energy_margin_fraction` × W⁺ (not of the energy through the joints: a pumping feedback
//! moves huge sampled energy through a joint and would widen its own margin).

use anyhow::Result;
use nalgebra::DVector;
use serde::Serialize;
use vs_control::Controller;
use vs_robot::RobotModel;
use vs_scenario::WatchdogSpec;

use crate::faults::EnergyLedger;

/// Where the watchdog saw the problem.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum Stage {
    /// The plant's state (q, q̇).
    Plant,
    /// The camera's pixels.
    Camera,
    /// The controller's torque or internal signals.
    Controller,
    /// The controller's parameter and depth estimates.
    Estimates,
    /// The energy balance of the arm.
    Energy,
}

impl Stage {
    /// Lower-case name, as in the summary.
    pub fn name(self) -> &'static str {
        match self {
            Self::Plant => "plant",
            Self::Camera => "camera",
            Self::Controller => "controller",
            Self::Estimates => "estimates",
            Self::Energy => "energy",
        }
    }
}

/// Why the watchdog stopped a run.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct WatchdogTrip {
    /// Stage.
    pub stage: Stage,
    /// Simulated time (s).
    pub t: f64,
    /// What was wrong.
    pub message: String,
}

impl std::fmt::Display for WatchdogTrip {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "watchdog: {} at t = {:.4} s: {}",
            self.stage.name(),
            self.t,
            self.message
        )
    }
}

/// The energy balance's worst point over a run.
#[derive(Clone, Copy, Debug, Default, PartialEq, Serialize)]
pub struct EnergyBalance {
    /// E(0) (J).
    pub initial_j: f64,
    /// Largest E(t) − E(0) − W⁺(t) seen (J) (negative: below everything put in).
    pub max_excess_j: f64,
    /// When (s).
    pub max_excess_t: f64,
    /// W⁺ at the end: ∫ max(τ·q̇, 0) dt (J).
    pub energy_in_j: f64,
    /// ∫ Σ_j |τ_j q̇_j| dt at the end (J).
    pub energy_through_joints_j: f64,
    /// Checks made.
    pub checks: u64,
}

/// Kinetic (with the armature) and potential energy of the robot `model` with parameters θ_d at
/// (q, q̇) (J). Potential: −g·Σ_i (m_i p_i + R_i h_i), h_i = m_i c_i of link i in its frame.
pub fn mechanical_energy(
    model: &RobotModel,
    theta: &DVector<f64>,
    armature: &[f64],
    q: &[f64],
    dq: &[f64],
) -> Result<(f64, f64)> {
    // ½ q̇ᵀ(H + armature)q̇ with H q̇ from one Newton-Euler pass.
    let h_dq = model.mass_matrix_times(q, dq, theta)?;
    let kinetic = 0.5
        * dq.iter()
            .zip(h_dq.iter())
            .zip(armature)
            .map(|((v, hv), a)| v * (hv + a * v))
            .sum::<f64>();
    let poses = model.link_poses(q)?;
    let mut potential = 0.0;
    for (i, pose) in poses.iter().enumerate().skip(1) {
        let k = vs_robot::PARAMS_PER_LINK * (i - 1);
        let m = theta[k];
        let first = nalgebra::Vector3::new(theta[k + 1], theta[k + 2], theta[k + 3]);
        let moment = pose.translation.vector * m + pose.rotation * first;
        potential -= model.gravity.dot(&moment);
    }
    Ok((kinetic, potential))
}

/// What one step sensed and commanded, for [`Watchdog::check_step`].
pub struct StepCheck<'a> {
    /// The plant's q at t.
    pub q: &'a [f64],
    /// The plant's q̇ at t.
    pub dq: &'a [f64],
    /// The plant's true robot model (kinematics for the energy).
    pub model: &'a RobotModel,
    /// The plant's true θ_d now.
    pub theta_d: &'a DVector<f64>,
    /// The energy put in, when the energy is checked.
    pub energy: Option<&'a EnergyLedger>,
    /// The pixels of the frame delivered at this step, if one was.
    pub pixels: Option<&'a [Option<[f64; 2]>]>,
    /// At a control update: the torque the controller returned, and the controller.
    pub command: Option<(&'a [f64], &'a dyn Controller)>,
}

/// The watchdog of one run.
#[derive(Clone, Debug)]
pub struct Watchdog {
    spec: WatchdogSpec,
    period: f64,
    next_signals: f64,
    next_energy: f64,
    depth_range: Option<(f64, f64)>,
    initial_norms: [f64; 3],
    /// The energy balance's worst point, when the energy is checked (the work put in is the
    /// plant's [`EnergyLedger`]).
    energy: Option<EnergyBalance>,
}

fn first_bad(v: &[f64]) -> Option<(usize, f64)> {
    v.iter().copied().enumerate().find(|(_, x)| !x.is_finite())
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}

impl Watchdog {
    /// The watchdog of a run about to start with the thresholds `spec`: the controller's
    /// depth range (if it has one) for the estimates check, the controller itself not yet
    /// updated (its estimates are the initial ones the growth check compares with), and E(0)
    /// where the energy is checked ([`Self::checks_energy`]).
    pub fn new(
        spec: &WatchdogSpec,
        depth_range: Option<(f64, f64)>,
        controller: &dyn Controller,
        initial_energy: Option<f64>,
    ) -> Self {
        let (d, k, z) = controller.estimates();
        let energy = initial_energy.map(|e0| EnergyBalance {
            initial_j: e0,
            max_excess_j: f64::NEG_INFINITY,
            ..EnergyBalance::default()
        });
        Self {
            period: 1.0 / spec.check_hz,
            spec: spec.clone(),
            next_signals: 0.0,
            next_energy: 0.0,
            depth_range,
            initial_norms: [norm(&d), norm(&k), norm(&z)],
            energy,
        }
    }

    /// Whether `spec` asks for the energy balance (then the plant keeps an [`EnergyLedger`]).
    pub fn checks_energy(spec: &WatchdogSpec) -> bool {
        spec.enabled && spec.energy
    }

    /// The one check of a step, after the controller's update and before the plant gets its
    /// command, in the order a failure spreads: the plant's q and q̇ (every step), the energy
    /// balance (at `check_hz`), the pixels delivered this step, then the command (τ finite,
    /// and at `check_hz` the controller's signals and estimates).
    pub fn check_step(&mut self, t: f64, c: &StepCheck<'_>) -> Result<(), WatchdogTrip> {
        self.check_state(t, c.q, c.dq)?;
        self.check_energy(t, c.model, c.theta_d, (c.q, c.dq), c.energy)?;
        if let Some(pixels) = c.pixels {
            self.check_pixels(t, pixels)?;
        }
        if let Some((tau, controller)) = c.command {
            self.check_torque(t, tau)?;
            self.check_controller(t, controller)?;
        }
        Ok(())
    }

    fn trip(stage: Stage, t: f64, message: String) -> Result<(), WatchdogTrip> {
        Err(WatchdogTrip { stage, t, message })
    }

    /// Every physics step: the plant's q and q̇ at t.
    fn check_state(&self, t: f64, q: &[f64], dq: &[f64]) -> Result<(), WatchdogTrip> {
        if !self.spec.enabled {
            return Ok(());
        }
        if let Some((j, v)) = first_bad(q) {
            return Self::trip(Stage::Plant, t, format!("q{} = {v}", j + 1));
        }
        if let Some((j, v)) = first_bad(dq) {
            return Self::trip(Stage::Plant, t, format!("q̇{} = {v} rad/s", j + 1));
        }
        Ok(())
    }

    /// Every delivered frame: its pixels.
    fn check_pixels(&self, t: f64, pixels: &[Option<[f64; 2]>]) -> Result<(), WatchdogTrip> {
        if !self.spec.enabled {
            return Ok(());
        }
        for (i, p) in pixels.iter().enumerate() {
            if let Some(p) = p
                && !(p[0].is_finite() && p[1].is_finite())
            {
                return Self::trip(
                    Stage::Camera,
                    t,
                    format!("pixel of feature {} = ({}, {})", i + 1, p[0], p[1]),
                );
            }
        }
        Ok(())
    }

    /// Every control update: the torque the controller returned.
    fn check_torque(&self, t: f64, tau: &[f64]) -> Result<(), WatchdogTrip> {
        if !self.spec.enabled {
            return Ok(());
        }
        match first_bad(tau) {
            Some((j, v)) => Self::trip(
                Stage::Controller,
                t,
                format!("the controller returned τ{} = {v} N·m", j + 1),
            ),
            None => Ok(()),
        }
    }

    /// After a control update: at `check_hz`, the controller's signals and estimates.
    fn check_controller(
        &mut self,
        t: f64,
        controller: &dyn Controller,
    ) -> Result<(), WatchdogTrip> {
        if !self.spec.enabled || t + 1e-12 < self.next_signals {
            return Ok(());
        }
        self.next_signals = t + self.period;
        let tel = controller.telemetry();
        for (name, v) in [
            ("s_q", &tel.s_q),
            ("q̇_r", &tel.dq_r),
            ("Δy", &tel.image_error),
        ] {
            if let Some((i, x)) = first_bad(v) {
                return Self::trip(Stage::Controller, t, format!("{name}[{}] = {x}", i + 1));
            }
        }
        for (name, x) in [("λ", tel.lambda), ("residual", tel.residual)] {
            if !x.is_finite() {
                return Self::trip(Stage::Controller, t, format!("{name} = {x}"));
            }
        }
        if let Some((i, z)) = first_bad(&tel.depth_estimates) {
            return Self::trip(Stage::Estimates, t, format!("ẑ{} = {z}", i + 1));
        }
        if let Some((lo, hi)) = self.depth_range {
            let tol = self.spec.depth_tolerance_m;
            for (i, &z) in tel.depth_estimates.iter().enumerate() {
                if z < lo - tol || z > hi + tol {
                    return Self::trip(
                        Stage::Estimates,
                        t,
                        format!(
                            "ẑ{} = {z} m is outside [depth_min, depth_max] = [{lo}, {hi}] m by more than {tol} m",
                            i + 1
                        ),
                    );
                }
            }
        }
        let (d, k, z) = controller.estimates();
        for ((name, v), n0) in [("θ̂_d", &d), ("θ̂_k", &k), ("θ̂_z", &z)]
            .into_iter()
            .zip(self.initial_norms)
        {
            if let Some((i, x)) = first_bad(v) {
                return Self::trip(Stage::Estimates, t, format!("{name}[{i}] = {x}"));
            }
            let n = norm(v);
            let bound = self.spec.estimate_growth_factor * n0 + 1.0;
            if n > bound {
                return Self::trip(
                    Stage::Estimates,
                    t,
                    format!(
                        "‖{name}‖ = {n:.4e} exceeds {} × its initial {n0:.4e} (+1)",
                        self.spec.estimate_growth_factor
                    ),
                );
            }
        }
        Ok(())
    }

    /// At `check_hz`: the energy balance at (q, q̇), with all the work up to t.
    fn check_energy(
        &mut self,
        t: f64,
        model: &RobotModel,
        theta: &DVector<f64>,
        (q, dq): (&[f64], &[f64]),
        ledger: Option<&EnergyLedger>,
    ) -> Result<(), WatchdogTrip> {
        let (Some(balance), Some(e)) = (&mut self.energy, ledger) else {
            return Ok(());
        };
        if t + 1e-12 < self.next_energy {
            return Ok(());
        }
        self.next_energy = t + self.period;
        let (kin, pot) = match mechanical_energy(model, theta, &e.armature, q, dq) {
            Ok(v) => v,
            Err(err) => return Self::trip(Stage::Energy, t, format!("cannot evaluate E: {err}")),
        };
        let energy = kin + pot;
        let excess = energy - e.reference - e.work;
        balance.checks += 1;
        balance.energy_through_joints_j = e.through;
        if excess > balance.max_excess_j || !excess.is_finite() {
            balance.max_excess_j = excess;
            balance.max_excess_t = t;
        }
        let margin = self.spec.energy_margin_j + self.spec.energy_margin_fraction * e.work;
        // NaN (an overflowed E) trips too.
        if excess.is_nan() || excess > margin {
            return Self::trip(
                Stage::Energy,
                t,
                format!(
                    "E = {energy:.4e} J (kinetic {kin:.4e} J) exceeds E(0) + W⁺ = {:.4e} J (the energy put in by the torques, q̇ sampled at each step) by {excess:.4e} J, more than the margin {margin:.4e} J: energy grows without input (a sampled-data instability, or the plant creating energy)",
                    e.reference + e.work
                ),
            );
        }
        Ok(())
    }

    /// The energy balance so far (when checked), with the plant's `ledger`.
    pub fn energy_balance(&self, ledger: Option<&EnergyLedger>) -> Option<EnergyBalance> {
        let (b, e) = (self.energy.as_ref()?, ledger?);
        (b.checks > 0).then_some(EnergyBalance {
            energy_in_j: e.work,
            energy_through_joints_j: e.through,
            ..*b
        })
    }
}
