"""Episodes drawn from a benchmark suite's tasks: :class:`SuiteTasks` gives
:class:`ibuvs.gym.IbuvsEnv` (``suite=...``) a new start, goal, prior, sensor and true camera
pose at each reset, from the task distribution of ``benchmarks/NAME.toml`` (the benchmark's
drawn tasks, not a second generator), so that a policy is trained on the distribution it is
scored on and scored on tasks it has not seen (``indices``).

A task is the suite's scenario with the controller file ``controller`` applied as ``testbed
benchmark`` applies it (``Benchmark.scenario_text(i, controller)``): the controller behind the
environment's ``"residual"`` mode is then the one the benchmark scores, so a residual policy
and that controller alone are compared on the same runs (:func:`ibuvs.benchmark.score_policy`).
In the other action modes the environment's drive replaces the controller and only the task's
plant, camera, board, sensor and prior matter.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import weakref
from collections.abc import Sequence

import numpy as np

from ibuvs._ibuvs import Benchmark

__all__ = ["SETUPS", "SuiteTasks"]

#: The set-up kinds a suite may draw (``factors(i)["setup"]``).
SETUPS: tuple[str, ...] = ("eye_to_hand", "eye_in_hand")


class SuiteTasks:
    """The tasks of suite ``suite`` an environment draws its episodes from.

    Args:
        suite: a suite name (``benchmarks/NAME.toml``) or path.
        setup: only the tasks of this set-up (``"eye_in_hand"`` or ``"eye_to_hand"``); needed
            when the suite draws both, since their cameras (and so the observation spaces)
            differ.
        controller: the controller file applied to every task (default: the suite's).
        indices: only these task indices (e.g. a training split; the rest held out).
    """

    def __init__(
        self,
        suite: str,
        setup: str | None = None,
        controller: str | None = None,
        indices: Sequence[int] | None = None,
    ) -> None:
        if setup is not None and setup not in SETUPS:
            raise ValueError(f"suite_setup {setup!r}: one of {list(SETUPS)}")
        self.benchmark = Benchmark(suite)
        self.suite = suite
        self.controller = controller or self.benchmark.default_controller
        n = len(self.benchmark)
        pool = range(n) if indices is None else [int(i) for i in indices]
        bad = [i for i in pool if not 0 <= i < n]
        if bad:
            raise ValueError(f"suite_indices: {bad[:5]} outside suite `{suite}`'s {n} tasks")
        setups = {i: self.benchmark.factors(i)["setup"] for i in pool}
        if setup is None and len(set(setups.values())) > 1:
            raise ValueError(
                f"suite `{suite}` draws the set-ups {sorted(set(setups.values()))}: give suite_setup "
                "(their cameras, and so the observation spaces, differ)"
            )
        #: The task indices episodes are drawn from, ascending.
        self.indices: list[int] = sorted(i for i in pool if setup is None or setups[i] == setup)
        if not self.indices:
            raise ValueError(f"suite `{suite}`: no task of set-up {setup!r} among the given indices")
        self.setup = setup or next(iter(setups.values()))
        self._dir = tempfile.mkdtemp(prefix=f"ibuvs-{self.benchmark.name}-")
        weakref.finalize(self, shutil.rmtree, self._dir, ignore_errors=True)
        self._paths: dict[int, str] = {}

    def __len__(self) -> int:
        return len(self.indices)

    def draw(self, rng: np.random.Generator) -> int:
        """A task index, uniform over :attr:`indices`, from ``rng`` (the environment's
        ``np_random``: the same seed draws the same tasks)."""
        return self.indices[int(rng.integers(0, len(self.indices)))]

    def scenario_path(self, i: int) -> str:
        """Task ``i`` (the controller applied) as a scenario file, written once per task."""
        if i not in self._paths:
            path = os.path.join(self._dir, f"task_{i:04d}.toml")
            with open(path, "w", encoding="utf-8") as f:
                f.write(self.benchmark.scenario_text(i, self.controller))
            self._paths[i] = path
        return self._paths[i]

    def __repr__(self) -> str:
        return (
            f"SuiteTasks({self.suite!r}, setup={self.setup!r}, controller={self.controller!r}, "
            f"{len(self)} tasks)"
        )
