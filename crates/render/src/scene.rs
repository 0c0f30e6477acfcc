//! What one frame shows: the camera and board poses and the arm's capsules, in the base frame.

use nalgebra::{Isometry3, Point3};
use vs_robot::{CollisionShape, RobotModel};
use vs_vision::Rig;

use crate::RenderError;

/// A capsule that hides what lies behind it, in the base (world) frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CapsuleOccluder {
    /// First end of the axis (m, base frame).
    pub a: Point3<f64>,
    /// Second end of the axis (m, base frame); equal to `a` for a ball.
    pub b: Point3<f64>,
    /// Radius (m).
    pub radius: f64,
    /// The robot link it belongs to, if any.
    pub link: Option<usize>,
}

/// The state of the world a frame is rendered from (all poses in the base frame).
#[derive(Clone, Debug, PartialEq)]
pub struct SceneState {
    /// Camera pose: z along the optical axis, x along u, y along v.
    pub base_from_camera: Isometry3<f64>,
    /// Board pose (features on its plane y = 0).
    pub base_from_board: Isometry3<f64>,
    /// Occluders: the arm's link capsules posed by the link poses.
    pub occluders: Vec<CapsuleOccluder>,
}

/// The robot's collision primitives posed by `base_from_link` (one pose per link, base first,
/// as [`RobotModel::link_poses`] gives them): capsules and balls become [`CapsuleOccluder`]s;
/// the number of other primitives (boxes, cylinders: not rendered) is returned beside them.
pub fn link_capsules(
    robot: &RobotModel,
    base_from_link: &[Isometry3<f64>],
) -> (Vec<CapsuleOccluder>, usize) {
    let mut out = Vec::new();
    let mut skipped = 0;
    for (i, (link, pose)) in robot.links.iter().zip(base_from_link).enumerate() {
        for s in &link.collision {
            match *s {
                CollisionShape::Capsule { a, b, radius } => out.push(CapsuleOccluder {
                    a: pose.transform_point(&a),
                    b: pose.transform_point(&b),
                    radius,
                    link: Some(i),
                }),
                CollisionShape::Ball { center, radius } => {
                    let c = pose.transform_point(&center);
                    out.push(CapsuleOccluder {
                        a: c,
                        b: c,
                        radius,
                        link: Some(i),
                    });
                }
                CollisionShape::Cuboid { .. } | CollisionShape::Cylinder { .. } => skipped += 1,
            }
        }
    }
    (out, skipped)
}

impl SceneState {
    /// The scene of `rig` at joint positions `q`: its camera and board poses and its robot's
    /// capsules (boxes and cylinders of the model are not drawn).
    pub fn from_rig(rig: &Rig, q: &[f64]) -> Result<Self, RenderError> {
        let poses = rig.robot().link_poses(q)?;
        Ok(Self {
            base_from_camera: rig.base_from_camera(q)?,
            base_from_board: rig.base_from_board(q)?,
            occluders: link_capsules(rig.robot(), &poses).0,
        })
    }

    /// The board's pose in the camera frame.
    pub fn camera_from_board(&self) -> Isometry3<f64> {
        self.base_from_camera.inverse() * self.base_from_board
    }
}
