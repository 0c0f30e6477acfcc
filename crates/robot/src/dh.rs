//! Modified (Craig) Denavit-Hartenberg chains, the form of the paper's Table 3, kept as data in
//! `assets/robots/<robot>/mdh.toml` and used to cross-check the URDF kinematics.

use std::path::Path;

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use serde::Deserialize;

use crate::RobotModelError;

/// One row: frame i from frame i−1 is Rot_x(α_{i−1}) Trans_x(a_{i−1}) Rot_z(θ_i) Trans_z(d_i) with
/// θ_i = sign·q_i + offset.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct DhRow {
    /// α_{i−1} (rad).
    pub alpha: f64,
    /// a_{i−1} (m).
    pub a: f64,
    /// d_i (m).
    pub d: f64,
    /// Sign relating θ_i to the URDF joint angle q_i.
    pub sign: f64,
    /// Offset of θ_i (rad).
    pub offset: f64,
}

/// A modified-DH chain.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ModifiedDh {
    /// Rows, base to tip.
    pub rows: Vec<DhRow>,
}

impl ModifiedDh {
    /// Reads a chain from a TOML file with a `rows` array.
    pub fn from_toml_file(path: impl AsRef<Path>) -> Result<Self, RobotModelError> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path).map_err(|e| RobotModelError::Io {
            path: path.to_path_buf(),
            reason: e.to_string(),
        })?;
        let dh: Self = toml::from_str(&text).map_err(|e| RobotModelError::Parse {
            source_name: path.display().to_string(),
            reason: e.to_string(),
        })?;
        for (i, r) in dh.rows.iter().enumerate() {
            if ![r.alpha, r.a, r.d, r.sign, r.offset]
                .iter()
                .all(|v| v.is_finite())
            {
                return Err(RobotModelError::BadNumber {
                    source_name: path.display().to_string(),
                    element: "row",
                    name: format!("{}", i + 1),
                    field: "alpha/a/d/sign/offset",
                    reason: "not a finite number".into(),
                });
            }
        }
        Ok(dh)
    }

    /// Pose of the last DH frame in frame 0.
    pub fn tip_pose(&self, q: &[f64]) -> Isometry3<f64> {
        self.rows
            .iter()
            .zip(q)
            .fold(Isometry3::identity(), |t, (r, &qi)| {
                let theta = r.sign * qi + r.offset;
                t * Isometry3::from_parts(
                    Translation3::identity(),
                    UnitQuaternion::from_axis_angle(&Vector3::x_axis(), r.alpha),
                ) * Isometry3::translation(r.a, 0.0, 0.0)
                    * Isometry3::from_parts(
                        Translation3::identity(),
                        UnitQuaternion::from_axis_angle(&Vector3::z_axis(), theta),
                    )
                    * Isometry3::translation(0.0, 0.0, r.d)
            })
    }
}
