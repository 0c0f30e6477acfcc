"""Gymnasium environments of the testbed: joint commands in, joint state and camera pixels out.

Registered ids (on ``import ibuvs`` when gymnasium is installed, and on ``import ibuvs.gym``):

- ``ibuvs/EyeToHand-v0``: scenario ``eth_cam2`` (camera on a tripod, board on the end-effector);
- ``ibuvs/EyeInHand-v0``: scenario ``eih_pose1`` (camera on the end-effector, board fixed).

``gym.make(id, **kwargs)`` passes ``kwargs`` to :class:`IbuvsEnv` (``action_mode``,
``observation_mode``, ``render_mode``, ``max_duration``, …).

**Step.** The action is held for ``frame_skip`` physics steps (default: one camera period,
``round(1 / (frame_rate_hz · dt))`` = 33 steps of 1 ms at 30 Hz). It is a command held by a
Rust drive in the testbed's controller slot (``Simulation(controller="external",
external=...)``), which makes it a torque at each control update: the watchdog refuses a
non-finite torque before the plant and the plant clamps it to the URDF effort limits τ_max, as
for any controller. An action outside the Box is clipped to it. The drives see only what a
controller sees (encoders, pixels) and the controller's prior (:class:`ibuvs.Kinematics`: the
URDF and θ̂_d(0) = ``controller.prior.dynamics_scale`` × θ_d, whose gravity is ĝ(q)): nothing of
the true plant or camera. ``action_mode``:

- ``"normalized"`` (the default, Gymnasium's and Stable-Baselines3's convention): a ∈ [−1, 1]ⁿ
  (float32), τ = a · τ_max;
- ``"torque"``: τ (N·m) itself, ``Box(−τ_max, τ_max)`` (float64);
- ``"gravity_compensated"``: a ∈ [−1, 1]ⁿ, τ = ĝ(q) + a · τ_max, ĝ of the dynamics PRIOR (never
  the plant's true gravity) at every physics step, as the MICO's base does in its torque mode
  (the scenario's control rate is set to the physics rate);
- ``"joint_velocity"``: a ∈ [−1, 1]ⁿ, q̇_cmd = a · q̇_max (the URDF velocity limits), tracked by
  an inner loop at every physics step on the prior's model, τ = ĝ(q) + K_v (q̇_cmd − q̇), K_v =
  ``velocity_gain`` (default 40, 40, 40, 10, 10, 10 N·m per rad/s: a discrete P loop at 1 kHz,
  stable while dt · K_v / I_j < 2 for each joint's inertia I_j with the reflected rotor; it
  oscillates from about 75 on joints 1-3 and 22 on the wrist of the shipped scenarios' arm, the
  defaults are about half that; its steady-state error is the prior's gravity error over K_v,
  0.05 rad/s on joint 2 and 0.04 rad/s on joint 4 of ``eth_cam2``);
- ``"residual"``: a ∈ [−1, 1]ⁿ, τ = τ_c + a · ``residual_scale`` · τ_max, τ_c the scenario's
  own controller (IBUVS-F for both ids: calibration-free, from the prior) run in Rust at its
  own rate; ``residual_scale`` default 0.1. With a = 0 the run is the scenario's own.

**Observation** (``observation_mode``):

- ``"state"`` (the default; ``Dict``, float64 unless said):

  - ``pixels`` (2 nf,): the last measured pixel of each feature (px), (u₁, v₁, u₂, v₂, …)
    (flat, as Stable-Baselines3's checker asks of a vector; ``reshape(nf, 2)`` gives rows),
    clipped to the image [0, width] × [0, height]; a feature not visible is reported as
    (−1, −1), which lies in the Box but outside the image, so the Box stays finite;
  - ``visible`` (nf,) ``MultiBinary``: 1 where ``pixels`` is a measurement;
  - ``desired`` (2 nf,): y_d(t) (px), the same order, clipped to [−width, 2 width] ×
    [−height, 2 height];
  - ``q`` (n,): joint positions (rad), in [−4π, 4π] (the continuous joints wrapped to it);
  - ``dq`` (n,): joint velocities (rad/s), clipped to ±10 × the URDF velocity limits;

- ``"pixels"``: the TRUE camera's rendered image of the current state (vs-render: the board,
  its squares, the link capsules; ``Simulation.camera_image``), ``Box(0, 255, (H, W, 3),
  uint8)``, rendered at ``image_size`` = (W, H) itself (default (84, 84); ``None``: the
  camera's own 640 × 480) by the camera with its intrinsics scaled, with the image statistics
  of the full frame resized by a triangle filter (``crates/python/bench/pixel_paths.py``);
- ``"state+pixels"``: the state's ``Dict`` with the image added under the key ``image`` (the
  state already has a ``pixels`` key, the feature pixels; a flat ``Dict`` as Gymnasium's
  ``AddRenderObservation`` makes for a ``Dict`` observation and as SB3's ``MultiInputPolicy``
  takes).

**Reward** per step: ``−e / 100 − c_a · mean(a_n²)``, e the average TRUE pixel error of the
features (the summary's error; the paper's convergence measure) in px (1000 px if it cannot be
evaluated), a_n the action in units of its Box's half-width (a itself for the normalised modes,
τ / τ_max for ``"torque"``), ``c_a = torque_penalty`` (default 0.1).

**Termination**: ``terminated`` when e < ``convergence_px`` (default 10 px, the paper's
criterion) or when the run was stopped (watchdog, plant failure: ``info["stopped_early"]``);
``truncated`` at the scenario's duration (or ``max_duration`` s when given).

**Reset**: ``reset(seed=...)`` seeds ``np_random``, from which the scenario seed (camera noise,
frame drops, image noise) is drawn; ``options`` may hold ``{"overrides": {...}}`` for the
simulation (``ibuvs.Simulation`` overrides, e.g. ``{"robot.initial_q": [...]}``), kept for later
resets. With ``suite="standard"`` (and ``suite_setup``, ``suite_controller``, ``suite_indices``:
:class:`ibuvs.tasks.SuiteTasks`) each reset first draws a task of that benchmark suite from
``np_random`` (its start, goal, prior, sensor and camera pose; ``info["task"]``), then the
scenario seed; ``scenario`` is then unused.

**Render**: ``render_mode="rgb_array"``: ``render()`` returns the camera image (uint8 H × W × 3,
``render_size`` = (W, H), default the camera's resolution) with the features marked: a ring in
each feature's colour at y_d and a white cross at each measured pixel. ``render_mode=None``:
``render()`` returns ``None``.

**Vector environments** (:class:`IbuvsVectorEnv`, the ids' ``vector_entry_point``):
``gym.make_vec(id, num_envs=N, **kwargs)`` (the default mode for these ids, or
``vectorization_mode="vector_entry_point"``) makes N environments stepped together by one Rust
batch (:class:`ibuvs.BatchSimulation`): one call per step sets the N commands, steps the N
simulations ``frame_skip`` physics steps each in parallel on rayon's worker threads with the GIL
released, and writes the observations, rewards, terminations, truncations and infos into
NumPy arrays preallocated by the vector environment (no Python object per environment). Every
action and observation mode is supported (``pixels`` and ``state+pixels`` render each
environment's image with the single environment's renderer call, in parallel too). Environment
i is the i-th environment of ``gym.make_vec(id, N, vectorization_mode="sync", **kwargs)``
(Gymnasium's ``SyncVectorEnv`` over :class:`IbuvsEnv`) bit for bit: observations batched
along axis 0 (each key of the ``Dict``), ``reset(seed=s)`` seeding environment i with s + i
(its scenario seed drawn from its own ``np_random`` as :meth:`IbuvsEnv.reset` draws it),
``metadata["autoreset_mode"]`` = ``AutoresetMode.NEXT_STEP`` (after a termination or
truncation, the environment's next step resets it, ignores its action and returns its reset
observation with reward 0, neither terminated nor truncated), ``options["reset_mask"]``, and
infos batched with their ``_key`` masks. ``vectorization_mode="sync"`` and ``"async"`` still
make Gymnasium's own vector environments of :class:`IbuvsEnv`. ``num_threads`` sizes a pool of
the batch's own (default rayon's global pool: ``RAYON_NUM_THREADS``, else one thread per core);
``copy=False`` returns the arrays the next step overwrites. ``crates/python/bench/throughput.py``
measures the steps per second of both kinds.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, SupportsFloat

import numpy as np
import numpy.typing as npt

try:
    import gymnasium as gym
    from gymnasium import spaces
except ImportError as e:  # pragma: no cover - the message says what to install
    raise ImportError("ibuvs.gym needs gymnasium: pip install gymnasium") from e


from ibuvs import GYM_ENV_IDS
from ibuvs._ibuvs import CONVERGENCE_PX, Simulation
from ibuvs.tasks import SuiteTasks

__all__ = [
    "ACTION_MODES",
    "DEFAULT_RESIDUAL_SCALE",
    "ENV_IDS",
    "IbuvsEnv",
    "IbuvsVectorEnv",
    "OBSERVATION_MODES",
    "register_envs",
]

#: Registered id → scenario (``ibuvs.GYM_ENV_IDS``).
ENV_IDS: dict[str, str] = GYM_ENV_IDS

#: ``action_mode`` → the Rust drive (``Simulation(external=...)``) holding its command.
ACTION_MODES: dict[str, str] = {
    "normalized": "torque",
    "torque": "torque",
    "gravity_compensated": "gravity_compensated",
    "joint_velocity": "joint_velocity",
    "residual": "residual",
}

#: The values of ``observation_mode``.
OBSERVATION_MODES: tuple[str, ...] = ("state", "pixels", "state+pixels")

#: The residual's half-width, as a fraction of the effort limits, when none is given.
DEFAULT_RESIDUAL_SCALE = 0.1

#: Error assumed when the true error cannot be evaluated (a feature behind the camera), px.
MISSING_ERROR_PX = 1000.0

Observation = dict[str, np.ndarray] | np.ndarray


def _size(value: tuple[int, int] | None, name: str) -> tuple[int, int] | None:
    if value is None:
        return None
    w, h = (int(x) for x in value)
    if w < 1 or h < 1:
        raise ValueError(f"{name}: (width, height) of at least 1 px, got {value!r}")
    return (w, h)


class IbuvsEnv(gym.Env[Observation, np.ndarray]):
    """A testbed scenario as a Gymnasium environment (see the module doc for the action and
    observation modes, the reward and the termination).

    Args:
        scenario: a scenario name or path (``ibuvs.Simulation``'s).
        overrides: ``ibuvs.Simulation`` overrides.
        frame_skip: physics steps per action (default one camera period).
        torque_penalty: c_a of the reward's action penalty.
        convergence_px: the error (px) below which an episode terminates.
        max_duration: truncate at this simulated time (s) instead of the scenario's duration.
        render_mode: ``None`` or ``"rgb_array"``.
        action_mode: one of :data:`ACTION_MODES`.
        observation_mode: one of :data:`OBSERVATION_MODES`.
        image_size: (width, height) of the image observation (``None``: the camera's).
        residual_scale: the residual's half-width as a fraction of τ_max (``"residual"``).
        velocity_gain: K_v, n gains (N·m per rad/s), of ``"joint_velocity"``.
        render_size: (width, height) of ``render()``'s image (``None``: the camera's).
        suite, suite_setup, suite_controller, suite_indices: episodes drawn from a benchmark
            suite's tasks (:class:`ibuvs.tasks.SuiteTasks`' arguments).
    """

    metadata: dict[str, Any] = {"render_modes": ["rgb_array"], "render_fps": 30}

    def __init__(
        self,
        scenario: str = "eth_cam2",
        overrides: dict[str, Any] | None = None,
        frame_skip: int | None = None,
        torque_penalty: float = 0.1,
        convergence_px: float = CONVERGENCE_PX,
        max_duration: float | None = None,
        render_mode: str | None = None,
        action_mode: str = "normalized",
        observation_mode: str = "state",
        image_size: tuple[int, int] | None = (84, 84),
        residual_scale: float = DEFAULT_RESIDUAL_SCALE,
        velocity_gain: npt.ArrayLike | None = None,
        render_size: tuple[int, int] | None = None,
        suite: str | None = None,
        suite_setup: str | None = None,
        suite_controller: str | None = None,
        suite_indices: Sequence[int] | None = None,
    ) -> None:
        if suite is None and (suite_setup, suite_controller, suite_indices) != (None, None, None):
            raise ValueError("suite_setup, suite_controller, suite_indices: only with suite=...")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode {render_mode!r}: None or one of {self.metadata['render_modes']}")
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode {action_mode!r}: one of {list(ACTION_MODES)}")
        if observation_mode not in OBSERVATION_MODES:
            raise ValueError(f"observation_mode {observation_mode!r}: one of {list(OBSERVATION_MODES)}")
        if not (np.isfinite(residual_scale) and residual_scale > 0):
            raise ValueError(f"residual_scale: a positive fraction of the effort limits, got {residual_scale!r}")
        if velocity_gain is not None and action_mode != "joint_velocity":
            raise ValueError("velocity_gain: only with action_mode='joint_velocity'")
        self.render_mode = render_mode
        self.scenario = scenario
        self.overrides = dict(overrides or {})
        self.action_mode = action_mode
        self.observation_mode = observation_mode
        self.torque_penalty = float(torque_penalty)
        self.convergence_px = float(convergence_px)
        self.max_duration = max_duration
        self.residual_scale = float(residual_scale)
        self._velocity_gain = None if velocity_gain is None else [float(k) for k in np.ravel(velocity_gain)]
        self.tasks = None if suite is None else SuiteTasks(suite, suite_setup, suite_controller, suite_indices)
        #: The benchmark task of the current episode (``suite=...``), else ``None``.
        self.task: int | None = None
        if self.tasks is not None:
            self.task = self.tasks.indices[0]
            self.scenario = self.tasks.scenario_path(self.task)
        self._sim = self._make_simulation()
        self._shape = self._shape_of(self._sim)
        rates = self._sim.rates
        self.dt: float = rates["dt"]
        self.frame_skip = int(frame_skip or max(1, round(1.0 / (rates["frame_rate_hz"] * self.dt))))
        self.metadata = {**type(self).metadata, "render_fps": 1.0 / (self.frame_skip * self.dt)}
        kin = self._sim.kinematics
        self.n: int = kin.dof
        self.nf: int = rates["feature_count"]
        self.effort = np.asarray(kin.effort_limits, dtype=np.float64)
        self.velocity_limits = np.asarray(kin.velocity_limits, dtype=np.float64)
        self._vmax = 10.0 * self.velocity_limits
        w, h = (int(x) for x in rates["image_size"])
        self.camera_size = (w, h)
        self.image_size = _size(image_size, "image_size") or self.camera_size
        self.render_size = _size(render_size, "render_size") or self.camera_size
        self._img_hi = np.tile([float(w), float(h)], (self.nf, 1))
        #: The command per unit of action: τ_max, q̇_max or residual_scale · τ_max (1 for torque).
        self.action_scale = {
            "normalized": self.effort,
            "torque": np.ones(self.n),
            "gravity_compensated": self.effort,
            "joint_velocity": self.velocity_limits,
            "residual": self.residual_scale * self.effort,
        }[action_mode]
        if action_mode == "torque":
            self.action_space = spaces.Box(-self.effort, self.effort, dtype=np.float64)
        else:
            self.action_space = spaces.Box(-1.0, 1.0, shape=(self.n,), dtype=np.float32)
        self._half_width = self.effort if action_mode == "torque" else np.ones(self.n)
        state_space = spaces.Dict(
            {
                "pixels": spaces.Box(-1.0, self._img_hi.ravel(), dtype=np.float64),
                "visible": spaces.MultiBinary(self.nf),
                "desired": spaces.Box(-self._img_hi.ravel(), 2 * self._img_hi.ravel(), dtype=np.float64),
                "q": spaces.Box(-4 * np.pi, 4 * np.pi, shape=(self.n,), dtype=np.float64),
                "dq": spaces.Box(-self._vmax, self._vmax, dtype=np.float64),
            }
        )
        iw, ih = self.image_size
        image_space = spaces.Box(0, 255, shape=(ih, iw, 3), dtype=np.uint8)
        self.observation_space: spaces.Space[Any]
        if observation_mode == "state":
            self.observation_space = state_space
        elif observation_mode == "pixels":
            self.observation_space = image_space
        else:
            self.observation_space = spaces.Dict({**state_space.spaces, "image": image_space})

    def _make_simulation(self) -> Simulation:
        return Simulation(
            self.scenario,
            overrides=self.overrides,
            controller="external",
            external=ACTION_MODES[self.action_mode],
            velocity_gain=self._velocity_gain,
        )

    @staticmethod
    def _shape_of(sim: Simulation) -> tuple[Any, ...]:
        r, k = sim.rates, sim.kinematics
        return (r["dt"], r["frame_rate_hz"], r["feature_count"], tuple(r["image_size"]), k.dof)

    @property
    def simulation(self) -> Simulation:
        """The simulation behind the environment."""
        return self._sim

    @property
    def velocity_gain(self) -> np.ndarray | None:
        """K_v of ``"joint_velocity"`` (N·m per rad/s), ``None`` in the other modes."""
        k = self._sim.velocity_gain
        return None if k is None else np.asarray(k, dtype=np.float64)

    def state_observation(self, st: dict[str, Any]) -> dict[str, np.ndarray]:
        """The ``"state"`` observation of a state dict (``Simulation.state()``'s keys
        ``visible``, ``pixels``, ``desired_pixels``, ``q``, ``dq``)."""
        vis = np.asarray(st["visible"], dtype=bool)
        px = np.where(vis[:, None], np.nan_to_num(st["pixels"], nan=-1.0), -1.0)
        px = np.where(vis[:, None], np.clip(px, 0.0, self._img_hi), -1.0)
        q = np.asarray(st["q"], dtype=np.float64)
        q = np.where(np.abs(q) > 4 * np.pi, np.remainder(q + np.pi, 2 * np.pi) - np.pi, q)
        return {
            "pixels": px.astype(np.float64).reshape(-1),
            "visible": vis.astype(np.int8),
            "desired": np.clip(st["desired_pixels"], -self._img_hi, 2 * self._img_hi).astype(np.float64).reshape(-1),
            "q": q,
            "dq": np.clip(np.asarray(st["dq"], dtype=np.float64), -self._vmax, self._vmax),
        }

    def camera_image(self, size: tuple[int, int] | None = None, mark_features: bool = False) -> np.ndarray:
        """The true camera's image of the current state, uint8 (H, W, 3) at ``size`` = (W, H)
        (default ``image_size``)."""
        w, h = size or self.image_size
        if (w, h) == self.camera_size:
            return self._sim.camera_image(mark_features=mark_features)
        return self._sim.camera_image(w, h, mark_features=mark_features)

    def _obs(self, st: dict[str, Any]) -> Observation:
        if self.observation_mode == "state":
            return self.state_observation(st)
        if self.observation_mode == "pixels":
            return self.camera_image()
        return {**self.state_observation(st), "image": self.camera_image()}

    def _info(self, st: dict[str, Any]) -> dict[str, Any]:
        info = {
            "t": st["t"],
            "err_avg_px": st["err_avg_px"],
            "true_pixels": st["true_pixels"],
            "stopped_early": st["stopped_early"],
        }
        if self.task is not None:
            info["task"] = self.task
        return info

    def command_of(self, action: npt.ArrayLike) -> tuple[np.ndarray, np.ndarray]:
        """The held command of ``action`` (clipped to the Box: N·m, or rad/s for
        ``"joint_velocity"``) and the action in units of the Box's half-width."""
        low, high = self.action_space.low.astype(np.float64), self.action_space.high.astype(np.float64)
        a = np.clip(np.asarray(action, dtype=np.float64).reshape(self.n), low, high)
        return a * self.action_scale, a / self._half_width

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[Observation, dict[str, Any]]:
        super().reset(seed=seed)
        rebuild = bool(options and "overrides" in options)
        if rebuild:
            self.overrides = dict(options["overrides"])  # type: ignore[index]
        if self.tasks is not None:
            self.task = self.tasks.draw(self.np_random)
            self.scenario = self.tasks.scenario_path(self.task)
            rebuild = True
        if rebuild:
            self._sim = self._make_simulation()
            if self._shape_of(self._sim) != self._shape:
                raise ValueError(
                    f"{self.scenario}: its rates, cameras or arm differ from the environment's "
                    "first (the observation and action spaces are fixed at construction)"
                )
        scenario_seed = int(self.np_random.integers(0, 2**31 - 1))
        self._sim.reset(seed=scenario_seed)
        st = self._sim.state()
        return self._obs(st), self._info(st)

    def step(self, action: npt.ArrayLike) -> tuple[Observation, SupportsFloat, bool, bool, dict[str, Any]]:
        command, a_n = self.command_of(action)
        self._sim.set_command(command)
        status = self._sim.step(self.frame_skip)
        st = self._sim.state()
        err = float(st["err_avg_px"])
        err = MISSING_ERROR_PX if not np.isfinite(err) else min(err, MISSING_ERROR_PX)
        reward = -err / 100.0 - self.torque_penalty * float(np.mean(a_n**2))
        stopped = status == "stopped"
        terminated = bool(stopped or err < self.convergence_px)
        over = self.max_duration is not None and st["t"] >= self.max_duration - 0.5 * self.dt
        truncated = bool(not terminated and (status == "finished" or over))
        return self._obs(st), reward, terminated, truncated, self._info(st)

    def render(self) -> np.ndarray | None:  # type: ignore[override]
        """``"rgb_array"``: the camera image at ``render_size`` with the features marked (a ring
        in each feature's colour at y_d, a white cross at each measured pixel); else ``None``."""
        if self.render_mode == "rgb_array":
            return self.camera_image(self.render_size, mark_features=True)
        return None


# The vector environment lives in its own module; imported here, after IbuvsEnv, for the ids'
# vector entry point and for `from ibuvs.gym import IbuvsVectorEnv`.
from ibuvs._vector import INFO_KEYS, IbuvsVectorEnv  # noqa: E402,F401


def register_envs() -> None:
    """Registers ``ibuvs/EyeToHand-v0`` and ``ibuvs/EyeInHand-v0`` (idempotent), with the
    vector entry point :class:`IbuvsVectorEnv`."""
    for env_id, scenario in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(
                id=env_id,
                entry_point="ibuvs.gym:IbuvsEnv",
                vector_entry_point="ibuvs.gym:IbuvsVectorEnv",
                kwargs={"scenario": scenario},
            )


register_envs()
