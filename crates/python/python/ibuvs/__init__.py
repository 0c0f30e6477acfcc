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
- :mod:`ibuvs.gym`: Gymnasium environments ``ibuvs/EyeToHand-v0`` and ``ibuvs/EyeInHand-v0``,
  registered by ``import ibuvs`` itself when gymnasium is installed (``gym.make`` works after
  it; the environment module is imported only when one is made);
- :mod:`ibuvs.sweep`: ``testbed sweep``'s grid / Monte Carlo sweeps as Ray tasks;
- :mod:`ibuvs.benchmark`: ``testbed benchmark``'s suites, scoring Rust or Python controllers and
  Gymnasium policies on the same tasks with the same metrics (:func:`benchmark`);
- :mod:`ibuvs.tune`: the gain search (``python -m ibuvs.tune``: Optuna on a scenario, a benchmark
  suite or a Table 5 study; the ``tune`` extra, imported only by ``import ibuvs.tune``).
"""

from ibuvs._ibuvs import (
    BatchSimulation,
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
    "BatchSimulation",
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
    "GYM_ENV_IDS",
    "comparable_summary",
]

#: Summary fields that measure the machine, not the simulation (left out when comparing runs).
WALL_CLOCK_FIELDS = ("wall_s", "real_time_factor")

from ibuvs.benchmark import benchmark  # noqa: E402  (needs the extension module above)


def comparable_summary(summary: dict) -> dict:
    """The summary without its wall-clock fields (:data:`WALL_CLOCK_FIELDS`)."""
    return {k: v for k, v in summary.items() if k not in WALL_CLOCK_FIELDS}


#: The Gymnasium ids registered on import (id → scenario); ``ibuvs.gym.ENV_IDS`` is this dict.
GYM_ENV_IDS: dict[str, str] = {"ibuvs/EyeToHand-v0": "eth_cam2", "ibuvs/EyeInHand-v0": "eih_pose1"}


def _register_gym_envs() -> None:
    """Registers :data:`GYM_ENV_IDS` with Gymnasium when it is installed (Gymnasium 1.x reads no
    entry points: a package registers its ids when imported). Only the ids and the entry points
    ``ibuvs.gym:IbuvsEnv`` and ``ibuvs.gym:IbuvsVectorEnv`` (strings: imported by ``gym.make`` and
    ``gym.make_vec``); nothing is imported when
    gymnasium is not installed, and a failing gymnasium leaves ``import ibuvs`` working (with a
    warning)."""
    import importlib.util

    try:
        if importlib.util.find_spec("gymnasium") is None:
            return
    except (ImportError, ValueError):  # blocked (sys.modules["gymnasium"] = None) or broken
        return
    try:
        from gymnasium.envs.registration import register, registry

        for env_id, scenario in GYM_ENV_IDS.items():
            if env_id not in registry:
                register(
                    id=env_id,
                    entry_point="ibuvs.gym:IbuvsEnv",
                    vector_entry_point="ibuvs.gym:IbuvsVectorEnv",
                    kwargs={"scenario": scenario},
                )
    except Exception as e:  # pragma: no cover - a broken gymnasium install
        import warnings

        warnings.warn(f"ibuvs: the Gymnasium environments were not registered: {e!r}", stacklevel=2)


_register_gym_envs()
