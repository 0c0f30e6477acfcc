//! Robot model: a serial-chain manipulator loaded from URDF, with the kinematics and dynamics a
//! visual servoing controller needs.
//!
//! - [`RobotModel`]: the immutable chain (joints, links, inertials, collision primitives); exact
//!   capsules, which standard URDF cannot express, come from a sidecar file beside the URDF
//!   ([`RobotModel::capsule_sidecar_path`]).
//! - Kinematics: forward kinematics of every link, the end-effector pose with its partial
//!   derivatives ∂R/∂q, ∂P/∂q (paper (10)-(11)), the geometric Jacobian, and the unified
//!   eye-in-hand / eye-to-hand transform T(q) of Table 1 ([`CameraMounting`]).
//! - Dynamics: recursive Newton-Euler inverse dynamics, the mass matrix, the Christoffel-consistent
//!   Coriolis matrix, and the Slotine-Li regressor Y_d(q, q̇, q̇_r, q̈_r) of (30)/(37), linear in
//!   the 10 standard inertial parameters of each moving link.
//!
//! No physics engine here: the plant crate builds its rapier multibody from the same URDF.
#![warn(missing_docs)]

mod capsules;
mod dh;
mod dynamics;
mod error;
mod kinematics;
mod model;
mod urdf;

pub use capsules::CAPSULE_SIDECAR_EXTENSION;
pub use dh::{DhRow, ModifiedDh};
pub use dynamics::{PARAMS_PER_LINK, inertial_parameters_of};
pub use error::RobotModelError;
pub use kinematics::{CameraMounting, PoseDerivatives};
pub use model::{
    CollisionShape, JointKind, JointModel, LinkInertial, LinkModel, RobotModel, VisualMesh,
};
