//! Controllers across the boundary.
//!
//! - [`PyController`]: a Python object with `update(inp) -> tau` as a Rust [`Controller`],
//!   called under the GIL at each control update with a [`ControlInput`] that holds exactly the
//!   fields of [`vs_control::ControlInput`]; an exception becomes [`ControlError::BadInput`] with
//!   the Python traceback (the run stops, `stopped_early` says `controller failure: …`); τ goes
//!   back unchanged, so the watchdog refuses a non-finite one before the plant, as in Rust.
//! - [`ExternalDrive`]: a command set from outside and held (the Gymnasium environment's
//!   action), made a torque at each update by its [`DriveMode`]: the torque itself, on top of the
//!   prior's gravity, a joint-velocity loop on the prior's model, or a residual added to the
//!   scenario's own controller.
//! - [`RustController`]: a scenario's own Rust controller callable from Python.
//! - [`Kinematics`]: what a controller may know besides its inputs
//!   ([`testbed::setup::ControllerPrior`]): the kinematic model, the prior rig's image Jacobian,
//!   the dynamics prior's gravity. Nothing of the true camera, board or dynamics.

use std::sync::{Arc, Mutex};

use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1};
use pyo3::prelude::*;
use pyo3::types::PyDict;
use testbed::setup::ControllerPrior;
use vs_control::{
    ControlError, ControlInput as RustInput, ControlOutput, Controller, DesiredSample, Telemetry,
};
use vs_robot::CameraMounting;

use crate::to_py_err;

/// A vector as a 1-D float64 array.
pub fn array1<'py>(py: Python<'py>, v: &[f64]) -> Bound<'py, PyArray1<f64>> {
    PyArray1::from_slice(py, v)
}

/// `rows` × `cols` row-major values as a 2-D float64 array.
pub fn array2<'py>(
    py: Python<'py>,
    v: Vec<f64>,
    rows: usize,
    cols: usize,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    PyArray1::from_vec(py, v).reshape([rows, cols])
}

/// Pixels per feature as an nf × 2 array, NaN where `None`.
pub fn pixels_array<'py>(
    py: Python<'py>,
    px: &[Option<[f64; 2]>],
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let v = px.iter().flat_map(|p| p.unwrap_or([f64::NAN; 2])).collect();
    array2(py, v, px.len(), 2)
}

/// Points per feature as an nf × 2 array.
pub fn points_array<'py>(py: Python<'py>, px: &[[f64; 2]]) -> PyResult<Bound<'py, PyArray2<f64>>> {
    array2(py, px.iter().flatten().copied().collect(), px.len(), 2)
}

/// A DMatrix as a 2-D array.
pub fn matrix_array<'py>(
    py: Python<'py>,
    m: &nalgebra::DMatrix<f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (r, c) = m.shape();
    array2(py, m.transpose().as_slice().to_vec(), r, c)
}

/// A float vector from Python: a float64 array without a copy through Python, else any
/// sequence of numbers.
pub fn vec_of(v: &Bound<'_, PyAny>) -> PyResult<Vec<f64>> {
    if let Ok(a) = v.extract::<PyReadonlyArray1<'_, f64>>() {
        return Ok(a.as_array().to_vec());
    }
    if v.hasattr("tolist")? {
        return v.call_method0("tolist")?.extract();
    }
    v.extract()
}

/// The desired trajectory sample as a dict of nf × 2 arrays `y`, `dy`, `ddy`.
fn desired_dict<'py>(py: Python<'py>, d: &DesiredSample) -> PyResult<Bound<'py, PyDict>> {
    let out = PyDict::new(py);
    out.set_item("y", points_array(py, &d.y)?)?;
    out.set_item("dy", points_array(py, &d.dy)?)?;
    out.set_item("ddy", points_array(py, &d.ddy)?)?;
    Ok(out)
}

/// What a controller receives at one control update (the fields of the Rust `ControlInput`):
/// `t`, `dt` (s since the previous update), `q`, `dq` (encoders, rad, rad/s), `pixels`
/// (nf × 2 px, the last measured pixel of each feature, NaN while not visible) with `visible`
/// (nf bools), `pixel_age` (s since that image was captured), `new_frame` (a frame arrived since
/// the previous update), `desired` (dict of nf × 2 arrays `y`, `dy`, `ddy`: y_d, ẏ_d, ÿ_d).
#[pyclass(frozen, module = "ibuvs._ibuvs")]
pub struct ControlInput {
    /// Time (s).
    #[pyo3(get)]
    t: f64,
    /// Time since the previous update (s).
    #[pyo3(get)]
    dt: f64,
    /// Joint positions (rad).
    #[pyo3(get)]
    q: Py<PyArray1<f64>>,
    /// Joint velocities (rad/s).
    #[pyo3(get)]
    dq: Py<PyArray1<f64>>,
    /// Measured pixels, nf × 2, NaN while not visible.
    #[pyo3(get)]
    pixels: Py<PyArray2<f64>>,
    /// Whether each feature is visible.
    #[pyo3(get)]
    visible: Py<PyArray1<bool>>,
    /// Age of the pixels (s).
    #[pyo3(get)]
    pixel_age: f64,
    /// A new frame since the previous update.
    #[pyo3(get)]
    new_frame: bool,
    /// y_d, ẏ_d, ÿ_d.
    #[pyo3(get)]
    desired: Py<PyDict>,
    /// The Rust-side copy, for [`RustController`].
    raw: vs_control::OwnedControlInput,
}

impl ControlInput {
    fn new(py: Python<'_>, i: &RustInput<'_>) -> PyResult<Self> {
        let visible: Vec<bool> = i.pixels.iter().map(|p| p.is_some()).collect();
        Ok(Self {
            t: i.t,
            dt: i.dt,
            q: array1(py, i.q).unbind(),
            dq: array1(py, i.dq).unbind(),
            pixels: pixels_array(py, i.pixels)?.unbind(),
            visible: PyArray1::from_vec(py, visible).unbind(),
            pixel_age: i.pixel_age,
            new_frame: i.new_frame,
            desired: desired_dict(py, i.desired)?.unbind(),
            raw: vs_control::OwnedControlInput::of(i),
        })
    }
}

#[pymethods]
impl ControlInput {
    fn __repr__(&self) -> String {
        format!(
            "ControlInput(t={}, dt={}, pixel_age={}, new_frame={}, visible={:?})",
            self.t,
            self.dt,
            self.pixel_age,
            self.new_frame,
            self.raw
                .pixels
                .iter()
                .map(|p| p.is_some())
                .collect::<Vec<_>>()
        )
    }
}

/// The Python traceback of an exception, as `traceback.format_exception` prints it.
pub fn traceback_text(py: Python<'_>, e: &PyErr) -> String {
    let formatted = py.import("traceback").and_then(|tb| {
        tb.call_method1(
            "format_exception",
            (e.get_type(py), e.value(py), e.traceback(py)),
        )?
        .extract::<Vec<String>>()
    });
    match formatted {
        Ok(lines) => lines.concat().trim_end().to_string(),
        Err(_) => e.to_string(),
    }
}

/// A Python controller as a Rust one.
pub struct PyController {
    obj: Py<PyAny>,
    name: String,
}

impl Clone for PyController {
    fn clone(&self) -> Self {
        Python::attach(|py| Self {
            obj: self.obj.clone_ref(py),
            name: self.name.clone(),
        })
    }
}

impl PyController {
    /// Wraps `obj` (its `update` method is called); named `python:NAME`, NAME its `name`
    /// attribute or its class name.
    pub fn new(obj: &Bound<'_, PyAny>) -> PyResult<Self> {
        if !obj.getattr("update").is_ok_and(|u| u.is_callable()) {
            return Err(pyo3::exceptions::PyTypeError::new_err(
                "controller: expected an object with a method update(inp) -> tau",
            ));
        }
        let name = match obj.getattr("name").and_then(|n| n.extract::<String>()) {
            Ok(n) => n,
            Err(_) => obj.get_type().name()?.to_string(),
        };
        Ok(Self {
            obj: obj.clone().unbind(),
            name: format!("python:{name}"),
        })
    }

    /// The Python object.
    pub fn object(&self) -> &Py<PyAny> {
        &self.obj
    }

    /// Its name (`python:NAME`).
    pub fn name(&self) -> &str {
        &self.name
    }

    fn call(&self, py: Python<'_>, input: &RustInput<'_>) -> PyResult<Vec<f64>> {
        let inp = Bound::new(py, ControlInput::new(py, input)?)?;
        let tau = self.obj.bind(py).call_method1("update", (inp,))?;
        vec_of(&tau)
    }
}

impl Controller for PyController {
    fn name(&self) -> &str {
        &self.name
    }

    fn update(&mut self, input: &RustInput<'_>) -> Result<ControlOutput, ControlError> {
        let tau = Python::attach(|py| {
            self.call(py, input).map_err(|e| ControlError::BadInput {
                controller: self.name.clone(),
                reason: format!(
                    "Python exception in update() at t = {:.4} s:\n{}",
                    input.t,
                    traceback_text(py, &e)
                ),
            })
        })?;
        if tau.len() != input.q.len() {
            return Err(ControlError::BadInput {
                controller: self.name.clone(),
                reason: format!(
                    "update() returned {} torques for {} joints",
                    tau.len(),
                    input.q.len()
                ),
            });
        }
        // Non-finite entries go on as they are: the watchdog refuses them before the plant.
        Ok(ControlOutput {
            tau,
            warnings: Vec::new(),
        })
    }

    fn telemetry(&self) -> Telemetry {
        Telemetry::default()
    }
}

/// What the command held by an [`ExternalDrive`] means: the Gymnasium environment's action
/// modes that need a loop in Rust (the environment's `normalized` mode is `Torque` scaled in
/// Python).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum DriveMode {
    /// τ = u (N·m).
    Torque,
    /// τ = ĝ(q) + u: u (N·m) on top of the dynamics prior's gravity, as the MICO's base does in
    /// its torque mode.
    GravityCompensated,
    /// τ = ĝ(q) + K_v (u − q̇): a joint-velocity loop on the prior's model, u the commanded
    /// q̇ (rad/s).
    JointVelocity,
    /// τ = τ_c + u: u (N·m) added to the scenario's own controller's torque τ_c.
    Residual,
}

impl DriveMode {
    /// The modes' names, as Python gives them.
    pub const NAMES: [&'static str; 4] = [
        "torque",
        "gravity_compensated",
        "joint_velocity",
        "residual",
    ];

    /// The mode of a name of [`Self::NAMES`].
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "torque" => Some(Self::Torque),
            "gravity_compensated" => Some(Self::GravityCompensated),
            "joint_velocity" => Some(Self::JointVelocity),
            "residual" => Some(Self::Residual),
            _ => None,
        }
    }

    /// Its name.
    pub fn name(self) -> &'static str {
        match self {
            Self::Torque => "torque",
            Self::GravityCompensated => "gravity_compensated",
            Self::JointVelocity => "joint_velocity",
            Self::Residual => "residual",
        }
    }

    /// Whether the drive is a low-level loop of the arm's base, run at every physics step (the
    /// scenario's control rate is then the physics rate): gravity compensation and the
    /// joint-velocity loop.
    pub fn at_physics_rate(self) -> bool {
        matches!(self, Self::GravityCompensated | Self::JointVelocity)
    }

    /// Whether the command is a torque (N·m), not a velocity.
    pub fn command_is_torque(self) -> bool {
        self != Self::JointVelocity
    }
}

/// The velocity gain K_v (N·m per rad/s) of the joint-velocity drive when none is given, for a
/// 6-joint arm (the MICO): 40 on the three large actuators, 10 on the wrist. The loop
/// τ = ĝ(q) + K_v (q̇_cmd − q̇) is a discrete P loop at the physics rate, stable while
/// dt·K_v / I_j < 2 for each joint's inertia I_j seen from the motor (link and reflected rotor).
/// Measured on eth_cam2 and eih_pose1 (dt = 1 ms, their armature), it oscillates from about 75
/// on joints 1-3 (joint 3 binding) and 22 on the wrist: these defaults are about half that. Its
/// steady-state error is the prior's gravity error over K_v (eth_cam2, a prior 20 % light and
/// no board: 0.05 rad/s on joint 2, 0.04 on joint 4; `crates/python/tests/test_gym.py`).
pub const DEFAULT_VELOCITY_GAIN: [f64; 6] = [40.0, 40.0, 40.0, 10.0, 10.0, 10.0];

/// A command set from outside and held, turned into a torque at each control update by its
/// [`DriveMode`]: the Gymnasium environment's action. It sees only the controller's inputs
/// (encoders, pixels) and the prior ([`ControllerPrior`]: ĝ(q) of θ̂_d(0)), or is the
/// scenario's own controller plus the residual; nothing of the true plant or camera.
#[derive(Clone)]
pub struct ExternalDrive {
    mode: DriveMode,
    /// The command the next updates use (N·m, or rad/s for [`DriveMode::JointVelocity`]).
    command: Arc<Mutex<Vec<f64>>>,
    /// The prior whose gravity the gravity-compensated and velocity drives use.
    prior: Arc<ControllerPrior>,
    /// K_v of the velocity drive (N·m per rad/s, one per joint).
    velocity_gain: Vec<f64>,
    /// The scenario's own controller of the residual drive.
    inner: Option<Box<dyn Controller>>,
    name: String,
}

impl ExternalDrive {
    /// A drive of `mode` holding `command` (one value per joint); `inner` is the scenario's
    /// controller (used by [`DriveMode::Residual`] only), `velocity_gain` K_v (used by
    /// [`DriveMode::JointVelocity`] only).
    pub fn new(
        mode: DriveMode,
        command: Arc<Mutex<Vec<f64>>>,
        prior: Arc<ControllerPrior>,
        velocity_gain: Vec<f64>,
        inner: Box<dyn Controller>,
    ) -> Self {
        let name = match mode {
            DriveMode::Torque => "external torque".to_string(),
            DriveMode::GravityCompensated => "external torque + prior gravity".to_string(),
            DriveMode::JointVelocity => "external joint velocity (prior gravity + K_v)".to_string(),
            DriveMode::Residual => format!("{} + external residual", inner.name()),
        };
        Self {
            mode,
            command,
            prior,
            velocity_gain,
            inner: (mode == DriveMode::Residual).then_some(inner),
            name,
        }
    }

    fn bad(&self, reason: String) -> ControlError {
        ControlError::BadInput {
            controller: self.name.clone(),
            reason,
        }
    }

    /// ĝ(q) of the prior.
    fn gravity(&self, q: &[f64]) -> Result<nalgebra::DVector<f64>, ControlError> {
        self.prior
            .gravity(q)
            .map_err(|e| self.bad(format!("prior gravity: {e:#}")))
    }
}

impl Controller for ExternalDrive {
    fn name(&self) -> &str {
        &self.name
    }

    fn update(&mut self, input: &RustInput<'_>) -> Result<ControlOutput, ControlError> {
        let u = self
            .command
            .lock()
            .map_err(|_| self.bad("the command's lock is poisoned".into()))?
            .clone();
        if u.len() != input.q.len() {
            return Err(self.bad(format!("{} commands for {} joints", u.len(), input.q.len())));
        }
        // Non-finite commands go on as they are: the watchdog refuses the torque.
        let (tau, warnings) = match self.mode {
            DriveMode::Torque => (u, Vec::new()),
            DriveMode::GravityCompensated => {
                let g = self.gravity(input.q)?;
                (g.iter().zip(&u).map(|(g, u)| g + u).collect(), Vec::new())
            }
            DriveMode::JointVelocity => {
                let g = self.gravity(input.q)?;
                let tau = (0..u.len())
                    .map(|j| g[j] + self.velocity_gain[j] * (u[j] - input.dq[j]))
                    .collect();
                (tau, Vec::new())
            }
            DriveMode::Residual => {
                let inner = self
                    .inner
                    .as_mut()
                    .expect("the residual drive holds the scenario's controller");
                let out = inner.update(input)?;
                let tau = out.tau.iter().zip(&u).map(|(t, u)| t + u).collect();
                (tau, out.warnings)
            }
        };
        Ok(ControlOutput { tau, warnings })
    }

    fn telemetry(&self) -> Telemetry {
        self.inner
            .as_ref()
            .map_or_else(Telemetry::default, |c| c.telemetry())
    }

    fn estimates(&self) -> (Vec<f64>, Vec<f64>, Vec<f64>) {
        self.inner
            .as_ref()
            .map_or_else(|| (Vec::new(), Vec::new(), Vec::new()), |c| c.estimates())
    }

    fn lyapunov(&self, truth: &vs_control::LyapunovTruth<'_>) -> Option<f64> {
        self.inner.as_ref().and_then(|c| c.lyapunov(truth))
    }

    fn image_jacobian(&self) -> Option<nalgebra::DMatrix<f64>> {
        self.inner.as_ref().and_then(|c| c.image_jacobian())
    }
}

/// What a controller may know besides its inputs: the robot's kinematic model (URDF), the camera
/// mounting kind, the image Jacobian of its prior rig (the believed intrinsics, placement and
/// features of `controller.prior`: the Broyden baseline's J0), gravity of its dynamics prior
/// θ̂_d(0) = `controller.prior.dynamics_scale` × θ_d. Nothing of the true camera, board or
/// dynamics.
#[pyclass(frozen, module = "ibuvs._ibuvs")]
pub struct Kinematics {
    prior: ControllerPrior,
}

impl Kinematics {
    /// Of a controller prior.
    pub fn new(prior: ControllerPrior) -> Self {
        Self { prior }
    }

    /// `f` of the prior at `q`: the convert-and-call of every method taking joint angles. `q`
    /// must be one angle per joint (else a `ValueError`); an error of `f` raises `IbuvsError`.
    fn at<T, E: Into<anyhow::Error>>(
        &self,
        q: &Bound<'_, PyAny>,
        f: impl FnOnce(&ControllerPrior, &[f64]) -> Result<T, E>,
    ) -> PyResult<T> {
        let q = vec_of(q)?;
        let n = self.prior.model.dof();
        if q.len() != n {
            return Err(pyo3::exceptions::PyValueError::new_err(format!(
                "q: {} angles for {n} joints",
                q.len()
            )));
        }
        f(&self.prior, &q).map_err(|e| to_py_err(e.into()))
    }
}

/// A 2-D float64 array returned to Python.
type Array2<'py> = PyResult<Bound<'py, PyArray2<f64>>>;

/// A 4×4 homogeneous matrix.
fn homogeneous<'py>(
    py: Python<'py>,
    r: &nalgebra::Matrix3<f64>,
    p: &nalgebra::Vector3<f64>,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let mut m = nalgebra::DMatrix::identity(4, 4);
    m.view_mut((0, 0), (3, 3)).copy_from(r);
    m.view_mut((0, 3), (3, 1)).copy_from(p);
    matrix_array(py, &m)
}

#[pymethods]
impl Kinematics {
    /// Number of joints.
    #[getter]
    fn dof(&self) -> usize {
        self.prior.model.dof()
    }

    /// Number of features.
    #[getter]
    fn feature_count(&self) -> usize {
        self.prior.rig.feature_count()
    }

    /// `"eye_to_hand"` or `"eye_in_hand"`.
    #[getter]
    fn mounting(&self) -> &'static str {
        match self.prior.mounting {
            CameraMounting::EyeToHand => "eye_to_hand",
            CameraMounting::EyeInHand => "eye_in_hand",
        }
    }

    /// Control rate (Hz).
    #[getter]
    fn rate_hz(&self) -> f64 {
        self.prior.rate_hz
    }

    /// Joint names, base to tip.
    #[getter]
    fn joint_names(&self) -> Vec<String> {
        self.prior
            .model
            .joints
            .iter()
            .map(|j| j.name.clone())
            .collect()
    }

    /// URDF effort limits (N·m).
    #[getter]
    fn effort_limits<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        array1(py, &self.prior.model.effort_limits())
    }

    /// URDF velocity limits (rad/s).
    #[getter]
    fn velocity_limits<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        array1(py, &self.prior.model.velocity_limits())
    }

    /// The prior's intrinsics [fx, fy, u0, v0] (px): `controller.prior.intrinsics`.
    #[getter]
    fn prior_intrinsics(&self) -> [f64; 4] {
        let c = self.prior.rig.camera();
        [c.fx, c.fy, c.u0, c.v0]
    }

    /// The image size (px) [width, height].
    #[getter]
    fn image_size(&self) -> [u32; 2] {
        let c = self.prior.rig.camera();
        [c.width, c.height]
    }

    /// Pose of the tool frame in the base frame, T_e^b(q), 4 × 4.
    fn tool_pose<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>) -> Array2<'py> {
        let t = self.at(q, |p, q| p.model.tool_pose(q))?;
        let r = t.rotation.to_rotation_matrix();
        homogeneous(py, r.matrix(), &t.translation.vector)
    }

    /// T(q) of the unified model (20), Table 1: T_e^b eye-to-hand, its inverse eye-in-hand, 4 × 4.
    fn unified_transform<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>) -> Array2<'py> {
        let t = self.at(q, |p, q| p.model.unified_transform(q, p.mounting))?;
        homogeneous(py, &t.r, &t.p)
    }

    /// Geometric Jacobian of the tool frame in the base frame (6 × n: linear, then angular).
    fn geometric_jacobian<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>) -> Array2<'py> {
        matrix_array(py, &self.at(q, |p, q| p.model.geometric_jacobian(q))?)
    }

    /// The prior rig's image Jacobian D̂/ẑ at q (2 nf × n, px/rad; rows u1, v1, u2, …).
    fn prior_image_jacobian<'py>(&self, py: Python<'py>, q: &Bound<'py, PyAny>) -> Array2<'py> {
        matrix_array(py, &self.at(q, |p, q| p.image_jacobian(q))?)
    }

    /// Gravity torques of the dynamics prior θ̂_d(0) at q (N·m).
    fn prior_gravity<'py>(
        &self,
        py: Python<'py>,
        q: &Bound<'py, PyAny>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        Ok(array1(py, self.at(q, |p, q| p.gravity(q))?.as_slice()))
    }

    fn __repr__(&self) -> String {
        format!(
            "Kinematics({}, {} joints, {} features, {})",
            self.prior.model.name,
            self.dof(),
            self.feature_count(),
            self.mounting()
        )
    }
}

/// A scenario's own Rust controller (IBUVS-F, -A, -AAG or a baseline, as the scenario file
/// configures it, started from its prior), callable from Python: `update(inp) -> tau`. Passed as
/// a Simulation's `controller`, it runs through the Python boundary (the comparison of the
/// examples and the bench).
#[pyclass(unsendable, module = "ibuvs._ibuvs")]
pub struct RustController {
    inner: Box<dyn Controller>,
    /// The controller as built (its prior), for `reset`.
    initial: Box<dyn Controller>,
}

impl RustController {
    /// A Rust controller as built (its prior kept for `reset`).
    pub fn from_controller(controller: Box<dyn Controller>) -> Self {
        Self {
            initial: controller.clone(),
            inner: controller,
        }
    }
}

#[pymethods]
impl RustController {
    /// The controller of scenario `scenario` (name or path) with `overrides` applied.
    #[new]
    #[pyo3(signature = (scenario, overrides=None))]
    fn py_new(scenario: &str, overrides: Option<&Bound<'_, PyDict>>) -> PyResult<Self> {
        let ov = crate::overrides::parse(overrides)?;
        let root = testbed::repo_root();
        let loaded = crate::overrides::load(scenario, &root, &ov).map_err(to_py_err)?;
        let controller = testbed::Models::build(&loaded)
            .map(|m| m.controller())
            .map_err(to_py_err)?;
        Ok(Self {
            initial: controller.clone(),
            inner: controller,
        })
    }

    /// Back to the controller as built (its estimates at their prior); a Simulation calls it
    /// at its own reset.
    fn reset(&mut self) {
        self.inner = self.initial.clone();
    }

    /// The controller's name (e.g. "IBUVS-F").
    #[getter]
    fn name(&self) -> String {
        self.inner.name().to_string()
    }

    /// One update: the torque (N·m). A controller error raises `IbuvsError`.
    fn update<'py>(
        &mut self,
        py: Python<'py>,
        inp: &Bound<'py, ControlInput>,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let input = inp.get().raw.input();
        let out = self.inner.update(&input).map_err(|e| to_py_err(e.into()))?;
        Ok(array1(py, &out.tau))
    }

    /// The estimates (θ̂_d, θ̂_k, θ̂_z), flattened (empty arrays for a scheme without one).
    fn estimates<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyDict>> {
        let (d, k, z) = self.inner.estimates();
        let out = PyDict::new(py);
        out.set_item("theta_d", array1(py, &d))?;
        out.set_item("theta_k", array1(py, &k))?;
        out.set_item("theta_z", array1(py, &z))?;
        Ok(out)
    }
}
