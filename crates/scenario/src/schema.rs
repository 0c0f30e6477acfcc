//! The scenario file format. Field docs say what each number means; the scenario files say why
//! each value was chosen.

use serde::{Deserialize, Serialize};
use vs_control::IbuvsConfig;
use vs_control::baselines::{BroydenConfig, CalibratedIbvsConfig};

/// A 3 × 4 homogeneous transform given by its first three rows [R | t].
pub type Transform3x4 = [[f64; 4]; 3];

/// A complete run.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct AssetSpec {
    /// Path relative to the repository root.
    pub file: String,
}

/// Camera mounting kind.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum MountingKind {
    /// Camera fixed in the world, board on the end-effector.
    EyeToHand,
    /// Camera on the end-effector, board fixed in the world.
    EyeInHand,
}

/// Camera and board placement; one form for both mountings (Table 1). Transforms are named
/// after the frames they map, `a_from_b` meaning p_a = T p_b (the paper's T_b^a).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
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
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
    /// documented in [`vs_render::RenderConfig`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub render: Option<vs_render::RenderConfig>,
    /// `[sensor.tracker]`, with `kind = "rendered"` only: how the squares are segmented and
    /// followed ([`vs_render::TrackerConfig`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub tracker: Option<vs_render::TrackerConfig>,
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

impl SensorSpec {
    /// The rendered camera's settings: `[sensor.render]` and `[sensor.tracker]` with their
    /// defaults filled in.
    pub fn rendered_config(&self) -> vs_render::RenderedSensorConfig {
        vs_render::RenderedSensorConfig {
            render: self.render.clone().unwrap_or_default(),
            tracker: self.tracker.clone().unwrap_or_default(),
        }
    }
}

/// Plane of the Cartesian circle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", deny_unknown_fields)]
pub enum CirclePlane {
    /// Perpendicular to the camera's optical axis at the centre pose: the features draw circles
    /// in the image.
    ImagePlane,
    /// Perpendicular to this base-frame vector.
    Normal([f64; 3]),
}

/// Desired trajectory: the images of one rigid motion, so that zero error is reachable (NOTES §2).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ControllerSpec {
    /// Control rate (Hz); torques are held between updates. With `update_on = "frame"` it must
    /// equal the sensor's frame rate (the nominal rate the controller is designed for).
    pub rate_hz: f64,
    /// What triggers an update: the control clock (`"clock"`, every 1 / rate_hz) or the arrival
    /// of a camera frame (`"frame"`: one torque per frame, held by the plant between frames, as
    /// the paper's 30 Hz loop; also at t = 0, before the first frame arrives).
    #[serde(default, skip_serializing_if = "UpdateOn::is_clock")]
    pub update_on: UpdateOn,
    /// Scheme and gains.
    pub scheme: SchemeSpec,
    /// The controller's prior knowledge of the unknowns.
    pub prior: PriorSpec,
}

/// What triggers a control update ([`ControllerSpec::update_on`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum UpdateOn {
    /// Every 1 / rate_hz.
    #[default]
    Clock,
    /// When a camera frame is delivered (and once at t = 0).
    Frame,
}

impl UpdateOn {
    /// Whether this is the default.
    pub fn is_clock(&self) -> bool {
        *self == UpdateOn::Clock
    }
}

/// A controller scheme.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
// One per run, parsed once: boxing IbuvsConfig would only change every `SchemeSpec::Ibuvs(c)`.
#[allow(clippy::large_enum_variant)]
pub enum SchemeSpec {
    /// IBUVS-F / IBUVS-A / IBUVS-AAG.
    Ibuvs(IbuvsConfig),
    /// Classic calibrated IBVS (not from the paper).
    CalibratedIbvs(CalibratedIbvsConfig),
    /// Broyden uncalibrated IBVS (not from the paper).
    Broyden(BroydenConfig),
}

/// What the controller believes about the unknowns, used only for its initial estimates.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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

/// A box obstacle.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ObstacleSpec {
    /// Pose of the box centre in the base frame.
    pub pose: Transform3x4,
    /// Half extents (m).
    pub half_extents: [f64; 3],
}

/// How often the Rerun recorder logs.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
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

/// A fault injected into a run (`[[faults]]`, tagged by `kind`). Times are simulated seconds
/// from the start, within the scenario's duration. A window fault acts for `start ≤ t < end`; a
/// step fault (payload, encoder bias) acts from `start` to the end of the run. Joints and
/// features are numbered from 1, as in the trace columns (`tau1`…`tau6`, `u1`…`u4`) and the URDF
/// joint names. The controller is never told.
///
/// ```toml
/// [[faults]]
/// kind = "occlusion"   # feature 2 not visible for half a second
/// feature = 2
/// start = 3.0
/// end = 3.5
///
/// [[faults]]
/// kind = "payload"     # a 0.3 kg load picked up 5 cm in front of the tool at t = 4 s
/// start = 4.0
/// mass_kg = 0.3
/// offset_m = [0.0, 0.0, 0.05]
/// ```
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum FaultSpec {
    /// Feature `feature` is lost: the sensor reports it not visible in the frames captured in
    /// the window (as an occluder would).
    Occlusion {
        /// Feature number, 1-based.
        feature: usize,
        /// Start (s).
        start: f64,
        /// End (s).
        end: f64,
    },
    /// The camera freezes: frames keep arriving on the frame clock, all with the image of the
    /// last frame delivered before `start` (the pixels stop updating).
    CameraFreeze {
        /// Start (s).
        start: f64,
        /// End (s).
        end: f64,
    },
    /// The camera drops out: no frame is delivered in the window (the controller keeps its last).
    CameraDrop {
        /// Start (s).
        start: f64,
        /// End (s).
        end: f64,
    },
    /// A point mass fixed to the end-effector at `start`: the plant's last link gains its mass,
    /// centre of mass and inertia; the controller's prior is unchanged.
    Payload {
        /// When it is picked up (s).
        start: f64,
        /// Mass (kg).
        mass_kg: f64,
        /// Its position in the tool frame (m).
        offset_m: [f64; 3],
    },
    /// An external torque on one joint in the window, added to the motor torque in the plant
    /// (after the effort clamp; the trace's `tau_dist` columns).
    TorqueDisturbance {
        /// Joint number, 1-based.
        joint: usize,
        /// Torque (N·m).
        torque_nm: f64,
        /// Start (s).
        start: f64,
        /// End (s).
        end: f64,
    },
    /// From `start` on, the controller reads joint `joint` as q + `bias_rad`; the plant, the
    /// camera and the trace keep the true q.
    EncoderBias {
        /// Joint number, 1-based.
        joint: usize,
        /// Offset added to the reading (rad).
        bias_rad: f64,
        /// Start (s).
        start: f64,
    },
}

impl FaultSpec {
    /// The `kind` as written in the file.
    pub fn kind(&self) -> &'static str {
        match self {
            Self::Occlusion { .. } => "occlusion",
            Self::CameraFreeze { .. } => "camera_freeze",
            Self::CameraDrop { .. } => "camera_drop",
            Self::Payload { .. } => "payload",
            Self::TorqueDisturbance { .. } => "torque_disturbance",
            Self::EncoderBias { .. } => "encoder_bias",
        }
    }

    /// When it starts (s).
    pub fn start(&self) -> f64 {
        match *self {
            Self::Occlusion { start, .. }
            | Self::CameraFreeze { start, .. }
            | Self::CameraDrop { start, .. }
            | Self::Payload { start, .. }
            | Self::TorqueDisturbance { start, .. }
            | Self::EncoderBias { start, .. } => start,
        }
    }

    /// When it ends (s); `None` for a step fault, which lasts to the end of the run.
    pub fn end(&self) -> Option<f64> {
        match *self {
            Self::Occlusion { end, .. }
            | Self::CameraFreeze { end, .. }
            | Self::CameraDrop { end, .. }
            | Self::TorqueDisturbance { end, .. } => Some(end),
            Self::Payload { .. } | Self::EncoderBias { .. } => None,
        }
    }

    /// Whether it acts at time t.
    pub fn active(&self, t: f64) -> bool {
        t >= self.start() && self.end().is_none_or(|e| t < e)
    }
}

/// The run loop's numerical watchdog (`[watchdog]`, every field optional). It stops a run with a
/// diagnosis naming the stage (plant, camera, controller, estimates, energy) and the time when:
/// q, q̇, a torque, a measured pixel or a controller signal is not finite; a depth estimate is
/// outside [depth_min, depth_max] by more than `depth_tolerance_m`; a parameter estimate's norm
/// exceeds `estimate_growth_factor` × its initial norm (plus 1); or the mechanical energy
/// (kinetic, with the armature, plus potential, of the true robot) exceeds its initial value plus
/// the energy the torques put in, ∫ max(τ·q̇, 0) dt with τ held and q̇ sampled at each physics
/// step, by more than `energy_margin_j` + `energy_margin_fraction` × that energy put in
/// (`crates/testbed/src/watchdog.rs` says why energy taken out is not credited).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct WatchdogSpec {
    /// Whether the watchdog runs at all.
    pub enabled: bool,
    /// Rate of the costlier checks (estimates, controller signals, energy) (Hz); q, q̇, τ and
    /// pixels are checked whenever they are produced.
    pub check_hz: f64,
    /// A parameter estimate (θ̂_d, θ̂_k, θ̂_z) trips when its norm exceeds this factor times
    /// its initial norm, plus 1.
    pub estimate_growth_factor: f64,
    /// Slack on the controller's depth range (m).
    pub depth_tolerance_m: f64,
    /// Whether the energy balance is checked.
    pub energy: bool,
    /// Absolute slack of the energy balance (J).
    pub energy_margin_j: f64,
    /// Relative slack: a fraction of the energy put in, ∫ max(τ·q̇, 0) dt (the sampled work
    /// differs from the true work by O(K·dt/I) of it for a velocity gain K).
    pub energy_margin_fraction: f64,
}

impl Default for WatchdogSpec {
    fn default() -> Self {
        Self {
            enabled: true,
            check_hz: 100.0,
            estimate_growth_factor: 1e3,
            depth_tolerance_m: 1e-3,
            energy: true,
            energy_margin_j: 1.0,
            energy_margin_fraction: 0.1,
        }
    }
}

/// A study: the same base scenario run with several controllers (Table 5).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Table5Study {
    /// Must be "table5".
    pub study: String,
    /// One line for `testbed list`.
    pub description: String,
    /// Base scenario name or path.
    pub base: String,
    /// Duration of each run (s).
    pub duration: f64,
    /// Convergence threshold on the average pixel error (px).
    pub threshold_px: f64,
    /// IBUVS-A gains template (λ is set per group).
    pub ibuvs_a: IbuvsConfig,
    /// IBUVS-AAG template (the adaptive gain is set per group).
    pub ibuvs_aag: IbuvsConfig,
    /// IBUVS-F template (λ is set per group).
    pub ibuvs_f: IbuvsConfig,
    /// The seven groups of Table 5.
    pub groups: Vec<Table5Group>,
}

/// One row of Table 5 with the paper's times.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Table5Group {
    /// IBUVS-A λ.
    pub a_lambda: f64,
    /// IBUVS-AAG λ(∞), λ(0), λ'(0).
    pub aag: [f64; 3],
    /// IBUVS-F λ.
    pub f_lambda: f64,
    /// The paper's convergent times (s): A, AAG, F.
    pub paper_s: [f64; 3],
}

#[cfg(test)]
mod tests {
    use std::path::{Path, PathBuf};

    fn root() -> PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("../..")
    }

    /// eth_cam2 with its `enforce_position_limits` line replaced by `line`.
    fn parse_with(line: &str) -> Result<crate::LoadedScenario, crate::ScenarioError> {
        let path = root().join("scenarios/eth_cam2.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        let key = text
            .lines()
            .find(|l| l.starts_with("enforce_position_limits"))
            .expect("eth_cam2 sets enforce_position_limits");
        crate::parse(&text.replace(key, line), &path, &root())
    }

    /// eth_cam2 with `extra` appended (tables after its last one).
    fn parse_appended(extra: &str) -> Result<crate::LoadedScenario, crate::ScenarioError> {
        let path = root().join("scenarios/eth_cam2.toml");
        let text = std::fs::read_to_string(&path).unwrap();
        crate::parse(&format!("{text}\n{extra}"), &path, &root())
    }

    #[test]
    fn faults_and_watchdog_parse_with_defaults() {
        let l = parse_appended(
            "[[faults]]\nkind = \"occlusion\"\nfeature = 2\nstart = 3.0\nend = 3.5\n\n\
             [[faults]]\nkind = \"payload\"\nstart = 4.0\nmass_kg = 0.3\noffset_m = [0.0, 0.0, 0.05]\n\n\
             [[faults]]\nkind = \"encoder_bias\"\njoint = 6\nbias_rad = 0.02\nstart = 1.0\n\n\
             [watchdog]\nenergy_margin_j = 2.0\n",
        )
        .unwrap();
        let sc = &l.scenario;
        assert_eq!(sc.faults.len(), 3);
        assert_eq!(
            sc.faults[0],
            crate::FaultSpec::Occlusion {
                feature: 2,
                start: 3.0,
                end: 3.5
            }
        );
        assert!(sc.faults[1].active(10.0) && !sc.faults[1].active(3.9));
        assert!(sc.faults[0].active(3.0) && !sc.faults[0].active(3.5));
        assert_eq!(sc.watchdog.energy_margin_j, 2.0);
        assert_eq!(sc.watchdog.check_hz, 100.0);
        assert!(parse_appended("").unwrap().scenario.faults.is_empty());
    }

    #[test]
    fn the_readme_fault_example_parses() {
        let readme = std::fs::read_to_string(root().join("README.md")).unwrap();
        let section = &readme[readme.find("## Faults and the watchdog").unwrap()..];
        let start = section.find("```toml\n").unwrap() + "```toml\n".len();
        let block = &section[start..start + section[start..].find("```").unwrap()];
        let l = parse_appended(block).unwrap();
        let kinds: Vec<&str> = l.scenario.faults.iter().map(|f| f.kind()).collect();
        assert_eq!(
            kinds,
            [
                "occlusion",
                "camera_freeze",
                "payload",
                "torque_disturbance",
                "encoder_bias"
            ]
        );
    }

    #[test]
    fn fault_errors_name_the_field() {
        let cases = [
            (
                "[[faults]]\nkind = \"melt\"\nstart = 1.0\n",
                "faults[0].kind",
            ),
            (
                "[[faults]]\nkind = \"camera_drop\"\nstart = 1.0\nend = 2.0\nfeature = 1\n",
                "faults[0].feature",
            ),
            (
                "[[faults]]\nkind = \"camera_drop\"\nstart = 1.0\nend = 60.0\n",
                "faults[0].end",
            ),
            (
                "[[faults]]\nkind = \"camera_drop\"\nstart = 2.0\nend = 1.0\n",
                "faults[0].end",
            ),
            (
                "[[faults]]\nkind = \"camera_freeze\"\nstart = -1.0\nend = 1.0\n",
                "faults[0].start",
            ),
            (
                "[[faults]]\nkind = \"camera_freeze\"\nstart = 1.0\nend = 2.0\n\n\
                 [[faults]]\nkind = \"torque_disturbance\"\njoint = 7\ntorque_nm = 1.0\nstart = 1.0\nend = 2.0\n",
                "faults[1].joint",
            ),
            (
                "[[faults]]\nkind = \"torque_disturbance\"\njoint = 2\ntorque_nm = nan\nstart = 1.0\nend = 2.0\n",
                "faults[0].torque_nm",
            ),
            (
                "[[faults]]\nkind = \"payload\"\nstart = 1.0\nmass_kg = 0.0\noffset_m = [0.0, 0.0, 0.0]\n",
                "faults[0].mass_kg",
            ),
            (
                "[[faults]]\nkind = \"encoder_bias\"\njoint = 0\nbias_rad = 0.1\nstart = 1.0\n",
                "faults[0].joint",
            ),
            ("[watchdog]\ncheck_hz = 0.0\n", "watchdog.check_hz"),
            (
                "[watchdog]\nestimate_growth_factor = 0.5\n",
                "watchdog.estimate_growth_factor",
            ),
            ("[watchdog]\nenergy_margin = 1.0\n", "energy_margin"),
        ];
        for (extra, field) in cases {
            let err = parse_appended(extra).unwrap_err().to_string();
            println!("{field}: {err}");
            assert!(err.contains(field), "{extra}: {err}");
        }
    }

    #[test]
    fn enforce_position_limits_defaults_to_true_and_takes_a_bool() {
        let on = parse_with("").unwrap();
        assert!(on.scenario.plant.enforce_position_limits);
        let off = parse_with("enforce_position_limits = false").unwrap();
        assert!(!off.scenario.plant.enforce_position_limits);
        let err = parse_with("enforce_position_limits = 1").unwrap_err();
        assert!(err.to_string().contains("enforce_position_limits"), "{err}");
    }
}
