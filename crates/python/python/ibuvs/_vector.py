"""The vector environment of :mod:`ibuvs.gym`: :class:`IbuvsVectorEnv`, N
:class:`ibuvs.gym.IbuvsEnv` s stepped together by one Rust batch (``ibuvs.BatchSimulation``).
Import it from :mod:`ibuvs.gym`, which registers it as the ids' vector entry point.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import numpy.typing as npt
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space, create_empty_array

from ibuvs._ibuvs import CONVERGENCE_PX, BatchSimulation
from ibuvs.gym import ACTION_MODES, DEFAULT_RESIDUAL_SCALE, IbuvsEnv, Observation

__all__ = ["INFO_KEYS", "IbuvsVectorEnv"]


#: The info keys of a step or reset (``IbuvsEnv._info``'s), batched.
INFO_KEYS: tuple[str, ...] = ("t", "err_avg_px", "true_pixels", "stopped_early")


class IbuvsVectorEnv(VectorEnv[Observation, np.ndarray, np.ndarray]):
    """``num_envs`` :class:`IbuvsEnv` s stepped together in Rust (:class:`ibuvs.BatchSimulation`):
    one call per step sets the N commands, steps the N simulations ``frame_skip`` physics steps
    each in parallel (rayon threads, the GIL released) and writes the observations, rewards,
    terminations, truncations and infos into arrays preallocated here. ``gymnasium.make_vec(id,
    num_envs=N)`` (or ``vectorization_mode="vector_entry_point"``) makes one.

    Environment i behaves as the i-th environment of ``SyncVectorEnv([IbuvsEnv(**kwargs)] * N)``
    in the ``NEXT_STEP`` autoreset mode, bit for bit: the same action modes, observation modes,
    reward, termination and truncation (the single environment's, computed in Rust with NumPy's
    floating-point operations), ``reset(seed=s)`` seeding environment i with s + i (each draws
    its scenario seed from its own ``np_random`` as :meth:`IbuvsEnv.reset` does), and after an
    environment terminates or truncates, its next ``step`` resets it (its action ignored) and
    returns its reset observation with reward 0, neither terminated nor truncated. Infos are
    ``SyncVectorEnv``'s: each key of the single info batched along axis 0, with its ``_key``
    mask.

    Args:
        num_envs: the number of environments.
        scenario, overrides, frame_skip, torque_penalty, convergence_px, max_duration,
            render_mode, action_mode, observation_mode, image_size, residual_scale,
            velocity_gain, render_size: :class:`IbuvsEnv`'s, for every environment.
        copy: return copies of the observation arrays (as ``SyncVectorEnv(copy=True)``);
            ``False`` returns the arrays the next step overwrites.
        num_threads: worker threads of a pool of the batch's own (``None``: rayon's global
            pool, ``RAYON_NUM_THREADS`` or one per core).
        suite: not supported here (a :class:`ValueError` says what to use instead).
        profile: time the batch's parts (:meth:`ibuvs.BatchSimulation.profile`, through
            :attr:`batch`).
    """

    metadata: dict[str, Any] = {
        "render_modes": ["rgb_array"],
        "render_fps": 30,
        "autoreset_mode": AutoresetMode.NEXT_STEP,
    }

    def __init__(
        self,
        num_envs: int = 1,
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
        copy: bool = True,
        num_threads: int | None = None,
        profile: bool = False,
        suite: str | None = None,
    ) -> None:
        if suite is not None:
            raise ValueError(
                "suite: episodes drawn from a benchmark suite are the single environment's "
                "(IbuvsEnv); vectorise it with gym.make_vec(..., vectorization_mode='sync')"
            )
        if int(num_envs) < 1:
            raise ValueError(f"num_envs: at least 1, got {num_envs!r}")
        # A single environment of the same arguments: its checks, spaces and constants.
        self._kwargs: dict[str, Any] = dict(
            scenario=scenario,
            overrides=overrides,
            frame_skip=frame_skip,
            torque_penalty=torque_penalty,
            convergence_px=convergence_px,
            max_duration=max_duration,
            render_mode=render_mode,
            action_mode=action_mode,
            observation_mode=observation_mode,
            image_size=image_size,
            residual_scale=residual_scale,
            velocity_gain=velocity_gain,
            render_size=render_size,
        )
        single = IbuvsEnv(**self._kwargs)
        self.num_envs = int(num_envs)
        self.copy = bool(copy)
        self.num_threads = num_threads
        self.profile = bool(profile)
        self.render_mode = render_mode
        self.scenario = scenario
        self.overrides = dict(overrides or {})
        self.action_mode = action_mode
        self.observation_mode = observation_mode
        self.max_duration = max_duration
        self.frame_skip: int = single.frame_skip
        self.dt: float = single.dt
        self.n: int = single.n
        self.nf: int = single.nf
        self.image_size = single.image_size
        self.render_size = single.render_size
        self.camera_size = single.camera_size
        self._single = single
        self.metadata = {
            **type(self).metadata,
            "render_fps": single.metadata["render_fps"],
            "autoreset_mode": AutoresetMode.NEXT_STEP,
        }
        self.autoreset_mode = AutoresetMode.NEXT_STEP
        self.single_action_space = single.action_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.single_observation_space = single.observation_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._batch = self._make_batch()
        n = self.num_envs
        # The arrays Rust writes in place, made once.
        self._obs: Observation = create_empty_array(self.single_observation_space, n=n, fn=np.zeros)
        self._rewards = np.zeros(n, dtype=np.float64)
        self._terminations = np.zeros(n, dtype=np.bool_)
        self._truncations = np.zeros(n, dtype=np.bool_)
        self._t = np.zeros(n, dtype=np.float64)
        self._err = np.zeros(n, dtype=np.float64)
        self._true_pixels = np.zeros((n, self.nf, 2), dtype=np.float64)
        obs_out = self._obs if isinstance(self._obs, dict) else {"image": self._obs}
        self._out: dict[str, np.ndarray] = {
            **obs_out,
            "reward": self._rewards,
            "terminated": self._terminations,
            "truncated": self._truncations,
            "t": self._t,
            "err_avg_px": self._err,
            "true_pixels": self._true_pixels,
        }
        self._autoreset_envs = np.zeros(n, dtype=np.bool_)
        self._reset_seeds = np.full(n, -1, dtype=np.int64)
        self._np_randoms: list[np.random.Generator | None] = [None] * n
        self._np_random_seeds: list[int | None] = [None] * n

    def _make_batch(self) -> BatchSimulation:
        s = self._single
        return BatchSimulation(
            self.scenario,
            self.num_envs,
            overrides=self.overrides,
            external=ACTION_MODES[self.action_mode],
            velocity_gain=s._velocity_gain,
            frame_skip=self.frame_skip,
            action_low=np.asarray(s.action_space.low, dtype=np.float64),
            action_high=np.asarray(s.action_space.high, dtype=np.float64),
            action_scale=np.asarray(s.action_scale, dtype=np.float64),
            action_half_width=np.asarray(s._half_width, dtype=np.float64),
            torque_penalty=s.torque_penalty,
            convergence_px=s.convergence_px,
            max_duration=None if self.max_duration is None else float(self.max_duration),
            image_size=tuple(self.image_size),
            num_threads=self.num_threads,
            profile=self.profile,
        )

    @property
    def batch(self) -> BatchSimulation:
        """The Rust batch behind the environments."""
        return self._batch

    @property
    def np_random(self) -> tuple[np.random.Generator, ...]:  # type: ignore[override]
        """Each environment's generator (its scenario seeds are drawn from it), as
        ``SyncVectorEnv.np_random``."""
        return tuple(self._rng(i) for i in range(self.num_envs))

    @property
    def np_random_seed(self) -> tuple[int, ...]:  # type: ignore[override]
        """Each environment's ``np_random_seed``."""
        for i in range(self.num_envs):
            self._rng(i)
        return tuple(int(s) for s in self._np_random_seeds)  # type: ignore[arg-type]

    def _rng(self, i: int) -> np.random.Generator:
        rng = self._np_randoms[i]
        if rng is None:
            rng, self._np_random_seeds[i] = seeding.np_random()
            self._np_randoms[i] = rng
        return rng

    def _scenario_seed(self, i: int) -> int:
        """Environment i's next scenario seed, drawn as :meth:`IbuvsEnv.reset` draws it."""
        return int(self._rng(i).integers(0, 2**31 - 1))

    def _infos(self, stopped: list[str | None], mask: np.ndarray | None = None) -> dict[str, Any]:
        """``SyncVectorEnv``'s batched infos of the rows just written (``mask``: the
        environments they hold; all when ``None``)."""
        n = self.num_envs
        if mask is None:
            # Every row: plain copies (the masked path's values, without its fancy indexing).
            m = np.ones(n, dtype=np.bool_)
            stopped_early = np.empty(n, dtype=object)
            stopped_early[:] = stopped
            t, err, tp = self._t.copy(), self._err.copy(), self._true_pixels.copy()
        else:
            m = mask.copy()
            stopped_early = np.full(n, None, dtype=object)
            t, err, tp = np.zeros(n), np.zeros(n), np.zeros((n, self.nf, 2))
            for i in np.flatnonzero(m):
                stopped_early[i] = stopped[i]
            t[m], err[m], tp[m] = self._t[m], self._err[m], self._true_pixels[m]
        return {
            "t": t,
            "_t": m,
            "err_avg_px": err,
            "_err_avg_px": m.copy(),
            "true_pixels": tp,
            "_true_pixels": m.copy(),
            "stopped_early": stopped_early,
            "_stopped_early": m.copy(),
        }

    def _observations(self) -> Observation:
        if not self.copy:
            return self._obs
        if isinstance(self._obs, dict):
            return {k: v.copy() for k, v in self._obs.items()}
        return self._obs.copy()

    def reset(
        self,
        *,
        seed: int | list[int | None] | None = None,
        options: dict[str, Any] | None = None,
    ) -> tuple[Observation, dict[str, Any]]:
        """Resets the environments (``options["reset_mask"]``: those where it is true), as
        ``SyncVectorEnv.reset``: ``seed`` an int s seeds environment i with s + i, a list one
        seed per environment, ``None`` keeps the generators. ``options["overrides"]``: new
        :class:`ibuvs.Simulation` overrides for every environment (kept for later resets; not
        with a partial ``reset_mask``)."""
        n = self.num_envs
        if seed is None:
            seeds: list[int | None] = [None] * n
        elif isinstance(seed, (int, np.integer)):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
        if len(seeds) != n:
            raise ValueError(
                f"If seeds are passed as a list the length must match num_envs={n} but got length={len(seeds)}."
            )
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        if mask is not None:
            if not isinstance(mask, np.ndarray):
                raise TypeError(f"`options['reset_mask']` must be a numpy array, got {type(mask)}")
            if mask.shape != (n,):
                raise ValueError(f"`options['reset_mask']` must have shape `({n},)`, got {mask.shape}")
            if mask.dtype != np.bool_:
                raise TypeError(f"`options['reset_mask']` must have `dtype=np.bool_`, got {mask.dtype}")
            if not np.any(mask):
                raise ValueError(
                    f"`options['reset_mask']` must contain a boolean array with at least one True value, got reset_mask={mask}"
                )
        if "overrides" in options:
            if mask is not None and not np.all(mask):
                raise ValueError("options['overrides'] with a reset_mask leaving environments out: not supported")
            self.overrides = dict(options["overrides"])
            self._batch = self._make_batch()
        todo = np.ones(n, dtype=np.bool_) if mask is None else mask
        scenario_seeds: list[int | None] = [None] * n
        for i in np.flatnonzero(todo):
            if seeds[i] is not None:
                self._np_randoms[i], self._np_random_seeds[i] = seeding.np_random(seeds[i])
            scenario_seeds[i] = self._scenario_seed(i)
        stopped = self._batch.reset(scenario_seeds, self._out)
        self._terminations[todo] = False
        self._truncations[todo] = False
        self._autoreset_envs[todo] = False
        return self._observations(), self._infos(stopped, None if mask is None else todo)

    def step(
        self, actions: npt.ArrayLike
    ) -> tuple[Observation, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """One step of every environment (an environment that terminated or truncated at the
        previous step is reset instead, its action ignored: ``NEXT_STEP``)."""
        a = np.asarray(actions, dtype=np.float64).reshape(self.num_envs, self.n)
        seeds = self._reset_seeds
        seeds.fill(-1)
        for i in np.flatnonzero(self._autoreset_envs):
            seeds[i] = self._scenario_seed(i)
        stopped = self._batch.step(a, seeds, self._out)
        self._autoreset_envs = np.logical_or(self._terminations, self._truncations)
        return (
            self._observations(),
            np.copy(self._rewards),
            np.copy(self._terminations),
            np.copy(self._truncations),
            self._infos(stopped),
        )

    def render(self) -> tuple[np.ndarray, ...] | None:
        """``"rgb_array"``: each environment's :meth:`IbuvsEnv.render` image; else ``None``."""
        if self.render_mode != "rgb_array":
            return None
        w, h = self.render_size
        return tuple(self._batch.camera_image(i, w, h, mark_features=True) for i in range(self.num_envs))

    def close_extras(self, **kwargs: Any) -> None:
        """Drops the simulations."""
        self._single.close()
