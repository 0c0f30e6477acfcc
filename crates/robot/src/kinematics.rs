//! Forward kinematics, pose derivatives and the unified camera model's T(q) (paper Table 1).

use nalgebra::{DMatrix, Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};

use crate::{RobotModel, RobotModelError};

/// Which frame the camera is fixed in; selects T(q) and the frame of x_i in (20) (Table 1).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum CameraMounting {
    /// Camera fixed in the world, features on the end-effector: T(q) = T_e^b (tool → base), x_i in
    /// the tool frame, M̄ = Ω[R_b^c | P_b^c].
    EyeToHand,
    /// Camera on the end-effector, features fixed in the world: T(q) = T_b^e (base → tool), x_i in
    /// the base frame, M̄ = Ω[R_e^c | P_e^c].
    EyeInHand,
}

/// A pose T = [R P; 0 1] with its partial derivatives ∂R/∂q_j, ∂P/∂q_j (used in (11), (14), (23)).
#[derive(Clone, Debug, PartialEq)]
pub struct PoseDerivatives {
    /// Rotation R(q).
    pub r: Matrix3<f64>,
    /// Translation P(q).
    pub p: Vector3<f64>,
    /// ∂R/∂q_j, one per joint.
    pub dr: Vec<Matrix3<f64>>,
    /// ∂P/∂q_j, one per joint.
    pub dp: Vec<Vector3<f64>>,
}

impl PoseDerivatives {
    /// The pose as an isometry.
    pub fn isometry(&self) -> Isometry3<f64> {
        let rot = nalgebra::Rotation3::from_matrix_unchecked(self.r);
        Isometry3::from_parts(
            Translation3::from(self.p),
            UnitQuaternion::from_rotation_matrix(&rot),
        )
    }

    /// Maps a point: R x + P.
    pub fn apply(&self, x: &Point3<f64>) -> Vector3<f64> {
        self.r * x.coords + self.p
    }

    /// ∂(R x + P)/∂q, a 3 × n matrix (the bracket of (23)).
    pub fn point_jacobian(&self, x: &Point3<f64>) -> DMatrix<f64> {
        let n = self.dr.len();
        let mut j = DMatrix::zeros(3, n);
        for k in 0..n {
            let col = self.dr[k] * x.coords + self.dp[k];
            j.fixed_view_mut::<3, 1>(0, k).copy_from(&col);
        }
        j
    }
}

fn skew(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

impl RobotModel {
    /// Poses of every link in the base frame, `base_from_link[i]`, base (identity) first.
    pub fn link_poses(&self, q: &[f64]) -> Result<Vec<Isometry3<f64>>, RobotModelError> {
        self.check_len("q", q.len())?;
        let mut out = Vec::with_capacity(self.links.len());
        let mut t = Isometry3::identity();
        out.push(t);
        for (j, &qj) in self.joints.iter().zip(q) {
            t = t * j.parent_from_joint * UnitQuaternion::from_axis_angle(&j.axis, qj);
            out.push(t);
        }
        Ok(out)
    }

    /// Pose of the tool (end-effector) frame in the base frame, T_e^b(q).
    pub fn tool_pose(&self, q: &[f64]) -> Result<Isometry3<f64>, RobotModelError> {
        // `link_poses`' products in its order, without its Vec (the loop asks at every step).
        self.check_len("q", q.len())?;
        let mut t = Isometry3::identity();
        for (j, &qj) in self.joints.iter().zip(q) {
            t = t * j.parent_from_joint * UnitQuaternion::from_axis_angle(&j.axis, qj);
        }
        Ok(t * self.last_link_from_tool)
    }

    /// Joint axes and origins in the base frame: (origin of joint i, unit axis of joint i).
    pub(crate) fn joint_axes(
        poses: &[Isometry3<f64>],
        model: &RobotModel,
    ) -> Vec<(Point3<f64>, Vector3<f64>)> {
        model
            .joints
            .iter()
            .enumerate()
            .map(|(i, j)| {
                let t = &poses[i + 1];
                (
                    Point3::from(t.translation.vector),
                    t.rotation * j.axis.into_inner(),
                )
            })
            .collect()
    }

    /// T_e^b(q) with ∂R/∂q_j = [z_j]× R and ∂P/∂q_j = z_j × (P − o_j) (revolute joints).
    pub fn tool_pose_derivatives(&self, q: &[f64]) -> Result<PoseDerivatives, RobotModelError> {
        let poses = self.link_poses(q)?;
        let tool = poses[poses.len() - 1] * self.last_link_from_tool;
        let r = *tool.rotation.to_rotation_matrix().matrix();
        let p = tool.translation.vector;
        let axes = Self::joint_axes(&poses, self);
        let dr = axes.iter().map(|(_, z)| skew(z) * r).collect();
        let dp = axes.iter().map(|(o, z)| z.cross(&(p - o.coords))).collect();
        Ok(PoseDerivatives { r, p, dr, dp })
    }

    /// The unified model's T(q) of (20) and Table 1 with its derivatives: T_e^b for eye-to-hand,
    /// its inverse T_b^e = [Rᵀ, −RᵀP] for eye-in-hand (∂Rᵀ = (∂R)ᵀ, ∂(−RᵀP) = −(∂R)ᵀP − Rᵀ∂P).
    pub fn unified_transform(
        &self,
        q: &[f64],
        mounting: CameraMounting,
    ) -> Result<PoseDerivatives, RobotModelError> {
        let t = self.tool_pose_derivatives(q)?;
        Ok(match mounting {
            CameraMounting::EyeToHand => t,
            CameraMounting::EyeInHand => {
                let rt = t.r.transpose();
                PoseDerivatives {
                    r: rt,
                    p: -rt * t.p,
                    dr: t.dr.iter().map(|d| d.transpose()).collect(),
                    dp: t
                        .dr
                        .iter()
                        .zip(&t.dp)
                        .map(|(d, dp)| -(d.transpose() * t.p) - rt * dp)
                        .collect(),
                }
            }
        })
    }

    /// Geometric Jacobian of the tool frame in the base frame: rows 0-2 linear velocity of the tool
    /// origin, rows 3-5 angular velocity.
    pub fn geometric_jacobian(&self, q: &[f64]) -> Result<DMatrix<f64>, RobotModelError> {
        let poses = self.link_poses(q)?;
        let tool = poses[poses.len() - 1] * self.last_link_from_tool;
        let p = tool.translation.vector;
        let mut j = DMatrix::zeros(6, self.dof());
        for (k, (o, z)) in Self::joint_axes(&poses, self).iter().enumerate() {
            j.fixed_view_mut::<3, 1>(0, k)
                .copy_from(&z.cross(&(p - o.coords)));
            j.fixed_view_mut::<3, 1>(3, k).copy_from(z);
        }
        Ok(j)
    }
}
