//! What flows in and out of a controller.

use crate::ControlError;

/// The desired image trajectory at one instant, per feature (pixels, px/s, px/s²).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct DesiredSample {
    /// y_d per feature.
    pub y: Vec<[f64; 2]>,
    /// ẏ_d per feature.
    pub dy: Vec<[f64; 2]>,
    /// ÿ_d per feature.
    pub ddy: Vec<[f64; 2]>,
}

/// Everything a real controller receives at one control instant.
#[derive(Clone, Copy, Debug)]
pub struct ControlInput<'a> {
    /// Time (s).
    pub t: f64,
    /// Time since the previous update (s); the first update receives the control period.
    pub dt: f64,
    /// Joint positions from the encoders (rad).
    pub q: &'a [f64],
    /// Joint velocities from the encoders (rad/s).
    pub dq: &'a [f64],
    /// The last measured pixel of each feature, `None` while it is not visible.
    pub pixels: &'a [Option<[f64; 2]>],
    /// Time since those pixels' image was captured (s): zero-order hold between frames.
    pub pixel_age: f64,
    /// Whether `pixels` come from a frame delivered since the previous update.
    pub new_frame: bool,
    /// Desired trajectory at `t`.
    pub desired: &'a DesiredSample,
}

/// A [`ControlInput`] that owns its data: recorded from a run and replayed later (benches,
/// tests), or kept beside a copy handed to another language.
#[derive(Clone, Debug)]
pub struct OwnedControlInput {
    /// Time (s).
    pub t: f64,
    /// Time since the previous update (s).
    pub dt: f64,
    /// Joint positions from the encoders (rad).
    pub q: Vec<f64>,
    /// Joint velocities from the encoders (rad/s).
    pub dq: Vec<f64>,
    /// The last measured pixel of each feature, `None` while it is not visible.
    pub pixels: Vec<Option<[f64; 2]>>,
    /// Time since those pixels' image was captured (s).
    pub pixel_age: f64,
    /// Whether `pixels` come from a frame delivered since the previous update.
    pub new_frame: bool,
    /// Desired trajectory at `t`.
    pub desired: DesiredSample,
}

impl OwnedControlInput {
    /// A copy of `input`.
    pub fn of(input: &ControlInput<'_>) -> Self {
        Self {
            t: input.t,
            dt: input.dt,
            q: input.q.to_vec(),
            dq: input.dq.to_vec(),
            pixels: input.pixels.to_vec(),
            pixel_age: input.pixel_age,
            new_frame: input.new_frame,
            desired: input.desired.clone(),
        }
    }

    /// As the controller sees it.
    pub fn input(&self) -> ControlInput<'_> {
        ControlInput {
            t: self.t,
            dt: self.dt,
            q: &self.q,
            dq: &self.dq,
            pixels: &self.pixels,
            pixel_age: self.pixel_age,
            new_frame: self.new_frame,
            desired: &self.desired,
        }
    }
}

/// What went wrong but left the run alive.
///
/// Two sorts ([`WarningKind::changes_figures`]): the loop departed from the law its scenario
/// configures (a feature left out, stale pixels, a projected depth estimate): the run's figures
/// are not those of that law, and a summary warns; or the law's own numerical safeguards acted
/// as configured (the damping of (34), the least-squares residual of the tall Q̂): telemetry,
/// counted and plotted, not warned about.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum WarningKind {
    /// σ_min(Q̂) < `sigma_threshold`: the pseudo-inverse (34) is damped (μ ≤ `mu_max`).
    NearSingularJacobian,
    /// A feature is not visible: its rows are left out of the law.
    FeatureLost,
    /// An estimated depth hit its lower bound: θ̂_z was projected.
    DepthAtBound,
    /// The least-squares residual of q̇_r is large (tall Q̂: Q̂q̇_r ≠ Ẑẏ_r).
    LargeResidual,
    /// Too few features are visible to control: torque is gravity/dynamics compensation only.
    NoFeatures,
    /// The last frame is older than the controller's `max_pixel_age`: no feature is used.
    StalePixels,
    /// The implicit discretization's prior inertia was not finite and positive definite: the
    /// fractional terms were sampled explicitly at this update.
    ImplicitFallback,
}

/// A warning with its context. Numbers, not text: some are raised at every update, and the
/// text is built only when asked ([`Warning::detail`]).
#[derive(Clone, Debug, PartialEq)]
pub struct Warning {
    /// Kind.
    pub kind: WarningKind,
    /// Feature index where it applies.
    pub feature: Option<usize>,
    /// The quantities behind it: NearSingularJacobian [σ_min, threshold, μ²]; DepthAtBound
    /// [bound (m), 0, 0]; LargeResidual [‖Q̂q̇_r − Ẑẏ_r‖, ‖Ẑẏ_r‖, 0] (controller image units ·
    /// m/s, as [`Telemetry::residual`]); StalePixels [age (s),
    /// limit (s), 0]; others unused.
    pub values: [f64; 3],
}

impl WarningKind {
    /// Every kind.
    pub const ALL: [Self; 7] = [
        Self::NearSingularJacobian,
        Self::FeatureLost,
        Self::DepthAtBound,
        Self::LargeResidual,
        Self::NoFeatures,
        Self::StalePixels,
        Self::ImplicitFallback,
    ];

    /// The kind's name (its `Debug` form, the key of a summary's warning counts).
    pub fn name(self) -> &'static str {
        match self {
            Self::NearSingularJacobian => "NearSingularJacobian",
            Self::FeatureLost => "FeatureLost",
            Self::DepthAtBound => "DepthAtBound",
            Self::LargeResidual => "LargeResidual",
            Self::NoFeatures => "NoFeatures",
            Self::StalePixels => "StalePixels",
            Self::ImplicitFallback => "ImplicitFallback",
        }
    }

    /// The kind of a [`Self::name`].
    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|k| k.name() == name)
    }

    /// Whether the kind means the run's figures are not those of the law its scenario
    /// configures (a summary warns about it); `false`: the law's configured numerical
    /// safeguard acted, which is telemetry (the damping of (34) below `sigma_threshold`, the
    /// least-squares residual of the stacked Q̂ (NOTES §2)).
    pub fn changes_figures(self) -> bool {
        !matches!(self, Self::NearSingularJacobian | Self::LargeResidual)
    }

    /// One sentence: what happened, why it matters and what to change.
    pub fn advice(self) -> &'static str {
        match self {
            Self::NearSingularJacobian => {
                "σ_min(Q̂) fell below controller.scheme.sigma_threshold, so the pseudo-inverse (34) \
                 was damped (μ² = (1 − (σ_min/sigma_threshold)²)·mu_max²), which slows the image \
                 error only along Q̂'s weakest direction; lower sigma_threshold or mu_max for less \
                 damping, or move the camera or the board so that the features span more of the \
                 image"
            }
            Self::FeatureLost => {
                "a feature was out of view or occluded and left out of the law, so the image \
                 error was not driven to zero there; move the desired trajectory, the camera or \
                 the obstacles so that every feature stays visible"
            }
            Self::DepthAtBound => {
                "an estimated depth ẑ hit controller.scheme.depth_min or depth_max and θ̂_z was \
                 projected, so the depth law (46) did not run as written; lower psi_z_inv or \
                 widen the depth bounds"
            }
            Self::LargeResidual => {
                "Q̂q̇_r missed Ẑẏ_r by more than controller.scheme.residual_warning of its norm \
                 (four features give Q̂ more rows than joints, so (33) holds only in the \
                 least-squares sense, NOTES §2); raise residual_warning to count fewer, or use \
                 law = \"square\" for an exact inverse"
            }
            Self::NoFeatures => {
                "no feature was visible, so the torque held the arm with the dynamics term only \
                 and the image error was not controlled; keep the board in the camera's view"
            }
            Self::StalePixels => {
                "the last frame was older than controller.scheme.max_pixel_age, so image \
                 feedback and adaptation paused; lower the sensor latency or drops, or raise \
                 max_pixel_age if older pixels are acceptable"
            }
            Self::ImplicitFallback => {
                "the prior inertia H(q; θ̂_d(0)) + diag(controller.prior.armature) was not finite                  and positive definite, so discretization = \"implicit\" sampled the fractional                  terms explicitly (the paper's law, which cycles near convergence); check                  controller.prior.dynamics_scale and controller.prior.armature"
            }
        }
    }
}

impl Warning {
    /// A warning without numbers.
    pub fn new(kind: WarningKind, feature: Option<usize>) -> Self {
        Self::with_values(kind, feature, [0.0; 3])
    }

    /// A warning with its quantities (see [`Warning::values`]).
    pub fn with_values(kind: WarningKind, feature: Option<usize>, values: [f64; 3]) -> Self {
        Self {
            kind,
            feature,
            values,
        }
    }

    /// Human-readable detail.
    pub fn detail(&self) -> String {
        let [a, b, c] = self.values;
        let f = self.feature.map_or("?".to_string(), |i| i.to_string());
        match self.kind {
            WarningKind::NearSingularJacobian => {
                format!(
                    "σ_min(Q̂) = {a:.3e} < sigma_threshold = {b:.3e}: pseudo-inverse (34) damped, μ² = {c:.3e} (μ ≤ mu_max)"
                )
            }
            WarningKind::FeatureLost => format!("feature {f} not visible: left out of the law"),
            WarningKind::DepthAtBound => format!("ẑ{f} projected onto {a} m"),
            WarningKind::LargeResidual => {
                format!("‖Q̂q̇_r − Ẑẏ_r‖ = {a:.3e} of ‖Ẑẏ_r‖ = {b:.3e}")
            }
            WarningKind::StalePixels => {
                format!(
                    "pixels {a:.3} s old (limit {b:.3} s): held, no image feedback or adaptation"
                )
            }
            WarningKind::NoFeatures => {
                "no feature visible: q̇_r = 0, holding with the dynamics term".to_string()
            }
            WarningKind::ImplicitFallback => {
                "prior inertia not positive definite: fractional terms sampled explicitly"
                    .to_string()
            }
        }
    }
}

impl std::fmt::Display for Warning {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{:?}: {}", self.kind, self.detail())
    }
}

/// What a controller returns.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ControlOutput {
    /// Joint torques (N·m), finite.
    pub tau: Vec<f64>,
    /// Warnings raised by this update.
    pub warnings: Vec<Warning>,
}

/// The controller's internal signals, for plots and the Lyapunov function.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Telemetry {
    /// Estimated depth per feature (m), if the scheme estimates depth.
    pub depth_estimates: Vec<f64>,
    /// ‖θ̂_d‖, if estimated.
    pub theta_d_norm: Option<f64>,
    /// ‖θ̂_k‖, if estimated.
    pub theta_k_norm: Option<f64>,
    /// ‖θ̂_z‖, if estimated.
    pub theta_z_norm: Option<f64>,
    /// Image error Δy = y − y_d, stacked (px); empty entries for hidden features are 0.
    pub image_error: Vec<f64>,
    /// Sliding vector s_q = q̇ − q̇_r (35).
    pub s_q: Vec<f64>,
    /// Reference joint velocity q̇_r (33).
    pub dq_r: Vec<f64>,
    /// Smallest singular value of Q̂ over the largest.
    pub jacobian_inverse_condition: f64,
    /// ‖Q̂q̇_r − Ẑẏ_r‖, the least-squares residual of (33), in controller image units · m/s
    /// (px·m/s ÷ `image_scale`; px·m/s only when image_scale = 1): Q̂ and ẏ_r are those of the law.
    pub residual: f64,
    /// ρ = Q̂q̇_r − Ẑẏ_r per feature, stacked as `image_error` (2 per feature, 0 for a feature
    /// not in the law), in the units of `residual`. Zero where (34) is an exact inverse.
    pub lsq_residual: Vec<f64>,
    /// sig(Δy)^α1ᵀ K_y ρ: the term ρ adds to V̇ of (57) (it enters (50) as +ρ), in the units of
    /// V̇ (K_y · unit^α1 · unit·m/s, unit = the controller image unit). It has no sign; where it
    /// exceeds `image_dissipation` the image part of V̇ can be positive.
    pub residual_power: f64,
    /// λ Σ_i ẑ_i Δy_iᵀ K_y sig(Δy_i)^α1, the image dissipation of (57) with ẑ for z (same units
    /// as `residual_power`).
    pub image_dissipation: f64,
    /// The features in the law at this update, 0-based: every visible one for the stacked law,
    /// n/2 of them for the square one.
    pub law_features: Vec<usize>,
    /// Image gain λ in use (after (66) for IBUVS-AAG).
    pub lambda: f64,
    /// The damping of the pseudo-inverse (34) at this update, for a scheme that damps one.
    pub pinv: Option<PinvDamping>,
}

/// The damped least-squares pseudo-inverse of one update (Q̂⁺ of (34), J⁺ of a baseline):
/// μ² = (1 − (σ_min/sigma_threshold)²)·mu_max² while σ_min < sigma_threshold, else 0.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct PinvDamping {
    /// μ² used (0: σ_min ≥ `sigma_threshold`, undamped).
    pub mu2: f64,
    /// The controller's threshold on σ_min (its image unit · m/rad for IBUVS, px/rad for the
    /// baselines).
    pub sigma_threshold: f64,
    /// The largest damping factor μ (same unit).
    pub mu_max: f64,
}

/// A visual servoing controller: one update per control period.
///
/// Controllers are cloneable (through [`ControllerClone`], implemented for every `Clone`
/// controller), so that a simulation's state can be forked or checkpointed with its estimates.
/// They are `Send + Sync` (plain data): a simulation, whose models hold the scenario's controller
/// as built, can then be moved to another thread, as the Python batch of the vector environment
/// does to step its simulations in parallel.
pub trait Controller: Send + Sync + ControllerClone {
    /// Short name used in traces and tables (e.g. "IBUVS-F").
    fn name(&self) -> &str;
    /// Computes the torque for this instant and advances internal estimates by `input.dt`.
    fn update(&mut self, input: &ControlInput<'_>) -> Result<ControlOutput, ControlError>;
    /// Internal signals after the last update.
    fn telemetry(&self) -> Telemetry;
    /// Current estimates, flattened, for the Lyapunov function: (θ̂_d, θ̂_k, θ̂_z); empty if none.
    fn estimates(&self) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        (Vec::new(), Vec::new(), Vec::new())
    }
    /// The Lyapunov function (52) of the last update given the plant's truth, if the scheme has one.
    fn lyapunov(&self, _truth: &crate::LyapunovTruth<'_>) -> Option<f64> {
        None
    }
    /// The controller's estimate of the image Jacobian ∂y/∂q (22), 2 rows per feature (u, v),
    /// one column per joint, in pixels per radian, if it has one. Compare it with the true one
    /// ([`crate::regressor::image_jacobian`] of the true parameters) by
    /// [`crate::jacobian_angles`].
    fn image_jacobian(&self) -> Option<nalgebra::DMatrix<f64>> {
        None
    }
    /// Whether the controller has the split loop's two stages ([`Self::image_update`],
    /// [`Self::joint_update`]); a scenario with `update_on = "split"` needs it.
    fn splits(&self) -> bool {
        false
    }
    /// Split loop, image stage (once per camera frame): the image-driven terms for `input`
    /// (IBUVS: q̇_r of (33), q̈_r, −Q̂ᵀK_y sig(Δy)^α1 of (36), one step of (45)-(46) over
    /// `input.dt`, the time since the last image stage), kept for the joint stages until the
    /// next frame. Gives its warnings. A controller without the split refuses it.
    fn image_update(
        &mut self,
        _input: &ControlInput<'_>,
    ) -> Result<Vec<crate::Warning>, ControlError> {
        Err(self.no_split())
    }
    /// Split loop, joint stage (every physics step, on the encoders): the torque from the joint
    /// positions and velocities of `input` with the image stage's outputs held (IBUVS: Y_d θ̂_d
    /// with one step of (44) over `input.dt`, −K_s sig(s_q)^α2, s_q = q̇ − q̇_r). A controller
    /// without the split refuses it.
    fn joint_update(&mut self, _input: &ControlInput<'_>) -> Result<ControlOutput, ControlError> {
        Err(self.no_split())
    }
    /// The error of a split-loop call to a controller without one.
    fn no_split(&self) -> ControlError {
        ControlError::BadConfig {
            field: "controller.update_on".into(),
            reason: format!("\"split\": controller `{}` has no split loop", self.name()),
        }
    }
}

/// Cloning a boxed controller: implemented for every `Controller + Clone`, so a controller only
/// has to derive `Clone`.
pub trait ControllerClone {
    /// A boxed copy of this controller, estimates and all.
    fn clone_box(&self) -> Box<dyn Controller>;
}

impl<T: Controller + Clone + 'static> ControllerClone for T {
    fn clone_box(&self) -> Box<dyn Controller> {
        Box::new(self.clone())
    }
}

impl Clone for Box<dyn Controller> {
    fn clone(&self) -> Self {
        self.clone_box()
    }
}
