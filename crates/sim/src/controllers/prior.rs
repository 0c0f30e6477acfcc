//! The controller's prior: what a controller of a scenario may know besides its inputs (the
//! kinematic model, the mounting kind, the believed rig of `controller.prior`, θ̂_d(0)).

use anyhow::{Context, Result, bail};
use nalgebra::{DVector, Point3};
use vs_robot::{CameraMounting, RobotModel};
use vs_scenario::{LoadedScenario, Scenario};
use vs_vision::{Board, Camera, Rig};

use crate::setup::{camera_mounting, mounting_of, rig_parameters};

/// The controller's prior rig: believed intrinsics, transforms and feature positions. The true
/// files give only what the prior keeps of them: the image size, the number of features, their
/// names and colours.
pub fn believed_rig(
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

/// The image Jacobian D̂/ẑ (22) of the controller's prior rig at `q`: 2 rows per feature (u, v),
/// one column per joint, px/rad. The Broyden baseline's J0 (at q(0)), and what a controller
/// written outside the testbed may start from ([`ControllerPrior`]): built from the prior's
/// intrinsics, placement and features only, never from the true camera.
pub fn prior_image_jacobian(
    prior_rig: &Rig,
    kind: CameraMounting,
    q: &[f64],
) -> Result<nalgebra::DMatrix<f64>> {
    use vs_control::regressor;
    let model = prior_rig.robot();
    let n = model.dof();
    let (theta_k0, theta_z0) = rig_parameters(prior_rig);
    let t = model.unified_transform(q, kind)?;
    let proj = prior_rig.project_with(&t);
    let mut j = nalgebra::DMatrix::zeros(2 * theta_k0.len(), n);
    for (i, (tk, tz)) in theta_k0.iter().zip(&theta_z0).enumerate() {
        let px = [proj[i].pixel.x, proj[i].pixel.y];
        let (d, _) = regressor::jacobians(&t, px, tk);
        let z = (regressor::depth_row(&t.r, &t.p) * tz)[0];
        j.view_mut((2 * i, 0), (2, n)).copy_from(&(d / z));
    }
    Ok(j)
}

/// What a controller of a scenario may know besides its inputs: the robot's kinematic model, the
/// camera mounting kind, the prior rig (believed intrinsics, placement, features:
/// `controller.prior`) and the dynamics prior θ̂_d(0) = `controller.prior.dynamics_scale` × θ_d
/// of the URDF; every scheme's controller is built from it (the Python package's too). Nothing
/// of the true camera or board.
#[derive(Clone, Debug)]
pub struct ControllerPrior {
    /// The kinematic model (URDF).
    pub model: RobotModel,
    /// Eye-to-hand or eye-in-hand.
    pub mounting: CameraMounting,
    /// The prior rig.
    pub rig: Rig,
    /// θ̂_d(0).
    pub theta_d0: DVector<f64>,
    /// Control rate (Hz).
    pub rate_hz: f64,
}

impl ControllerPrior {
    /// The prior of a loaded scenario, reading its URDF, camera and board files; errors name the
    /// file and field.
    pub fn of(loaded: &LoadedScenario) -> Result<Self> {
        let file = loaded.path.display().to_string();
        let sc = &loaded.scenario;
        let model = RobotModel::from_urdf_file(loaded.asset(&sc.robot.urdf))
            .with_context(|| format!("{file}: field `robot.urdf`"))?;
        let camera = Camera::from_toml_file(loaded.asset(&sc.camera.file))
            .with_context(|| format!("{file}: field `camera.file`"))?;
        let board = Board::from_toml_file(loaded.asset(&sc.board.file))
            .with_context(|| format!("{file}: field `board.file`"))?;
        Self::from_files(loaded, &model, (&camera, &board), &mut Vec::new())
    }

    /// The prior of a loaded scenario whose URDF `model`, camera and board files are read.
    pub fn from_files(
        loaded: &LoadedScenario,
        model: &RobotModel,
        files: (&Camera, &Board),
        notes: &mut Vec<String>,
    ) -> Result<Self> {
        let file = loaded.path.display().to_string();
        let sc = &loaded.scenario;
        let rig = believed_rig(sc, model, files, &file, notes)?;
        Ok(Self {
            model: model.clone(),
            mounting: camera_mounting(sc.mounting.kind),
            rig,
            theta_d0: model.inertial_parameters() * sc.controller.prior.dynamics_scale,
            rate_hz: sc.controller.rate_hz,
        })
    }

    /// [`prior_image_jacobian`] at `q`.
    pub fn image_jacobian(&self, q: &[f64]) -> Result<nalgebra::DMatrix<f64>> {
        prior_image_jacobian(&self.rig, self.mounting, q)
    }

    /// Gravity torques g(q) of the dynamics prior θ̂_d(0) (N·m).
    pub fn gravity(&self, q: &[f64]) -> Result<DVector<f64>> {
        Ok(self.model.gravity_torques(q, &self.theta_d0)?)
    }
}
