//! One sample of the plotted time series.

/// One sample of every plotted signal, logged by [`crate::RerunRecorder::log_series`]
/// (typically at the control rate, e.g. 100 Hz).
///
/// Entity paths (all under `series/`):
///
/// | field | entity | one line per |
/// |---|---|---|
/// | `feature_error_px` | `series/error/feature_px` | feature (`f0`, `f1`, ...) |
/// | `avg_error_px` | `series/error/avg_px` | – |
/// | `q` | `series/joints/q` | joint (`q1`..`q6`) |
/// | `dq` | `series/joints/dq` | joint (`dq1`..`dq6`) |
/// | `tau` | `series/joints/tau` | joint (`tau1`..`tau6`) |
/// | `depth_true` | `series/depth/true` | feature (`z0 true`, ...) |
/// | `depth_estimated` | `series/depth/estimated` | feature (`z0 est`, ...) |
/// | `theta_d_norm` | `series/estimates/theta_d` | – |
/// | `theta_k_norm` | `series/estimates/theta_k` | – |
/// | `theta_z_norm` | `series/estimates/theta_z` | – |
/// | `lyapunov` | `series/lyapunov/V` | – |
/// | `extra` | `series/extra/<name>` | – |
///
/// Empty vectors and `None` values are simply not logged for that sample, so a
/// controller without estimates (IBUVS-F) leaves those plots empty. Non-finite
/// values are logged as they are (the viewer shows a gap).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SeriesFrame {
    /// Simulated time, seconds.
    pub t: f64,
    /// Per-feature image error `‖s_i − s_i*‖`, pixels.
    pub feature_error_px: Vec<f64>,
    /// Average of the per-feature image errors, pixels.
    pub avg_error_px: Option<f64>,
    /// Joint positions, rad.
    pub q: [f64; 6],
    /// Joint velocities, rad/s.
    pub dq: [f64; 6],
    /// Joint torques, N·m.
    pub tau: [f64; 6],
    /// True feature depths in the camera frame, metres.
    pub depth_true: Vec<f64>,
    /// Estimated feature depths, metres (empty if the controller has none).
    pub depth_estimated: Vec<f64>,
    /// Norm of the estimated depth-independent parameters θ_d.
    pub theta_d_norm: Option<f64>,
    /// Norm of the estimated kinematic parameters θ_k.
    pub theta_k_norm: Option<f64>,
    /// Norm of the estimated depth parameters θ_z.
    pub theta_z_norm: Option<f64>,
    /// Lyapunov function value V.
    pub lyapunov: Option<f64>,
    /// Free-form extra signals: `(name, value)`, logged to `series/extra/<name>`.
    /// The name must be a valid entity-path part (letters, digits, `_`, `-`, `.`).
    pub extra: Vec<(String, f64)>,
}
