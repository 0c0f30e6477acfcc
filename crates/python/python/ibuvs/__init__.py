"""The IBUVS testbed from Python.

A physics testbed for image-based uncalibrated visual servoing of a Kinova MICO (Rust:
rapier3d multibody, pinhole camera with occlusion rays, IBUVS-F/A/AAG controllers), driven from
Python:

- :class:`Simulation`: a scenario by name or file, with overrides (the keys of
  ``testbed sweep --param`` and any scenario field as a dotted path), stepped or run, its
  summary (the CLI's ``--summary-json``), state and trace as NumPy arrays, Rerun output;
- controllers written in Python: ``Simulation(..., controller=obj)`` with ``obj.update(inp) ->
  tau`` (``inp`` a :class:`ControlInput`), or a callable taking the :class:`Kinematics` and
  returning such an object;
- :class:`RustController`: a scenario's own Rust controller callable from Python;
- :mod:`ibuvs.gym`: Gymnasium environments ``ibuvs/EyeToHand-v0`` and ``ibuvs/EyeInHand-v0``;
- :mod:`ibuvs.sweep`: ``testbed sweep``'s grid / Monte Carlo sweeps as Ray tasks;
- :mod:`ibuvs.benchmark`: ``testbed benchmark``'s suites, scoring Rust or Python controllers and
  Gymnasium policies on the same tasks with the same metrics (:func:`benchmark`).
"""

from ibuvs._ibuvs import (
    Benchmark,
    CONVERGENCE_PX,
    ControlInput,
    IbuvsError,
    Kinematics,
    RustController,
    Simulation,
    SweepPlan,
    param_keys,
    repo_root,
)

__all__ = [
    "Benchmark",
    "benchmark",
    "CONVERGENCE_PX",
    "ControlInput",
    "IbuvsError",
    "Kinematics",
    "RustController",
    "Simulation",
    "SweepPlan",
    "param_keys",
    "repo_root",
    "WALL_CLOCK_FIELDS",
    "comparable_summary",
]

#: Summary fields that measure the machine, not the simulation (left out when comparing runs).
WALL_CLOCK_FIELDS = ("wall_s", "real_time_factor")

from ibuvs.benchmark import benchmark  # noqa: E402  (needs the extension module above)


def comparable_summary(summary: dict) -> dict:
    """The summary without its wall-clock fields (:data:`WALL_CLOCK_FIELDS`)."""
    return {k: v for k, v in summary.items() if k not in WALL_CLOCK_FIELDS}
