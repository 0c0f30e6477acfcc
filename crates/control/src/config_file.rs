//! How an [`IbuvsConfig`] is written in a scenario file: the numbers the controller uses, except
//! that an image unit may be `"prior"` ([`UnitSpec`]) and a limit may be `"off"`.
//!
//! The controller itself only ever sees numbers: a unit given as `"prior"` is parsed into the
//! placeholder 0 with [`UnitSource::Prior`] beside it, and the scenario loader fills the number
//! from the controller's prior intrinsics ([`IbuvsConfig::resolve_prior_units`]) before the
//! controller is built. [`crate::Ibuvs::new`] refuses an unresolved one.

use serde::de::{self, Deserializer, Unexpected, Visitor};
use serde::{Deserialize, Serialize, Serializer};

use crate::ibuvs::{AdaptOn, GainSchedule, IbuvsConfig, LawMode, RobustAdaptation};

/// An image unit as a scenario gives it: `"prior"` (the controller's prior nominal focal length,
/// see [`IbuvsConfig::resolve_prior_units`]) or an explicit number of pixels.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum UnitSpec {
    /// The prior's nominal focal length √(fx·fy) of `controller.prior.intrinsics`.
    Prior,
    /// This many pixels.
    Value(f64),
}

impl Serialize for UnitSpec {
    fn serialize<S: Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        match self {
            Self::Prior => s.serialize_str("prior"),
            Self::Value(v) => s.serialize_f64(*v),
        }
    }
}

struct UnitVisitor;

impl Visitor<'_> for UnitVisitor {
    type Value = UnitSpec;
    fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str("a number of pixels or \"prior\"")
    }
    fn visit_f64<E: de::Error>(self, v: f64) -> Result<UnitSpec, E> {
        Ok(UnitSpec::Value(v))
    }
    fn visit_i64<E: de::Error>(self, v: i64) -> Result<UnitSpec, E> {
        Ok(UnitSpec::Value(v as f64))
    }
    fn visit_u64<E: de::Error>(self, v: u64) -> Result<UnitSpec, E> {
        Ok(UnitSpec::Value(v as f64))
    }
    fn visit_str<E: de::Error>(self, v: &str) -> Result<UnitSpec, E> {
        if v == "prior" {
            Ok(UnitSpec::Prior)
        } else {
            Err(E::invalid_value(Unexpected::Str(v), &self))
        }
    }
}

impl<'de> Deserialize<'de> for UnitSpec {
    fn deserialize<D: Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        d.deserialize_any(UnitVisitor)
    }
}

/// Where an image unit of an [`IbuvsConfig`] comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum UnitSource {
    /// A number written in the scenario (or set in code).
    #[default]
    Explicit,
    /// `"prior"` in the scenario: the number is the prior's nominal focal length, filled by
    /// [`IbuvsConfig::resolve_prior_units`] (0 until then).
    Prior,
}

/// Where `image_scale` and `gain.error_unit_px` come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ImageUnits {
    /// Source of [`IbuvsConfig::image_scale`].
    pub image_scale: UnitSource,
    /// Source of `error_unit_px` of [`GainSchedule::Adaptive`] (Explicit for a constant gain).
    pub error_unit_px: UnitSource,
}

/// A positive number, or `"off"` for +∞ (a limit that never binds).
pub(crate) mod number_or_off {
    use super::*;

    struct OffVisitor;

    impl Visitor<'_> for OffVisitor {
        type Value = f64;
        fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
            f.write_str("a number or \"off\"")
        }
        fn visit_f64<E: de::Error>(self, v: f64) -> Result<f64, E> {
            Ok(v)
        }
        fn visit_i64<E: de::Error>(self, v: i64) -> Result<f64, E> {
            Ok(v as f64)
        }
        fn visit_u64<E: de::Error>(self, v: u64) -> Result<f64, E> {
            Ok(v as f64)
        }
        fn visit_str<E: de::Error>(self, v: &str) -> Result<f64, E> {
            if v == "off" {
                Ok(f64::INFINITY)
            } else {
                Err(E::invalid_value(Unexpected::Str(v), &self))
            }
        }
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<f64, D::Error> {
        d.deserialize_any(OffVisitor)
    }

    pub fn serialize<S: Serializer>(v: &f64, s: S) -> Result<S::Ok, S::Error> {
        if *v == f64::INFINITY {
            s.serialize_str("off")
        } else {
            s.serialize_f64(*v)
        }
    }
}

fn is_default<T: Default + PartialEq>(v: &T) -> bool {
    *v == T::default()
}

/// [`GainSchedule`] as written.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub(crate) enum GainScheduleFile {
    Constant {
        lambda: f64,
    },
    Adaptive {
        lambda_inf: f64,
        lambda_zero: f64,
        slope_zero: f64,
        error_unit_px: UnitSpec,
    },
}

/// [`IbuvsConfig`] as written: the same keys, in the same order.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub(crate) struct IbuvsConfigFile {
    name: String,
    gain: GainScheduleFile,
    alpha1: f64,
    k_y: f64,
    k_s: Vec<f64>,
    psi_d_inv: f64,
    psi_k_inv: f64,
    psi_z_inv: f64,
    image_scale: UnitSpec,
    depth_min: f64,
    #[serde(with = "number_or_off")]
    depth_max: f64,
    sigma_threshold: f64,
    mu_max: f64,
    ddq_r_filter_tau: f64,
    predict_pixels: bool,
    residual_warning: f64,
    #[serde(
        default = "crate::ibuvs::default_max_pixel_age",
        with = "number_or_off"
    )]
    max_pixel_age: f64,
    #[serde(default, skip_serializing_if = "is_default")]
    law: LawMode,
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    law_features: Vec<usize>,
    #[serde(default, skip_serializing_if = "is_default")]
    robust: RobustAdaptation,
    #[serde(default, skip_serializing_if = "is_default")]
    adapt_on: AdaptOn,
}

/// The number and source of a unit as written: `"prior"` → (0, Prior).
fn unit_from(u: UnitSpec) -> (f64, UnitSource) {
    match u {
        UnitSpec::Prior => (0.0, UnitSource::Prior),
        UnitSpec::Value(v) => (v, UnitSource::Explicit),
    }
}

fn unit_to(v: f64, src: UnitSource) -> UnitSpec {
    match src {
        UnitSource::Prior => UnitSpec::Prior,
        UnitSource::Explicit => UnitSpec::Value(v),
    }
}

impl From<IbuvsConfigFile> for IbuvsConfig {
    fn from(f: IbuvsConfigFile) -> Self {
        let (image_scale, image_src) = unit_from(f.image_scale);
        let (gain, error_src) = match f.gain {
            GainScheduleFile::Constant { lambda } => {
                (GainSchedule::Constant { lambda }, UnitSource::Explicit)
            }
            GainScheduleFile::Adaptive {
                lambda_inf,
                lambda_zero,
                slope_zero,
                error_unit_px,
            } => {
                let (error_unit_px, src) = unit_from(error_unit_px);
                (
                    GainSchedule::Adaptive {
                        lambda_inf,
                        lambda_zero,
                        slope_zero,
                        error_unit_px,
                    },
                    src,
                )
            }
        };
        Self {
            name: f.name,
            gain,
            alpha1: f.alpha1,
            k_y: f.k_y,
            k_s: f.k_s,
            psi_d_inv: f.psi_d_inv,
            psi_k_inv: f.psi_k_inv,
            psi_z_inv: f.psi_z_inv,
            image_scale,
            depth_min: f.depth_min,
            depth_max: f.depth_max,
            sigma_threshold: f.sigma_threshold,
            mu_max: f.mu_max,
            ddq_r_filter_tau: f.ddq_r_filter_tau,
            predict_pixels: f.predict_pixels,
            residual_warning: f.residual_warning,
            max_pixel_age: f.max_pixel_age,
            law: f.law,
            law_features: f.law_features,
            robust: f.robust,
            adapt_on: f.adapt_on,
            units: ImageUnits {
                image_scale: image_src,
                error_unit_px: error_src,
            },
        }
    }
}

impl From<IbuvsConfig> for IbuvsConfigFile {
    fn from(c: IbuvsConfig) -> Self {
        let gain = match c.gain {
            GainSchedule::Constant { lambda } => GainScheduleFile::Constant { lambda },
            GainSchedule::Adaptive {
                lambda_inf,
                lambda_zero,
                slope_zero,
                error_unit_px,
            } => GainScheduleFile::Adaptive {
                lambda_inf,
                lambda_zero,
                slope_zero,
                error_unit_px: unit_to(error_unit_px, c.units.error_unit_px),
            },
        };
        Self {
            name: c.name,
            gain,
            alpha1: c.alpha1,
            k_y: c.k_y,
            k_s: c.k_s,
            psi_d_inv: c.psi_d_inv,
            psi_k_inv: c.psi_k_inv,
            psi_z_inv: c.psi_z_inv,
            image_scale: unit_to(c.image_scale, c.units.image_scale),
            depth_min: c.depth_min,
            depth_max: c.depth_max,
            sigma_threshold: c.sigma_threshold,
            mu_max: c.mu_max,
            ddq_r_filter_tau: c.ddq_r_filter_tau,
            predict_pixels: c.predict_pixels,
            residual_warning: c.residual_warning,
            max_pixel_age: c.max_pixel_age,
            law: c.law,
            law_features: c.law_features,
            robust: c.robust,
            adapt_on: c.adapt_on,
        }
    }
}
