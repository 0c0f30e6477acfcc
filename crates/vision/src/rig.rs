//! The true camera-board-robot geometry, projected through the unified model (20) of Table 1.

use nalgebra::{Isometry3, Matrix3x4, Point2, Point3, Vector2, Vector4};
use vs_robot::{CameraMounting, PoseDerivatives, RobotModel};

use crate::{Board, Camera, VisionError};

/// Smallest depth (m) at which a point counts as in front of the camera.
pub const NEAR_PLANE: f64 = 1e-3;

/// How camera and board are attached, as data: the same two transforms in both configurations,
/// read through Table 1.
///
/// | `kind` | `fixed` (constant part of M̄ = Ω[R\|P]) | `board` (frame of x_i ← board) | T(q) |
/// |---|---|---|---|
/// | [`CameraMounting::EyeToHand`] | T_b^c = camera_from_base | tool_from_board | T_e^b (tool → base) |
/// | [`CameraMounting::EyeInHand`] | T_e^c = camera_from_tool | base_from_board | T_b^e (base → tool) |
///
/// Transforms map coordinates, `a_from_b · p_in_b = p_in_a` (NOTES §5: p_to = T_from^to p_from).
/// Call the frame T(q) acts on the *feature frame* (ETH: tool, EIH: base) and the frame it maps
/// into the *mount frame* (ETH: base, EIH: tool): then x_i = board · p_board, and the camera
/// sees camera_from_feature = fixed · T(q), one expression for both configurations.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Mounting {
    /// Which configuration of Table 1.
    pub kind: CameraMounting,
    /// camera_from_mount: T_b^c (ETH) or T_e^c (EIH).
    pub fixed: Isometry3<f64>,
    /// feature_frame_from_board: where the board sits in the frame T(q) acts on; tool_from_board
    /// (ETH, the board rides on the end-effector) or base_from_board (EIH, the board is fixed in
    /// the world).
    pub board: Isometry3<f64>,
}

impl Mounting {
    /// Eye-to-hand: a fixed camera (`camera_from_base` = T_b^c), the board on the end-effector.
    pub fn eye_to_hand(camera_from_base: Isometry3<f64>, tool_from_board: Isometry3<f64>) -> Self {
        Self {
            kind: CameraMounting::EyeToHand,
            fixed: camera_from_base,
            board: tool_from_board,
        }
    }

    /// Eye-in-hand: the camera on the end-effector (`camera_from_tool` = T_e^c), the board fixed.
    pub fn eye_in_hand(camera_from_tool: Isometry3<f64>, base_from_board: Isometry3<f64>) -> Self {
        Self {
            kind: CameraMounting::EyeInHand,
            fixed: camera_from_tool,
            board: base_from_board,
        }
    }
}

/// What the ideal camera sees of one feature at one configuration.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Projection {
    /// Pixel (u, v) of z [y; 1] = M̄ T(q) [x; 1] (20), with the lens distortion if the camera has
    /// one. Meaningful only when `in_front`; NaN when the depth is exactly 0.
    pub pixel: Point2<f64>,
    /// Depth z of (21) (m), along the optical axis; negative behind the camera.
    pub depth: f64,
    /// depth > [`NEAR_PLANE`].
    pub in_front: bool,
    /// `in_front` and the pixel inside the image ([`Camera::contains_pixel`]).
    pub in_image: bool,
}

/// The true geometry of a set-up: robot, camera, board and mounting, with the unified model's
/// x_i and M̄ = Ω[R|P] (Table 1) precomputed. Immutable; one per set-up.
#[derive(Clone, Debug)]
pub struct Rig {
    robot: RobotModel,
    camera: Camera,
    board: Board,
    mounting: Mounting,
    features: Vec<Point3<f64>>,
    m_bar: Matrix3x4<f64>,
}

impl Rig {
    /// Builds the rig and precomputes x_i = board · p_board (ETH: tool frame, EIH: base frame)
    /// and M̄ = Ω [R | P] of `mounting.fixed` (Table 1).
    pub fn new(robot: RobotModel, camera: Camera, board: Board, mounting: Mounting) -> Self {
        let features = board
            .features
            .iter()
            .map(|f| mounting.board.transform_point(&f.position))
            .collect();
        let mut rp = Matrix3x4::zeros();
        rp.fixed_view_mut::<3, 3>(0, 0)
            .copy_from(mounting.fixed.rotation.to_rotation_matrix().matrix());
        rp.fixed_view_mut::<3, 1>(0, 3)
            .copy_from(&mounting.fixed.translation.vector);
        let m_bar = camera.intrinsics() * rp;
        Self {
            robot,
            camera,
            board,
            mounting,
            features,
            m_bar,
        }
    }

    /// The robot (true kinematics).
    pub fn robot(&self) -> &RobotModel {
        &self.robot
    }

    /// The camera.
    pub fn camera(&self) -> &Camera {
        &self.camera
    }

    /// The board.
    pub fn board(&self) -> &Board {
        &self.board
    }

    /// The mounting.
    pub fn mounting(&self) -> &Mounting {
        &self.mounting
    }

    /// The unified x_i of (20): features in the tool frame (ETH) or the base frame (EIH).
    pub fn unified_features(&self) -> &[Point3<f64>] {
        &self.features
    }

    /// M̄ = Ω [R | P] of (20) and Table 1 (3 × 4).
    pub fn projection_matrix(&self) -> &Matrix3x4<f64> {
        &self.m_bar
    }

    /// Number of features.
    pub fn feature_count(&self) -> usize {
        self.features.len()
    }

    /// T(q) of Table 1 with its derivatives, from the robot model.
    pub fn unified_transform(&self, q: &[f64]) -> Result<PoseDerivatives, VisionError> {
        Ok(self.robot.unified_transform(q, self.mounting.kind)?)
    }

    /// Projects every feature by (20): z [y; 1] = M̄ T(q) [x; 1], z of (21).
    pub fn project(&self, q: &[f64]) -> Result<Vec<Projection>, VisionError> {
        let mut out = Vec::with_capacity(self.features.len());
        self.project_each(q, |_, p| out.push(p))?;
        Ok(out)
    }

    /// [`Self::project`] handing each feature's projection to `f` (index, projection), with
    /// no allocation: the loop's truth at every step.
    pub fn project_each(
        &self,
        q: &[f64],
        mut f: impl FnMut(usize, Projection),
    ) -> Result<(), VisionError> {
        // T(q) alone: the projection needs no derivatives.
        let tool = self.robot.tool_pose(q)?;
        let pose = match self.mounting.kind {
            CameraMounting::EyeToHand => tool,
            CameraMounting::EyeInHand => tool.inverse(),
        };
        let t = PoseDerivatives {
            r: *pose.rotation.to_rotation_matrix().matrix(),
            p: pose.translation.vector,
            dr: Vec::new(),
            dp: Vec::new(),
        };
        for i in 0..self.features.len() {
            f(i, self.project_feature_with(&t, i));
        }
        Ok(())
    }

    /// (20) for a given T(q), one code path for both configurations.
    pub fn project_with(&self, t: &PoseDerivatives) -> Vec<Projection> {
        (0..self.features.len())
            .map(|i| self.project_feature_with(t, i))
            .collect()
    }

    /// (20) for feature `i` (panics if there is no such feature: callers iterate
    /// `0..feature_count()`).
    pub fn project_feature_with(&self, t: &PoseDerivatives, i: usize) -> Projection {
        let v = t.apply(&self.features[i]);
        let h = self.m_bar * Vector4::new(v.x, v.y, v.z, 1.0);
        self.projection_from_homogeneous(h.x, h.y, h.z)
    }

    /// From z [y; 1] to a [`Projection`], applying the lens distortion (if any) in normalised
    /// coordinates Ω⁻¹ [y; 1].
    fn projection_from_homogeneous(&self, hu: f64, hv: f64, z: f64) -> Projection {
        let ideal = if z == 0.0 {
            Point2::new(f64::NAN, f64::NAN)
        } else {
            Point2::new(hu / z, hv / z)
        };
        let pixel = match &self.camera.distortion {
            Some(_) if z != 0.0 => {
                let n: Vector2<f64> = self.camera.normalised_from_pixel(ideal);
                self.camera.pixel_from_normalised(n)
            }
            _ => ideal,
        };
        let in_front = z > NEAR_PLANE;
        Projection {
            pixel,
            depth: z,
            in_front,
            in_image: in_front && self.camera.contains_pixel(&pixel),
        }
    }

    /// (base_from_mount, base_from_feature_frame) at q: (identity, tool) for ETH, (tool,
    /// identity) for EIH. The only place the configuration is looked at outside T(q).
    pub fn moving_frames(
        &self,
        q: &[f64],
    ) -> Result<(Isometry3<f64>, Isometry3<f64>), VisionError> {
        Ok(self.moving_frames_at_tool(&self.robot.tool_pose(q)?))
    }

    /// [`Self::moving_frames`] for a known base_from_tool pose (no forward kinematics).
    pub fn moving_frames_at_tool(&self, tool: &Isometry3<f64>) -> (Isometry3<f64>, Isometry3<f64>) {
        match self.mounting.kind {
            CameraMounting::EyeToHand => (Isometry3::identity(), *tool),
            CameraMounting::EyeInHand => (*tool, Isometry3::identity()),
        }
    }

    /// Pose of the camera in the base frame at q (z along the optical axis, y down the image).
    pub fn base_from_camera(&self, q: &[f64]) -> Result<Isometry3<f64>, VisionError> {
        Ok(self.base_from_camera_at_tool(&self.robot.tool_pose(q)?))
    }

    /// [`Self::base_from_camera`] for a known base_from_tool pose.
    pub fn base_from_camera_at_tool(&self, tool: &Isometry3<f64>) -> Isometry3<f64> {
        let (mount, _) = self.moving_frames_at_tool(tool);
        mount * self.mounting.fixed.inverse()
    }

    /// Pose of the board in the base frame at q.
    pub fn base_from_board(&self, q: &[f64]) -> Result<Isometry3<f64>, VisionError> {
        let (_, features) = self.moving_frames(q)?;
        Ok(features * self.mounting.board)
    }

    /// Feature points in the base frame at q.
    pub fn features_in_base(&self, q: &[f64]) -> Result<Vec<Point3<f64>>, VisionError> {
        let (_, frame) = self.moving_frames(q)?;
        Ok(self
            .features
            .iter()
            .map(|x| frame.transform_point(x))
            .collect())
    }
}
