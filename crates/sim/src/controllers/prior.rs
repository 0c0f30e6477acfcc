//! The controller's prior: what a controller of a scenario may know besides its inputs (the
//! kinematic model, the mounting kind, the believed rig of `controller.prior`, θ̂_d(0)).

use anyhow::Result;
use nalgebra::{DVector, SVector};
use vs_control::regressor::{P1, P2};
use vs_robot::{CameraMounting, RobotModel};
use vs_vision::Rig;

use crate::setup::rig_parameters;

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
    /// θ̂_k(0), θ̂_z(0): θ_k, θ_z of the prior rig's features (its units), the IBUVS schemes'
    /// initial estimates.
    pub theta_kz0: (Vec<SVector<f64, P1>>, Vec<SVector<f64, P2>>),
}

impl ControllerPrior {
    /// [`prior_image_jacobian`] at `q`.
    pub fn image_jacobian(&self, q: &[f64]) -> Result<nalgebra::DMatrix<f64>> {
        prior_image_jacobian(&self.rig, self.mounting, q)
    }

    /// Gravity torques g(q) of the dynamics prior θ̂_d(0) (N·m).
    pub fn gravity(&self, q: &[f64]) -> Result<DVector<f64>> {
        Ok(self.model.gravity_torques(q, &self.theta_d0)?)
    }
}
