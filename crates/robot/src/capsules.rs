//! The capsule sidecar: exact capsule collision shapes kept in a TOML file beside a URDF.
//!
//! The URDF specification has no capsule geometry (urdfdom, and so ROS, `check_urdf` and
//! Pinocchio, reject `<capsule>`), so a standard URDF carries a capsule as its exact equivalent, a
//! `<cylinder>` with a `<sphere>` at each end. The occlusion rays want the capsule itself (one
//! primitive, the same one the scene has always used), so [`RobotModel::from_urdf_file`] looks for
//! `<stem>.capsules.toml` beside `<stem>.urdf` ([`RobotModel::capsule_sidecar_path`]) and, when it
//! is there, gives every link it names the capsules it lists instead of that link's URDF
//! `<collision>` elements. Without a sidecar the URDF's own (standard) shapes are used.
//!
//! The format, one table per capsule, in the link's URDF frame:
//!
//! ```toml
//! [[capsule]]
//! link = "link_2"                               # URDF link whose frame the numbers are in
//! xyz = [0.0, -0.145, 0.0]                      # centre of the segment (m)
//! rpy = [1.5707963267948966, 0.0, 0.0]          # URDF roll-pitch-yaw (rad); the axis is local z
//! length = 0.29                                 # distance between the end-sphere centres (m)
//! radius = 0.035                                # (m)
//! ```
//!
//! The segment ends are `xyz ∓ R(rpy)·(0, 0, length/2)`, computed exactly as for a `<capsule>`
//! (urdf-rs's extension) or a `<cylinder>` with the same origin and length.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{Isometry3, Point3};

use crate::RobotModelError;
use crate::model::{CollisionShape, RobotModel};
use crate::urdf::{MAX_MAGNITUDE, pose_from};

/// What [`RobotModel::capsule_sidecar_path`] puts in place of the URDF's extension.
pub const CAPSULE_SIDECAR_EXTENSION: &str = "capsules.toml";

impl RobotModel {
    /// Where [`RobotModel::from_urdf_file`] looks for the capsule sidecar of `urdf`: the same path
    /// with its extension replaced by `capsules.toml` (`m1n6s200.urdf` → `m1n6s200.capsules.toml`).
    pub fn capsule_sidecar_path(urdf: impl AsRef<Path>) -> PathBuf {
        urdf.as_ref().with_extension(CAPSULE_SIDECAR_EXTENSION)
    }
}

/// The capsule between `pose · (0, 0, ∓length/2)`: the one computation for URDF capsules and
/// sidecar capsules alike.
pub(crate) fn capsule(pose: &Isometry3<f64>, length: f64, radius: f64) -> CollisionShape {
    let half = 0.5 * length;
    CollisionShape::Capsule {
        a: pose.transform_point(&Point3::new(0.0, 0.0, -half)),
        b: pose.transform_point(&Point3::new(0.0, 0.0, half)),
        radius,
    }
}

/// A parsed sidecar: capsules per link name, in file order.
#[derive(Debug)]
pub(crate) struct Sidecar {
    /// The file, as errors name it.
    pub(crate) path: PathBuf,
    /// Capsules by link, with the index of the first `[[capsule]]` naming each link.
    pub(crate) by_link: BTreeMap<String, (usize, Vec<CollisionShape>)>,
}

fn err(path: &Path, field: impl Into<String>, reason: impl Into<String>) -> RobotModelError {
    RobotModelError::Sidecar {
        path: path.to_path_buf(),
        field: field.into(),
        reason: reason.into(),
    }
}

/// Reads the sidecar of `urdf` if there is one: `Ok(None)` when the file does not exist.
pub(crate) fn read_sidecar(urdf: &Path) -> Result<Option<Sidecar>, RobotModelError> {
    let path = RobotModel::capsule_sidecar_path(urdf);
    match std::fs::read_to_string(&path) {
        Ok(text) => parse_sidecar(&text, &path).map(Some),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Ok(None),
        Err(e) => Err(err(&path, "(file)", format!("cannot read: {e}"))),
    }
}

/// Parses sidecar text; `path` labels errors.
pub(crate) fn parse_sidecar(text: &str, path: &Path) -> Result<Sidecar, RobotModelError> {
    let table: toml::Table = toml::from_str(text).map_err(|e| {
        err(
            path,
            "(syntax)",
            format!("not valid TOML: {}", e.to_string().trim_end()),
        )
    })?;
    if let Some(key) = table.keys().find(|k| k.as_str() != "capsule") {
        return Err(err(
            path,
            key.as_str(),
            "unknown key (the file holds only [[capsule]] tables)",
        ));
    }
    let mut by_link: BTreeMap<String, (usize, Vec<CollisionShape>)> = BTreeMap::new();
    for (i, entry) in capsule_entries(&table, path)?.iter().enumerate() {
        let (link, shape) = parse_capsule(entry, i, path)?;
        by_link
            .entry(link)
            .or_insert_with(|| (i, Vec::new()))
            .1
            .push(shape);
    }
    Ok(Sidecar {
        path: path.to_path_buf(),
        by_link,
    })
}

/// The `[[capsule]]` tables of a sidecar: a non-empty array.
fn capsule_entries<'t>(
    table: &'t toml::Table,
    path: &Path,
) -> Result<&'t Vec<toml::Value>, RobotModelError> {
    match table.get("capsule") {
        None => Err(err(path, "capsule", "no [[capsule]] table")),
        Some(toml::Value::Array(a)) if a.is_empty() => {
            Err(err(path, "capsule", "no [[capsule]] table"))
        }
        Some(toml::Value::Array(a)) => Ok(a),
        Some(v) => Err(err(
            path,
            "capsule",
            format!(
                "must be an array of tables ([[capsule]]), got a {}",
                v.type_str()
            ),
        )),
    }
}

/// `[[capsule]]` number `i`: its link and the capsule in the link's frame.
fn parse_capsule(
    entry: &toml::Value,
    i: usize,
    path: &Path,
) -> Result<(String, CollisionShape), RobotModelError> {
    let at = |key: &str| format!("capsule[{i}].{key}");
    let toml::Value::Table(t) = entry else {
        return Err(err(
            path,
            format!("capsule[{i}]"),
            format!("must be a table, got a {}", entry.type_str()),
        ));
    };
    const KEYS: [&str; 5] = ["link", "xyz", "rpy", "length", "radius"];
    if let Some(key) = t.keys().find(|k| !KEYS.contains(&k.as_str())) {
        return Err(err(
            path,
            at(key),
            format!("unknown key (expected {})", KEYS.join(", ")),
        ));
    }
    let get = |key: &str| t.get(key).ok_or_else(|| err(path, at(key), "missing"));
    let link = match get("link")? {
        toml::Value::String(s) if !s.is_empty() => s.clone(),
        toml::Value::String(_) => return Err(err(path, at("link"), "empty link name")),
        v => {
            return Err(err(
                path,
                at("link"),
                format!(
                    "must be a string (a URDF link name), got a {}",
                    v.type_str()
                ),
            ));
        }
    };
    let number = |key: &str, v: &toml::Value| -> Result<f64, RobotModelError> {
        let x = match v {
            toml::Value::Float(x) => *x,
            // Integers as small as a geometry's convert exactly; larger ones fail the range.
            toml::Value::Integer(n) => *n as f64,
            v => {
                return Err(err(
                    path,
                    at(key),
                    format!("must be a number, got a {}", v.type_str()),
                ));
            }
        };
        if !x.is_finite() {
            Err(err(path, at(key), format!("not a finite number: {x:?}")))
        } else if x.abs() > MAX_MAGNITUDE {
            Err(err(
                path,
                at(key),
                format!("out of range (magnitude above {MAX_MAGNITUDE:e}): {x:?}"),
            ))
        } else {
            Ok(x)
        }
    };
    let triple = |key: &str| -> Result<[f64; 3], RobotModelError> {
        match get(key)? {
            toml::Value::Array(a) if a.len() == 3 => Ok([
                number(key, &a[0])?,
                number(key, &a[1])?,
                number(key, &a[2])?,
            ]),
            toml::Value::Array(a) => Err(err(
                path,
                at(key),
                format!("must hold 3 numbers, got {}", a.len()),
            )),
            v => Err(err(
                path,
                at(key),
                format!("must be an array of 3 numbers, got a {}", v.type_str()),
            )),
        }
    };
    // Normal, not subnormal, as for URDF sizes: half of a subnormal length rounds to 0.
    let size = |key: &str| -> Result<f64, RobotModelError> {
        let v = number(key, get(key)?)?;
        if v.is_normal() && v > 0.0 {
            Ok(v)
        } else {
            Err(err(
                path,
                at(key),
                format!("must be a positive number up to {MAX_MAGNITUDE:e}, got {v:?}"),
            ))
        }
    };
    let (xyz, rpy) = (triple("xyz")?, triple("rpy")?);
    let (length, radius) = (size("length")?, size("radius")?);
    Ok((link, capsule(&pose_from(xyz, rpy), length, radius)))
}
