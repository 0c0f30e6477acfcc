//! The scenario file format. Field docs say what each number means; the scenario files say why
//! each value was chosen.

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

/// A 3 × 4 homogeneous transform given by its first three rows [R | t].
pub type Transform3x4 = [[f64; 4]; 3];

/// A complete run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Scenario {
    /// One line for `testbed list`.
    pub description: String,
    /// Seed of every random number in the run (sensor noise, dropped frames).
    pub seed: u64,
    /// Simulated duration (s).
    #[serde(default = "default_duration")]
    pub duration: f64,
    /// The robot.
    pub robot: RobotSpec,
    /// Physics.
    pub plant: PlantSpec,
    /// Camera intrinsics asset.
    pub camera: AssetSpec,
    /// Board asset.
    pub board: AssetSpec,
    /// Where camera and board are (Table 1).
    pub mounting: MountingSpec,
    /// Sensor realism.
    #[serde(default)]
    pub sensor: SensorSpec,
    /// Desired trajectory.
    pub trajectory: TrajectorySpec,
    /// Controller, its rate, gains and prior.
    pub controller: ControllerSpec,
    /// Static obstacles (occluders) in the base frame.
    #[serde(default)]
    pub obstacles: Vec<ObstacleSpec>,
    /// Logging rates.
    #[serde(default)]
    pub recording: RecordingSpec,
    /// Faults injected during the run, scheduled in time (`[[faults]]`; none by default).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub faults: Vec<FaultSpec>,
    /// Thresholds of the numerical watchdog that stops a run going non-finite or unphysical.
    #[serde(default)]
    pub watchdog: WatchdogSpec,
}

/// 1500 control periods at 30 Hz, as Table 5.
pub fn default_duration() -> f64 {
    49.5
}

/// Robot description and initial state.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct RobotSpec {
    /// URDF path, relative to the repository root.
    pub urdf: String,
    /// q(0) (rad).
    pub initial_q: Vec<f64>,
    /// q̇(0) (rad/s); zero when absent.
    #[serde(default)]
    pub initial_dq: Option<Vec<f64>>,
}

/// Physics parameters.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PlantSpec {
    /// Physics step (s).
    pub dt: f64,
    /// rapier substeps per step.
    #[serde(default = "default_substeps")]
    pub substeps: usize,
    /// Reflected rotor inertia per joint (kg·m²).
    pub armature: Vec<f64>,
    /// Viscous damping per joint (N·m·s/rad); URDF values when absent.
    #[serde(default)]
    pub damping: Option<Vec<f64>>,
    /// Dry friction per joint (N·m); URDF values when absent.
    #[serde(default)]
    pub friction: Option<Vec<f64>>,
    /// Clamp torques to the URDF effort limits.
    #[serde(default = "default_true")]
    pub clamp_to_effort_limits: bool,
    /// Enforce the URDF position limits of the revolute joints in the multibody (rapier joint
    /// limits); the velocity limits are monitored and reported either way.
    #[serde(default = "default_true")]
    pub enforce_position_limits: bool,
    /// How the simulated arm differs from the URDF the controller reads (its nominal model):
    /// the plant's true dynamics. Absent: the plant is the URDF.
    #[serde(default)]
    pub as_built: Option<AsBuiltSpec>,
}

/// The arm as built (`[plant.as_built]`): the plant's true inertials are the URDF's with each
/// moving link's mass scaled, plus what is mounted on the tool. The controller never sees these
/// numbers; its dynamics prior comes from the URDF (`controller.prior.dynamics_scale`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct AsBuiltSpec {
    /// Per moving link (base to tip): its mass and inertia tensor are multiplied by this (centre
    /// of mass unchanged); all 1 when absent.
    #[serde(default)]
    pub link_mass_scale: Option<Vec<f64>>,
    /// Rigid bodies fixed to the tool (a camera, a board and their brackets).
    #[serde(default)]
    pub mounted: Vec<MountedMassSpec>,
}

/// A body fixed to the tool frame (`[[plant.as_built.mounted]]`).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MountedMassSpec {
    /// What it is (shown in the resolved scenario).
    pub name: String,
    /// Mass (kg).
    pub mass_kg: f64,
    /// Centre of mass in the tool frame (m).
    pub com_m: [f64; 3],
    /// Principal moments about the centre of mass, tool-frame axes (kg·m²); a point mass when
    /// absent.
    #[serde(default)]
    pub inertia_kgm2: Option<[f64; 3]>,
}

fn default_substeps() -> usize {
    4
}

fn default_true() -> bool {
    true
}

/// A path to an asset file.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct AssetSpec {
    /// Path relative to the repository root.
    pub file: String,
}

/// Camera mounting kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum MountingKind {
    /// Camera fixed in the world, board on the end-effector.
    EyeToHand,
    /// Camera on the end-effector, board fixed in the world.
    EyeInHand,
}

/// Camera and board placement; one form for both mountings (Table 1). Transforms are named
/// after the frames they map, `a_from_b` meaning p_a = T p_b (the paper's T_b^a).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct MountingSpec {
    /// Which mounting.
    pub kind: MountingKind,
    /// Eye-to-hand camera pose, T_b^c.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_from_base: Option<Transform3x4>,
    /// Eye-in-hand camera pose, T_e^c.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_from_tool: Option<Transform3x4>,
    /// Eye-to-hand board pose, T_End^ColorBoard.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub board_from_tool: Option<Transform3x4>,
    /// Eye-in-hand board pose, T_b^B.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub board_from_base: Option<Transform3x4>,
}

impl MountingSpec {
    /// The placement fields as one value.
    pub fn placement(&self) -> Placement {
        Placement {
            camera_from_base: self.camera_from_base,
            camera_from_tool: self.camera_from_tool,
            board_from_tool: self.board_from_tool,
            board_from_base: self.board_from_base,
        }
    }
}

/// The two transforms that place camera and board: eye-to-hand needs `camera_from_base` (T_b^c)
/// and `board_from_tool` (T_End^ColorBoard); eye-in-hand needs `camera_from_tool` (T_e^c) and
/// `board_from_base` (T_b^B).
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct Placement {
    /// Eye-to-hand camera pose, T_b^c.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_from_base: Option<Transform3x4>,
    /// Eye-in-hand camera pose, T_e^c.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub camera_from_tool: Option<Transform3x4>,
    /// Eye-to-hand board pose, T_End^ColorBoard.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub board_from_tool: Option<Transform3x4>,
    /// Eye-in-hand board pose, T_b^B.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub board_from_base: Option<Transform3x4>,
}

impl Placement {
    /// (camera transform, board transform, their field names) for `kind`.
    pub fn pair(
        &self,
        kind: MountingKind,
    ) -> (
        Option<&Transform3x4>,
        Option<&Transform3x4>,
        &'static str,
        &'static str,
    ) {
        match kind {
            MountingKind::EyeToHand => (
                self.camera_from_base.as_ref(),
                self.board_from_tool.as_ref(),
                "camera_from_base",
                "board_from_tool",
            ),
            MountingKind::EyeInHand => (
                self.camera_from_tool.as_ref(),
                self.board_from_base.as_ref(),
                "camera_from_tool",
                "board_from_base",
            ),
        }
    }
}

/// What the camera delivers (`sensor.kind`).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum SensorKind {
    /// The projection (20) of each feature centre, with the occlusion rays (the default).
    #[default]
    Analytic,
    /// The true camera renders the scene (board squares, link capsules) and a colour-blob
    /// tracker measures each square's centroid in the image (vs-render, issue 14).
    Rendered,
}

impl SensorKind {
    /// The default.
    pub fn is_analytic(&self) -> bool {
        *self == Self::Analytic
    }
}

/// Sensor realism (defaults: ideal except the 30 Hz frame rate of the paper's cameras). The
/// frame clock, latency, drops, noise and quantisation apply to both kinds; with `kind =
/// "rendered"` the pixels they act on are the tracker's centroids.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct SensorSpec {
    /// `"analytic"` (default) or `"rendered"`.
    #[serde(skip_serializing_if = "SensorKind::is_analytic")]
    pub kind: SensorKind,
    /// Frames per second.
    pub frame_rate_hz: f64,
    /// Delay of a frame, in frames.
    pub latency_frames: usize,
    /// Gaussian pixel noise σ (px), per axis.
    pub noise_sigma_px: f64,
    /// Round measured pixels to integers.
    pub quantise: bool,
    /// Probability that a frame is lost.
    pub drop_probability: f64,
    /// Observe at every control update instead (the "continuous camera" of the tests).
    pub continuous: bool,
    /// `[sensor.render]`, with `kind = "rendered"` only: how the frame is drawn (square side,
    /// anti-aliasing, colours, blur, exposure gain, read and shot noise; every field optional,
    /// documented in vs-render's `RenderConfig`). Data here: the testbed's compile step parses
    /// it into the renderer's type.
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schemars(schema_with = "any_table")]
    pub render: Option<toml::Table>,
    /// `[sensor.tracker]`, with `kind = "rendered"` only: how the squares are segmented and
    /// followed (vs-render's `TrackerConfig`; data, like `render`).
    #[serde(skip_serializing_if = "Option::is_none")]
    #[schemars(schema_with = "any_table")]
    pub tracker: Option<toml::Table>,
}

impl Default for SensorSpec {
    fn default() -> Self {
        Self {
            kind: SensorKind::Analytic,
            frame_rate_hz: 30.0,
            latency_frames: 0,
            noise_sigma_px: 0.0,
            quantise: false,
            drop_probability: 0.0,
            continuous: false,
            render: None,
            tracker: None,
        }
    }
}

/// Plane of the Cartesian circle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum CirclePlane {
    /// Perpendicular to the camera's optical axis at the centre pose: the features draw circles
    /// in the image.
    ImagePlane,
    /// Perpendicular to this base-frame vector.
    Normal([f64; 3]),
}

/// Desired trajectory: the images of one rigid motion, so that zero error is reachable (NOTES §2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct TrajectorySpec {
    /// End-effector configuration at the centre of the circle (rad).
    pub center_q: Vec<f64>,
    /// Circle radius (m) traced by the end-effector origin, orientation held.
    pub radius: f64,
    /// Period of one revolution (s).
    pub period: f64,
    /// Phase at t = 0 (rad).
    #[serde(default)]
    pub phase: f64,
    /// Plane of the circle.
    pub plane: CirclePlane,
}

/// The controller, its rate and its prior.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ControllerSpec {
    /// Control rate (Hz); torques are held between updates. With `update_on = "frame"` it must
    /// equal the sensor's frame rate (the nominal rate the controller is designed for).
    pub rate_hz: f64,
    /// What triggers an update: the control clock (`"clock"`, every 1 / rate_hz), the arrival
    /// of a camera frame (`"frame"`: one torque per frame, held by the plant between frames, as
    /// the paper's 30 Hz loop; also at t = 0, before the first frame arrives), or the split loop
    /// (`"split"`: the image-driven terms once per frame, the joint-level terms every physics
    /// step; [`UpdateOn::Split`]).
    #[serde(default, skip_serializing_if = "UpdateOn::is_clock")]
    pub update_on: UpdateOn,
    /// Scheme and gains.
    pub scheme: SchemeSpec,
    /// The controller's prior knowledge of the unknowns.
    pub prior: PriorSpec,
    /// `[controller.driver]`: what the arm's driver and base do with the commands (the MICO's
    /// gravity compensation, the command timeout); absent: nothing, the plant gets the
    /// controller's torque as it is.
    #[serde(default, skip_serializing_if = "DriverSpec::is_off")]
    pub driver: DriverSpec,
}

/// `[controller.driver]`: the arm as the paper ran it, between the controller and the joints.
/// Source: kinova-ros (`kinova_driver`, the MICO in torque mode): the driver sends the
/// controller's torque commands at the control rate; the base can add its own gravity
/// compensation at the firmware's rate (every physics step here); the torques drop to zero when
/// no command has come for 250 ms. Every option defaults to off.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct DriverSpec {
    /// The base's gravity compensation: `"off"` (default), or `"prior"`: g(q) of the
    /// controller's declared gravity model, the prior θ̂_d(0) = `controller.prior.dynamics_scale`
    /// × θ_d of the URDF (never the plant's true parameters), added to the commanded torque at
    /// every physics step on the encoders' q.
    #[serde(default, skip_serializing_if = "BaseGravity::is_off")]
    pub gravity_compensation: BaseGravity,
    /// Seconds without a controller command after which the applied command drops to zero (the
    /// base's gravity compensation, if on, stays); kinova-ros's driver uses 0.25 s. Absent:
    /// off (the last command is held for ever).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub command_timeout: Option<f64>,
}

impl DriverSpec {
    /// Whether every option is off (the plant gets the controller's torque as it is).
    pub fn is_off(&self) -> bool {
        *self == Self::default()
    }
}

/// The gravity model the arm's base compensates with ([`DriverSpec::gravity_compensation`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum BaseGravity {
    /// No compensation.
    #[default]
    Off,
    /// g(q) of the controller's prior θ̂_d(0).
    Prior,
}

impl BaseGravity {
    /// Whether this is the default.
    pub fn is_off(&self) -> bool {
        *self == BaseGravity::Off
    }
}

/// What triggers a control update ([`ControllerSpec::update_on`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
#[serde(rename_all = "snake_case")]
pub enum UpdateOn {
    /// Every 1 / rate_hz.
    #[default]
    Clock,
    /// When a camera frame is delivered (and once at t = 0).
    Frame,
    /// The split loop of the MICO's torque mode (kinova-ros: the joint loop on the encoders at
    /// the firmware rate, the camera at its frame rate): the image-driven terms (q̇_r of (33),
    /// q̈_r, −Q̂ᵀK_y sig(Δy)^α1 of (36), the laws (45)-(46)) once per delivered frame (and at
    /// t = 0), held in between; the joint-level terms (Y_d θ̂_d with (44), −K_s sig(s_q)^α2 with
    /// s_q = q̇ − q̇_r) at every physics step. `rate_hz` must equal the frame rate; only a
    /// controller with a joint stage (the `ibuvs` scheme) takes it.
    Split,
}

impl UpdateOn {
    /// Whether this is the default.
    pub fn is_clock(&self) -> bool {
        *self == UpdateOn::Clock
    }
}

/// A controller scheme as data: its `kind` and every other key of `[controller.scheme]`. The
/// testbed's controller registry maps the kind to the parser of its typed configuration, so a
/// new scheme needs no change here.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct SchemeSpec {
    /// Which scheme (`"ibuvs"`, `"calibrated_ibvs"`, `"broyden"`, `"kalman_jacobian"`, or one
    /// registered elsewhere).
    pub kind: String,
    /// The scheme's own keys, parsed by its registered parser.
    #[serde(flatten)]
    pub params: toml::Table,
}

/// The schema of `[controller.scheme]` as this crate knows it: a table with a string `kind`
/// and any other keys. The schema generator (`testbed::docs`) replaces it with the registered
/// schemes' own schemas, generated from their typed configurations.
impl JsonSchema for SchemeSpec {
    fn schema_name() -> std::borrow::Cow<'static, str> {
        "SchemeSpec".into()
    }

    fn json_schema(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
        schemars::json_schema!({
            "description": "`[controller.scheme]`: the scheme's `kind` and its own keys, parsed by that kind's registered parser.",
            "type": "object",
            "properties": { "kind": { "type": "string" } },
            "required": ["kind"]
        })
    }
}

/// The schema of a table this crate keeps as data for another crate to parse (`[sensor.render]`,
/// `[sensor.tracker]`, a study's scheme templates): any TOML table.
pub fn any_table(_: &mut schemars::SchemaGenerator) -> schemars::Schema {
    schemars::json_schema!({ "type": "object" })
}

/// What the controller believes about the unknowns, used only for its initial estimates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct PriorSpec {
    /// θ̂_d(0) = dynamics_scale × θ_d of the URDF.
    pub dynamics_scale: f64,
    /// Believed intrinsics fx, fy, u0, v0 (px).
    pub intrinsics: [f64; 4],
    /// Believed camera and board transforms (same names and meaning as in `mounting`).
    pub placement: Placement,
    /// Believed feature positions in the board frame (m), one per feature of the board; required
    /// (an `Option` only so that its absence gets the validator's message naming the field).
    #[serde(default)]
    pub features: Option<Vec<[f64; 3]>>,
}

impl PriorSpec {
    /// Why `features` may not be absent (the validator's and the compile step's message).
    pub const FEATURES_MISSING: &'static str = "missing: the controller needs its own belief of \
        the feature layout (board frame, m), one [x, y, z] per feature; the true board's is \
        never given to it";
}

/// A box obstacle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields)]
pub struct ObstacleSpec {
    /// Pose of the box centre in the base frame.
    pub pose: Transform3x4,
    /// Half extents (m).
    pub half_extents: [f64; 3],
}

/// How often the Rerun recorder logs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize, JsonSchema)]
#[serde(deny_unknown_fields, default)]
pub struct RecordingSpec {
    /// 3D scene and image plane (Hz).
    pub scene_hz: f64,
    /// Time series (Hz).
    pub series_hz: f64,
    /// With `sensor.kind = "rendered"`: log every n-th rendered frame to the camera view
    /// (`world/camera/image`, with the tracked blobs); 1 = every frame (the camera rate), 0 =
    /// none. Default 10 (3 images per second at 30 Hz): each 640 × 480 frame is 0.9 MB of
    /// raw RGB in the recording, 1.4 GB for a 49.5 s run at every frame.
    #[serde(skip_serializing_if = "is_default_image_every")]
    pub image_every: u32,
}

/// Default of [`RecordingSpec::image_every`].
pub const DEFAULT_IMAGE_EVERY: u32 = 10;

fn is_default_image_every(v: &u32) -> bool {
    *v == DEFAULT_IMAGE_EVERY
}

impl Default for RecordingSpec {
    fn default() -> Self {
        Self {
            scene_hz: 30.0,
            series_hz: 100.0,
            image_every: DEFAULT_IMAGE_EVERY,
        }
    }
}

mod faults;
mod study;
#[cfg(test)]
mod tests;

pub use faults::{FaultSpec, WatchdogSpec};
pub use study::{Criterion, DiscretizationCase, DiscretizationStudy, Table5Group, Table5Study};
