//! Geometry of the target board carrying the image features.

use nalgebra::{Isometry3, Point3, Vector3};

/// The target board: a box plus coloured feature points, all in the board frame.
#[derive(Debug, Clone, PartialEq)]
pub struct BoardGeometry {
    /// Half extents of the board box.
    pub half_extents: Vector3<f64>,
    /// `board_from_box`: pose of the box centre in the board frame
    /// (identity when the board frame is the box centre).
    pub box_pose_in_board: Isometry3<f64>,
    /// Feature points in the board frame with their colour (sRGB). The index of a
    /// feature here is the index used in [`crate::SceneFrame::features`] and in
    /// [`crate::StaticScene::desired_image_paths`].
    pub features: Vec<(Point3<f64>, [u8; 3])>,
}

impl Default for BoardGeometry {
    fn default() -> Self {
        Self {
            half_extents: Vector3::new(0.1, 0.1, 0.005),
            box_pose_in_board: Isometry3::identity(),
            features: Vec::new(),
        }
    }
}
