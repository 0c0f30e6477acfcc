//! Collision/visual primitives of a robot link.

use nalgebra::{Isometry3, Point3, Vector3};

/// One geometric primitive, expressed in its link's frame (metres).
#[derive(Debug, Clone, PartialEq)]
pub enum Primitive {
    /// A capsule: the set of points within `radius` of the segment `a`–`b`.
    Capsule {
        /// First end point of the axis segment.
        a: Point3<f64>,
        /// Second end point of the axis segment.
        b: Point3<f64>,
        /// Radius.
        radius: f64,
    },
    /// An oriented box.
    Box {
        /// Half extents along the box's own axes.
        half_extents: Vector3<f64>,
        /// `link_from_box`: pose of the box centre and axes in the link frame.
        pose: Isometry3<f64>,
    },
    /// A sphere.
    Sphere {
        /// Centre in the link frame.
        center: Point3<f64>,
        /// Radius.
        radius: f64,
    },
}
