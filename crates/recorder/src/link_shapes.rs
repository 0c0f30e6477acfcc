//! Geometry of one robot link.

use std::path::PathBuf;

use nalgebra::{Isometry3, Vector3};

use crate::Primitive;

/// The primitives that make up one robot link, all in the link frame, and the meshes that draw
/// it.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct LinkShapes {
    /// Human-readable link name (e.g. the URDF link name); shown as a label in the viewer.
    pub name: String,
    /// Primitives in the link frame (the occluders the rendered camera sees).
    pub primitives: Vec<Primitive>,
    /// Visual meshes (files Rerun reads: glTF, GLB, OBJ or STL), drawn beside the primitives,
    /// each its own entity so that either can be hidden in the viewer.
    pub meshes: Vec<LinkMesh>,
}

/// A mesh file drawn at a pose in its link's frame.
#[derive(Debug, Clone, PartialEq)]
pub struct LinkMesh {
    /// The file.
    pub path: PathBuf,
    /// Pose of the mesh's frame in the link frame.
    pub link_from_mesh: Isometry3<f64>,
    /// Scale per axis.
    pub scale: Vector3<f64>,
    /// Colour (RGBA 0-255) multiplied into the mesh's own, if any.
    pub rgba: Option<[u8; 4]>,
}
