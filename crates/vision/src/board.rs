//! The colour board: the feature points x_board of Section V-A and the board's body.

use std::path::Path;

use nalgebra::{Isometry3, Point3, Translation3, Vector3};
use serde::{Deserialize, Serialize};

use crate::VisionError;
use crate::error::{finite, parse_toml, positive, read_file};

/// Which side of the feature plane y = 0 the features are printed on (the side a camera must
/// be on to see them). The board's box lies on the other side.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub enum FrontNormal {
    /// Features face +y; the box occupies −thickness ≤ y ≤ 0.
    #[serde(rename = "+y")]
    PlusY,
    /// Features face −y; the box occupies 0 ≤ y ≤ thickness.
    #[serde(rename = "-y")]
    MinusY,
}

impl FrontNormal {
    /// The outward normal of the front face, board frame.
    pub fn normal(self) -> Vector3<f64> {
        match self {
            Self::PlusY => Vector3::y(),
            Self::MinusY => -Vector3::y(),
        }
    }
}

/// One feature point: the centre of a coloured square.
#[derive(Clone, Debug, PartialEq)]
pub struct Feature {
    /// Label (its colour's name).
    pub name: String,
    /// sRGB colour of the square, for display.
    pub colour: [u8; 3],
    /// Position in the board frame (m).
    pub position: Point3<f64>,
}

/// The board as a box collider: x and z ranges in the board frame, its thickness behind the
/// feature plane y = 0, and which face is the front.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct BoardBody {
    /// x range (m), board frame.
    pub x: [f64; 2],
    /// z range (m), board frame.
    pub z: [f64; 2],
    /// Thickness behind the feature plane (m).
    pub thickness: f64,
    /// The printed side.
    pub front: FrontNormal,
}

impl BoardBody {
    /// Pose of the box centre in the board frame (axes aligned with the board's).
    pub fn board_from_box(&self) -> Isometry3<f64> {
        let y = -0.5 * self.thickness * self.front.normal().y;
        Isometry3::from_parts(
            Translation3::new(
                0.5 * (self.x[0] + self.x[1]),
                y,
                0.5 * (self.z[0] + self.z[1]),
            ),
            nalgebra::UnitQuaternion::identity(),
        )
    }

    /// Half extents of the box (m).
    pub fn half_extents(&self) -> Vector3<f64> {
        Vector3::new(
            0.5 * (self.x[1] - self.x[0]),
            0.5 * self.thickness,
            0.5 * (self.z[1] - self.z[0]),
        )
    }
}

/// The colour board: feature points in the board frame and its body.
#[derive(Clone, Debug, PartialEq)]
pub struct Board {
    /// Label (the file's `name`).
    pub name: String,
    /// Feature points, in the order the sensor reports them.
    pub features: Vec<Feature>,
    /// The box collider.
    pub body: BoardBody,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawFeature {
    name: String,
    colour: [u8; 3],
    position: [f64; 3],
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBody {
    x: [f64; 2],
    z: [f64; 2],
    thickness: f64,
    front: FrontNormal,
}

#[derive(Clone, Debug, Deserialize)]
#[serde(deny_unknown_fields)]
struct RawBoard {
    name: String,
    features: Vec<RawFeature>,
    body: RawBody,
}

/// Largest |y| (m) of a feature off the plane y = 0 accepted by validation.
const PLANE_TOLERANCE: f64 = 1e-9;

impl Board {
    /// Loads and validates a board file (see `assets/boards/colour_board.toml`).
    pub fn from_toml_file(path: impl AsRef<Path>) -> Result<Self, VisionError> {
        let path = path.as_ref();
        Self::from_toml_str(&read_file(path)?, &path.display().to_string())
    }

    /// Parses and validates board TOML; `source_name` labels errors.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Self, VisionError> {
        let raw: RawBoard = parse_toml(text, source_name)?;
        let board = Board {
            name: raw.name,
            features: raw
                .features
                .into_iter()
                .map(|f| Feature {
                    name: f.name,
                    colour: f.colour,
                    position: Point3::from(f.position),
                })
                .collect(),
            body: BoardBody {
                x: raw.body.x,
                z: raw.body.z,
                thickness: raw.body.thickness,
                front: raw.body.front,
            },
        };
        board.validate(source_name)?;
        Ok(board)
    }

    /// Checks: at least one feature, unique names, finite positions on the front face (y = 0)
    /// and inside the body's x and z ranges; ordered, finite ranges and a positive thickness.
    pub fn validate(&self, source_name: &str) -> Result<(), VisionError> {
        let b = &self.body;
        for (field, r) in [("body.x", b.x), ("body.z", b.z)] {
            finite(source_name, field, r[0])?;
            finite(source_name, field, r[1])?;
            if r[0] >= r[1] {
                return Err(VisionError::invalid(
                    source_name,
                    field,
                    format!(
                        "range [{}, {}] is empty: the first bound must be below the second",
                        r[0], r[1]
                    ),
                ));
            }
        }
        positive(source_name, "body.thickness", b.thickness)?;
        if self.features.is_empty() {
            return Err(VisionError::invalid(
                source_name,
                "features",
                "the board needs at least one feature",
            ));
        }
        for (i, f) in self.features.iter().enumerate() {
            let field = format!("features[{i}].position");
            for v in f.position.iter() {
                finite(source_name, &field, *v)?;
            }
            if f.position.y.abs() > PLANE_TOLERANCE {
                return Err(VisionError::invalid(
                    source_name,
                    field,
                    format!(
                        "feature `{}` has y = {}: features lie on the front face y = 0",
                        f.name, f.position.y
                    ),
                ));
            }
            let inside = |r: [f64; 2], v: f64| v >= r[0] && v <= r[1];
            if !inside(b.x, f.position.x) || !inside(b.z, f.position.z) {
                return Err(VisionError::invalid(
                    source_name,
                    field,
                    format!(
                        "feature `{}` at x = {}, z = {} is off the board (body.x {:?}, body.z {:?})",
                        f.name, f.position.x, f.position.z, b.x, b.z
                    ),
                ));
            }
            if self.features[..i].iter().any(|g| g.name == f.name) {
                return Err(VisionError::invalid(
                    source_name,
                    format!("features[{i}].name"),
                    format!("two features are named `{}`", f.name),
                ));
            }
        }
        Ok(())
    }

    /// Feature positions in the board frame (m).
    pub fn feature_points(&self) -> Vec<Point3<f64>> {
        self.features.iter().map(|f| f.position).collect()
    }
}
