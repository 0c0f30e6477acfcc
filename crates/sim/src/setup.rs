//! From a scenario file to a runnable world: the plant and the camera hold the truth, the
//! controller gets only its prior, encoders and pixels.

use std::sync::Arc;

use anyhow::{Context, Result, anyhow, bail};
use nalgebra::{DVector, Isometry3, Matrix3x4, Point3, Translation3, UnitQuaternion, Vector3};
use serde_json::json;
use vs_control::regressor::{self, P1, P2};
use vs_plant::{Plant, PlantConfig};
use vs_robot::{CameraMounting, RobotModel};
use vs_scenario::{CirclePlane, LoadedScenario, MountingKind, Placement, Scenario, Transform3x4};
use vs_vision::{
    Board, BoxObstacle, Camera, CameraSensor, Mounting, OcclusionScene, Rig, SensorConfig,
    rotation_from_rows,
};

use crate::controllers::{BuildContext, ControllerRegistry, Scheme};
pub use crate::controllers::{ControllerPrior, prior_image_jacobian};
use crate::rendered::RenderedCamera;
use crate::sim::{Models, Rates};
use crate::trajectory::CircleTrajectory;
use vs_control::Controller;
use vs_control::baselines::Calibration;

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

/// The true (or believed) [`Mounting`] of a placement; errors name `prefix.FIELD`.
pub fn mounting_of(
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

/// The controller's prior rig: believed intrinsics, transforms and feature positions. The true
/// files give only what the prior keeps of them: the image size, the number of features, their
/// names and colours.
fn believed_rig(
    sc: &Scenario,
    model: &RobotModel,
    (camera, board): (&Camera, &Board),
    file: &str,
    notes: &mut Vec<String>,
) -> Result<Rig> {
    let prior = &sc.controller.prior;
    let prior_mounting = mounting_of(
        sc.mounting.kind,
        &prior.placement,
        "controller.prior.placement",
        notes,
    )
    .with_context(|| file.to_string())?;
    let mut prior_camera = camera.clone();
    [
        prior_camera.fx,
        prior_camera.fy,
        prior_camera.u0,
        prior_camera.v0,
    ] = prior.intrinsics;
    prior_camera.skew = 0.0;
    prior_camera.distortion = None;
    // The prior board keeps the true board's feature names, colours and body (for display and
    // matching the tracker's output); its positions are the prior's own.
    let mut prior_board = board.clone();
    let Some(f) = &prior.features else {
        bail!(
            "{file}: field `controller.prior.features`: {}",
            vs_scenario::PriorSpec::FEATURES_MISSING
        );
    };
    if f.len() != board.features.len() {
        bail!(
            "{file}: field `controller.prior.features`: {} given, the board has {}",
            f.len(),
            board.features.len()
        );
    }
    for (feat, p) in prior_board.features.iter_mut().zip(f) {
        feat.position = Point3::from(*p);
    }
    Ok(Rig::new(
        model.clone(),
        prior_camera,
        prior_board,
        prior_mounting,
    ))
}

/// The controller's prior of a scenario (the compile step's reading of `controller.prior`):
/// the URDF `model`, the believed rig, θ̂_d(0) = `dynamics_scale` × θ_d of the URDF and the
/// prior rig's θ̂_k(0), θ̂_z(0); of the true files only what [`believed_rig`] keeps.
fn controller_prior(
    loaded: &LoadedScenario,
    model: &RobotModel,
    files: (&Camera, &Board),
    notes: &mut Vec<String>,
) -> Result<ControllerPrior> {
    let file = loaded.path.display().to_string();
    let sc = &loaded.scenario;
    let rig = believed_rig(sc, model, files, &file, notes)?;
    Ok(ControllerPrior {
        model: model.clone(),
        mounting: camera_mounting(sc.mounting.kind),
        theta_kz0: rig_parameters(&rig),
        rig,
        theta_d0: model.inertial_parameters() * sc.controller.prior.dynamics_scale,
        rate_hz: sc.controller.rate_hz,
    })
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

impl Models {
    /// Compiles a loaded scenario with the shipped schemes ([`Self::build_with`]).
    pub fn build(loaded: &LoadedScenario) -> Result<Self> {
        Self::build_with(loaded, &ControllerRegistry::shipped())
    }

    /// Compiles a loaded scenario into the models of its runs: every file read, every
    /// section turned into its typed model once, the scheme by its kind's parser in
    /// `registry` (errors name the file and field); nothing of the scenario is read after
    /// this.
    pub fn build_with(loaded: &LoadedScenario, registry: &ControllerRegistry) -> Result<Self> {
        let file = loaded.path.display().to_string();
        let sc = &loaded.scenario;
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
        let obstacles = obstacles_of(sc, &file, &mut notes)?;
        let scene = OcclusionScene::new(rig.clone(), obstacles.clone());

        // The plant is the arm as built; the controller reads the URDF (`model`) alone.
        let true_model = as_built_model(sc, &model, &file)?;
        let plant = initial_plant(sc, &true_model, &file)?;

        let sensor_cfg = sensor_config(sc);
        let sensor = CameraSensor::new(sensor_cfg, sc.seed)
            .with_context(|| format!("{file}: field `sensor`"))?;

        let trajectory = desired_trajectory(sc, &model, &rig, &file)?;

        // Truth, for evaluation only.
        let (theta_k, theta_z) = rig_parameters(&rig);
        let truth = Truth {
            theta_d: true_model.inertial_parameters(),
            theta_k,
            theta_z,
        };

        // The controller's prior from `controller.prior` and the URDF alone (the true board
        // gives only its feature count, names and colours); then its scheme, parsed once by
        // the registry, builds the controller from it (the calibrated baseline alone is given
        // the true calibration).
        let prior = controller_prior(loaded, &model, (&camera, &board), &mut notes)?;
        let build = BuildContext {
            prior: &prior,
            initial_q: &sc.robot.initial_q,
            true_calibration: Calibration {
                intrinsics: [camera.fx, camera.fy, camera.u0, camera.v0],
                mounting: prior.mounting,
                camera_from_mount: mounting.fixed,
            },
            file: &loaded.path,
        };
        let (scheme, controller) = registry.compile(loaded, (n, board.features.len()), &build)?;
        let scheme: Arc<dyn Scheme> = scheme.into();
        let (rates, steps_per_control) = rates_of(loaded, controller.as_ref())?;
        crate::faults::check(&sc.faults, n, rig.feature_count()).with_context(|| file.clone())?;

        let mut resolved = resolved_json(
            loaded,
            (&urdf, &model, &true_model),
            (&camera, &board, &mounting, &rig),
            (&sensor_cfg, steps_per_control),
            scheme.as_ref(),
            &notes,
        )?;
        let rendered = rendered_camera(sc, &rig, &file, &mut resolved)?;
        Ok(Self {
            name,
            scenario_file: loaded.path.clone(),
            duration: sc.duration,
            model: true_model,
            urdf,
            armature: sc.plant.armature.clone(),
            plant,
            scene,
            obstacles,
            sensor,
            rendered,
            prior,
            initial_q: sc.robot.initial_q.clone(),
            scheme,
            initial_controller: controller,
            truth,
            trajectory,
            rates,
            faults: sc.faults.clone(),
            watchdog: sc.watchdog.clone(),
            recording: sc.recording.clone(),
            driver: sc.controller.driver.clone(),
            resolved,
            notes,
        })
    }

    /// Loads a scenario by name or path (under `root`) and compiles it.
    pub fn load(name_or_path: &str, root: &std::path::Path) -> Result<Self> {
        let path = vs_scenario::resolve(name_or_path, root)?;
        Self::build(&vs_scenario::load(&path, root)?)
    }
}

/// The time base of `loaded` (and its physics steps per control update); a split loop
/// (`update_on = "split"`) refused for a controller without the image and joint stages.
fn rates_of(loaded: &LoadedScenario, controller: &dyn Controller) -> Result<(Rates, usize)> {
    let sc = &loaded.scenario;
    let steps_per_control = (1.0 / (sc.controller.rate_hz * sc.plant.dt)).round() as usize;
    let rates = Rates {
        dt: sc.plant.dt,
        steps_per_control: steps_per_control as u64,
        continuous_camera: sc.sensor.continuous,
        control_on_frames: sc.controller.update_on == vs_scenario::UpdateOn::Frame,
        split_loop: sc.controller.update_on == vs_scenario::UpdateOn::Split,
    };
    if rates.split_loop && !controller.splits() {
        return Err(vs_scenario::ScenarioError::Invalid {
            file: loaded.path.clone(),
            field: "controller.update_on".into(),
            reason: format!(
                "\"split\" needs a controller with an image and a joint stage (the `ibuvs` scheme); `{}` has none",
                sc.controller.scheme.kind
            ),
        }
        .into());
    }
    Ok((rates, steps_per_control))
}

/// The fully resolved scenario (every default filled in, the files' contents, the controller's
/// units and parameters with their sources), for the trace's JSON.
fn resolved_json(
    loaded: &LoadedScenario,
    (urdf, model, true_model): (&std::path::Path, &RobotModel, &RobotModel),
    (camera, board, mounting, rig): (&Camera, &Board, &Mounting, &Rig),
    (sensor_cfg, steps_per_control): (&SensorConfig, usize),
    scheme: &dyn Scheme,
    notes: &[String],
) -> Result<serde_json::Value> {
    let sc = &loaded.scenario;
    let continuous = sc.sensor.continuous;
    let kind = camera_mounting(sc.mounting.kind);
    Ok(json!({
        "testbed_version": env!("CARGO_PKG_VERSION"),
        "scenario_file": loaded.path.display().to_string(),
        "scenario": serde_json::to_value(sc)?,
        "robot": robot_json(urdf, model, true_model),
        "camera": camera_json(camera),
        "board": board_json(board),
        "mounting": mounting_json(sc.mounting.kind, mounting, kind, rig),
        "sensor": {
            "frame_rate_hz": sensor_cfg.frame_rate_hz, "latency_frames": sensor_cfg.latency_frames,
            "noise_sigma_px": sensor_cfg.noise_sigma_px, "quantise": sensor_cfg.quantise,
            "drop_probability": sensor_cfg.drop_probability, "continuous": continuous,
        },
        "rates": {
            "physics_dt_s": sc.plant.dt, "substeps": sc.plant.substeps,
            "control_rate_hz": sc.controller.rate_hz, "steps_per_control": steps_per_control,
        },
        "controller": crate::controllers::resolved_json(scheme),
        "seed": sc.seed,
        "duration_s": sc.duration,
        "notes": notes,
    }))
}

/// With `sensor.kind = "rendered"`: the rendered camera of the true rig at the start, and its
/// every setting into the resolved scenario.
fn rendered_camera(
    sc: &Scenario,
    rig: &Rig,
    file: &str,
    resolved: &mut serde_json::Value,
) -> Result<Option<RenderedCamera>> {
    let Some(config) = crate::compile::rendered_sensor(&sc.sensor, std::path::Path::new(file))?
    else {
        return Ok(None);
    };
    let camera = RenderedCamera::new(&config, rig, sc.seed)
        .with_context(|| format!("{file}: field `sensor`"))?;
    if let Some(obj) = resolved.get_mut("sensor").and_then(|v| v.as_object_mut()) {
        obj.insert("kind".into(), json!("rendered"));
        obj.insert("rendered".into(), serde_json::to_value(&config)?);
        obj.insert(
            "render_seed".into(),
            json!(sc.seed ^ crate::rendered::RENDER_STREAM),
        );
    }
    Ok(Some(camera))
}
