//! Entity paths and the timeline used by [`super::RerunRecorder`].
//!
//! Public so that tools reading an `.rrd` (and the tests) do not hard-code strings.

/// Timeline of all temporal data: simulated time (a duration, seconds).
pub const SIM_TIME: &str = "sim_time";
/// Root of the 3D scene (Z up).
pub const WORLD: &str = "world";
/// Parent of the robot links; each link is `world/robot/<link>` with a per-frame transform
/// and static primitives in `<link>/capsules`, `<link>/boxes`, `<link>/spheres`.
pub const ROBOT: &str = "world/robot";
/// Board pose (per frame).
pub const BOARD: &str = "world/board";
/// Board box (static, board frame).
pub const BOARD_BOX: &str = "world/board/box";
/// Coloured feature points on the board (static, board frame).
pub const BOARD_FEATURES: &str = "world/board/features";
/// Fixed obstacles (static, world frame).
pub const OBSTACLES: &str = "world/obstacles";
/// Camera pose (per frame).
pub const CAMERA: &str = "world/camera";
/// Pinhole (static); everything below it is in pixels of the camera image.
pub const IMAGE: &str = "world/camera/image";
/// Image border rectangle, so features leaving the image are seen as such (static).
pub const BORDER: &str = "world/camera/image/border";
/// Desired image paths, closed polylines (static).
pub const DESIRED: &str = "world/camera/image/desired";
/// Desired image position at the current instant (per frame).
pub const TARGET: &str = "world/camera/image/target";
/// Measured (noisy) feature positions (per frame).
pub const MEASURED: &str = "world/camera/image/measured";
/// Noise-free projections (per frame).
pub const TRUE_PX: &str = "world/camera/image/true";
/// Hidden features, at their true projection or last measured pixel (per frame).
pub const HIDDEN: &str = "world/camera/image/hidden";
/// Bounded trail of past measured positions per feature (logged when it changes).
pub const TRAILS: &str = "world/camera/image/trails";
/// The rendered camera image (issue 14, `sensor.kind = "rendered"`; per logged frame).
pub const RENDERED_IMAGE: &str = "world/camera/image/rendered";
/// Boxes of the tracker's blobs on that image, labelled with their status (per logged frame).
pub const BLOB_BOXES: &str = "world/camera/image/blobs";
/// Centroids of the tracker's blobs (per logged frame).
pub const BLOB_CENTROIDS: &str = "world/camera/image/blob_centroids";
/// Rays from the camera centre to the visible features (per frame, world frame).
pub const RAYS: &str = "world/rays";

/// Per-feature image error.
pub const ERROR_FEATURE: &str = "series/error/feature_px";
/// Average image error.
pub const ERROR_AVG: &str = "series/error/avg_px";
/// Joint positions.
pub const Q: &str = "series/joints/q";
/// Joint velocities.
pub const DQ: &str = "series/joints/dq";
/// Joint torques.
pub const TAU: &str = "series/joints/tau";
/// True feature depths.
pub const DEPTH_TRUE: &str = "series/depth/true";
/// Estimated feature depths.
pub const DEPTH_EST: &str = "series/depth/estimated";
/// ‖θ_d‖.
pub const THETA_D: &str = "series/estimates/theta_d";
/// ‖θ_k‖.
pub const THETA_K: &str = "series/estimates/theta_k";
/// ‖θ_z‖.
pub const THETA_Z: &str = "series/estimates/theta_z";
/// Lyapunov function.
pub const LYAPUNOV: &str = "series/lyapunov/V";
/// Parent of the free-form extra signals, `series/extra/<name>`.
pub const EXTRA: &str = "series/extra";
