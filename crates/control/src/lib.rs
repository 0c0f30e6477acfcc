//! Visual servoing controllers, the "controller" block of the paper's Fig. 2.
//!
//! A controller receives what a real controller receives ([`ControlInput`]: time, encoders,
//! measured pixels or "not visible", the desired image trajectory) and returns joint torques. It
//! knows the robot's kinematic model ([`vs_robot::RobotModel`]) and which camera mounting the rig
//! uses (Table 1), never the camera, board or dynamic parameters themselves: this crate does not
//! depend on the plant or vision crates.
//!
//! - [`regressor`]: the unified kinematic regressors Y_k1, Y_k2 (26)-(27), Y_z (28), Y_k (40)-(41)
//!   and Y_z of (42)-(43), for any number of features and both mountings.
//! - [`Ibuvs`]: the paper's finite-time adaptive controller IBUVS-F (31)-(46); with α1 = 1 it is
//!   IBUVS-A (ref. [31]); with the adaptive gain (66) it is IBUVS-AAG (ref. [32]).
//! - [`baselines`]: classic calibrated IBVS and two Jacobian-estimating schemes (Broyden's
//!   rule, a Kalman filter), not from the paper.
//! - [`jacobian_angles`]: how far a controller's image Jacobian ([`Controller::image_jacobian`])
//!   points from the true one ([`regressor::image_jacobian`] of the true parameters).
//! - [`IbuvsConfig`]: the typed configuration, every rule of it in [`IbuvsConfig::check`];
//!   [`UnitSource`] says whether an image unit was written as a number or as `"prior"`.
//!
//! To add a scheme, implement [`Controller`] (here or in your own crate) and write, in one file,
//! its typed configuration, its parser and its `testbed::controllers::Scheme`; then add one
//! registration line to a `testbed::controllers::ControllerRegistry` (the shipped schemes are
//! registered in `ControllerRegistry::shipped`). No other file matches on the scheme.
#![warn(missing_docs)]
// Index loops mirror the paper's component-wise definitions (m_ra x_b, rows r of M).
#![allow(clippy::needless_range_loop)]

pub mod baselines;
mod error;
mod ibuvs;
mod linalg;
pub mod regressor;
mod sig;
mod types;
mod units;

pub use error::ControlError;
pub use ibuvs::{
    AdaptOn, Discretization, GainArgument, GainSchedule, Ibuvs, IbuvsConfig, IbuvsLimits,
    InitialEstimates, JointSpeedUnit, LawMode, LyapunovTruth, PixelFilter, ReferenceForm,
    RobustAdaptation, default_max_pixel_age,
};
pub use linalg::{
    DampedPseudoInverse, DampedSolve, DampedSolver, JacobianAngles, damped_least_squares,
    damped_pseudo_inverse, jacobian_angles, singular_values_via_gram,
};
pub use sig::{sig, sig_implicit, sig_scalar};
pub use types::{
    ControlInput, ControlOutput, Controller, ControllerClone, DesiredSample, OwnedControlInput,
    PinvDamping, Telemetry, Warning, WarningKind,
};
pub use units::{ImageUnits, UnitSource};
