//! The sensor side of the plant: what the camera really sees.
//!
//! This crate holds the *true* camera, colour board and mounting of a set-up; the controllers
//! never see them (vs-control does not depend on this crate). It provides
//!
//! - [`Camera`]: the pinhole intrinsics Ω of (6), image size, optional radial-tangential
//!   distortion, loaded from `assets/cameras/*.toml`;
//! - [`Board`]: the four feature points of Section V-A with their colours and the board's box,
//!   from `assets/boards/colour_board.toml`;
//! - [`Mounting`] and [`Rig`]: eye-to-hand or eye-in-hand through the unified model of
//!   Table 1, one code path: z [y; 1] = M̄ T(q) [x; 1] (20), z = m̄₃ᵀ T(q) [x; 1] (21), with x_i and
//!   M̄ = Ω[R|P] precomputed and T(q) from [`vs_robot::RobotModel::unified_transform`];
//! - [`OcclusionScene`]: line of sight against the robot's link primitives, the board box and
//!   static obstacles (parry3d-f64);
//! - [`CameraSensor`]: frame clock (30 FPS), latency, Gaussian pixel noise, quantisation and
//!   dropped frames, deterministic for a seed;
//! - [`load_setups`]: set-up files (camera, board, mounting as data) and
//!   [`find_visible_configuration`] to pick a configuration where every feature is seen.
//!
//! # Reading of the paper's transforms
//!
//! T_from^to maps coordinates, p_to = T_from^to p_from (NOTES §5), for all four of the paper's
//! transforms: T_b^c = camera_from_base, T_e^c (64) = camera_from_tool, T_b^B = board_from_base,
//! T_End^ColorBoard (65) = board_from_tool. Checked against the alternatives
//! (`tests/setups.rs`): with it the ETH camera stands 1.4 m from the base at 0.55 m looking at
//! the robot; the EIH camera sits 60 mm off the tool axis, outside the hand (the inverse puts it
//! inside the hand's capsule); the ETH board lies beside the hand (the inverse cuts through it);
//! the EIH board origins lie 0.88-0.97 m from the base origin, features 0.50-0.80 m high,
//! printed side (−y_board) towards the arm. Both readings of T_b^B admit fully visible configurations; the one the other three
//! transforms require is used. `assets/setups/paper_setups.toml` states the reading per field.
//!
//! Frames are in the names: `a_from_b` maps coordinates in b to coordinates in a
//! (p_in_a = a_from_b · p_in_b); the paper's T_from^to is to_from_from in this notation
//! (NOTES §5). Lengths in metres, angles in radians, pixels with integer coordinates at pixel
//! centres.
#![warn(missing_docs)]

mod board;
mod camera;
mod error;
mod occlusion;
mod rig;
mod search;
mod sensor;
mod setup;
mod transform;

pub use board::{Board, BoardBody, Feature, FrontNormal};
pub use camera::{Camera, Distortion};
pub use error::{RotationError, VisionError};
pub use occlusion::{
    BoxObstacle, DEFAULT_RAY_END_MARGIN, Occluder, OcclusionScene, Visibility, VisibilityStatus,
    to_pose,
};
pub use rig::{Mounting, NEAR_PLANE, Projection, Rig};
pub use search::{
    FoundConfiguration, SearchOptions, configuration_score, find_visible_configuration,
};
pub use sensor::{CameraSensor, Frame, SensorConfig};
pub use setup::{Setup, load_setups};
pub use transform::{ROTATION_TOLERANCE, RotationNote, TransformSpec, rotation_from_rows};

/// Re-exported so users name the mounting kind without depending on vs-robot directly.
pub use vs_robot::CameraMounting;
