//! The plant with its faults: the rapier multibody as the loop drives it, with the scenario's
//! payloads, torque disturbances and encoder biases acting on it, and the energy put into it.
//! A faulted plant is still a plant: it derefs to [`Plant`] for everything read from it.

use anyhow::Result;
use nalgebra::{DVector, Point3};
use vs_plant::{ClampReport, Plant, PlantError};
use vs_robot::RobotModel;
use vs_scenario::FaultSpec;

use crate::watchdog::mechanical_energy;

/// The energy put into the arm (the watchdog's energy balance): W⁺ = Σ max(τ·q̇, 0) dt over
/// the physics steps with the held torque (motor plus disturbance) and q̇ at each step's start.
#[derive(Clone, Debug)]
pub struct EnergyLedger {
    /// Reflected rotor inertia per joint (kg·m²), part of the kinetic energy.
    pub armature: Vec<f64>,
    /// E(0), moved by the jump of E when a payload is picked up (J).
    pub reference: f64,
    /// W⁺ so far (J).
    pub work: f64,
    /// ∫ Σ_j |τ_j q̇_j| dt so far (J).
    pub through: f64,
}

impl EnergyLedger {
    /// The ledger of an arm whose energy at the start is `initial` (J).
    pub fn new(armature: Vec<f64>, initial: f64) -> Self {
        Self {
            armature,
            reference: initial,
            work: 0.0,
            through: 0.0,
        }
    }

    fn add_work(&mut self, dq: &[f64], motor: &[f64], disturbance: &[f64], dt: f64) {
        let mut power = 0.0;
        for ((v, m), d) in dq.iter().zip(motor).zip(disturbance) {
            let p = (m + d) * v;
            power += p;
            self.through += p.abs() * dt;
        }
        self.work += power.max(0.0) * dt;
    }

    /// θ_d changed at (q, q̇): the jump of E from the new mass is not work, so the reference
    /// moves with it.
    fn rebase(
        &mut self,
        model: &RobotModel,
        old: &DVector<f64>,
        new: &DVector<f64>,
        q: &[f64],
        dq: &[f64],
    ) -> Result<()> {
        let (k0, p0) = mechanical_energy(model, old, &self.armature, q, dq)?;
        let (k1, p1) = mechanical_energy(model, new, &self.armature, q, dq)?;
        self.reference += (k1 + p1) - (k0 + p0);
        Ok(())
    }
}

/// The plant with the scenario's plant-side faults (`payload`, `torque_disturbance`,
/// `encoder_bias`) and its energy ledger.
#[derive(Clone)]
pub struct FaultedPlant {
    plant: Plant,
    specs: Vec<FaultSpec>,
    /// Per fault: a payload already fixed to the plant (done once).
    fixed: Vec<bool>,
    /// Disturbance torque of the current step, per joint.
    disturbance: Vec<f64>,
    /// Whether a disturbance was set on the plant last step (to clear it once).
    disturbing: bool,
    /// The true robot with the payloads picked up so far (`None` before the first).
    loaded_model: Option<RobotModel>,
    /// The plant's true θ_d (a payload changes it).
    theta_d: DVector<f64>,
    energy: Option<EnergyLedger>,
}

impl std::ops::Deref for FaultedPlant {
    type Target = Plant;
    fn deref(&self) -> &Plant {
        &self.plant
    }
}

impl FaultedPlant {
    /// `plant` (true parameters `theta_d`) with the (checked) faults; `energy`: the ledger,
    /// when the watchdog checks the energy balance.
    pub fn new(
        plant: Plant,
        specs: &[FaultSpec],
        theta_d: DVector<f64>,
        energy: Option<EnergyLedger>,
    ) -> Self {
        let dof = plant.dof();
        Self {
            plant,
            specs: specs.to_vec(),
            fixed: vec![false; specs.len()],
            disturbance: vec![0.0; dof],
            disturbing: false,
            loaded_model: None,
            theta_d,
            energy,
        }
    }

    /// The torque the joints hold (N·m): the last command the plant got, after clamping.
    pub fn applied_torque(&self) -> &[f64] {
        self.plant.applied_torque()
    }

    /// The plant's true θ_d now (with the payloads picked up).
    pub fn theta_d(&self) -> &DVector<f64> {
        &self.theta_d
    }

    /// The energy ledger, when kept.
    pub fn energy(&self) -> Option<&EnergyLedger> {
        self.energy.as_ref()
    }

    /// Per fault: whether it is a payload the plant picked up.
    pub fn payloads_fixed(&self) -> &[bool] {
        &self.fixed
    }

    /// The encoders at t: the plant's true q and q̇, and the joint positions they report to
    /// the controller (`reported_q`: the true q plus any encoder bias).
    pub fn sense(&self, t: f64, q: &mut Vec<f64>, dq: &mut Vec<f64>, reported_q: &mut Vec<f64>) {
        self.plant.read_encoders(q, dq);
        reported_q.clone_from(q);
        for f in &self.specs {
            if let FaultSpec::EncoderBias {
                joint, bias_rad, ..
            } = *f
                && f.active(t)
            {
                reported_q[joint - 1] += bias_rad;
            }
        }
    }

    /// Actuation for the step from t at (q, q̇): the controller's new torque `tau` if there is
    /// one (clamped to the effort limits, then held), and the plant faults' disturbance and
    /// payloads due. The error is the reason the run stops.
    pub fn actuate(
        &mut self,
        t: f64,
        tau: Option<&[f64]>,
        model: &RobotModel,
        (q, dq): (&[f64], &[f64]),
    ) -> Result<Option<ClampReport>, String> {
        let report = match tau {
            Some(tau) => Some(
                self.plant
                    .apply_torque(tau)
                    .map_err(|e| format!("plant refused the torque: {e}"))?,
            ),
            None => None,
        };
        self.before_step(t, model, q, dq)
            .map_err(|e| format!("fault injection failed: {e:#}"))?;
        Ok(report)
    }

    /// Before the plant steps from t at (q, q̇): the disturbance torque of the step, and the
    /// payloads due fixed to the tool (the truth θ_d and the energy reference follow).
    fn before_step(&mut self, t: f64, model: &RobotModel, q: &[f64], dq: &[f64]) -> Result<()> {
        if self.specs.is_empty() {
            return Ok(());
        }
        self.disturbance.iter_mut().for_each(|d| *d = 0.0);
        let mut any = false;
        let mut theta = None;
        for (f, fixed) in self.specs.iter().zip(&mut self.fixed) {
            match *f {
                FaultSpec::TorqueDisturbance {
                    joint, torque_nm, ..
                } if f.active(t) => {
                    self.disturbance[joint - 1] += torque_nm;
                    any = true;
                }
                FaultSpec::Payload {
                    start,
                    mass_kg,
                    offset_m,
                } if t >= start && !*fixed => {
                    let com = Point3::from(offset_m);
                    self.plant.add_payload(mass_kg, com)?;
                    let base = self.loaded_model.as_ref().unwrap_or(model);
                    let loaded = base.with_tool_payload(mass_kg, com, nalgebra::Matrix3::zeros());
                    theta = Some(loaded.inertial_parameters());
                    self.loaded_model = Some(loaded);
                    *fixed = true;
                }
                _ => {}
            }
        }
        if any || self.disturbing {
            self.plant.set_disturbance(&self.disturbance)?;
            self.disturbing = any;
        }
        if let Some(theta) = theta {
            if let Some(e) = &mut self.energy {
                e.rebase(model, &self.theta_d, &theta, q, dq)?;
            }
            self.theta_d = theta;
        }
        Ok(())
    }

    /// The plant steps by `dt` with the held torque; its work (q̇ at the step's start, `dq`)
    /// goes to the ledger first.
    pub fn integrate(&mut self, dq: &[f64], dt: f64) -> Result<(), PlantError> {
        if let Some(e) = &mut self.energy {
            e.add_work(
                dq,
                self.plant.applied_torque(),
                self.plant.disturbance(),
                dt,
            );
        }
        self.plant.step()
    }
}
