//! Finding a robot configuration from which the camera sees every feature: random sampling over
//! the joint ranges, then hill climbing. Used to pick initial configurations for scenarios.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use vs_robot::JointKind;

use crate::{OcclusionScene, Visibility, VisionError};

/// Acceptance rules and effort of [`find_visible_configuration`].
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct SearchOptions {
    /// Random configurations drawn uniformly over the joint ranges (continuous joints: [0, 2π)).
    pub samples: usize,
    /// Hill-climbing steps from the best sample.
    pub refine_steps: usize,
    /// Every feature at least this far (px) from the image border.
    pub min_margin_px: f64,
    /// Every link frame beyond the shoulder, the tool, the camera and the features at least
    /// this high (m) above the floor z = 0 of the base frame.
    pub min_height: f64,
    /// Revolute joints at least this far (rad) from their limits.
    pub limit_clearance: f64,
    /// Margins above this (px) do not raise the score.
    pub margin_cap_px: f64,
    /// Feature spread (the smaller side of their bounding box, px) above this does not raise
    /// the score.
    pub spread_cap_px: f64,
}

impl Default for SearchOptions {
    fn default() -> Self {
        Self {
            samples: 20_000,
            refine_steps: 3_000,
            min_margin_px: 40.0,
            min_height: 0.05,
            limit_clearance: 0.1,
            margin_cap_px: 120.0,
            spread_cap_px: 150.0,
        }
    }
}

/// A configuration that passed [`configuration_score`].
#[derive(Clone, Debug, PartialEq)]
pub struct FoundConfiguration {
    /// Joint angles (rad).
    pub q: Vec<f64>,
    /// Its score.
    pub score: f64,
    /// Smallest distance of a feature to the image border (px).
    pub min_margin_px: f64,
    /// Smaller side of the features' bounding box (px).
    pub spread_px: f64,
    /// Per-feature visibility at q.
    pub visibility: Vec<Visibility>,
}

/// Scores a configuration, `None` when it is not acceptable: every feature visible with the
/// margin, no link through the board or an obstacle, everything above the floor, revolute joints
/// clear of their limits. Score = min(margin, margin cap) + ½ min(spread, spread cap).
pub fn configuration_score(
    scene: &OcclusionScene,
    q: &[f64],
    options: &SearchOptions,
) -> Result<Option<FoundConfiguration>, VisionError> {
    let rig = scene.rig();
    let robot = rig.robot();
    for (j, &qj) in robot.joints.iter().zip(q) {
        if let JointKind::Revolute { lower, upper } = j.kind
            && (qj < lower + options.limit_clearance || qj > upper - options.limit_clearance)
        {
            return Ok(None);
        }
    }
    let visibility = scene.visibility(q)?;
    if !visibility.iter().all(|v| v.visible) {
        return Ok(None);
    }
    let margin = visibility
        .iter()
        .map(|v| rig.camera().border_margin(&v.projection.pixel))
        .fold(f64::INFINITY, f64::min);
    if margin < options.min_margin_px {
        return Ok(None);
    }
    let poses = robot.link_poses(q)?;
    let low = |z: f64| z < options.min_height;
    if poses.iter().skip(2).any(|p| low(p.translation.vector.z))
        || low(robot.tool_pose(q)?.translation.vector.z)
        || low(rig.base_from_camera(q)?.translation.vector.z)
        || rig.features_in_base(q)?.iter().any(|p| low(p.z))
    {
        return Ok(None);
    }
    if !scene.penetrations(q)?.is_empty() {
        return Ok(None);
    }
    let (mut lo, mut hi) = ([f64::INFINITY; 2], [f64::NEG_INFINITY; 2]);
    for v in &visibility {
        let p = v.projection.pixel;
        lo = [lo[0].min(p.x), lo[1].min(p.y)];
        hi = [hi[0].max(p.x), hi[1].max(p.y)];
    }
    let spread = (hi[0] - lo[0]).min(hi[1] - lo[1]);
    let score = margin.min(options.margin_cap_px) + 0.5 * spread.min(options.spread_cap_px);
    Ok(Some(FoundConfiguration {
        q: q.to_vec(),
        score,
        min_margin_px: margin,
        spread_px: spread,
        visibility,
    }))
}

/// Searches for a configuration where every feature is visible (see [`configuration_score`]):
/// `options.samples` uniform draws, then `options.refine_steps` of hill climbing from the best
/// one with Gaussian steps shrinking from 0.2 to 0.01 rad. Deterministic for a seed; `None` if
/// no sample was acceptable.
pub fn find_visible_configuration(
    scene: &OcclusionScene,
    options: &SearchOptions,
    seed: u64,
) -> Result<Option<FoundConfiguration>, VisionError> {
    let robot = scene.rig().robot();
    let ranges: Vec<(f64, f64)> = robot
        .joints
        .iter()
        .map(|j| match j.kind {
            JointKind::Revolute { lower, upper } => (lower, upper),
            JointKind::Continuous => (0.0, std::f64::consts::TAU),
        })
        .collect();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut best: Option<FoundConfiguration> = None;
    for _ in 0..options.samples {
        let q: Vec<f64> = ranges
            .iter()
            .map(|&(a, b)| rng.random_range(a..b))
            .collect();
        if let Some(found) = configuration_score(scene, &q, options)?
            && best.as_ref().is_none_or(|b| found.score > b.score)
        {
            best = Some(found);
        }
    }
    let Some(mut best) = best else {
        return Ok(None);
    };
    for step in 0..options.refine_steps {
        let frac = step as f64 / options.refine_steps.max(1) as f64;
        let sigma = 0.2 * (0.01f64 / 0.2).powf(frac);
        let normal = Normal::new(0.0, sigma).expect("finite positive sigma");
        let q: Vec<f64> = best
            .q
            .iter()
            .zip(&ranges)
            .map(|(&qj, &(a, b))| (qj + normal.sample(&mut rng)).clamp(a, b))
            .collect();
        if let Some(found) = configuration_score(scene, &q, options)?
            && found.score > best.score
        {
            best = found;
        }
    }
    Ok(Some(best))
}
