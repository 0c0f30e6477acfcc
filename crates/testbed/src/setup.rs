//! From a scenario file to a runnable world: the plant and the camera hold the truth, the
//! controller gets only its prior, encoders and pixels.

use anyhow::{Context, Result, anyhow, bail};
use nalgebra::{DVector, Isometry3, Matrix3x4, Point3, Translation3, UnitQuaternion, Vector3};
use serde_json::json;
use vs_control::Controller;
use vs_control::regressor::{self, P1, P2};
use vs_plant::{Plant, PlantConfig};
use vs_robot::{CameraMounting, RobotModel};
use vs_scenario::{CirclePlane, LoadedScenario, MountingKind, Placement, Scenario, Transform3x4};
use vs_vision::{
    Board, BoxObstacle, Camera, CameraSensor, Mounting, OcclusionScene, Rig, SensorConfig,
    rotation_from_rows,
};

use crate::controllers::{ControllerChoice, ControllerRegistry, Scheme};
pub use crate::controllers::{ControllerPrior, prior_image_jacobian};
use crate::trajectory::CircleTrajectory;

/// The plant-side truth an evaluator needs (Lyapunov function, depth plots); never given to the
/// controller.
#[derive(Clone, Debug)]
pub struct Truth {
    /// θ_d of the URDF (the plant's rigid-body parameters).
    pub theta_d: DVector<f64>,
    /// θ_k,i of the true camera and features (pixel units).
    pub theta_k: Vec<nalgebra::SVector<f64, P1>>,
    /// θ_z,i.
    pub theta_z: Vec<nalgebra::SVector<f64, P2>>,
}

/// Everything a run needs, built from one scenario.
pub struct World {
    /// Scenario name (file stem).
    pub name: String,
    /// The scenario as loaded.
    pub loaded: LoadedScenario,
    /// The plant's true robot model: the URDF as built (`plant.as_built`: link masses, bodies
    /// mounted on the tool). Its kinematics are the URDF's, which the controller reads; its
    /// inertials are the truth, which it never does.
    pub model: RobotModel,
    /// The rapier multibody.
    pub plant: Plant,
    /// True rig with occluders.
    pub scene: OcclusionScene,
    /// The scenario's static boxes (also inside `scene`), for the viewer.
    pub obstacles: Vec<BoxObstacle>,
    /// Frame rate, latency, noise.
    pub sensor: CameraSensor,
    /// Observe at every control update instead of at the frame rate.
    pub continuous_camera: bool,
    /// The controller.
    pub controller: Box<dyn Controller>,
    /// Its scheme, parsed once from `controller.scheme` by the controller registry.
    pub scheme: Box<dyn Scheme>,
    /// The rendered camera's settings (`sensor.kind = "rendered"`), parsed once.
    pub rendered_sensor: Option<vs_render::RenderedSensorConfig>,
    /// Plant truth for evaluation.
    pub truth: Truth,
    /// Desired trajectory.
    pub trajectory: CircleTrajectory,
    /// Physics steps per control update.
    pub steps_per_control: usize,
    /// The fully resolved scenario (every default filled in), for the trace's JSON.
    pub resolved: serde_json::Value,
    /// Things done to the input worth saying (re-orthonormalised rotations).
    pub notes: Vec<String>,
}

/// A scenario's 3×4 transform as an isometry, its rotation re-orthonormalised if needed (then
/// a note says by how much); errors name `field`. The one conversion of the testbed.
pub fn isometry(t: &Transform3x4, field: &str, notes: &mut Vec<String>) -> Result<Isometry3<f64>> {
    let rows = [
        [t[0][0], t[0][1], t[0][2]],
        [t[1][0], t[1][1], t[1][2]],
        [t[2][0], t[2][1], t[2][2]],
    ];
    let (rot, note) = rotation_from_rows(rows).map_err(|e| anyhow!("field `{field}`: {e}"))?;
    if note.reorthonormalised {
        notes.push(format!(
            "{field}: rotation re-orthonormalised (max |RᵀR − I| was {:.4}, largest entry change {:.4})",
            note.deviation, note.max_entry_change
        ));
    }
    Ok(Isometry3::from_parts(
        Translation3::new(t[0][3], t[1][3], t[2][3]),
        UnitQuaternion::from_rotation_matrix(&rot),
    ))
}

pub(crate) fn mounting_of(
    kind: MountingKind,
    p: &Placement,
    prefix: &str,
    notes: &mut Vec<String>,
) -> Result<Mounting> {
    let (cam, board, cam_name, board_name) = p.pair(kind);
    let cam = cam.ok_or_else(|| anyhow!("field `{prefix}.{cam_name}` missing"))?;
    let board = board.ok_or_else(|| anyhow!("field `{prefix}.{board_name}` missing"))?;
    let cam = isometry(cam, &format!("{prefix}.{cam_name}"), notes)?;
    let board = isometry(board, &format!("{prefix}.{board_name}"), notes)?;
    Ok(match kind {
        MountingKind::EyeToHand => Mounting::eye_to_hand(cam, board.inverse()),
        MountingKind::EyeInHand => Mounting::eye_in_hand(cam, board.inverse()),
    })
}

fn matrix_json(t: &Isometry3<f64>) -> serde_json::Value {
    let m = t.to_homogeneous();
    json!(
        (0..4)
            .map(|r| (0..4).map(|c| m[(r, c)]).collect::<Vec<_>>())
            .collect::<Vec<_>>()
    )
}

/// θ_k, θ_z of every feature of a rig (pixel units).
pub fn rig_parameters(
    rig: &Rig,
) -> (
    Vec<nalgebra::SVector<f64, P1>>,
    Vec<nalgebra::SVector<f64, P2>>,
) {
    let m: &Matrix3x4<f64> = rig.projection_matrix();
    let xs = rig.unified_features();
    (
        xs.iter()
            .map(|x| regressor::kinematic_parameters(m, &x.coords))
            .collect(),
        xs.iter()
            .map(|x| regressor::depth_parameters(m, &x.coords))
            .collect(),
    )
}

/// The box obstacles of `[[obstacles]]`, in the base frame.
fn obstacles_of(sc: &Scenario, file: &str, notes: &mut Vec<String>) -> Result<Vec<BoxObstacle>> {
    let mut obstacles = Vec::new();
    for (i, o) in sc.obstacles.iter().enumerate() {
        obstacles.push(BoxObstacle {
            name: format!("obstacle{i}"),
            base_from_box: isometry(&o.pose, &format!("obstacles[{i}].pose"), notes)
                .with_context(|| file.to_string())?,
            half_extents: Vector3::from(o.half_extents),
        });
    }
    Ok(obstacles)
}

/// The rapier plant of `[plant]` at the initial state of `[robot]`.
/// The controller library's name for the scenario's mounting kind.
pub(crate) fn camera_mounting(kind: MountingKind) -> CameraMounting {
    match kind {
        MountingKind::EyeToHand => CameraMounting::EyeToHand,
        MountingKind::EyeInHand => CameraMounting::EyeInHand,
    }
}

/// The resolved JSON's robot entry: the URDF's joints and limits, and its link masses beside the
/// arm as built's.
fn robot_json(
    urdf: &std::path::Path,
    model: &RobotModel,
    true_model: &RobotModel,
) -> serde_json::Value {
    let masses = |m: &RobotModel| {
        m.links
            .iter()
            .skip(1)
            .map(|l| l.inertial.mass)
            .collect::<Vec<_>>()
    };
    json!({
        "urdf": urdf.display().to_string(),
        "name": model.name,
        "joints": model.joints.iter().map(|j| j.name.clone()).collect::<Vec<_>>(),
        "effort_limits": model.effort_limits(),
        "link_masses_urdf_kg": masses(model),
        "link_masses_as_built_kg": masses(true_model),
    })
}

/// The arm as built (`plant.as_built`): the URDF's link masses scaled and the mounted bodies
/// added to the last link; the URDF itself when the section is absent.
fn as_built_model(sc: &Scenario, model: &RobotModel, file: &str) -> Result<RobotModel> {
    let Some(ab) = &sc.plant.as_built else {
        return Ok(model.clone());
    };
    let mut out = match &ab.link_mass_scale {
        Some(scales) => model
            .with_link_mass_scales(scales)
            .with_context(|| format!("{file}: field `plant.as_built.link_mass_scale`"))?,
        None => model.clone(),
    };
    for m in &ab.mounted {
        let inertia = nalgebra::Matrix3::from_diagonal(&nalgebra::Vector3::from(
            m.inertia_kgm2.unwrap_or([0.0; 3]),
        ));
        out = out.with_tool_payload(m.mass_kg, Point3::from(m.com_m), inertia);
    }
    Ok(out)
}

fn initial_plant(sc: &Scenario, model: &RobotModel, file: &str) -> Result<Plant> {
    let plant_cfg = PlantConfig {
        dt: sc.plant.dt,
        substeps: sc.plant.substeps,
        damping: sc.plant.damping.clone(),
        friction: sc.plant.friction.clone(),
        armature: sc.plant.armature.clone(),
        clamp_to_effort_limits: sc.plant.clamp_to_effort_limits,
        enforce_position_limits: sc.plant.enforce_position_limits,
    };
    let mut plant =
        Plant::new(model, &plant_cfg).with_context(|| format!("{file}: field `plant`"))?;
    let dq0 = sc
        .robot
        .initial_dq
        .clone()
        .unwrap_or_else(|| vec![0.0; model.dof()]);
    plant
        .set_state(&sc.robot.initial_q, &dq0)
        .with_context(|| format!("{file}: field `robot`"))?;
    Ok(plant)
}

/// The camera sensor's settings; a continuous camera delivers every control update, at once.
fn sensor_config(sc: &Scenario) -> SensorConfig {
    let continuous = sc.sensor.continuous;
    SensorConfig {
        frame_rate_hz: if continuous {
            sc.controller.rate_hz
        } else {
            sc.sensor.frame_rate_hz
        },
        latency_frames: if continuous {
            0
        } else {
            sc.sensor.latency_frames as u32
        },
        noise_sigma_px: sc.sensor.noise_sigma_px,
        quantise: sc.sensor.quantise,
        drop_probability: sc.sensor.drop_probability,
    }
}

/// The desired trajectory: a Cartesian circle of the tool about its pose at centre_q.
fn desired_trajectory(
    sc: &Scenario,
    model: &RobotModel,
    rig: &Rig,
    file: &str,
) -> Result<CircleTrajectory> {
    let tr = &sc.trajectory;
    let centre = model
        .tool_pose(&tr.center_q)
        .with_context(|| format!("{file}: field `trajectory.center_q`"))?;
    let normal = match &tr.plane {
        CirclePlane::ImagePlane => {
            rig.base_from_camera(&tr.center_q)
                .map_err(|e| anyhow!("{e}"))?
                .rotation
                * Vector3::z()
        }
        CirclePlane::Normal(v) => Vector3::from(*v),
    };
    Ok(CircleTrajectory::new(
        centre, normal, tr.radius, tr.period, tr.phase,
    ))
}

/// The camera's entry of the resolved scenario.
fn camera_json(camera: &Camera) -> serde_json::Value {
    json!({
        "name": camera.name, "width": camera.width, "height": camera.height,
        "fx": camera.fx, "fy": camera.fy, "u0": camera.u0, "v0": camera.v0, "skew": camera.skew,
        "distortion": camera.distortion.map(|d| vec![d.k1, d.k2, d.p1, d.p2, d.k3]),
    })
}

/// The board's entry of the resolved scenario.
fn board_json(board: &Board) -> serde_json::Value {
    json!({
        "name": board.name,
        "features": board.features.iter().map(|f| json!({"name": f.name, "colour": f.colour, "position_in_board": [f.position.x, f.position.y, f.position.z]})).collect::<Vec<_>>(),
    })
}

/// The mounting's entry of the resolved scenario: both transforms with their meaning, and the
/// unified feature positions x_i.
fn mounting_json(
    spec_kind: MountingKind,
    mounting: &Mounting,
    kind: CameraMounting,
    rig: &Rig,
) -> serde_json::Value {
    json!({
        "kind": format!("{:?}", spec_kind),
        "camera_from_mount": matrix_json(&mounting.fixed),
        "camera_from_mount_meaning": match kind { CameraMounting::EyeToHand => "camera_from_base, T_b^c: p_camera = T p_base", CameraMounting::EyeInHand => "camera_from_tool, T_e^c: p_camera = T p_tool" },
        "board_in_feature_frame": matrix_json(&mounting.board),
        "board_in_feature_frame_meaning": match kind { CameraMounting::EyeToHand => "tool_from_board = (T_End^ColorBoard)^-1: p_tool = T p_board", CameraMounting::EyeInHand => "base_from_board = (T_b^B)^-1: p_base = T p_board" },
        "unified_features_x_i": rig.unified_features().iter().map(|x| [x.x, x.y, x.z]).collect::<Vec<_>>(),
    })
}

impl World {
    /// Builds the world of a loaded scenario, with the shipped schemes and its own controller.
    pub fn build(loaded: LoadedScenario) -> Result<Self> {
        Self::build_with(
            loaded,
            &ControllerRegistry::shipped(),
            ControllerChoice::Scheme,
        )
    }

    /// Builds the world of a loaded scenario, its scheme parsed by `registry`; its controller is
    /// the scheme's or the one `choice` gives.
    pub fn build_with(
        loaded: LoadedScenario,
        registry: &ControllerRegistry,
        choice: ControllerChoice,
    ) -> Result<Self> {
        let file = loaded.path.display().to_string();
        let sc = loaded.scenario.clone();
        let name = loaded
            .path
            .file_stem()
            .map(|s| s.to_string_lossy().into_owned())
            .unwrap_or_else(|| "scenario".into());
        let mut notes = Vec::new();
        let urdf = loaded.asset(&sc.robot.urdf);
        let model = RobotModel::from_urdf_file(&urdf)
            .with_context(|| format!("{file}: field `robot.urdf`"))?;
        let n = model.dof();
        if sc.robot.initial_q.len() != n {
            bail!(
                "{file}: field `robot.initial_q`: the robot has {n} joints, {} angles given",
                sc.robot.initial_q.len()
            );
        }
        let camera = Camera::from_toml_file(loaded.asset(&sc.camera.file))
            .with_context(|| format!("{file}: field `camera.file`"))?;
        let board = Board::from_toml_file(loaded.asset(&sc.board.file))
            .with_context(|| format!("{file}: field `board.file`"))?;
        let mounting = mounting_of(
            sc.mounting.kind,
            &sc.mounting.placement(),
            "mounting",
            &mut notes,
        )
        .with_context(|| file.clone())?;
        let rig = Rig::new(model.clone(), camera.clone(), board.clone(), mounting);
        let obstacles = obstacles_of(&sc, &file, &mut notes)?;
        let scene = OcclusionScene::new(rig.clone(), obstacles.clone());

        // The plant is the arm as built; the controller reads the URDF (`model`) alone.
        let true_model = as_built_model(&sc, &model, &file)?;
        let plant = initial_plant(&sc, &true_model, &file)?;

        let continuous = sc.sensor.continuous;
        let sensor_cfg = sensor_config(&sc);
        let sensor = CameraSensor::new(sensor_cfg, sc.seed)
            .with_context(|| format!("{file}: field `sensor`"))?;

        let trajectory = desired_trajectory(&sc, &model, &rig, &file)?;

        // Truth, for evaluation only.
        let (theta_k, theta_z) = rig_parameters(&rig);
        let truth = Truth {
            theta_d: true_model.inertial_parameters(),
            theta_k,
            theta_z,
        };

        // The controller: its scheme parsed once by the registry and built from the prior
        // (never the true camera: only the calibrated baseline gets the calibration); the
        // rendered camera's settings parsed once.
        let kind = camera_mounting(sc.mounting.kind);
        let compiled = crate::controllers::compile(
            registry,
            choice,
            &loaded,
            &model,
            (&camera, &board, &mounting),
            &mut notes,
        )?;
        let (controller, scheme) = (compiled.controller, compiled.scheme);
        let rendered_sensor = crate::compile::rendered_sensor(&sc.sensor, &loaded.path)?;
        let steps_per_control = (1.0 / (sc.controller.rate_hz * sc.plant.dt)).round() as usize;

        let resolved = json!({
            "testbed_version": env!("CARGO_PKG_VERSION"),
            "scenario_file": loaded.path.display().to_string(),
            "scenario": serde_json::to_value(&sc)?,
            "robot": robot_json(&urdf, &model, &true_model),
            "camera": camera_json(&camera),
            "board": board_json(&board),
            "mounting": mounting_json(sc.mounting.kind, &mounting, kind, &rig),
            "sensor": {
                "frame_rate_hz": sensor_cfg.frame_rate_hz, "latency_frames": sensor_cfg.latency_frames,
                "noise_sigma_px": sensor_cfg.noise_sigma_px, "quantise": sensor_cfg.quantise,
                "drop_probability": sensor_cfg.drop_probability, "continuous": continuous,
            },
            "rates": {
                "physics_dt_s": sc.plant.dt, "substeps": sc.plant.substeps,
                "control_rate_hz": sc.controller.rate_hz, "steps_per_control": steps_per_control,
            },
            "controller": crate::controllers::resolved_json(scheme.as_ref()),
            "seed": sc.seed,
            "duration_s": sc.duration,
            "notes": notes,
        });
        Ok(Self {
            name,
            loaded,
            model: true_model,
            plant,
            scene,
            obstacles,
            sensor,
            continuous_camera: continuous,
            controller,
            scheme,
            rendered_sensor,
            truth,
            trajectory,
            steps_per_control,
            resolved,
            notes,
        })
    }

    /// The true rig.
    pub fn rig(&self) -> &Rig {
        self.scene.rig()
    }
}
