//! Geometry of one robot link.

use crate::Primitive;

/// The primitives that make up one robot link, all in the link frame.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LinkShapes {
    /// Human-readable link name (e.g. the URDF link name); shown as a label in the viewer.
    pub name: String,
    /// Primitives in the link frame.
    pub primitives: Vec<Primitive>,
}
