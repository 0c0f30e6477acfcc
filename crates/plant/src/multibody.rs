//! The rapier multibody, its configuration and its sensors (encoders).

use nalgebra::{Isometry3, Point3, Quaternion, Translation3, UnitQuaternion, Vector3};
use rapier3d_f64::math::{Pose, Rotation, Vector};
use rapier3d_f64::prelude::SoftBodySet;
use rapier3d_f64::prelude::{
    BroadPhaseBvh, CCDSolver, ColliderSet, GenericJointBuilder, ImpulseJointSet,
    IntegrationParameters, IslandManager, JointAxesMask, JointAxis, MassProperties,
    MultibodyJointHandle, MultibodyJointSet, NarrowPhase, PhysicsPipeline, RigidBodyBuilder,
    RigidBodyHandle, RigidBodySet,
};
use vs_robot::{JointKind, JointModel, LinkInertial, RobotModel};

use crate::PlantError;
use crate::limits::{JointLimitState, LimitMonitor, LimitReport};

/// How far outside its position limits (rad) [`Plant::set_state`] may put a joint when the limits
/// are enforced: rapier's limit constraint removes an excursion within one step, so a joint set
/// further out would be flung back at excursion / dt.
pub const SET_STATE_LIMIT_MARGIN: f64 = 1e-2;

/// Physical parameters of the simulation that the URDF does not hold.
#[derive(Clone, Debug, PartialEq)]
pub struct PlantConfig {
    /// Physics time step (s).
    pub dt: f64,
    /// rapier substeps per step (`num_solver_iterations`): each is one symplectic-Euler step of
    /// dt / substeps with a linearly implicit Coriolis term (NOTES §7).
    pub substeps: usize,
    /// Viscous joint damping per joint (N·m·s/rad); `None` takes the URDF's `dynamics/damping`.
    pub damping: Option<Vec<f64>>,
    /// Dry joint friction per joint (N·m); `None` takes the URDF's `dynamics/friction`.
    pub friction: Option<Vec<f64>>,
    /// Armature (reflected rotor inertia) per joint (kg·m²), added to the mass matrix diagonal.
    pub armature: Vec<f64>,
    /// Whether torques above the URDF effort limits are clamped.
    pub clamp_to_effort_limits: bool,
    /// Whether rapier enforces the URDF position limits of the revolute joints (a unilateral
    /// velocity constraint on each limited joint coordinate; continuous joints have none). The
    /// limits and the URDF velocity limits are monitored either way ([`Plant::limit_report`]).
    pub enforce_position_limits: bool,
}

impl PlantConfig {
    /// The substeps a plant accepts (the one place this limit lives; scenarios are checked
    /// against it when their plant is built).
    pub const SUBSTEPS: std::ops::RangeInclusive<usize> = 1..=64;

    /// Ideal plant: no damping, friction or armature, 1 ms step, 4 substeps (rapier's default).
    pub fn ideal(dof: usize) -> Self {
        Self {
            dt: 1e-3,
            substeps: 4,
            damping: Some(vec![0.0; dof]),
            friction: Some(vec![0.0; dof]),
            armature: vec![0.0; dof],
            clamp_to_effort_limits: true,
            enforce_position_limits: true,
        }
    }
}

/// What [`Plant::apply_torque`] did to the requested torque.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ClampReport {
    /// Torque actually applied (N·m), after clamping.
    pub applied: Vec<f64>,
    /// Joints whose request exceeded the effort limit.
    pub clamped_joints: Vec<usize>,
}

impl ClampReport {
    /// Whether any joint was clamped.
    pub fn any(&self) -> bool {
        !self.clamped_joints.is_empty()
    }
}

/// The torque-driven multibody.
pub struct Plant {
    pipeline: PhysicsPipeline,
    params: IntegrationParameters,
    islands: IslandManager,
    broad_phase: BroadPhaseBvh,
    narrow_phase: NarrowPhase,
    bodies: RigidBodySet,
    colliders: ColliderSet,
    impulse_joints: ImpulseJointSet,
    multibody_joints: MultibodyJointSet,
    soft_bodies: SoftBodySet,
    ccd: CCDSolver,
    gravity: Vector,
    /// Rigid bodies, base first (same order as the model's links).
    link_bodies: Vec<RigidBodyHandle>,
    joint_handles: Vec<MultibodyJointHandle>,
    /// Joint axis in the child link's frame.
    axes: Vec<Vector>,
    effort_limits: Vec<f64>,
    clamp: bool,
    torque: Vec<f64>,
    time: f64,
    steps: u64,
    clamp_events: u64,
    clamped_now: usize,
    enforce_position_limits: bool,
    limits: LimitMonitor,
    /// External joint torque (N·m) added to the held torque at every step, not clamped
    /// ([`Plant::set_disturbance`]).
    disturbance: Vec<f64>,
    /// Pose of the tool frame in the last link's frame (where payloads are placed).
    last_link_from_tool: Isometry3<f64>,
    /// Payload mass added to the last link so far (kg).
    payload_mass: f64,
    /// The last link's mass properties as set on its body (URDF inertial plus payloads).
    last_mprops: MassProperties,
}

/// A copy of the plant's whole state (bodies, joints, warm-start impulses, counters); the
/// pipeline holds only per-step workspace, so the copy gets a fresh one. Stepping a copy gives
/// the same trajectory as stepping the original, bit for bit (`tests/simulation_fork.rs`).
impl Clone for Plant {
    fn clone(&self) -> Self {
        Self {
            pipeline: PhysicsPipeline::new(),
            params: self.params,
            islands: self.islands.clone(),
            broad_phase: self.broad_phase.clone(),
            narrow_phase: self.narrow_phase.clone(),
            bodies: self.bodies.clone(),
            colliders: self.colliders.clone(),
            impulse_joints: self.impulse_joints.clone(),
            multibody_joints: self.multibody_joints.clone(),
            soft_bodies: self.soft_bodies.clone(),
            ccd: self.ccd.clone(),
            gravity: self.gravity,
            link_bodies: self.link_bodies.clone(),
            joint_handles: self.joint_handles.clone(),
            axes: self.axes.clone(),
            effort_limits: self.effort_limits.clone(),
            clamp: self.clamp,
            torque: self.torque.clone(),
            time: self.time,
            steps: self.steps,
            clamp_events: self.clamp_events,
            clamped_now: self.clamped_now,
            enforce_position_limits: self.enforce_position_limits,
            limits: self.limits.clone(),
            disturbance: self.disturbance.clone(),
            last_link_from_tool: self.last_link_from_tool,
            payload_mass: self.payload_mass,
            last_mprops: self.last_mprops,
        }
    }
}

pub(crate) fn to_pose(t: &Isometry3<f64>) -> Pose {
    let q = t.rotation.quaternion();
    Pose::from_parts(
        Vector::new(t.translation.x, t.translation.y, t.translation.z),
        Rotation::from_xyzw(q.i, q.j, q.k, q.w),
    )
}

pub(crate) fn to_isometry(p: &Pose) -> Isometry3<f64> {
    let r = p.rotation;
    Isometry3::from_parts(
        Translation3::new(p.translation.x, p.translation.y, p.translation.z),
        UnitQuaternion::new_normalize(Quaternion::new(r.w, r.x, r.y, r.z)),
    )
}

fn per_joint(what: &'static str, v: &[f64], dof: usize) -> Result<(), PlantError> {
    if v.len() != dof {
        return Err(PlantError::DofMismatch {
            what,
            expected: dof,
            got: v.len(),
        });
    }
    match v.iter().enumerate().find(|(_, x)| !x.is_finite()) {
        Some((index, &value)) => Err(PlantError::NotFinite { what, index, value }),
        None => Ok(()),
    }
}

fn non_negative(field: &'static str, v: &[f64]) -> Result<(), PlantError> {
    match v.iter().find(|x| **x < 0.0) {
        Some(x) => Err(PlantError::BadConfig {
            field,
            reason: format!("must be non-negative, got {x}"),
        }),
        None => Ok(()),
    }
}

impl std::fmt::Debug for Plant {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Plant")
            .field("dof", &self.dof())
            .field("dt", &self.params.dt)
            .field("substeps", &self.params.num_solver_iterations)
            .field("time", &self.time)
            .finish_non_exhaustive()
    }
}

/// Checks `dt`, `substeps` and the per-joint terms of `config`; returns the damping and
/// friction per joint (the config's, or else the URDF's).
fn checked_joint_terms(
    model: &RobotModel,
    config: &PlantConfig,
) -> Result<(Vec<f64>, Vec<f64>), PlantError> {
    let dof = model.dof();
    if !(config.dt.is_finite() && config.dt > 0.0) {
        return Err(PlantError::BadConfig {
            field: "dt",
            reason: format!("must be a positive number of seconds, got {}", config.dt),
        });
    }
    if !PlantConfig::SUBSTEPS.contains(&config.substeps) {
        return Err(PlantError::BadConfig {
            field: "substeps",
            reason: format!(
                "must be in {}..={}, got {}",
                PlantConfig::SUBSTEPS.start(),
                PlantConfig::SUBSTEPS.end(),
                config.substeps
            ),
        });
    }
    let damping = config
        .damping
        .clone()
        .unwrap_or_else(|| model.joints.iter().map(|j| j.damping).collect());
    let friction = config
        .friction
        .clone()
        .unwrap_or_else(|| model.joints.iter().map(|j| j.friction).collect());
    per_joint("damping", &damping, dof)?;
    per_joint("friction", &friction, dof)?;
    per_joint("armature", &config.armature, dof)?;
    non_negative("damping", &damping)?;
    non_negative("friction", &friction)?;
    non_negative("armature", &config.armature)?;
    Ok((damping, friction))
}

/// The rapier mass properties of a link's URDF inertial (centre of mass, mass, inertia about
/// the centre of mass, in the link frame).
fn link_mass_properties(inertial: &LinkInertial) -> MassProperties {
    let c = inertial.com;
    let m = inertial.inertia_com;
    let inertia = rapier3d_f64::math::Matrix::from_cols_array(&[
        m[(0, 0)],
        m[(1, 0)],
        m[(2, 0)],
        m[(0, 1)],
        m[(1, 1)],
        m[(2, 1)],
        m[(0, 2)],
        m[(1, 2)],
        m[(2, 2)],
    ]);
    MassProperties::with_inertia_matrix(Vector::new(c.x, c.y, c.z), inertial.mass, inertia)
}

/// The rapier joint of a model joint, free about its axis only (limited to the URDF's range
/// when `enforce_position_limits` and the joint is revolute), and the axis.
fn revolute_joint(
    joint: &JointModel,
    enforce_position_limits: bool,
) -> (GenericJointBuilder, Vector3<f64>) {
    let a = joint.axis.into_inner();
    // rapier's revolute coordinate turns about the joint frame's x axis: map x onto the
    // URDF axis in both body frames, so body_to_parent = origin · rot(axis, q).
    let x_to_axis = UnitQuaternion::rotation_between(&Vector3::x(), &a).unwrap_or_else(|| {
        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::PI)
    });
    let frame1 =
        joint.parent_from_joint * Isometry3::from_parts(Translation3::identity(), x_to_axis);
    let frame2 = Isometry3::from_parts(Translation3::identity(), x_to_axis);
    let locked = JointAxesMask::LIN_AXES | JointAxesMask::ANG_Y | JointAxesMask::ANG_Z;
    let mut builder = GenericJointBuilder::new(locked)
        .local_frame1(to_pose(&frame1))
        .local_frame2(to_pose(&frame2));
    if let (true, JointKind::Revolute { lower, upper }) = (enforce_position_limits, joint.kind) {
        // The joint coordinate is the angle about the frame's x axis, which is q itself
        // (not wrapped: `coords()[3]` accumulates), so the URDF limits apply unchanged.
        builder = builder.limits(JointAxis::AngX, [lower, upper]);
    }
    (builder, a)
}

impl Plant {
    /// Builds the multibody from `model`: a fixed base, one dynamic body per moving link with the
    /// URDF inertial, one revolute multibody joint per model joint, limited to the URDF's
    /// position limits when `config.enforce_position_limits` (continuous joints stay unlimited).
    pub fn new(model: &RobotModel, config: &PlantConfig) -> Result<Self, PlantError> {
        let dof = model.dof();
        let (damping, friction) = checked_joint_terms(model, config)?;

        let mut bodies = RigidBodySet::new();
        let mut multibody_joints = MultibodyJointSet::new();
        let poses = model
            .link_poses(&vec![0.0; dof])
            .expect("zero configuration has the model's length");
        let mut link_bodies = Vec::with_capacity(dof + 1);
        let mut last_mprops = MassProperties::default();
        link_bodies.push(bodies.insert(RigidBodyBuilder::fixed().pose(to_pose(&poses[0]))));
        for (i, link) in model.links.iter().enumerate().skip(1) {
            let mprops = link_mass_properties(&link.inertial);
            last_mprops = mprops;
            let body = RigidBodyBuilder::dynamic()
                .pose(to_pose(&poses[i]))
                .additional_mass_properties(mprops)
                .can_sleep(false)
                .linear_damping(0.0)
                .angular_damping(0.0);
            link_bodies.push(bodies.insert(body));
        }

        let mut joint_handles = Vec::with_capacity(dof);
        let mut axes = Vec::with_capacity(dof);
        for (i, joint) in model.joints.iter().enumerate() {
            let (builder, a) = revolute_joint(joint, config.enforce_position_limits);
            let data = builder.build();
            let handle = multibody_joints
                .insert(link_bodies[i], link_bodies[i + 1], data, true)
                .ok_or_else(|| PlantError::BadConfig {
                    field: "joints",
                    reason: format!("rapier refused joint `{}` (would close a loop)", joint.name),
                })?;
            joint_handles.push(handle);
            axes.push(Vector::new(a.x, a.y, a.z));
        }

        let params = IntegrationParameters {
            dt: config.dt,
            num_solver_iterations: config.substeps,
            ..IntegrationParameters::default()
        };

        let mut plant = Self {
            pipeline: PhysicsPipeline::new(),
            params,
            islands: IslandManager::new(),
            broad_phase: BroadPhaseBvh::new(),
            narrow_phase: NarrowPhase::new(),
            bodies,
            colliders: ColliderSet::new(),
            impulse_joints: ImpulseJointSet::new(),
            multibody_joints,
            soft_bodies: SoftBodySet::new(),
            ccd: CCDSolver::new(),
            gravity: Vector::new(model.gravity.x, model.gravity.y, model.gravity.z),
            link_bodies,
            joint_handles,
            axes,
            effort_limits: model.effort_limits(),
            clamp: config.clamp_to_effort_limits,
            torque: vec![0.0; dof],
            time: 0.0,
            steps: 0,
            clamp_events: 0,
            clamped_now: 0,
            enforce_position_limits: config.enforce_position_limits,
            limits: LimitMonitor::new(model, config.enforce_position_limits),
            disturbance: vec![0.0; dof],
            last_link_from_tool: model.last_link_from_tool,
            payload_mass: 0.0,
            last_mprops,
        };
        {
            let (mb, ids) = plant.multibody_and_dofs();
            for (j, id) in ids.into_iter().enumerate() {
                mb.damping_mut()[id] = damping[j];
                mb.frictions_mut()[id] = friction[j];
                mb.armature_mut()[id] = config.armature[j];
            }
        }
        Ok(plant)
    }

    /// Number of joints.
    pub fn dof(&self) -> usize {
        self.joint_handles.len()
    }

    /// Simulated time (s).
    pub fn time(&self) -> f64 {
        self.time
    }

    /// Physics steps taken.
    pub fn steps(&self) -> u64 {
        self.steps
    }

    /// Physics time step (s).
    pub fn dt(&self) -> f64 {
        self.params.dt
    }

    /// Joint-steps on which a torque was clamped, since the start.
    pub fn clamp_events(&self) -> u64 {
        self.clamp_events
    }

    /// Whether rapier enforces the URDF position limits ([`PlantConfig::enforce_position_limits`]).
    pub fn position_limits_enforced(&self) -> bool {
        self.enforce_position_limits
    }

    /// Per joint, whether it is at a position limit or over its velocity limit after the last
    /// step (or `set_state`). A borrow of state kept up to date by [`Self::step`]: no allocation.
    pub fn limit_state(&self) -> &[JointLimitState] {
        self.limits.state()
    }

    /// Per joint, the steps spent at a position limit and over the velocity limit since the plant
    /// was built, when each first happened, the largest excursion and the peak speed.
    pub fn limit_report(&self) -> &LimitReport {
        self.limits.report()
    }

    /// Joint `j`'s position (rad) and velocity (rad/s), read without allocating.
    fn joint_state(&self, j: usize) -> (f64, f64) {
        let (mb, link) = self
            .multibody_joints
            .get(self.joint_handles[j])
            .expect("joint handles are kept valid");
        let link = mb.link(link).expect("link id from the handle");
        (
            link.joint.coords()[3],
            mb.generalized_velocity()[link.assembly_id()],
        )
    }

    /// Per joint, its index in the multibody's generalised coordinates. Looked up on every call:
    /// rapier renumbers the coordinates after construction (the fixed root's six coordinates go
    /// away at the first forward kinematics), so a cached list goes stale.
    fn dof_ids(&self) -> Vec<usize> {
        self.joint_handles
            .iter()
            .map(|h| {
                let (mb, link) = self
                    .multibody_joints
                    .get(*h)
                    .expect("joint handles are kept valid");
                mb.link(link)
                    .expect("link id from the handle")
                    .assembly_id()
            })
            .collect()
    }

    /// The multibody and, per joint, its generalised-coordinate index.
    fn multibody_and_dofs(&mut self) -> (&mut rapier3d_f64::prelude::Multibody, Vec<usize>) {
        let ids = self.dof_ids();
        let (mb, _) = self
            .multibody_joints
            .get_mut(self.joint_handles[0])
            .expect("joint handles are kept valid");
        (mb, ids)
    }

    fn multibody(&self) -> (&rapier3d_f64::prelude::Multibody, Vec<usize>) {
        let (mb, _) = self
            .multibody_joints
            .get(self.joint_handles[self.joint_handles.len() - 1])
            .expect("joint handles are kept valid");
        (mb, self.dof_ids())
    }

    /// Joint positions from the encoders (rad).
    pub fn q(&self) -> Vec<f64> {
        (0..self.dof()).map(|j| self.joint_state(j).0).collect()
    }

    /// Joint velocities from the encoders (rad/s).
    pub fn dq(&self) -> Vec<f64> {
        (0..self.dof()).map(|j| self.joint_state(j).1).collect()
    }

    /// [`Self::q`] and [`Self::dq`] into existing buffers (no allocation in the loop).
    pub fn read_encoders(&self, q: &mut Vec<f64>, dq: &mut Vec<f64>) {
        q.clear();
        dq.clear();
        for j in 0..self.dof() {
            let (a, b) = self.joint_state(j);
            q.push(a);
            dq.push(b);
        }
    }

    /// Joint accelerations of the last step (rad/s²), as rapier computed them.
    pub fn ddq(&self) -> Vec<f64> {
        let (mb, ids) = self.multibody();
        let a = mb.generalized_acceleration();
        ids.iter().map(|&i| a[i]).collect()
    }

    /// Sets the joint state (and recomputes the link poses).
    pub fn set_state(&mut self, q: &[f64], dq: &[f64]) -> Result<(), PlantError> {
        per_joint("q", q, self.dof())?;
        per_joint("dq", dq, self.dof())?;
        if self.enforce_position_limits {
            for (j, &qj) in q.iter().enumerate() {
                if let Some([lower, upper]) = self.limits.position_limits(j)
                    && !(lower - SET_STATE_LIMIT_MARGIN..=upper + SET_STATE_LIMIT_MARGIN)
                        .contains(&qj)
                {
                    return Err(PlantError::OutsidePositionLimits {
                        joint: j,
                        q: qj,
                        lower,
                        upper,
                    });
                }
            }
        }
        let current = self.q();
        let (mb, ids) = self.multibody_and_dofs();
        let mut disp = vec![0.0; mb.ndofs()];
        for (j, &id) in ids.iter().enumerate() {
            disp[id] = q[j] - current[j];
        }
        mb.apply_displacements(&disp);
        let mut v = mb.generalized_velocity_mut();
        for (j, &id) in ids.iter().enumerate() {
            v[id] = dq[j];
        }
        let (mb, _) = self
            .multibody_joints
            .get_mut(self.joint_handles[0])
            .expect("joint handles are kept valid");
        mb.forward_kinematics(&self.bodies, true);
        mb.update_rigid_bodies(&mut self.bodies, false);
        for j in 0..self.dof() {
            let (qj, dqj) = self.joint_state(j);
            self.limits.refresh(j, qj, dqj);
        }
        Ok(())
    }

    /// Sets the joint torque held over the following steps, clamped to the effort limits when the
    /// plant is so configured. Non-finite torques are refused: NaN never reaches the multibody.
    pub fn apply_torque(&mut self, tau: &[f64]) -> Result<ClampReport, PlantError> {
        per_joint("tau", tau, self.dof())?;
        let mut report = ClampReport {
            applied: Vec::with_capacity(tau.len()),
            clamped_joints: Vec::new(),
        };
        for (j, (&t, &limit)) in tau.iter().zip(&self.effort_limits).enumerate() {
            let applied = if self.clamp && t.abs() > limit {
                report.clamped_joints.push(j);
                limit.copysign(t)
            } else {
                t
            };
            report.applied.push(applied);
        }
        self.torque.copy_from_slice(&report.applied);
        self.clamped_now = report.clamped_joints.len();
        Ok(report)
    }

    /// The torque currently held (N·m), after clamping. It does not include the
    /// [disturbance](Self::disturbance).
    pub fn applied_torque(&self) -> &[f64] {
        &self.torque
    }

    /// Sets an external joint torque (N·m) that every following step adds to the held torque: a
    /// disturbance the controller does not command (a push, a cable snag). It is not clamped to
    /// the effort limits (it does not come from the motors) and stays until set again; zero at
    /// the start.
    pub fn set_disturbance(&mut self, tau: &[f64]) -> Result<(), PlantError> {
        per_joint("disturbance", tau, self.dof())?;
        self.disturbance.copy_from_slice(tau);
        Ok(())
    }

    /// The external joint torque currently added at every step (N·m).
    pub fn disturbance(&self) -> &[f64] {
        &self.disturbance
    }

    /// Fixes a point mass `mass` (kg) at `com_in_tool` (m, tool frame) to the last link: its
    /// mass, centre of mass and inertia (the point mass's parallel-axis term) change from the next
    /// step on, as when the end-effector picks up a load. The joint velocities are kept. The same
    /// change to a [`RobotModel`] is [`RobotModel::with_tool_payload`] with a zero inertia.
    pub fn add_payload(&mut self, mass: f64, com_in_tool: Point3<f64>) -> Result<(), PlantError> {
        if !(mass.is_finite() && mass > 0.0) {
            return Err(PlantError::BadConfig {
                field: "payload mass",
                reason: format!("must be a positive number of kg, got {mass}"),
            });
        }
        if !com_in_tool.coords.iter().all(|x| x.is_finite()) {
            return Err(PlantError::BadConfig {
                field: "payload offset",
                reason: format!("must be finite, got {com_in_tool:?}"),
            });
        }
        let c = self.last_link_from_tool.transform_point(&com_in_tool);
        let point = MassProperties::new(Vector::new(c.x, c.y, c.z), mass, Vector::ZERO);
        self.last_mprops += point;
        let last = self.link_bodies[self.link_bodies.len() - 1];
        self.bodies[last].set_additional_mass_properties(self.last_mprops, true);
        self.payload_mass += mass;
        Ok(())
    }

    /// Payload mass added with [`Self::add_payload`] so far (kg).
    pub fn payload_mass(&self) -> f64 {
        self.payload_mass
    }

    /// Advances one physics step with the held torque.
    pub fn step(&mut self) -> Result<(), PlantError> {
        // Joint axes move with the links: the world-frame torques are set anew every step.
        // Joint j pushes its child by +τ_j·axis and its parent by −τ_j·axis (the fixed base
        // takes no torque that matters).
        for h in &self.link_bodies {
            self.bodies[*h].reset_torques(false);
        }
        for (j, (&held, &dist)) in self.torque.iter().zip(&self.disturbance).enumerate() {
            let tau = held + dist;
            let child = self.link_bodies[j + 1];
            let torque = self.bodies[child].rotation() * self.axes[j] * tau;
            self.bodies[child].add_torque(torque, false);
            if j > 0 {
                self.bodies[self.link_bodies[j]].add_torque(-torque, false);
            }
        }
        self.pipeline.step(
            self.gravity,
            &self.params,
            &mut self.islands,
            &mut self.broad_phase,
            &mut self.narrow_phase,
            &mut self.bodies,
            &mut self.colliders,
            &mut self.impulse_joints,
            &mut self.multibody_joints,
            &mut self.soft_bodies,
            &mut self.ccd,
            &(),
            &(),
        );
        self.steps += 1;
        self.time = self.steps as f64 * self.params.dt;
        self.clamp_events += self.clamped_now as u64;
        // Divergence and limit checks, allocation-free: a few comparisons per joint.
        let mut diverged = None;
        for j in 0..self.dof() {
            let (q, dq) = self.joint_state(j);
            if !(q.is_finite() && dq.is_finite()) {
                diverged = diverged.or(Some(j));
            }
            self.limits.observe(j, q, dq, self.time);
        }
        self.limits.end_step();
        if let Some(joint) = diverged {
            return Err(PlantError::Diverged {
                t: self.time,
                joint,
            });
        }
        Ok(())
    }

    /// Poses of every link in the base frame, base first (same order as the model's links).
    pub fn link_poses(&self) -> Vec<Isometry3<f64>> {
        self.link_bodies
            .iter()
            .map(|h| to_isometry(self.bodies[*h].position()))
            .collect()
    }
}
