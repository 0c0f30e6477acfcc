//! The three baselines of [`vs_control::baselines`] as schemes: `calibrated_ibvs` (given the
//! true calibration, by definition), `broyden` and `kalman_jacobian` (J0 from the prior).

use anyhow::{Context, Result};
use serde_json::json;
use vs_control::Controller;
use vs_control::baselines::{
    BroydenConfig, BroydenIbvs, CalibratedIbvs, CalibratedIbvsConfig, JointLoopConfig,
    KalmanJacobianConfig, KalmanJacobianIbvs,
};
use vs_scenario::ScenarioError;

use super::{BuildContext, Scheme, SchemeContext, prior_image_jacobian};

/// Rules of every baseline's section: positive gains, one finite k_v per joint.
fn check_common(
    ctx: &SchemeContext<'_>,
    positive: &[(&str, f64)],
    joint_loop: &JointLoopConfig,
) -> Result<(), ScenarioError> {
    for &(field, v) in positive {
        if !(v.is_finite() && v > 0.0) {
            return Err(ctx.err(field, format!("must be a positive number, got {v}")));
        }
    }
    let k_v = &joint_loop.k_v;
    if k_v.len() != ctx.dof {
        return Err(ctx.err(
            "joint_loop.k_v",
            format!(
                "needs {} entries (one per joint, as the robot has), got {}",
                ctx.dof,
                k_v.len()
            ),
        ));
    }
    if let Some((i, v)) = k_v.iter().enumerate().find(|(_, v)| !v.is_finite()) {
        return Err(ctx.err(
            &format!("joint_loop.k_v[{i}]"),
            format!("must be a finite number, got {v}"),
        ));
    }
    let k_i = &joint_loop.k_i;
    if !(k_i.is_empty() || k_i.len() == ctx.dof) {
        return Err(ctx.err(
            "joint_loop.k_i",
            format!(
                "needs {} entries (one per joint) or none, got {}",
                ctx.dof,
                k_i.len()
            ),
        ));
    }
    if let Some((i, v)) = k_i
        .iter()
        .enumerate()
        .find(|(_, v)| !(v.is_finite() && **v >= 0.0))
    {
        return Err(ctx.err(
            &format!("joint_loop.k_i[{i}]"),
            format!("must be a non-negative number, got {v}"),
        ));
    }
    Ok(())
}

/// The parsed `calibrated_ibvs` scheme.
#[derive(Clone, Debug)]
pub struct CalibratedScheme(pub CalibratedIbvsConfig);

/// The registered parser of kind `calibrated_ibvs`.
pub fn parse_calibrated(
    params: &toml::Table,
    ctx: &SchemeContext<'_>,
) -> Result<Box<dyn Scheme>, ScenarioError> {
    let c: CalibratedIbvsConfig = ctx.section(params)?;
    check_common(
        ctx,
        &[("lambda", c.lambda), ("depth_estimate", c.depth_estimate)],
        &c.joint_loop,
    )?;
    Ok(Box::new(CalibratedScheme(c)))
}

impl Scheme for CalibratedScheme {
    /// The one scheme given the true calibration ([`BuildContext::true_calibration`]).
    fn build(&self, ctx: &BuildContext<'_>) -> Result<Box<dyn Controller>> {
        let p = ctx.prior;
        let c = CalibratedIbvs::new(
            p.model.clone(),
            ctx.true_calibration.clone(),
            self.0.clone(),
            p.theta_d0.clone(),
        )
        .with_context(|| ctx.field())?;
        Ok(Box::new(c))
    }

    fn as_run(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(&self.0).unwrap_or_default();
        if let Some(o) = v.as_object_mut() {
            o.insert("kind".into(), json!("calibrated_ibvs"));
        }
        v
    }
}

/// The parsed `broyden` scheme.
#[derive(Clone, Debug)]
pub struct BroydenScheme(pub BroydenConfig);

/// The registered parser of kind `broyden`.
pub fn parse_broyden(
    params: &toml::Table,
    ctx: &SchemeContext<'_>,
) -> Result<Box<dyn Scheme>, ScenarioError> {
    let c: BroydenConfig = ctx.section(params)?;
    check_common(
        ctx,
        &[("lambda", c.lambda), ("beta", c.beta)],
        &c.joint_loop,
    )?;
    Ok(Box::new(BroydenScheme(c)))
}

impl Scheme for BroydenScheme {
    fn build(&self, ctx: &BuildContext<'_>) -> Result<Box<dyn Controller>> {
        let p = ctx.prior;
        // J0 = D̂/ẑ of the prior at q(0): the same belief IBUVS starts from.
        let j0 = prior_image_jacobian(&p.rig, p.mounting, ctx.initial_q)?;
        let c = BroydenIbvs::new(p.model.clone(), self.0.clone(), j0, p.theta_d0.clone())
            .with_context(|| ctx.field())?;
        Ok(Box::new(c))
    }

    fn as_run(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(&self.0).unwrap_or_default();
        if let Some(o) = v.as_object_mut() {
            o.insert("kind".into(), json!("broyden"));
        }
        v
    }
}

/// The parsed `kalman_jacobian` scheme.
#[derive(Clone, Debug)]
pub struct KalmanJacobianScheme(pub KalmanJacobianConfig);

/// The registered parser of kind `kalman_jacobian`: the common rules, then every rule of
/// [`KalmanJacobianConfig::check`] (errors name `controller.scheme.FIELD`).
pub fn parse_kalman_jacobian(
    params: &toml::Table,
    ctx: &SchemeContext<'_>,
) -> Result<Box<dyn Scheme>, ScenarioError> {
    let c: KalmanJacobianConfig = ctx.section(params)?;
    check_common(ctx, &[("lambda", c.lambda)], &c.joint_loop)?;
    c.check().map_err(|e| ctx.control_error(e))?;
    Ok(Box::new(KalmanJacobianScheme(c)))
}

impl Scheme for KalmanJacobianScheme {
    fn build(&self, ctx: &BuildContext<'_>) -> Result<Box<dyn Controller>> {
        let p = ctx.prior;
        // J0 = D̂/ẑ of the prior at q(0), as Broyden's: the two differ in the update alone.
        let j0 = prior_image_jacobian(&p.rig, p.mounting, ctx.initial_q)?;
        let c = KalmanJacobianIbvs::new(p.model.clone(), self.0.clone(), j0, p.theta_d0.clone())
            .with_context(|| ctx.field())?;
        Ok(Box::new(c))
    }

    fn as_run(&self) -> serde_json::Value {
        let mut v = serde_json::to_value(&self.0).unwrap_or_default();
        if let Some(o) = v.as_object_mut() {
            o.insert("kind".into(), json!("kalman_jacobian"));
        }
        v
    }
}
