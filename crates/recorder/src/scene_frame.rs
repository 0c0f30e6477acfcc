//! One snapshot of the moving scene.

use nalgebra::Isometry3;

use crate::FeatureView;

/// One snapshot of the scene, logged by [`crate::RerunRecorder::log_scene`]
/// (typically at the display rate, e.g. 30 Hz).
#[derive(Debug, Clone, PartialEq)]
pub struct SceneFrame {
    /// Simulated time, seconds.
    pub t: f64,
    /// `world_from_link` per link, same order as [`crate::StaticScene::link_shapes`].
    pub link_poses: Vec<Isometry3<f64>>,
    /// Camera pose (camera frame: x right, y down, z forward).
    pub world_from_camera: Isometry3<f64>,
    /// Board pose.
    pub world_from_board: Isometry3<f64>,
    /// Per feature, same order as [`crate::BoardGeometry::features`].
    pub features: Vec<FeatureView>,
}
