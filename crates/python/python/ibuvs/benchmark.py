"""The testbed's visual-servoing benchmark from Python (``testbed benchmark``'s suites and scoring).

:func:`benchmark` scores a controller on a suite's tasks (``benchmarks/NAME.toml``) with the same
tasks and the same metrics as the CLI:

- a Rust controller file (``benchmarks/controllers/NAME.toml``, a name or a path; default the
  suite's): run in Rust in parallel, the GIL released (``backend="rust"``), or as Ray tasks on
  whatever cluster :func:`ray.init` finds (``backend="ray"``: a local one, or ``RAY_ADDRESS`` after
  ``ray start --head``; every node needs this package from the same repository), chunks of
  tasks per Ray task, each chunk scored by the same Rust code, so the rows are the same;
- a Python controller: an object with ``update(inp) -> tau`` (reset between tasks through its
  ``reset()`` when it has one) or a callable taking the task's :class:`ibuvs.Kinematics` and
  returning one (a fresh controller per task), run one task at a time;
- a Gymnasium policy through :class:`PolicyController`: the policy sees the observation
  :class:`ibuvs.gym.IbuvsEnv` would give at each camera frame and its action (a torque, or a
  normalised torque) is held between frames, as the environment holds it.

A Rust controller wrapped in Python (``Benchmark.rust_controller(i, name)`` returns the
:class:`ibuvs.RustController` the Rust run uses on task ``i``) scores the same per-task figures as
the Rust run (``crates/python/tests/test_benchmark.py``).
"""

from __future__ import annotations

from dataclasses import dataclass
from collections.abc import Sequence
from typing import Any, Callable

import os

import numpy as np

from ibuvs._ibuvs import Benchmark, ControlInput

__all__ = ["Benchmark", "BenchmarkResult", "PolicyController", "benchmark", "score_policy"]


@dataclass
class BenchmarkResult:
    """A scored suite: one row per task (the CLI's CSV columns as a dict: ``task``,
    ``controller``, ``factors``, ``rejections``, ``metrics``) and the report (success rate with
    its Wilson 95 % interval, medians with bootstrap 95 % intervals, per suite and per drawn
    factor)."""

    rows: list[dict[str, Any]]
    report: dict[str, Any]

    @property
    def success_rate(self) -> float:
        """The fraction of tasks that succeeded."""
        return float(self.report["overall"]["success_rate"])


class PolicyController:
    """A Gymnasium policy as a controller: at each new camera frame the policy gets the
    observation ``env`` would return and its action is held until the next frame, as
    :class:`ibuvs.gym.IbuvsEnv` holds it over its frame skip; the action becomes a torque as the
    environment's ``action_mode`` says (clipped to the Box; ``"normalized"``: × the effort
    limits, ``"torque"``: itself).

    ``"residual"`` needs ``base``, the controller the residual is added to (the task's
    :meth:`Benchmark.rust_controller`, as :func:`score_policy` builds it): τ = τ_base +
    a · ``residual_scale`` · τ_max, ``base`` updated at every control update and the action
    held between frames, as the environment's residual drive does. The other action modes
    (``"gravity_compensated"``, ``"joint_velocity"``) are drives at the physics rate in Rust
    and the image observation needs the simulation's renderer, neither of which a Python
    controller of a benchmark task has: only the ``"state"`` observation is supported.

    Args:
        policy: ``policy(observation) -> action``, e.g. ``lambda obs: model.predict(obs,
            deterministic=True)[0]`` for a Stable-Baselines3 model.
        env: the environment the policy was trained on (its observation and action spaces).
        base: ``"residual"``'s underlying controller (an object with ``update(inp) -> tau``).
    """

    def __init__(self, policy: Callable[[dict[str, np.ndarray]], Any], env: Any, base: Any = None) -> None:
        self.policy = policy
        self.env = env.unwrapped if hasattr(env, "unwrapped") else env
        mode = getattr(self.env, "action_mode", "torque")
        if mode not in ("normalized", "torque", "residual"):
            raise ValueError(
                f"PolicyController: action_mode {mode!r} is a drive in Rust; a benchmark's Python "
                "controller takes the modes 'normalized', 'torque' and 'residual'"
            )
        if (mode == "residual") != (base is not None):
            raise ValueError("PolicyController: base (the controller under the residual) with action_mode 'residual' only")
        self.base = base
        obs_mode = getattr(self.env, "observation_mode", "state")
        if obs_mode != "state":
            raise ValueError(f"PolicyController: observation_mode {obs_mode!r}; only 'state' is supported")
        self.name = "policy"
        self._tau: np.ndarray | None = None

    def reset(self) -> None:
        """Forgets the held action (called between tasks) and resets ``base``."""
        self._tau = None
        if self.base is not None and hasattr(self.base, "reset"):
            self.base.reset()

    def update(self, inp: ControlInput) -> np.ndarray:
        """The held torque (plus ``base``'s), renewed from the policy at each new frame."""
        under = None if self.base is None else np.asarray(self.base.update(inp), dtype=np.float64)
        if self._tau is None or inp.new_frame:
            st = {
                "visible": inp.visible,
                "pixels": inp.pixels,
                "desired_pixels": inp.desired["y"],
                "q": inp.q,
                "dq": inp.dq,
            }
            action = np.asarray(self.policy(self.env.state_observation(st)), dtype=np.float64)
            self._tau, _ = self.env.command_of(action)
        return self._tau if under is None else under + self._tau


def score_policy(
    policy: Callable[[dict[str, np.ndarray]], Any],
    env: Any,
    suite: str,
    indices: Sequence[int] | None = None,
    *,
    controller: str | None = None,
    name: str = "policy",
) -> BenchmarkResult:
    """Scores a Gymnasium policy on suite ``suite``'s tasks ``indices`` (default all) through
    :class:`PolicyController`, one task at a time, with the benchmark's metrics. In the
    ``"residual"`` mode each task's ``base`` is controller file ``controller``'s Rust controller
    on that task (default: the one ``env`` draws its tasks with, else the suite's), so
    ``benchmark(suite, controller)``'s rows on the same tasks are the residual's baseline."""
    bm = Benchmark(suite)
    u = env.unwrapped if hasattr(env, "unwrapped") else env
    residual = getattr(u, "action_mode", None) == "residual"
    tasks = getattr(u, "tasks", None)
    controller = controller or (tasks.controller if tasks is not None else None)
    rows = []
    for i in range(len(bm)) if indices is None else indices:
        base = bm.rust_controller(int(i), controller) if residual else None
        rows.append(bm.score(int(i), PolicyController(policy, u, base=base), name))
    return BenchmarkResult(rows=rows, report=bm.report(name, rows))


def _score_chunk(suite: str, tasks: int | None, controller: str | None, indices: list[int]) -> list[dict[str, Any]]:
    return Benchmark(suite, tasks).run(controller, 1, indices)


def _run_on_ray(bm: Benchmark, suite: str, tasks: int | None, controller: str | None,
                chunk: int, address: str | None) -> list[dict[str, Any]]:
    import ray

    from ibuvs._ibuvs import repo_root

    if not ray.is_initialized():
        kwargs: dict[str, Any] = {"address": address} if address else {}
        kwargs["runtime_env"] = {"env_vars": {"IBUVS_ROOT": os.environ.get("IBUVS_ROOT", repo_root())}}
        ray.init(**kwargs, log_to_driver=False)
    task = ray.remote(num_cpus=1)(_score_chunk)
    n = len(bm)
    refs = [task.remote(suite, tasks, controller, list(range(i, min(i + chunk, n)))) for i in range(0, n, chunk)]
    return [row for part in ray.get(refs) for row in part]


def benchmark(
    suite: str,
    controller: Any = None,
    *,
    tasks: int | None = None,
    threads: int | None = None,
    name: str | None = None,
    backend: str = "rust",
    chunk: int = 8,
    address: str | None = None,
    indices: Sequence[int] | None = None,
) -> BenchmarkResult:
    """Scores ``controller`` on suite ``suite`` (see the module doc for what ``controller`` may
    be); ``tasks`` limits the run to the first tasks, ``threads`` the Rust workers, ``name`` the
    controller's name in the rows and the report. A controller file runs on ``backend`` ``"rust"``
    (rayon threads) or ``"ray"`` (``chunk`` tasks per Ray task, ``ray.init(address=address)``);
    ``indices`` scores only those tasks (the ``"rust"`` backend and Python controllers)."""
    if backend not in ("rust", "ray"):
        raise ValueError(f"backend {backend!r}: expected 'rust' or 'ray'")
    bm = Benchmark(suite, tasks)
    picked = None if indices is None else [int(i) for i in indices]
    if picked is not None and backend == "ray":
        raise ValueError("indices: with backend 'rust' (the Ray backend scores whole suites)")
    if (controller is None or isinstance(controller, str)) and backend == "ray":
        rows = _run_on_ray(bm, suite, tasks, controller, max(1, int(chunk)), address)
        label = name or (rows[0]["controller"] if rows else str(controller))
    elif controller is None or isinstance(controller, str):
        rows = bm.run(controller, threads, picked)
        label = name or (rows[0]["controller"] if rows else str(controller))
    else:
        rows = [bm.score(i, controller, name) for i in (range(len(bm)) if picked is None else picked)]
        label = name or (rows[0]["controller"] if rows else "python")
    return BenchmarkResult(rows=rows, report=bm.report(label, rows))
