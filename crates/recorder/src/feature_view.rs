//! The state of one image feature at one instant.

use nalgebra::{Point2, Point3};

/// What the camera sees of one feature at one instant (pixels unless stated).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FeatureView {
    /// Measured (noisy, possibly delayed) image position; `None` when not measured.
    pub measured_px: Option<Point2<f64>>,
    /// Noise-free projection; `None` when behind the camera.
    pub true_px: Option<Point2<f64>>,
    /// Desired image position at this instant.
    pub desired_px: Point2<f64>,
    /// Whether the feature is visible (in the image and not occluded).
    pub visible: bool,
    /// Feature position in the world frame, metres.
    pub p_in_world: Point3<f64>,
}
