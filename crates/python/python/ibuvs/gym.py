"""Gymnasium environments of the testbed: joint torques in, pixels and joint state out.

Registered ids (on ``import ibuvs.gym``, and through the ``gymnasium.envs`` entry point):

- ``ibuvs/EyeToHand-v0``: scenario ``eth_cam2`` (camera on a tripod, board on the end-effector);
- ``ibuvs/EyeInHand-v0``: scenario ``eih_pose1`` (camera on the end-effector, board fixed).

**Step.** The action is the joint torque τ (N·m), held for ``frame_skip`` physics steps (default:
one camera period, ``round(1 / (frame_rate_hz · dt))`` = 33 steps of 1 ms at 30 Hz), applied
through the testbed's controller slot (``Simulation(controller="external")``): the watchdog
refuses a non-finite τ before the plant and the plant clamps it to the URDF effort limits, as
for any controller. An action outside the Box is clipped to it.

**Observation** (``Dict``, float64 unless said):

- ``pixels`` (nf, 2): the last measured pixel of each feature (px), clipped to the image
  [0, width] × [0, height]; a feature not visible is reported as (−1, −1), which lies in the Box
  but outside the image, so the Box stays finite;
- ``visible`` (nf,) ``MultiBinary``: 1 where ``pixels`` is a measurement;
- ``desired`` (nf, 2): y_d(t) (px), clipped to [−width, 2 width] × [−height, 2 height];
- ``q`` (n,): joint positions (rad), in [−4π, 4π] (the continuous joints wrapped to it);
- ``dq`` (n,): joint velocities (rad/s), clipped to ±10 × the URDF velocity limits.

**Reward** per step: ``−e / 100 − c_τ · mean((τ / τ_max)²)``, e the average TRUE pixel error of
the features (the summary's error; the paper's convergence measure) in px (1000 px if it cannot
be evaluated), τ_max the effort limits, ``c_τ = torque_penalty`` (default 0.1).

**Termination**: ``terminated`` when e < ``convergence_px`` (default 10 px, the paper's
criterion) or when the run was stopped (watchdog, plant failure: ``info["stopped_early"]``);
``truncated`` at the scenario's duration (or ``max_duration`` s when given).

**Reset**: ``reset(seed=...)`` seeds ``np_random``, from which the scenario seed (camera noise,
frame drops) is drawn; ``options`` may hold ``{"overrides": {...}}`` for the simulation
(``ibuvs.Simulation`` overrides, e.g. ``{"robot.initial_q": [...]}``), kept for later resets.
"""

from __future__ import annotations

from typing import Any

import numpy as np

try:
    import gymnasium as gym
    from gymnasium import spaces
except ImportError as e:  # pragma: no cover - the message says what to install
    raise ImportError("ibuvs.gym needs gymnasium: pip install gymnasium") from e

from ibuvs._ibuvs import CONVERGENCE_PX, Simulation

__all__ = ["IbuvsEnv", "register_envs", "ENV_IDS"]

#: Registered id → scenario.
ENV_IDS = {"ibuvs/EyeToHand-v0": "eth_cam2", "ibuvs/EyeInHand-v0": "eih_pose1"}

#: Error assumed when the true error cannot be evaluated (a feature behind the camera), px.
MISSING_ERROR_PX = 1000.0


class IbuvsEnv(gym.Env):
    """A testbed scenario as a Gymnasium environment (see the module doc for the spaces, the
    reward and the termination)."""

    metadata = {"render_modes": [], "render_fps": 30}

    def __init__(
        self,
        scenario: str = "eth_cam2",
        overrides: dict[str, Any] | None = None,
        frame_skip: int | None = None,
        torque_penalty: float = 0.1,
        convergence_px: float = CONVERGENCE_PX,
        max_duration: float | None = None,
        render_mode: str | None = None,
    ) -> None:
        if render_mode is not None:
            raise ValueError(f"render_mode {render_mode!r}: this environment does not render (None only)")
        self.render_mode = render_mode
        self.scenario = scenario
        self.overrides = dict(overrides or {})
        self.torque_penalty = float(torque_penalty)
        self.convergence_px = float(convergence_px)
        self.max_duration = max_duration
        self._sim = Simulation(scenario, overrides=self.overrides, controller="external")
        rates = self._sim.rates
        self.dt = rates["dt"]
        self.frame_skip = int(frame_skip or max(1, round(1.0 / (rates["frame_rate_hz"] * self.dt))))
        kin = self._sim.kinematics
        self.n, self.nf = kin.dof, rates["feature_count"]
        self.effort = np.asarray(kin.effort_limits, dtype=np.float64)
        self._vmax = 10.0 * np.asarray(kin.velocity_limits, dtype=np.float64)
        w, h = (float(x) for x in rates["image_size"])
        self._img_hi = np.tile([w, h], (self.nf, 1))
        self.action_space = spaces.Box(-self.effort, self.effort, dtype=np.float64)
        self.observation_space = spaces.Dict(
            {
                "pixels": spaces.Box(-1.0, self._img_hi, shape=(self.nf, 2), dtype=np.float64),
                "visible": spaces.MultiBinary(self.nf),
                "desired": spaces.Box(-self._img_hi, 2 * self._img_hi, shape=(self.nf, 2), dtype=np.float64),
                "q": spaces.Box(-4 * np.pi, 4 * np.pi, shape=(self.n,), dtype=np.float64),
                "dq": spaces.Box(-self._vmax, self._vmax, dtype=np.float64),
            }
        )

    @property
    def simulation(self) -> Simulation:
        """The simulation behind the environment."""
        return self._sim

    def _observation(self, st: dict[str, Any]) -> dict[str, np.ndarray]:
        vis = np.asarray(st["visible"], dtype=bool)
        px = np.where(vis[:, None], np.nan_to_num(st["pixels"], nan=-1.0), -1.0)
        px = np.where(vis[:, None], np.clip(px, 0.0, self._img_hi), -1.0)
        q = np.asarray(st["q"], dtype=np.float64)
        q = np.where(np.abs(q) > 4 * np.pi, np.remainder(q + np.pi, 2 * np.pi) - np.pi, q)
        return {
            "pixels": px.astype(np.float64),
            "visible": vis.astype(np.int8),
            "desired": np.clip(st["desired_pixels"], -self._img_hi, 2 * self._img_hi).astype(np.float64),
            "q": q,
            "dq": np.clip(np.asarray(st["dq"], dtype=np.float64), -self._vmax, self._vmax),
        }

    def _info(self, st: dict[str, Any]) -> dict[str, Any]:
        return {
            "t": st["t"],
            "err_avg_px": st["err_avg_px"],
            "true_pixels": st["true_pixels"],
            "stopped_early": st["stopped_early"],
        }

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if options and "overrides" in options:
            self.overrides = dict(options["overrides"])
            self._sim = Simulation(self.scenario, overrides=self.overrides, controller="external")
        scenario_seed = int(self.np_random.integers(0, 2**31 - 1))
        self._sim.reset(seed=scenario_seed)
        st = self._sim.state()
        return self._observation(st), self._info(st)

    def step(self, action):
        tau = np.clip(np.asarray(action, dtype=np.float64).reshape(self.n), -self.effort, self.effort)
        self._sim.set_torque(tau)
        status = self._sim.step(self.frame_skip)
        st = self._sim.state()
        err = float(st["err_avg_px"])
        err = MISSING_ERROR_PX if not np.isfinite(err) else min(err, MISSING_ERROR_PX)
        reward = -err / 100.0 - self.torque_penalty * float(np.mean((tau / self.effort) ** 2))
        stopped = status == "stopped"
        terminated = bool(stopped or err < self.convergence_px)
        over = self.max_duration is not None and st["t"] >= self.max_duration - 0.5 * self.dt
        truncated = bool(not terminated and (status == "finished" or over))
        return self._observation(st), reward, terminated, truncated, self._info(st)

    def render(self) -> None:
        return None


def register_envs() -> None:
    """Registers ``ibuvs/EyeToHand-v0`` and ``ibuvs/EyeInHand-v0`` (idempotent)."""
    for env_id, scenario in ENV_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point="ibuvs.gym:IbuvsEnv", kwargs={"scenario": scenario})


register_envs()
