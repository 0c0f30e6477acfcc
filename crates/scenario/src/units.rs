//! The controller's image units from its prior (issue 11): `image_scale = "prior"` and
//! `gain.error_unit_px = "prior"` become the prior's nominal focal length, so that no number the
//! controller uses comes from the true camera, not even as a unit.

use serde::Serialize;
use vs_control::{IbuvsConfig, UnitSource};

use crate::{ControllerSpec, PriorSpec, SchemeSpec};

/// Where one number of the controller comes from, for the resolved-scenario JSON.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct UnitProvenance {
    /// Dotted field (`controller.scheme.image_scale`, `controller.scheme.gain.error_unit_px`).
    pub parameter: String,
    /// The number the controller gets.
    pub value: f64,
    /// Its unit.
    pub unit: String,
    /// `controller.prior.intrinsics` or `explicit number in the scenario`.
    pub source: String,
    /// How it was obtained.
    pub derivation: String,
}

/// Why a unit cannot be resolved: the dotted field and the reason (the caller adds the file).
#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("field `{field}`: {reason}")]
pub struct UnitError {
    /// Dotted field.
    pub field: String,
    /// Why.
    pub reason: String,
}

/// The prior's nominal focal length √(fx·fy) (px) of `controller.prior.intrinsics`: the one
/// number a "prior" image unit means (the geometric mean, so that the normalised coordinates of
/// a non-square-pixel prior keep the pixel's area; fx itself when fx = fy, as for every shipped
/// prior).
pub fn prior_focal_px(prior: &PriorSpec) -> f64 {
    (prior.intrinsics[0] * prior.intrinsics[1]).sqrt()
}

/// The IBUVS configuration the controller gets: every `"prior"` unit of `cfg` filled from
/// `prior` (and nothing else: this function cannot see the true camera), with where each unit
/// came from.
pub fn resolve_ibuvs_units(
    cfg: &IbuvsConfig,
    prior: &PriorSpec,
) -> Result<(IbuvsConfig, Vec<UnitProvenance>), UnitError> {
    let f = prior_focal_px(prior);
    let resolved = cfg.resolve_prior_units(f).map_err(|e| match e {
        vs_control::ControlError::BadConfig { field, reason } => UnitError {
            field: if field == "prior intrinsics" {
                "controller.prior.intrinsics".into()
            } else {
                format!("controller.scheme.{field}")
            },
            reason,
        },
        other => UnitError {
            field: "controller.scheme".into(),
            reason: other.to_string(),
        },
    })?;
    let [fx, fy, ..] = prior.intrinsics;
    let entry = |parameter: &str, value: f64, src: UnitSource| UnitProvenance {
        parameter: parameter.into(),
        value,
        unit: "px per controller image unit".into(),
        source: match src {
            UnitSource::Prior => "controller.prior.intrinsics".into(),
            UnitSource::Explicit => "explicit number in the scenario".into(),
        },
        derivation: match src {
            UnitSource::Prior => format!("\"prior\": sqrt(fx·fy) = sqrt({fx} · {fy})"),
            UnitSource::Explicit => "as written".into(),
        },
    };
    let mut out = vec![entry(
        "controller.scheme.image_scale",
        resolved.image_scale,
        resolved.units.image_scale,
    )];
    if let vs_control::GainSchedule::Adaptive { error_unit_px, .. } = resolved.gain {
        out.push(entry(
            "controller.scheme.gain.error_unit_px",
            error_unit_px,
            resolved.units.error_unit_px,
        ));
    }
    Ok((resolved, out))
}

/// The scheme the controller gets, with its units resolved from the controller's own prior
/// ([`resolve_ibuvs_units`]); other schemes are returned as they are, with no provenance.
pub fn resolve_controller_units(
    controller: &ControllerSpec,
) -> Result<(SchemeSpec, Vec<UnitProvenance>), UnitError> {
    match &controller.scheme {
        SchemeSpec::Ibuvs(cfg) => {
            let (cfg, prov) = resolve_ibuvs_units(cfg, &controller.prior)?;
            Ok((SchemeSpec::Ibuvs(cfg), prov))
        }
        other => Ok((other.clone(), Vec::new())),
    }
}
