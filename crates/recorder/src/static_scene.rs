//! Everything that does not change during a run.

use nalgebra::{Isometry3, Point2, Vector3};

use crate::{BoardGeometry, CameraGeometry, LinkShapes};

/// Data logged once, as static (timeless) Rerun data, by [`crate::RerunRecorder::log_static`].
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StaticScene {
    /// Per robot link, in the same order as [`crate::SceneFrame::link_poses`].
    pub link_shapes: Vec<LinkShapes>,
    /// The target board.
    pub board: BoardGeometry,
    /// Camera intrinsics.
    pub camera: CameraGeometry,
    /// Per feature, a closed polyline (pixels) of its desired image trajectory
    /// (e.g. a sampled circle). The recorder closes the loop itself; the first
    /// point need not be repeated at the end.
    pub desired_image_paths: Vec<Vec<Point2<f64>>>,
    /// Fixed obstacles: `world_from_box` pose and half extents.
    pub obstacles: Vec<(Isometry3<f64>, Vector3<f64>)>,
}
