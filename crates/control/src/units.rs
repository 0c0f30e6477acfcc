//! Where the image units of an [`crate::IbuvsConfig`] come from: a number written in the scenario, or
//! `"prior"`, the controller's prior nominal focal length (filled by the testbed's scheme parse
//! or [`crate::IbuvsConfig::resolve_prior_units`]). [`crate::Ibuvs::new`] refuses an unresolved one.

/// Where an image unit of an [`crate::IbuvsConfig`] comes from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, schemars::JsonSchema)]
pub enum UnitSource {
    /// A number written in the scenario (or set in code).
    #[default]
    Explicit,
    /// `"prior"` in the scenario: the number is the prior's nominal focal length, filled by
    /// [`crate::IbuvsConfig::resolve_prior_units`] (0 until then).
    Prior,
}

/// Where `image_scale` and `gain.error_unit_px` come from.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, schemars::JsonSchema)]
pub struct ImageUnits {
    /// Source of [`crate::IbuvsConfig::image_scale`].
    pub image_scale: UnitSource,
    /// Source of `error_unit_px` of [`crate::GainSchedule::Adaptive`] (Explicit for a constant gain).
    pub error_unit_px: UnitSource,
}
