//! Plant: the Kinova MICO (or any serial chain from URDF) as a torque-driven rapier3d-f64
//! multibody, the physical system (29) H(q)q̈ + (½Ḣ + C)q̇ + g(q) = τ that the controllers drive.
//!
//! The multibody is built from the same [`vs_robot::RobotModel`] the controller's kinematic model
//! comes from, so the two share one URDF; the controller never sees this crate.
//!
//! - Joint torques are applied exactly (NOTES §7): rapier 0.36 has no generalised-force API for
//!   multibody joints, so +τ·axis goes on the child link and −τ·axis on the parent.
//! - Torques are clamped to the URDF effort limits and each clamp is counted. An external
//!   disturbance torque ([`Plant::set_disturbance`]) is added after the clamp, and a payload can
//!   be fixed to the end-effector mid-run ([`Plant::add_payload`]): the fault injection of the
//!   testbed's run loop.
//! - The URDF position limits of the revolute joints are enforced by rapier's multibody joint
//!   limits (`PlantConfig::enforce_position_limits`); after every step each joint is checked
//!   against its position and velocity limits, and the steps at or over them are counted
//!   ([`Plant::limit_state`], [`Plant::limit_report`]).
//! - Viscous damping, dry friction and armature (reflected rotor inertia) are plant parameters,
//!   zero by default (rapier's own default joint damping of 0.1 N·m·s/rad is removed).
//! - The links carry no colliders: the dynamics world does no collision work at all. Occlusion
//!   rays are cast against the link primitives by the vision crate.
#![warn(missing_docs)]

mod error;
mod limits;
mod multibody;

pub use error::PlantError;
pub use limits::{
    JointLimitReport, JointLimitState, LimitReport, POSITION_LIMIT_TOLERANCE, PositionLimit,
};
pub use multibody::{ClampReport, Plant, PlantConfig, SET_STATE_LIMIT_MARGIN};
