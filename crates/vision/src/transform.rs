//! Rigid transforms given as printed in the paper: a rotation to two decimals and a translation.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::VisionError;
use crate::error::RotationError;

/// Largest accepted max-entry |RᵀR − I| for a rotation given to two decimals.
///
/// Rounding every entry of a rotation to 0.01 perturbs each entry by at most 0.005, so each
/// entry of RᵀR − I by at most about 2·3·0.005 = 0.03; the paper's matrices reach 0.008
/// (T_b^c\[1\], rows of 0.71). A typo such as the paper's third row (−0.71, −0.71, 0) of
/// T_b^c\[1\] gives deviations near 1 and is refused.
pub const ROTATION_TOLERANCE: f64 = 0.03;

/// What [`rotation_from_rows`] did to make the given rows a rotation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RotationNote {
    /// max over entries of |RᵀR − I| of the rows as given.
    pub deviation: f64,
    /// Whether the rows were replaced by their nearest rotation (deviation above 1e-12).
    pub reorthonormalised: bool,
    /// Largest change of an entry made by the re-orthonormalisation.
    pub max_entry_change: f64,
}

impl std::fmt::Display for RotationNote {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        if self.reorthonormalised {
            write!(
                f,
                "re-orthonormalised (max |RᵀR − I| was {:.2e}; entries moved by at most {:.2e})",
                self.deviation, self.max_entry_change
            )
        } else {
            write!(f, "already orthonormal")
        }
    }
}

/// Turns three rows given to a few decimals into a rotation.
///
/// Accepts matrices with max |RᵀR − I| ≤ [`ROTATION_TOLERANCE`] and det > 0, replaces them by
/// the nearest rotation in the Frobenius norm (the orthogonal polar factor U Vᵀ of the SVD
/// R = U Σ Vᵀ) and says in the [`RotationNote`] that it did. Refuses non-finite entries, larger
/// deviations and reflections (det < 0).
pub fn rotation_from_rows(
    rows: [[f64; 3]; 3],
) -> Result<(Rotation3<f64>, RotationNote), RotationError> {
    for (r, row) in rows.iter().enumerate() {
        for (c, &value) in row.iter().enumerate() {
            if !value.is_finite() {
                return Err(RotationError::NotFinite {
                    row: r,
                    col: c,
                    value,
                });
            }
        }
    }
    let m = Matrix3::from_fn(|r, c| rows[r][c]);
    let deviation = (m.transpose() * m - Matrix3::identity()).abs().max();
    if deviation > ROTATION_TOLERANCE {
        return Err(RotationError::NotOrthonormal {
            deviation,
            tolerance: ROTATION_TOLERANCE,
            rows,
        });
    }
    let det = m.determinant();
    if det <= 0.0 {
        return Err(RotationError::Reflection { det, rows });
    }
    if deviation <= 1e-12 {
        let note = RotationNote {
            deviation,
            reorthonormalised: false,
            max_entry_change: 0.0,
        };
        return Ok((Rotation3::from_matrix_unchecked(m), note));
    }
    let svd = m.svd(true, true);
    let (u, v_t) = (svd.u.expect("requested U"), svd.v_t.expect("requested Vᵀ"));
    let r = u * v_t;
    let note = RotationNote {
        deviation,
        reorthonormalised: true,
        max_entry_change: (r - m).abs().max(),
    };
    Ok((Rotation3::from_matrix_unchecked(r), note))
}

/// A rigid transform as written in a file: the rotation's three rows and the translation (m),
/// i.e. the top 3 × 4 block of the paper's homogeneous matrices.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TransformSpec {
    /// Rotation rows (may be rounded: see [`rotation_from_rows`]).
    pub rotation: [[f64; 3]; 3],
    /// Translation (m).
    pub translation: [f64; 3],
}

impl TransformSpec {
    /// The transform of the homogeneous matrix [R t; 0 1].
    pub fn from_isometry(iso: &Isometry3<f64>) -> Self {
        let r = iso.rotation.to_rotation_matrix();
        let m = r.matrix();
        let t = iso.translation.vector;
        Self {
            rotation: [
                [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
                [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
                [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
            ],
            translation: [t.x, t.y, t.z],
        }
    }

    /// The isometry p ↦ R p + t, with the rotation checked and re-orthonormalised; errors name
    /// `source_name` and `field`.
    pub fn to_isometry(
        &self,
        source_name: &str,
        field: &str,
    ) -> Result<(Isometry3<f64>, RotationNote), VisionError> {
        let (rot, note) =
            rotation_from_rows(self.rotation).map_err(|source| VisionError::Rotation {
                source_name: source_name.to_string(),
                field: format!("{field}.rotation"),
                source: Box::new(source),
            })?;
        for (i, &v) in self.translation.iter().enumerate() {
            crate::error::finite(source_name, &format!("{field}.translation[{i}]"), v)?;
        }
        let t = Vector3::from(self.translation);
        Ok((
            Isometry3::from_parts(
                Translation3::from(t),
                UnitQuaternion::from_rotation_matrix(&rot),
            ),
            note,
        ))
    }
}
