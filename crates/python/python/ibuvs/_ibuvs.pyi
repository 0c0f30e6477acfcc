"""Type stubs of the extension module ``ibuvs._ibuvs`` (Rust, PyO3)."""

from os import PathLike
from typing import Any, Callable, Literal, Protocol

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
ImageArray = npt.NDArray[np.uint8]

#: The paper's convergence threshold: average pixel error of the four features below 10 px.
CONVERGENCE_PX: float

class IbuvsError(Exception):
    """An error of the testbed: a scenario file or field, an override, a sweep specification.
    The message names the file, the field and the reason."""

class ControlInput:
    """What a controller receives at one control update: exactly the fields of the Rust
    ``vs_control::ControlInput``. Read-only."""

    @property
    def t(self) -> float:
        """Time (s)."""
    @property
    def dt(self) -> float:
        """Time since the previous update (s); the first update receives the control period."""
    @property
    def q(self) -> FloatArray:
        """Joint positions from the encoders (rad), shape (n,)."""
    @property
    def dq(self) -> FloatArray:
        """Joint velocities from the encoders (rad/s), shape (n,)."""
    @property
    def pixels(self) -> FloatArray:
        """The last measured pixel of each feature (px), shape (nf, 2); NaN while not visible."""
    @property
    def visible(self) -> BoolArray:
        """Whether each feature is visible (its row of ``pixels`` is a measurement), (nf,)."""
    @property
    def pixel_age(self) -> float:
        """Time since those pixels' image was captured (s)."""
    @property
    def new_frame(self) -> bool:
        """Whether the pixels come from a frame delivered since the previous update."""
    @property
    def desired(self) -> dict[str, FloatArray]:
        """The desired trajectory at ``t``: ``y``, ``dy``, ``ddy`` (px, px/s, px/s²), each (nf, 2)."""

class Controller(Protocol):
    """A controller written in Python."""

    def update(self, inp: ControlInput) -> npt.ArrayLike:
        """The joint torques (N·m), n values. An exception stops the run (its traceback in the
        summary's ``stopped_early``); a non-finite torque is refused by the watchdog."""

class Kinematics:
    """What a controller may know besides its inputs (the Rust controllers get the same): the
    robot's kinematic model (URDF), the camera mounting kind, the image Jacobian of the
    controller's prior rig (``controller.prior``: believed intrinsics, placement, features) and
    gravity of its dynamics prior θ̂_d(0). Nothing of the true camera, board or dynamics."""

    @property
    def dof(self) -> int: ...
    @property
    def feature_count(self) -> int: ...
    @property
    def mounting(self) -> Literal["eye_to_hand", "eye_in_hand"]: ...
    @property
    def rate_hz(self) -> float:
        """Control rate (Hz)."""
    @property
    def joint_names(self) -> list[str]: ...
    @property
    def effort_limits(self) -> FloatArray:
        """URDF effort limits (N·m)."""
    @property
    def velocity_limits(self) -> FloatArray:
        """URDF velocity limits (rad/s)."""
    @property
    def prior_intrinsics(self) -> list[float]:
        """The prior's [fx, fy, u0, v0] (px), not the true camera's."""
    @property
    def image_size(self) -> list[int]:
        """[width, height] (px)."""
    def tool_pose(self, q: npt.ArrayLike) -> FloatArray:
        """T_e^b(q), the tool frame in the base frame, 4 × 4."""
    def unified_transform(self, q: npt.ArrayLike) -> FloatArray:
        """T(q) of the unified model (20): T_e^b eye-to-hand, its inverse eye-in-hand, 4 × 4."""
    def geometric_jacobian(self, q: npt.ArrayLike) -> FloatArray:
        """Geometric Jacobian of the tool frame in the base frame, 6 × n (linear, angular)."""
    def prior_image_jacobian(self, q: npt.ArrayLike) -> FloatArray:
        """D̂/ẑ of the prior rig at q, 2 nf × n (px/rad), rows u1, v1, u2, v2, …"""
    def prior_gravity(self, q: npt.ArrayLike) -> FloatArray:
        """g(q) of the dynamics prior θ̂_d(0) = dynamics_scale × θ_d (N·m)."""

class RustController:
    """A scenario's own Rust controller (IBUVS-F, -A, -AAG, a baseline), started from its prior,
    callable from Python; as a Simulation's ``controller`` it runs through the Python boundary."""

    def __init__(self, scenario: str, overrides: dict[str, Any] | None = None) -> None: ...
    @property
    def name(self) -> str: ...
    def update(self, inp: ControlInput) -> FloatArray:
        """One update; a controller error raises :class:`IbuvsError`."""
    def estimates(self) -> dict[str, FloatArray]:
        """θ̂_d, θ̂_k, θ̂_z flattened (empty for a scheme without them)."""
    def reset(self) -> None:
        """Back to the controller as built (estimates at their prior); Simulation.reset calls it."""

Status = Literal["running", "finished", "stopped"]

#: What the command of ``controller="external"`` means (``Simulation(external=...)``).
ExternalDrive = Literal["torque", "gravity_compensated", "joint_velocity", "residual"]

class Simulation:
    """One run of a scenario, made as the CLI makes it.

    Args:
        scenario: a name (``scenarios/NAME.toml``) or a path.
        overrides: ``{key: value}``: a key of :func:`param_keys` (the ``testbed sweep --param``
            keys, applied by the sweep's own code) or any scenario field as a dotted path into
            the TOML (``"duration"``, ``"sensor.noise_sigma_px"``, ``"controller.scheme.k_y"``).
            The overridden scenario is validated like a file: errors name the field.
        rerun: ``"spawn"``, ``"connect"``, ``"serve"``, ``"save"`` or ``"none"`` (the CLI's
            ``--rerun``). ``"serve"`` hosts Rerun's gRPC server in this process, for a viewer
            elsewhere (a laptop, through ``ssh -L PORT:localhost:PORT user@server``, then
            ``rerun --connect rerun+http://127.0.0.1:PORT/proxy``; both lines are printed on
            stderr when the server starts). The server keeps the data (up to
            ``serve_memory_limit``) for viewers that connect late and lives until the Python
            process exits: every later Simulation and :meth:`reset` on the same port streams to
            it (each episode a recording of its own in the viewer). To let a late viewer get a
            run, keep the process alive after it (``time.sleep``, the CLI's ``--serve-linger``).
        rrd: the ``.rrd`` of ``"save"`` and the fallback (default ``out/NAME.rrd``).
        connect_url: the viewer of ``"connect"`` (default the CLI's).
        controller: ``None`` / ``"scenario"``: the scenario's own; ``"external"``: a command
            held from outside (:meth:`set_command`, :meth:`set_torque`) and made a torque in Rust
            at each control update as ``external`` says; an object with ``update(inp) -> tau``;
            or a callable taking the :class:`Kinematics` and returning one (called again at each
            reset).
        trace_every: keep the CSV trace in memory, one row every N physics steps (:meth:`trace`).
        seed: the scenario seed (camera noise, frame drops), instead of the file's.
        external: the drive of ``controller="external"`` (default ``"torque"``); u the held
            command, ĝ(q) the gravity of the dynamics prior θ̂_d(0) (:meth:`Kinematics.prior_gravity`,
            never the plant's), q, q̇ the encoders:

            - ``"torque"``: τ = u (N·m);
            - ``"gravity_compensated"``: τ = ĝ(q) + u (N·m), at every physics step (the
              scenario's control rate becomes the physics rate), as the MICO's base in torque
              mode;
            - ``"joint_velocity"``: τ = ĝ(q) + K_v (u − q̇), u in rad/s, at every physics step;
            - ``"residual"``: τ = τ_c + u (N·m), τ_c the scenario's own controller at its own rate
              (its telemetry, estimates and watchdog checks as in the scenario's run; u = 0 gives
              the scenario's run bit for bit).

            The command starts at 0 and is set to 0 again by :meth:`reset`.
        velocity_gain: K_v of ``"joint_velocity"`` (N·m per rad/s, one per joint; default
            40, 40, 40, 10, 10, 10 for a 6-joint arm).
        serve_port: the port of ``"serve"`` (default 9876, the CLI's ``--serve-port``); a port
            that cannot be bound raises :class:`IbuvsError`.
        serve_bind: the address ``"serve"`` listens on (default ``"0.0.0.0"``; ``"127.0.0.1"``:
            this machine only, which an SSH tunnel still reaches).
        serve_memory_limit: how much ``"serve"`` keeps for late viewers, in Rerun's syntax
            (default ``"1GiB"``; ``"500MB"``, ``"25%"``, ``"unlimited"``); past it the oldest data
            is dropped. The first Simulation on a port sets it.
    """

    def __init__(
        self,
        scenario: str,
        overrides: dict[str, Any] | None = None,
        rerun: Literal["spawn", "connect", "serve", "save", "none"] = "none",
        rrd: str | PathLike[str] | None = None,
        connect_url: str | None = None,
        controller: Controller | Callable[[Kinematics], Controller] | str | None = None,
        trace_every: int | None = None,
        seed: int | None = None,
        external: ExternalDrive | None = None,
        velocity_gain: npt.ArrayLike | None = None,
        serve_port: int | None = None,
        serve_bind: str | None = None,
        serve_memory_limit: str | None = None,
    ) -> None: ...
    @property
    def serve_url(self) -> str | None:
        """The URL a viewer connects to with ``rerun="serve"`` (``rerun+http://127.0.0.1:PORT/proxy``,
        on this machine or through the SSH tunnel); ``None`` in another mode."""
    def reset(self, seed: int | None = None) -> None:
        """Back to t = 0 (a new world; a Python controller's ``reset()`` is called if it has one)."""
    def step(self, n: int = 1) -> Status:
        """``n`` physics steps (fewer at the end or a stop)."""
    def run(self, duration: float | None = None) -> dict[str, Any]:
        """``duration`` more simulated seconds (``None``: to the end) or until a stop; the summary."""
    def summary(self) -> dict[str, Any]:
        """The CLI's summary (``--summary-json``) as a dict: of the run so far, or the final one."""
    def render_summary(self) -> str:
        """The summary as the CLI prints it."""
    def set_torque(self, tau: npt.ArrayLike) -> None:
        """The held torque (N·m) of ``controller="external"`` with a torque command (``external``
        ``"torque"``, ``"gravity_compensated"``, ``"residual"``), from the next control update on;
        ``RuntimeError`` for ``"joint_velocity"`` or another controller."""
    def set_command(self, command: npt.ArrayLike) -> None:
        """The held command of ``controller="external"``, n values: N·m, or rad/s for
        ``"joint_velocity"``; from the next control update on."""
    @property
    def external(self) -> ExternalDrive | None:
        """The external drive, ``None`` for another controller."""
    @property
    def velocity_gain(self) -> list[float] | None:
        """K_v of ``external="joint_velocity"`` (N·m per rad/s), else ``None``."""
    def camera_image(
        self,
        width: int | None = None,
        height: int | None = None,
        mark_features: bool = False,
        oversample: int | None = None,
    ) -> ImageArray:
        """The TRUE camera's image of the current state, uint8 (height, width, 3): vs-render's
        drawing of the board, its squares and the link capsules at the plant's q (the scenario's
        ``[sensor.render]`` settings for a rendered sensor, the renderer's defaults otherwise;
        image noise, if any, from the scenario seed and the step: the same state gives the same
        image). Resized by the ``image`` crate (triangle filter) when ``width`` / ``height`` are
        given (one of them: the aspect ratio kept). ``oversample`` says from what: ``None``
        (default) rendered at the size itself (the camera's intrinsics scaled, the resize's
        spread added) when it is smaller than the camera's and the settings have no image noise,
        else from the camera's resolution; ``0`` always from the camera's resolution; ``k`` from
        a rendering at k × the size (``crates/python/bench/pixel_paths.py`` compares them). ``mark_features``: a ring
        in each feature's colour at y_d and a white cross at each measured (held) pixel."""
    def state(self) -> dict[str, Any]:
        """The current step: ``t``, ``step``, ``q``, ``dq`` (the plant's now, n), ``tau`` (held, after
        the clamp), ``pixels`` (measured, nf × 2, NaN hidden), ``visible`` (nf), ``pixel_time``,
        ``true_pixels``, ``desired_pixels``, ``desired_velocity`` (nf × 2), ``depths`` (true),
        ``err_avg_px`` (true average error; these at the last truth evaluation, every control
        update), ``depth_estimates``, ``theta_d_hat``, ``theta_k_hat``, ``theta_z_hat``,
        ``image_jacobian_hat`` (2 nf × n or None), ``stopped_early`` (str or None), ``done``."""
    def trace(self) -> dict[str, FloatArray]:
        """The trace kept with ``trace_every``: one array per CSV trace column, NaN = empty cell."""
    @property
    def trace_columns(self) -> list[str]: ...
    @property
    def kinematics(self) -> Kinematics: ...
    @property
    def controller(self) -> Controller | None:
        """The Python controller in use, if any."""
    @property
    def controller_name(self) -> str: ...
    @property
    def name(self) -> str: ...
    @property
    def time(self) -> float: ...
    @property
    def steps(self) -> int: ...
    @property
    def done(self) -> bool: ...
    @property
    def rates(self) -> dict[str, Any]:
        """``dt``, ``steps_per_control``, ``control_rate_hz``, ``frame_rate_hz``, ``duration``,
        ``end_step``, ``seed``, ``feature_count``, ``image_size``."""
    @property
    def resolved(self) -> dict[str, Any]:
        """The fully resolved scenario (the JSON beside a trace)."""

#: The arrays :class:`BatchSimulation` writes (``out``'s keys), each of shape (num_envs, …):
#: ``pixels`` (2 nf,) f8, ``visible`` (nf,) i1, ``desired`` (2 nf,) f8, ``q`` (n,) f8, ``dq`` (n,)
#: f8, ``image`` (H, W, 3) u1, ``reward`` () f8, ``terminated`` () bool, ``truncated`` () bool,
#: ``t`` () f8, ``err_avg_px`` () f8, ``true_pixels`` (nf, 2) f8.
BatchOutputKey = Literal[
    "pixels", "visible", "desired", "q", "dq", "image", "reward", "terminated", "truncated", "t",
    "err_avg_px", "true_pixels",
]

class BatchSimulation:
    """``num_envs`` runs of a scenario, each driven by an external drive (``Simulation(scenario,
    controller="external", external=external)``, each with its own scenario seed), stepped
    together: the Rust half of :class:`ibuvs.gym.IbuvsVectorEnv`.

    :meth:`step` sets the N commands from the actions, steps the N simulations ``frame_skip``
    physics steps each in parallel (rayon worker threads, the GIL released) and writes each
    environment's observation, reward, termination, truncation and info into the arrays of
    ``out`` (C-contiguous NumPy arrays the caller preallocates, written in place; any key may be
    left out). The map from action to command, the observation, the reward and the termination
    are :class:`ibuvs.gym.IbuvsEnv`'s, bit for bit:

    - a = clip(action, action_low, action_high), command = a · action_scale, a_n = a /
      action_half_width;
    - reward = −e / 100 − torque_penalty · mean(a_n²), e the true average pixel error (1000 px
      if not finite, at most 1000); terminated = stopped or e < convergence_px; truncated = not
      terminated and (the scenario's end or t ≥ max_duration − dt / 2);
    - ``pixels`` the measured pixels clipped to the image ((−1, −1) not visible), ``visible``,
      ``desired`` clipped to [−W, 2W] × [−H, 2H], ``q`` (wrapped to ±4π), ``dq`` (clipped to ±10 ×
      the velocity limits), ``image`` the true camera's image at ``image_size``
      (:meth:`Simulation.camera_image`), ``t``, ``err_avg_px``, ``true_pixels`` (NaN hidden) of
      ``Simulation.state()``.

    Args:
        scenario: a name or path (:class:`Simulation`'s).
        num_envs: the number of environments.
        overrides: :class:`Simulation` overrides, for every environment.
        external: the drive (:class:`Simulation`'s ``external``).
        velocity_gain: K_v of ``"joint_velocity"``.
        frame_skip: physics steps per step (default one camera period, ``round(1 / (frame rate
            · dt))``).
        action_low, action_high, action_scale, action_half_width: the action → command map (n
            values each; defaults: no clip, the command itself, a_n = a).
        torque_penalty, convergence_px, max_duration: the reward's c_a, the convergence
            threshold (px), the truncation time (s; ``None``: the scenario's duration).
        image_size: (width, height) of the ``image`` rows (default the camera's).
        num_threads: worker threads of a pool of its own (``None``: rayon's global pool).
        profile: time the parts of each step (:meth:`profile`).
    """

    def __init__(
        self,
        scenario: str,
        num_envs: int,
        *,
        overrides: dict[str, Any] | None = None,
        external: ExternalDrive = "torque",
        velocity_gain: npt.ArrayLike | None = None,
        frame_skip: int | None = None,
        action_low: FloatArray | None = None,
        action_high: FloatArray | None = None,
        action_scale: FloatArray | None = None,
        action_half_width: FloatArray | None = None,
        torque_penalty: float = 0.1,
        convergence_px: float = ...,
        max_duration: float | None = None,
        image_size: tuple[int, int] | None = None,
        num_threads: int | None = None,
        profile: bool = False,
    ) -> None: ...
    def reset(self, seeds: list[int | None], out: dict[BatchOutputKey, np.ndarray]) -> list[str | None]:
        """Resets environment i with scenario seed ``seeds[i]`` (``None``: left alone) as
        :meth:`Simulation.reset` does (the command zeroed, the models compiled anew) and writes
        its observation and info rows (reward 0, neither terminated nor truncated); each
        environment's ``stopped_early``."""
    def step(
        self, actions: FloatArray, reset_seeds: npt.NDArray[np.int64], out: dict[BatchOutputKey, np.ndarray]
    ) -> list[str | None]:
        """One step of every environment: those with ``reset_seeds[i] ≥ 0`` are reset with that
        scenario seed (their action ignored: the NEXT_STEP autoreset), the others stepped with
        ``actions[i]`` (float64, (num_envs, n)); every row of ``out`` written; each
        environment's ``stopped_early``."""
    def camera_image(
        self, i: int, width: int | None = None, height: int | None = None, mark_features: bool = False
    ) -> ImageArray:
        """Environment i's :meth:`Simulation.camera_image`."""
    def profile(self) -> dict[str, Any]:
        """Where the time went (with ``profile=True``), seconds summed over the environments:
        ``stages`` (the loop's stages, ``testbed bench``'s names), ``stepping_s``, ``writing_s``,
        ``image_s``, ``reset_s``; the calls' wall time ``call_s`` and ``parallel_s``; ``calls``,
        ``env_steps``, ``resets``, ``physics_steps``, ``num_threads``."""
    def reset_profile(self) -> None:
        """Starts :meth:`profile` again from zero."""
    def __len__(self) -> int: ...
    @property
    def num_envs(self) -> int: ...
    @property
    def frame_skip(self) -> int: ...
    @property
    def dt(self) -> float: ...
    @property
    def external(self) -> ExternalDrive: ...
    @property
    def image_size(self) -> tuple[int, int]: ...
    @property
    def seeds(self) -> list[int]:
        """Each environment's scenario seed (its last reset's)."""
    @property
    def times(self) -> list[float]:
        """Each environment's simulated time (s), NaN before its first reset."""
    @property
    def num_threads(self) -> int: ...

class SweepPlan:
    """``testbed sweep``'s runs, prepared by the testbed's own code; picklable."""

    def __init__(
        self,
        scenario: str,
        params: list[str] = ...,
        monte_carlo: int | None = None,
        camera_sigma_m: float | None = None,
        camera_sigma_rad: float | None = None,
        noise_px: float | None = None,
        prior_scale: float | None = None,
        duration: float | None = None,
        run_timeout: float | None = None,
    ) -> None: ...
    def __len__(self) -> int: ...
    @property
    def name(self) -> str: ...
    @property
    def header(self) -> str:
        """The CSV header line."""
    @property
    def labels(self) -> list[str]: ...
    @property
    def seeds(self) -> list[int]: ...
    def run(self, index: int) -> str:
        """Runs run ``index`` as ``testbed sweep`` runs each; its CSV line."""

def param_keys() -> list[str]:
    """The sweep keys (``testbed sweep --param KEY=...``)."""

def repo_root() -> str:
    """The repository root the scenarios are found under."""


class Benchmark:
    """A benchmark suite's tasks (``benchmarks/NAME.toml``), drawn once; scored with a Rust
    controller file in parallel (:meth:`run`) or with a Python controller (:meth:`score`) by
    the CLI's scoring code."""

    def __init__(self, suite: str, tasks: int | None = None) -> None: ...
    def __len__(self) -> int: ...
    @property
    def name(self) -> str: ...
    @property
    def version(self) -> int: ...
    @property
    def default_controller(self) -> str: ...
    @staticmethod
    def shipped_controllers() -> list[str]: ...
    def factors(self, i: int) -> dict[str, Any]:
        """What task ``i`` drew."""
    def scenario_text(self, i: int, controller: str | None = None) -> str:
        """Task ``i`` as a scenario file (as drawn, or with controller file ``controller``
        applied as :meth:`run` applies it)."""
    def export(self, directory: str) -> list[str]:
        """Every task written as a scenario file; their paths."""
    def rust_controller(self, i: int, controller: str | None = None) -> RustController:
        """The Rust controller a :meth:`run` of ``controller`` uses on task ``i``."""
    def run(self, controller: str | None = None, threads: int | None = None,
            indices: list[int] | None = None) -> list[dict[str, Any]]:
        """A Rust controller file scored on every task (or ``indices``) in parallel: one row per task."""
    def score(self, i: int, controller: Any, name: str | None = None) -> dict[str, Any]:
        """A Python controller (object or factory taking the Kinematics) scored on task ``i``."""
    def report(self, controller: str, rows: list[dict[str, Any]]) -> dict[str, Any]:
        """Rates with Wilson intervals and medians with bootstrap intervals of ``rows``."""
