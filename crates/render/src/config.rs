//! Settings of the renderer and the tracker (TOML, serde), validated with errors that name the
//! field, and the crate's error type.

use serde::{Deserialize, Serialize};

/// Errors of the crate: every variant names what failed.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// A setting is out of range.
    #[error("{source_name}: field `{field}`: {reason}")]
    Invalid {
        /// File (or label) the value came from.
        source_name: String,
        /// Dotted path of the field (`render.supersample`, `tracker.colour_tolerance`).
        field: String,
        /// What is wrong.
        reason: String,
    },
    /// The TOML is malformed, has an unknown field or a wrong type (the parser's message names
    /// the field and the line).
    #[error("{source_name}: {reason}")]
    Parse {
        /// File (or label) being parsed.
        source_name: String,
        /// Parser message.
        reason: String,
    },
    /// The camera, board or robot refused a query.
    #[error(transparent)]
    Vision(#[from] vs_vision::VisionError),
    /// The robot model refused a query (wrong number of joints).
    #[error(transparent)]
    Robot(#[from] vs_robot::RobotModelError),
}

impl RenderError {
    pub(crate) fn invalid(
        source_name: &str,
        field: impl Into<String>,
        reason: impl Into<String>,
    ) -> Self {
        Self::Invalid {
            source_name: source_name.to_owned(),
            field: field.into(),
            reason: reason.into(),
        }
    }
}

fn check(
    source_name: &str,
    field: &str,
    v: f64,
    ok: impl Fn(f64) -> bool,
    what: &str,
) -> Result<(), RenderError> {
    if v.is_finite() && ok(v) {
        Ok(())
    } else {
        Err(RenderError::invalid(
            source_name,
            field,
            format!("must be {what}, got {v}"),
        ))
    }
}

/// How the renderer draws a frame (TOML: every field optional, defaults below).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderConfig {
    /// Side of each coloured square (m). The board file gives only the squares' centres; 30 mm
    /// is this testbed's assumption (the board's 50 mm margins leave room for up to ~40 mm).
    /// Its natural home is a `square_side` field per board in `assets/boards/*.toml`.
    pub square_side_m: f64,
    /// Anti-aliasing: n × n samples in each pixel crossed by an edge (1..=16; 1 = one sample at
    /// the centre, no anti-aliasing), on a sheared grid (stratified n × n, and every sample in
    /// its own one of n² columns and rows). Pixels away from every edge take one sample.
    pub supersample: u32,
    /// n for the edge pixels with no square in their neighbourhood (the outlines of the links,
    /// of the board against the background): they move no centroid, so fewer samples do
    /// (1..=16, at most `supersample`).
    pub supersample_other: u32,
    /// Exact area coverage for the edges of the board and of the squares (polygon ∩ pixel by
    /// clipping) instead of samples, where that is exact: no lens distortion and no link in
    /// the pixel's neighbourhood. Elsewhere `supersample` applies.
    pub exact_coverage: bool,
    /// Colour (sRGB-coded values used linearly, 0-255) of what lies beyond the board and arm.
    pub background: [u8; 3],
    /// Colour of the board's face between the squares (and of its back).
    pub board_colour: [u8; 3],
    /// Colour of the link capsules, shaded by a head light: colour × (0.4 + 0.6 |cos|).
    pub link_colour: [u8; 3],
    /// Standard deviation of a Gaussian blur (px; 0 = none), the lens's point spread.
    pub blur_sigma_px: f64,
    /// Exposure: every value is multiplied by this gain before noise and clipping.
    pub gain: f64,
    /// Standard deviation of the Gaussian read noise (digital numbers, 0-255 scale).
    pub read_noise_dn: f64,
    /// Shot noise: variance = this × signal (DN² per DN: the DN per photo-electron); 0 = none.
    pub shot_noise_dn_per_electron: f64,
}

impl Default for RenderConfig {
    fn default() -> Self {
        Self {
            square_side_m: 0.030,
            supersample: 4,
            supersample_other: 2,
            exact_coverage: true,
            background: [70, 80, 90],
            board_colour: [235, 235, 230],
            link_colour: [60, 60, 65],
            blur_sigma_px: 0.0,
            gain: 1.0,
            read_noise_dn: 0.0,
            shot_noise_dn_per_electron: 0.0,
        }
    }
}

impl RenderConfig {
    /// Checks the ranges; `prefix` is prepended to field names (`"render."`).
    pub fn validate(&self, source_name: &str, prefix: &str) -> Result<(), RenderError> {
        let f = |name: &str| format!("{prefix}{name}");
        check(
            source_name,
            &f("square_side_m"),
            self.square_side_m,
            |v| v > 0.0 && v < 10.0,
            "a side in metres in (0, 10)",
        )?;
        if !(1..=16).contains(&self.supersample) {
            return Err(RenderError::invalid(
                source_name,
                f("supersample"),
                format!("must be in 1..=16, got {}", self.supersample),
            ));
        }
        if !(1..=16).contains(&self.supersample_other) {
            return Err(RenderError::invalid(
                source_name,
                f("supersample_other"),
                format!("must be in 1..=16, got {}", self.supersample_other),
            ));
        }
        check(
            source_name,
            &f("blur_sigma_px"),
            self.blur_sigma_px,
            |v| (0.0..=20.0).contains(&v),
            "in [0, 20] px",
        )?;
        check(
            source_name,
            &f("gain"),
            self.gain,
            |v| v > 0.0,
            "a positive number",
        )?;
        check(
            source_name,
            &f("read_noise_dn"),
            self.read_noise_dn,
            |v| v >= 0.0,
            "a number ≥ 0",
        )?;
        check(
            source_name,
            &f("shot_noise_dn_per_electron"),
            self.shot_noise_dn_per_electron,
            |v| v >= 0.0,
            "a number ≥ 0",
        )?;
        Ok(())
    }
}

/// How the tracker segments and follows the squares (TOML: every field optional).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct TrackerConfig {
    /// Largest distance (DN, RGB Euclidean) of a pixel from the line between the board's and
    /// the feature's colour for it to count as a mix of the two (coverage α along the line).
    pub colour_tolerance: f64,
    /// Smallest coverage α for a pixel to belong to a feature's mask (0-1).
    pub min_coverage: f64,
    /// Blobs with fewer mask pixels are ignored (speckle).
    pub min_blob_px: u32,
    /// A blob whose area falls below this fraction of its last clean area (measured while it
    /// touched no occluder) is LOST, occluded.
    pub min_area_fraction: f64,
    /// Margin (px) added around the last blob's box to make the region of interest.
    pub roi_margin_px: u32,
    /// A blob within this many pixels of the image border is LOST, left the image.
    pub border_margin_px: u32,
    /// LOST as soon as a blob touches a pixel its two colours do not explain (an occluder);
    /// when false, only the area test applies and a partly covered blob is delivered with its
    /// shifted centroid.
    pub lose_on_occluder_contact: bool,
    /// How many foreign pixels around a blob make a contact (≥ 1; noise outliers allowance).
    pub occluder_contact_px: u32,
}

impl Default for TrackerConfig {
    fn default() -> Self {
        Self {
            colour_tolerance: 40.0,
            min_coverage: 0.5,
            min_blob_px: 4,
            min_area_fraction: 0.8,
            roi_margin_px: 24,
            border_margin_px: 1,
            lose_on_occluder_contact: true,
            occluder_contact_px: 1,
        }
    }
}

impl TrackerConfig {
    /// Checks the ranges; `prefix` is prepended to field names (`"tracker."`).
    pub fn validate(&self, source_name: &str, prefix: &str) -> Result<(), RenderError> {
        let f = |name: &str| format!("{prefix}{name}");
        check(
            source_name,
            &f("colour_tolerance"),
            self.colour_tolerance,
            |v| v > 0.0,
            "a positive number of DN",
        )?;
        check(
            source_name,
            &f("min_coverage"),
            self.min_coverage,
            |v| v > 0.0 && v < 1.0,
            "in (0, 1)",
        )?;
        check(
            source_name,
            &f("min_area_fraction"),
            self.min_area_fraction,
            |v| (0.0..=1.0).contains(&v),
            "in [0, 1]",
        )?;
        if self.min_blob_px == 0 {
            return Err(RenderError::invalid(
                source_name,
                f("min_blob_px"),
                "must be at least 1",
            ));
        }
        if self.occluder_contact_px == 0 {
            return Err(RenderError::invalid(
                source_name,
                f("occluder_contact_px"),
                "must be at least 1",
            ));
        }
        Ok(())
    }
}

/// The `[sensor]` settings of a rendered camera: what is drawn and how it is tracked.
///
/// ```toml
/// [render]
/// square_side_m = 0.03
/// supersample = 4
/// blur_sigma_px = 0.7
/// read_noise_dn = 2.0
/// [tracker]
/// colour_tolerance = 40.0
/// ```
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RenderedSensorConfig {
    /// The renderer.
    pub render: RenderConfig,
    /// The tracker.
    pub tracker: TrackerConfig,
}

impl RenderedSensorConfig {
    /// Parses and validates TOML; `source_name` labels errors.
    pub fn from_toml_str(text: &str, source_name: &str) -> Result<Self, RenderError> {
        let c: Self = toml::from_str(text).map_err(|e| RenderError::Parse {
            source_name: source_name.to_owned(),
            reason: e.to_string(),
        })?;
        c.validate(source_name)?;
        Ok(c)
    }

    /// Checks both parts; fields are named `render.*` and `tracker.*`.
    pub fn validate(&self, source_name: &str) -> Result<(), RenderError> {
        self.render.validate(source_name, "render.")?;
        self.tracker.validate(source_name, "tracker.")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_validate_and_errors_name_the_field() {
        RenderedSensorConfig::default().validate("x").unwrap();
        let e = RenderedSensorConfig::from_toml_str("[render]\nsupersample = 0\n", "s.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("render.supersample"), "{e}");
        let e = RenderedSensorConfig::from_toml_str("[tracker]\nmin_coverage = 1.5\n", "s.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("tracker.min_coverage"), "{e}");
        let e = RenderedSensorConfig::from_toml_str("[render]\nsquare = 1\n", "s.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("square"), "{e}");
        let c = RenderedSensorConfig::from_toml_str(
            "[render]\nblur_sigma_px = 0.7\ngain = 1.2\n",
            "s.toml",
        )
        .unwrap();
        assert_eq!(c.render.blur_sigma_px, 0.7);
        assert_eq!(c.render.supersample, 4);
    }
}
