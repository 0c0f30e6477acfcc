"""Gain search with Optuna: ``python -m ibuvs.tune``.

A search declares its parameters (``KEY=LOW:HIGH[:log][:int]``), an objective and its
constraints, and runs Optuna trials on them:

- **scenario** (``--scenario NAME``): the keys are :class:`ibuvs.Simulation` overrides (dotted
  scenario fields, ``controller.scheme.k_y``, ``controller.scheme.gain.lambda``, or the sweep
  keys of :func:`ibuvs.param_keys`); minimise the convergent time (first time the average error
  falls below the scenario's threshold), subject to three constraints: no watchdog or early
  stop, the peak joint speed at most ``max_speed_ratio`` × its URDF limit on every joint, the
  final error at most ``max_final_error_px``. The run goes in ``slices`` equal slices of
  simulated time and reports after each the *projected objective* (below), which the pruner
  compares across trials.
- **benchmark** (``--suite NAME --controller FILE``): the keys are keys of the controller file
  (``scheme.k_y``, ``scheme.gain.lambda``: ``[controller.scheme]``; ``eye_in_hand.scheme.k_y``: one
  set-up's override); each trial writes the file with its values to a temporary controller file
  and scores it on the suite's first ``tasks`` tasks (:meth:`ibuvs.Benchmark.run`); maximise the
  success rate, ties broken by the median convergent time of the successes. Scored in chunks of
  tasks, reporting the running value after each chunk.
- **table5** (``--study NAME``): the keys are keys of a Table 5 study file (``scheme.k_y``: every
  scheme section; ``ibuvs_f.k_y``: one); each trial writes the modified study to a temporary file
  and runs ``testbed table5 --study TMP --csv TMP.csv`` as a local process; minimise the largest
  ``|t / t_paper − 1|`` over the study's cells. One step, no pruning.

The values, in the objective's unit (``direction`` says which way is better):

- scenario, seconds: ``t_c`` for a run that converged at ``t_c``; ``D + r · P`` for one that ran
  its duration ``D`` without converging, ``r = clip((e − θ) / (e0 − θ), 0, 1)`` (``e`` the final
  error, ``e0`` the initial one, ``θ`` the threshold) and ``P`` the penalty (``penalty_s``,
  default ``D``); ``D + P`` for a run stopped early (watchdog, controller or plant failure).
  The intermediate value at time ``t`` (what the pruner compares) is the same formula with ``t``
  for ``D`` and ``(D + P − t)`` for ``P`` (the value the run would get if it converged now, ``r =
  0``, or made no more progress, ``r = 1``; continuous at convergence), plus ``P · (stopped +
  log(1 + max(0, speed)))``, the penalty of the two constraints a run can only violate more as
  it goes on (below): a fast run over the speed limit does not get a feasible one pruned.
- benchmark, success fraction: ``s − w · m / T``, ``s`` the success rate, ``m`` the median
  convergent time of the successes (``T`` if none), ``T`` the suite's deadline, ``w = 1 / (2 N)``
  for ``N`` tasks: the time term is smaller than one task's success, so it only breaks ties.
- table5, fraction: ``max |t / t_paper − 1|`` over the cells; a cell that did not converge
  counts ``max(1, |D / t_paper − 1|)``.

Constraints (scenario only) are Optuna's convention, ``c ≤ 0`` feasible, recorded per trial
(``user_attrs["constraints"]``, the CSV's ``constraint.*`` columns): ``stopped`` (1 stopped,
0 not), ``speed`` (``peak / (max_speed_ratio · limit) − 1``), ``final_error`` (``e /
max_final_error_px − 1``). ``constraints="sampler"`` (the default for TPE) gives them to the
sampler (``Trial.set_constraint``, Optuna 5; ``TPESampler(constraints_func=...)``, Optuna 4:
feasible trials are preferred, the told value is the objective); ``"penalty"`` (the default for CMA-ES, whose sampler takes no constraints) tells
``value + P · Σ log(1 + max(0, c))`` instead. Either way the best trial reported is the best
*feasible* one when there is one.

Every trial lands in an Optuna storage (default ``sqlite:///out/tune_NAME.db``, opened with
``load_if_exists``: a second call continues the study and its trial numbering, its sampler
seeded ``seed + the trials so far`` so that it does not redraw the first call's start-up points)
and, at the end,
in ``out/tune_NAME_trials.csv`` (every trial of the study: number, state, value, feasibility,
duration, params, constraint figures, the objective's figures); ``out/tune_NAME_history.png``
and ``out/tune_NAME_importance.png`` are Optuna's optimization history and parameter importance
(``optuna.visualization.matplotlib``); a benchmark search also writes the best trial's
controller file, ``out/tune_NAME_best.toml``.

Backends: the trials in this process (default); ``workers=N`` local processes sharing the
storage (SQLite; each with its own sampler seeded ``seed + i``, so the search is no longer
reproducible); ``ray=True``: Ray Tune trials (``ray.tune.Tuner`` with
``ray.tune.search.optuna.OptunaSearch`` on the same storage and sampler, the pruner applied by a
Ray scheduler that asks Optuna's pruner, ``max_concurrent_trials = workers``). A sequential Ray
search (``workers=1``) asks and tells Optuna in the same order as the local one, so with the same
seed it gives the same trials (``crates/python/tests/test_tune.py``).

Needs the ``tune`` extra (``pip install ./crates/python[tune]``: optuna, cmaes, matplotlib) and
``ray[tune]`` for ``ray=True``; ``import ibuvs`` needs none of them.

Command line::

    python -m ibuvs.tune --scenario eth_cam2 --duration 5 \\
        --param controller.scheme.k_y=4:30:log --param controller.scheme.gain.lambda=0.2:3 \\
        --trials 30 --seed 1
    python -m ibuvs.tune --suite smoke --controller ibuvs_f --tasks 8 \\
        --param scheme.gain.lambda=0.5:2 --trials 10
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import statistics
import subprocess
import sys
import tempfile
import time
import tomllib
import warnings
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

from ibuvs._ibuvs import Benchmark, IbuvsError, Simulation, repo_root

if TYPE_CHECKING:  # the tune extra: imported where used, never by ``import ibuvs``
    import optuna

__all__ = [
    "Param",
    "ParamError",
    "Evaluation",
    "Objective",
    "ScenarioObjective",
    "BenchmarkObjective",
    "Table5Objective",
    "TuneResult",
    "parse_param",
    "parse_params",
    "tune",
    "main",
]

SamplerName = Literal["tpe", "cmaes", "random"]
PrunerName = Literal["median", "halving", "none"]
ConstraintMode = Literal["auto", "sampler", "penalty"]

#: Reports an intermediate value: ``report(step, value, partial) -> stop``; ``stop`` True when the
#: trial should end here (pruned).
Reporter = Callable[[int, float, "Evaluation"], bool]


class ParamError(ValueError):
    """A ``--param`` that cannot be searched; the message names it."""


# --------------------------------------------------------------------------------------------
# Parameters
# --------------------------------------------------------------------------------------------

_PARAM_RE = re.compile(r"^\s*([A-Za-z_][A-Za-z0-9_.\-\[\]]*)\s*=\s*(.+?)\s*$")


@dataclass(frozen=True)
class Param:
    """A searched parameter: ``key`` in ``[low, high]``, sampled log-uniformly if ``log``, as an
    integer if ``integer``."""

    key: str
    low: float
    high: float
    log: bool = False
    integer: bool = False

    @classmethod
    def parse(cls, text: str) -> Param:
        """``KEY=LOW:HIGH[:log][:int]``, e.g. ``controller.scheme.k_y=1:30:log``; raises
        :class:`ParamError` naming ``text``."""
        m = _PARAM_RE.match(text)
        if not m:
            raise ParamError(f"--param {text!r}: expected KEY=LOW:HIGH[:log][:int], e.g. controller.scheme.k_y=1:30:log")
        key, spec = m.group(1), m.group(2)
        parts = [p.strip() for p in spec.split(":")]
        if len(parts) < 2:
            raise ParamError(f"--param {text!r}: expected LOW:HIGH after '{key}=', got {spec!r}")
        try:
            low, high = float(parts[0]), float(parts[1])
        except ValueError:
            raise ParamError(f"--param {text!r}: LOW and HIGH must be numbers, got {parts[0]!r} and {parts[1]!r}") from None
        flags = [p.lower() for p in parts[2:]]
        unknown = [f for f in flags if f not in ("log", "int")]
        if unknown:
            raise ParamError(f"--param {text!r}: unknown flag {unknown[0]!r} (flags: log, int)")
        log, integer = "log" in flags, "int" in flags
        if not (math.isfinite(low) and math.isfinite(high)):
            raise ParamError(f"--param {text!r}: LOW and HIGH must be finite")
        if not low < high:
            raise ParamError(f"--param {text!r}: LOW must be below HIGH, got {low} and {high}")
        if log and low <= 0:
            raise ParamError(f"--param {text!r}: a log range needs LOW > 0, got {low}")
        if integer and (low != int(low) or high != int(high)):
            raise ParamError(f"--param {text!r}: an int range needs integer bounds, got {low} and {high}")
        return cls(key, low, high, log, integer)

    def distribution(self) -> optuna.distributions.BaseDistribution:
        """The Optuna distribution (for ``study.ask(fixed_distributions=...)`` and Ray's
        ``OptunaSearch``): the same as :meth:`suggest` samples."""
        import optuna

        if self.integer:
            return optuna.distributions.IntDistribution(int(self.low), int(self.high), log=self.log)
        return optuna.distributions.FloatDistribution(self.low, self.high, log=self.log)

    def suggest(self, trial: optuna.Trial) -> float | int:
        """The trial's value of this parameter."""
        if self.integer:
            return trial.suggest_int(self.key, int(self.low), int(self.high), log=self.log)
        return trial.suggest_float(self.key, self.low, self.high, log=self.log)

    def midpoint(self) -> float | int:
        """A value inside the range (the geometric mean for a log range): used to check a key
        before the search."""
        v = math.sqrt(self.low * self.high) if self.log else 0.5 * (self.low + self.high)
        return int(round(v)) if self.integer else v


def parse_param(text: str) -> Param:
    """:meth:`Param.parse`."""
    return Param.parse(text)


def parse_params(texts: Iterable[str | Param]) -> list[Param]:
    """Each of ``texts`` parsed (a :class:`Param` kept); a key given twice is an error."""
    out: list[Param] = []
    for t in texts:
        p = t if isinstance(t, Param) else Param.parse(t)
        if any(q.key == p.key for q in out):
            raise ParamError(f"--param {p.key}: given twice")
        out.append(p)
    if not out:
        raise ParamError("no --param: a search needs at least one KEY=LOW:HIGH")
    return out


def _literal(text: str) -> Any:
    """A ``--set`` value: JSON (numbers, true/false, lists, quoted strings), else the text."""
    try:
        return json.loads(text)
    except ValueError:
        return text


def _parse_sets(texts: Iterable[str]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    for t in texts:
        key, sep, value = t.partition("=")
        if not sep or not key.strip():
            raise ParamError(f"--set {t!r}: expected KEY=VALUE")
        out[key.strip()] = _literal(value.strip())
    return out


# --------------------------------------------------------------------------------------------
# TOML (controller and study files are written back with the trial's values)
# --------------------------------------------------------------------------------------------

_BARE_KEY = re.compile(r"^[A-Za-z0-9_-]+$")


def _toml_key(k: str) -> str:
    return k if _BARE_KEY.match(k) else json.dumps(k, ensure_ascii=False)


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "nan"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v, ensure_ascii=False)
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    if isinstance(v, Mapping):
        return "{ " + ", ".join(f"{_toml_key(k)} = {_toml_value(x)}" for k, x in v.items()) + " }"
    raise TypeError(f"cannot write {type(v).__name__} {v!r} as TOML")


def _is_table_array(v: Any) -> bool:
    return isinstance(v, list) and bool(v) and all(isinstance(x, Mapping) for x in v)


def toml_dumps(data: Mapping[str, Any], _prefix: tuple[str, ...] = ()) -> str:
    """``data`` (what :func:`tomllib.loads` returns) as TOML text: tables as ``[a.b]`` sections,
    lists of tables as ``[[a]]``; comments are not kept."""
    lines: list[str] = []
    for k, v in data.items():
        if not isinstance(v, Mapping) and not _is_table_array(v):
            lines.append(f"{_toml_key(k)} = {_toml_value(v)}")
    for k, v in data.items():
        path = (*_prefix, k)
        header = ".".join(_toml_key(p) for p in path)
        if isinstance(v, Mapping):
            # A table with only sub-tables needs no header of its own (TOML defines it implicitly).
            implicit = bool(v) and all(isinstance(x, Mapping) or _is_table_array(x) for x in v.values())
            if not implicit:
                lines.append(f"\n[{header}]")
            body = toml_dumps(v, path)
            if body:
                lines.append(body)
        elif _is_table_array(v):
            for item in v:
                lines.append(f"\n[[{header}]]")
                body = toml_dumps(item, path)
                if body:
                    lines.append(body)
    return "\n".join(lines).strip("\n") + ("\n" if not _prefix else "")


def _set_path(table: dict[str, Any], path: Sequence[str], value: Any, what: str) -> None:
    node = table
    for p in path[:-1]:
        nxt = node.setdefault(p, {})
        if not isinstance(nxt, dict):
            raise ParamError(f"--param {what}: '{p}' is a value, not a table, in the file")
        node = nxt
    node[path[-1]] = value


def _drop_path(table: dict[str, Any], path: Sequence[str]) -> bool:
    node: Any = table
    for p in path[:-1]:
        node = node.get(p) if isinstance(node, dict) else None
        if node is None:
            return False
    if isinstance(node, dict) and path[-1] in node:
        del node[path[-1]]
        return True
    return False


# --------------------------------------------------------------------------------------------
# Objectives
# --------------------------------------------------------------------------------------------


@dataclass
class Evaluation:
    """What one trial (or a trial so far) gave: its ``value`` in the objective's unit, its
    ``constraints`` (``c ≤ 0`` feasible; empty for an objective without them), figures for the
    record (``attrs``), the last step reached and whether it was stopped there (pruned)."""

    value: float
    constraints: list[float] = field(default_factory=list)
    attrs: dict[str, Any] = field(default_factory=dict)
    step: int = 1
    pruned: bool = False
    #: What the pruner compares (default ``value``): the scenario objective adds the penalty of
    #: the constraints a run can only violate more as it goes on (stopped, speed).
    progress: float | None = None

    @property
    def pruning_value(self) -> float:
        """The intermediate value reported for pruning."""
        return self.value if self.progress is None else self.progress

    @property
    def feasible(self) -> bool:
        """Whether every constraint holds."""
        return all(c <= 0.0 for c in self.constraints)


class Objective:
    """An objective: the searched ``params``, the ``direction`` of its value, the names of its
    constraints, and :meth:`evaluate`. Instances are picklable (local worker processes, Ray)."""

    params: list[Param]
    direction: Literal["minimize", "maximize"] = "minimize"
    constraint_names: tuple[str, ...] = ()
    #: The value unit, for messages.
    unit: str = ""

    def default_name(self) -> str:
        """The study's name when none is given (``out/tune_NAME...``)."""
        raise NotImplementedError

    def penalty_scale(self) -> float:
        """``P`` of the penalty mode (value units per unit of constraint violation)."""
        return 1.0

    def check(self) -> None:
        """Checks the keys before the search (a run set up at each range's midpoint); raises
        :class:`ParamError` naming the key."""

    def evaluate(self, values: Mapping[str, Any], report: Reporter | None = None) -> Evaluation:
        """Runs one trial with ``values`` (key → value); ``report(step, value, partial)`` after
        each step but the last, stopping (``pruned``) when it returns True."""
        raise NotImplementedError


def _peak_speed_ratio(summary: Mapping[str, Any]) -> float:
    ratios = [
        j["max_abs_velocity"] / j["velocity_limit"]
        for j in summary.get("limits", {}).get("joints", [])
        if j.get("velocity_limit") and j["velocity_limit"] > 0
    ]
    return max(ratios) if ratios else 0.0


@dataclass
class ScenarioObjective(Objective):
    """Minimise a scenario's convergent time under the constraints (module doc).

    Args:
        scenario: a name (``scenarios/NAME.toml``) or a path.
        params: the searched :class:`ibuvs.Simulation` override keys.
        duration: the runs' duration (s), instead of the scenario's.
        overrides: fixed overrides of every run (``--set KEY=VALUE``).
        max_speed_ratio: the peak ``|q̇_j|`` allowed, as a fraction of joint j's URDF limit.
        max_final_error_px: the final average error allowed (px).
        penalty_s: ``P`` (default the duration).
        slices: reports per run (pruning steps).
    """

    scenario: str
    params: list[Param]
    duration: float | None = None
    overrides: dict[str, Any] = field(default_factory=dict)
    max_speed_ratio: float = 1.0
    max_final_error_px: float = 10.0
    penalty_s: float | None = None
    slices: int = 10

    direction = "minimize"
    constraint_names = ("stopped", "speed", "final_error")
    unit = "s"

    def default_name(self) -> str:
        return Path(self.scenario).stem

    def _overrides(self, values: Mapping[str, Any]) -> dict[str, Any]:
        o = dict(self.overrides)
        if self.duration is not None:
            o["duration"] = float(self.duration)
        o.update(values)
        return o

    def _duration(self) -> float:
        if self.duration is not None:
            return float(self.duration)
        return float(Simulation(self.scenario, dict(self.overrides)).rates["duration"])

    def penalty_scale(self) -> float:
        return float(self.penalty_s) if self.penalty_s is not None else self._duration()

    def check(self) -> None:
        mid = {p.key: p.midpoint() for p in self.params}
        try:
            Simulation(self.scenario, self._overrides(mid))
        except IbuvsError as e:
            for p in self.params:  # name the key that is refused
                try:
                    Simulation(self.scenario, self._overrides({p.key: p.midpoint()}))
                except IbuvsError as e1:
                    raise ParamError(f"--param {p.key}: refused by scenario {self.scenario}: {e1}") from None
            raise ParamError(f"scenario {self.scenario} with --param/--set values {mid}: {e}") from None
        if self.slices < 1:
            raise ParamError(f"slices: at least 1, got {self.slices}")

    def _figures(self, summary: Mapping[str, Any], t: float, duration: float, penalty: float,
                 final: bool) -> Evaluation:
        stopped = summary.get("stopped_early") is not None or summary.get("watchdog") is not None
        e = float(summary["final_error_px"])
        e0 = float(summary["initial_error_px"])
        thr = float(summary["threshold_px"])
        tc = summary.get("convergent_time_s")
        worst = duration + penalty
        if stopped:
            value = worst
        elif tc is not None:
            value = float(tc)
        else:
            r = min(1.0, max(0.0, (e - thr) / (e0 - thr))) if e0 > thr else 1.0
            end = duration if final else t
            value = end + r * (worst - end)
        peak = _peak_speed_ratio(summary)
        constraints = [
            1.0 if stopped else 0.0,
            peak / self.max_speed_ratio - 1.0,
            e / self.max_final_error_px - 1.0,
        ]
        attrs = {
            "convergent_time_s": tc,
            "final_error_px": e,
            "initial_error_px": e0,
            "peak_speed_ratio": peak,
            "simulated_s": float(summary.get("simulated_s", t)),
            "stopped_early": summary.get("stopped_early"),
        }
        progress = value + penalty * (constraints[0] + math.log1p(max(0.0, constraints[1])))
        return Evaluation(value, constraints, attrs, progress=progress)

    def evaluate(self, values: Mapping[str, Any], report: Reporter | None = None) -> Evaluation:
        sim = Simulation(self.scenario, self._overrides(values))
        duration = float(sim.rates["duration"])
        penalty = float(self.penalty_s) if self.penalty_s is not None else duration
        n = max(1, int(self.slices))
        for k in range(1, n + 1):
            summary = sim.run() if k == n else sim.run(duration / n)
            final = sim.done or k == n
            ev = self._figures(summary, sim.time, duration, penalty, final)
            ev.step = k
            if final:
                return ev
            if report is not None and report(k, ev.pruning_value, ev):
                ev.pruned = True
                return ev
        raise AssertionError("unreachable")


def _resolve_controller(controller: str) -> Path:
    """``benchmarks/controllers/NAME.toml`` or a path (as the Rust ``Contender::resolve``)."""
    p = Path(controller)
    if p.suffix == ".toml" or p.is_file():
        return p.resolve()
    return Path(repo_root()) / "benchmarks" / "controllers" / f"{controller}.toml"


def _suite_deadline(suite: str) -> float | None:
    p = Path(suite)
    path = p if p.suffix == ".toml" and p.is_file() else Path(repo_root()) / "benchmarks" / f"{suite}.toml"
    try:
        return float(tomllib.loads(path.read_text())["suite"]["deadline_s"])
    except (OSError, KeyError, ValueError, TypeError):
        return None


#: The first component of a controller-file key.
_CONTROLLER_ROOTS = ("scheme", "controller", "eye_to_hand", "eye_in_hand")


@dataclass
class BenchmarkObjective(Objective):
    """Maximise a controller file's success rate on a suite's first tasks (module doc).

    A key ``scheme.X`` sets ``[controller.scheme].X`` for every set-up: an override of the same
    key under ``[eye_to_hand.scheme]`` / ``[eye_in_hand.scheme]`` is dropped (it would hide the
    trial's value on that set-up; :meth:`controller_text` notes it). ``eye_in_hand.scheme.X`` (or
    ``eye_to_hand.…``) sets one set-up's override only; ``controller.X`` any field of
    ``[controller]``.

    Args:
        suite: a suite name (``benchmarks/NAME.toml``).
        controller: the controller file searched around (a name or a path).
        params: the searched keys.
        tasks: the first N tasks (default all of the suite's).
        chunk: tasks per step (default a quarter of them, at least 2).
        threads: Rust threads per chunk (default all cores).
    """

    suite: str
    controller: str
    params: list[Param]
    tasks: int | None = None
    chunk: int | None = None
    threads: int | None = None

    direction = "maximize"
    unit = "success fraction"

    def __post_init__(self) -> None:
        self._bm: Benchmark | None = None

    def __getstate__(self) -> dict[str, Any]:
        d = dict(self.__dict__)
        d["_bm"] = None  # rebuilt where it runs
        return d

    def default_name(self) -> str:
        return f"{Path(self.suite).stem}_{_resolve_controller(self.controller).stem}"

    def benchmark(self) -> Benchmark:
        """The suite's tasks (drawn once per process)."""
        if self._bm is None:
            self._bm = Benchmark(self.suite, self.tasks)
        return self._bm

    def _paths(self, key: str) -> list[tuple[str, ...]]:
        parts = tuple(key.split("."))
        if parts[0] not in _CONTROLLER_ROOTS or len(parts) < 2:
            raise ParamError(
                f"--param {key}: a controller-file key starts with scheme. ([controller.scheme]), "
                "controller., eye_to_hand.scheme. or eye_in_hand.scheme."
            )
        if parts[0] == "scheme":
            return [("controller", *parts)]
        return [parts]

    def controller_data(self, values: Mapping[str, Any]) -> tuple[dict[str, Any], list[str]]:
        """The controller file with ``values`` set, and notes on what was dropped."""
        data = tomllib.loads(_resolve_controller(self.controller).read_text())
        notes: list[str] = []
        for key, v in values.items():
            for path in self._paths(key):
                _set_path(data, path, v, key)
                if path[:2] == ("controller", "scheme"):
                    for setup in ("eye_to_hand", "eye_in_hand"):
                        if _drop_path(data, (setup, *path[1:])):
                            notes.append(f"{key}: [{setup}.scheme]'s {'.'.join(path[2:])} dropped (the trial's value applies to both set-ups)")
        return data, notes

    def controller_text(self, values: Mapping[str, Any], note: str = "") -> str:
        """The controller file with ``values`` set, as TOML (the comments lost, a header kept)."""
        data, notes = self.controller_data(values)
        head = [f"# {_resolve_controller(self.controller).name} with {json.dumps(dict(values))} (ibuvs.tune)"]
        head += [f"# {n}" for n in notes]
        if note:
            head.append(f"# {note}")
        return "\n".join(head) + "\n" + toml_dumps(data)

    def check(self) -> None:
        for p in self.params:
            self._paths(p.key)
        bm = self.benchmark()
        if len(bm) == 0:
            raise ParamError(f"suite {self.suite}: no tasks")
        firsts: dict[str, int] = {}
        for i in range(len(bm)):
            firsts.setdefault(str(bm.factors(i)["setup"]), i)
        mid = {p.key: p.midpoint() for p in self.params}
        with tempfile.TemporaryDirectory(prefix="ibuvs_tune_") as d:
            path = Path(d) / "check.toml"
            path.write_text(self.controller_text(mid))
            for setup, i in firsts.items():
                try:
                    bm.rust_controller(i, str(path))
                except IbuvsError as e:
                    raise ParamError(f"--param {', '.join(mid)}: the controller file is refused on task {i} ({setup}): {e}") from None

    def _deadline(self, rows: list[dict[str, Any]]) -> float:
        d = _suite_deadline(self.suite)
        if d is None:
            d = max((float(r["metrics"]["simulated_s"]) for r in rows), default=1.0)
        return d

    def figures(self, rows: list[dict[str, Any]], total: int) -> Evaluation:
        """The value of ``rows`` (the tasks scored so far) out of ``total`` tasks."""
        ok = [r for r in rows if r["metrics"]["success"]]
        deadline = self._deadline(rows)
        times = [float(r["metrics"]["convergent_time_s"]) for r in ok if r["metrics"]["convergent_time_s"] is not None]
        median = statistics.median(times) if times else deadline
        rate = len(ok) / len(rows) if rows else 0.0
        w = 0.5 / max(1, total)
        failures: dict[str, int] = {}
        for r in rows:
            f = r["metrics"]["failure"]
            if f:
                failures[f] = failures.get(f, 0) + 1
        attrs = {
            "success_rate": rate,
            "successes": len(ok),
            "tasks_scored": len(rows),
            "median_time_s": median if times else None,
            "failures": ",".join(f"{k}:{v}" for k, v in sorted(failures.items())),
        }
        return Evaluation(rate - w * min(1.0, median / deadline), [], attrs)

    def evaluate(self, values: Mapping[str, Any], report: Reporter | None = None) -> Evaluation:
        bm = self.benchmark()
        n = len(bm)
        chunk = self.chunk if self.chunk else max(2, math.ceil(n / 4))
        chunks = [list(range(i, min(i + chunk, n))) for i in range(0, n, chunk)]
        rows: list[dict[str, Any]] = []
        with tempfile.TemporaryDirectory(prefix="ibuvs_tune_") as d:
            path = Path(d) / "controller.toml"
            path.write_text(self.controller_text(values))
            for k, idx in enumerate(chunks, 1):
                rows += bm.run(str(path), self.threads, idx)
                ev = self.figures(rows, n)
                ev.step = k
                if k == len(chunks):
                    return ev
                if report is not None and report(k, ev.pruning_value, ev):
                    ev.pruned = True
                    return ev
        raise AssertionError("unreachable")


def _testbed(profiles: Sequence[str] = ("debug", "release")) -> list[str]:
    """The testbed binary: $IBUVS_TESTBED, else the first of target/PROFILE/testbed that exists
    for ``profiles`` in order, else ``cargo run`` in the first profile."""
    if os.environ.get("IBUVS_TESTBED"):
        return [os.environ["IBUVS_TESTBED"]]
    root = Path(repo_root())
    for profile in profiles:
        built = root / "target" / profile / "testbed"
        if built.exists():
            return [str(built)]
    release = ["--release"] if profiles[0] == "release" else []
    return ["cargo", "run", "--quiet", *release, "--bin", "testbed", "--"]


#: The scheme sections of a Table 5 study file (one per column).
_TABLE5_SCHEMES = ("ibuvs_a", "ibuvs_aag", "ibuvs_f")


@dataclass
class Table5Objective(Objective):
    """Minimise the largest ``|t / t_paper − 1|`` of a Table 5 study (module doc): each trial
    writes the study with its values and runs ``testbed table5`` on it.

    Args:
        study: a study name (``scenarios/NAME.toml``) or path.
        params: ``scheme.KEY`` (every scheme section: ibuvs_a, ibuvs_aag, ibuvs_f) or
            ``SECTION.KEY`` (one section, or any table of the file).
        duration: each run's duration (``testbed table5 --duration``).
        jobs: ``testbed table5 --jobs``.
    """

    study: str
    params: list[Param]
    duration: float | None = None
    jobs: int | None = None

    direction = "minimize"
    unit = "fraction"

    def default_name(self) -> str:
        return Path(self.study).stem

    def _study_path(self) -> Path:
        p = Path(self.study)
        if p.suffix == ".toml" or p.is_file():
            return p.resolve()
        return Path(repo_root()) / "scenarios" / f"{self.study}.toml"

    def study_text(self, values: Mapping[str, Any]) -> str:
        """The study file with ``values`` set."""
        src = self._study_path()
        data = tomllib.loads(src.read_text())
        base = data.get("base")
        if isinstance(base, str) and not (Path(repo_root()) / "scenarios" / f"{base}.toml").is_file() \
                and not Path(base).is_absolute():
            data["base"] = str((src.parent / base).resolve())  # the temporary file is elsewhere
        for key, v in values.items():
            parts = key.split(".")
            if len(parts) < 2:
                raise ParamError(f"--param {key}: a study key is scheme.KEY or SECTION.KEY")
            if parts[0] == "scheme":
                paths = [(s, *parts[1:]) for s in _TABLE5_SCHEMES if s in data]
            elif isinstance(data.get(parts[0]), dict):
                paths = [tuple(parts)]
            else:
                raise ParamError(f"--param {key}: {src.name} has no table [{parts[0]}] (scheme. means {', '.join(_TABLE5_SCHEMES)})")
            for path in paths:
                _set_path(data, path, v, key)
        return f"# {src.name} with {json.dumps(dict(values))} (ibuvs.tune)\n" + toml_dumps(data)

    def check(self) -> None:
        if not self._study_path().is_file():
            raise ParamError(f"study {self.study}: no file {self._study_path()}")
        self.study_text({p.key: p.midpoint() for p in self.params})

    def read_csv(self, path: Path) -> list[dict[str, str]]:
        """The rows of ``testbed table5 --csv``."""
        with open(path, newline="") as f:
            return list(csv.DictReader(f))

    def evaluate(self, values: Mapping[str, Any], report: Reporter | None = None) -> Evaluation:
        with tempfile.TemporaryDirectory(prefix="ibuvs_tune_") as d:
            study = Path(d) / "study.toml"
            out = Path(d) / "table5.csv"
            study.write_text(self.study_text(values))
            cmd = [*_testbed(), "table5", "--study", str(study), "--csv", str(out)]
            if self.duration is not None:
                cmd += ["--duration", str(self.duration)]
            if self.jobs is not None:
                cmd += ["--jobs", str(self.jobs)]
            proc = subprocess.run(cmd, cwd=repo_root(), capture_output=True, text=True)
            if proc.returncode != 0 or not out.exists():
                raise RuntimeError(f"testbed table5 failed ({proc.returncode}): {proc.stderr.strip()[-2000:]}")
            rows = self.read_csv(out)
        return self.figures(rows)

    def _run_duration(self) -> float:
        if self.duration is not None:
            return float(self.duration)
        return float(tomllib.loads(self._study_path().read_text()).get("duration", 0.0))

    def figures(self, rows: list[dict[str, str]]) -> Evaluation:
        """The value of ``testbed table5``'s CSV rows (columns ``group``, ``scheme``, ``paper_s``,
        ``convergent_time_s``, ``stopped_early``, ``error``)."""
        dur = self._run_duration()
        worst, cell, devs, unconverged = -1.0, "", [], 0
        for r in rows:
            paper = float(r["paper_s"])
            t_text = (r.get("convergent_time_s") or "").strip()
            if t_text and not (r.get("error") or "").strip():
                dev = abs(float(t_text) / paper - 1.0)
            else:
                dev = max(1.0, abs(dur / paper - 1.0))
                unconverged += 1
            devs.append(dev)
            if dev > worst:
                worst, cell = dev, f"{r.get('scheme', '?')} group {r.get('group', '?')}"
        attrs = {"worst_cell": cell, "mean_deviation": statistics.fmean(devs) if devs else None,
                 "cells": len(rows), "unconverged": unconverged}
        return Evaluation(worst if devs else math.inf, [], attrs)


# --------------------------------------------------------------------------------------------
# The search
# --------------------------------------------------------------------------------------------


@dataclass
class TuneResult:
    """A finished search: the study, its best trial (the best feasible one when there is one),
    the files written and the wall-clock time of this call."""

    study: optuna.Study
    best_number: int | None
    best_value: float | None
    best_params: dict[str, Any]
    best_feasible: bool
    trials_run: int
    wall_s: float
    storage: str
    csv: Path
    plots: list[Path]
    best_controller: Path | None = None


@dataclass
class _Settings:
    """What every backend needs to rebuild the search (picklable)."""

    objective: Objective
    study_name: str
    storage: str
    sampler: SamplerName
    seed: int | None
    pruner: PrunerName
    constraints: Literal["sampler", "penalty"]
    startup_trials: int | None
    prune_after: int
    warmup_steps: int


def _constraints_func(frozen: optuna.trial.FrozenTrial) -> Sequence[float]:
    """The constraints a trial recorded (``user_attrs["constraints"]``): Optuna 4's
    ``constraints_func``; Optuna 5 reads those set by ``Trial.set_constraint``."""
    c = frozen.user_attrs.get("constraints")
    return c if c else [0.0]


def _has_set_constraint() -> bool:
    import optuna

    return hasattr(optuna.Trial, "set_constraint")


def _make_sampler(s: _Settings, seed: int | None) -> optuna.samplers.BaseSampler:
    import optuna

    cf = None
    if s.constraints == "sampler" and s.objective.constraint_names and not _has_set_constraint():
        cf = _constraints_func
    if s.sampler == "tpe":
        kw: dict[str, Any] = {} if s.startup_trials is None else {"n_startup_trials": s.startup_trials}
        return optuna.samplers.TPESampler(seed=seed, constraints_func=cf, **kw)
    if s.sampler == "cmaes":
        kw = {} if s.startup_trials is None else {"n_startup_trials": s.startup_trials}
        return optuna.samplers.CmaEsSampler(seed=seed, warn_independent_sampling=False, **kw)
    if s.sampler == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    raise ValueError(f"sampler {s.sampler!r}: expected tpe, cmaes or random")


def _make_pruner(s: _Settings) -> optuna.pruners.BasePruner:
    import optuna

    if s.pruner == "median":
        return optuna.pruners.MedianPruner(n_startup_trials=s.prune_after, n_warmup_steps=s.warmup_steps)
    if s.pruner == "halving":
        return optuna.pruners.SuccessiveHalvingPruner(min_resource=max(1, s.warmup_steps))
    if s.pruner == "none":
        return optuna.pruners.NopPruner()
    raise ValueError(f"pruner {s.pruner!r}: expected median, halving or none")


def _storage(url: str) -> optuna.storages.BaseStorage:
    import optuna

    if url.startswith("sqlite:///"):
        Path(url[len("sqlite:///"):]).parent.mkdir(parents=True, exist_ok=True)
        # Several worker processes write the same file: wait for its lock instead of failing.
        return optuna.storages.RDBStorage(url, engine_kwargs={"connect_args": {"timeout": 120}})
    return optuna.storages.RDBStorage(url)


def _open_study(s: _Settings, seed: int | None) -> optuna.Study:
    import optuna

    return optuna.create_study(
        study_name=s.study_name,
        storage=_storage(s.storage),
        sampler=_make_sampler(s, seed),
        pruner=_make_pruner(s),
        direction=s.objective.direction,
        load_if_exists=True,
    )


def _told_value(s: _Settings, ev: Evaluation, scale: float) -> float:
    """The value told to Optuna: the objective's, plus the penalty in the penalty mode."""
    if s.constraints != "penalty" or not ev.constraints:
        return ev.value
    pen = scale * sum(math.log1p(max(0.0, c)) for c in ev.constraints)
    return ev.value + pen if s.objective.direction == "minimize" else ev.value - pen


def _record(trial: Any, s: _Settings, ev: Evaluation) -> None:
    """The trial's figures as user attributes (what the CSV and ``constraints_func`` read)."""
    trial.set_user_attr("constraints", list(ev.constraints))
    trial.set_user_attr("feasible", ev.feasible)
    trial.set_user_attr("objective", ev.value)
    trial.set_user_attr("steps", ev.step)
    trial.set_user_attr("attrs", ev.attrs)
    if s.constraints == "sampler" and ev.constraints and _has_set_constraint():
        for n, c in zip(s.objective.constraint_names, ev.constraints, strict=True):
            trial.set_constraint(n, float(c))


def _optuna_objective(s: _Settings) -> Callable[[optuna.Trial], float]:
    import optuna

    scale = s.objective.penalty_scale() if s.constraints == "penalty" else 1.0

    def objective(trial: optuna.Trial) -> float:
        values = {p.key: p.suggest(trial) for p in s.objective.params}

        def report(step: int, value: float, partial: Evaluation) -> bool:
            trial.report(value, step)
            return trial.should_prune()

        ev = s.objective.evaluate(values, report)
        _record(trial, s, ev)
        if ev.pruned:
            raise optuna.TrialPruned(f"pruned at step {ev.step} (intermediate value {ev.pruning_value:.4g})")
        return _told_value(s, ev, scale)

    return objective


def _worker(s: _Settings, n_trials: int, seed: int | None, timeout: float | None) -> None:
    """One local worker process: ``n_trials`` trials on the shared storage."""
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = _open_study(s, seed)
    study.optimize(_optuna_objective(s), n_trials=n_trials, timeout=timeout)


def _run_local(s: _Settings, study: optuna.Study, n_trials: int, workers: int, timeout: float | None,
               seed: int | None) -> None:
    if workers <= 1:
        study.optimize(_optuna_objective(s), n_trials=n_trials, timeout=timeout)
        return
    import multiprocessing

    ctx = multiprocessing.get_context("spawn")
    share = [n_trials // workers + (1 if i < n_trials % workers else 0) for i in range(workers)]
    procs = [
        ctx.Process(target=_worker, args=(s, k, None if seed is None else seed + 1 + i, timeout), daemon=False)
        for i, k in enumerate(share)
        if k > 0
    ]
    for p in procs:
        p.start()
    for p in procs:
        p.join()
    bad = [p.exitcode for p in procs if p.exitcode != 0]
    if bad:
        raise RuntimeError(f"{len(bad)} tune worker process(es) failed (exit codes {bad})")


def _ray_trainable(config: dict[str, Any], settings: _Settings) -> None:
    """A Ray Tune trial: the objective with Ray's reports (each step; the last one ``final``)."""
    from ray import tune as rtune

    scale = settings.objective.penalty_scale() if settings.constraints == "penalty" else 1.0

    def metrics(ev: Evaluation, value: float, final: bool) -> dict[str, Any]:
        return {
            "objective": value,
            "final": final,
            "ibuvs_eval": json.dumps({"value": ev.value, "constraints": ev.constraints, "attrs": ev.attrs,
                                     "step": ev.step}),
        }

    def report(step: int, value: float, partial: Evaluation) -> bool:
        rtune.report(metrics(partial, value, False))
        return False  # the scheduler stops the trial

    values = {p.key: config[p.key] for p in settings.objective.params}
    ev = settings.objective.evaluate(values, report)
    rtune.report(metrics(ev, _told_value(settings, ev, scale), True))


def _run_ray(s: _Settings, study: optuna.Study, n_trials: int, workers: int, out_dir: Path,
             timeout: float | None) -> None:
    import optuna
    import ray
    from ray import tune as rtune
    from ray.tune.schedulers import FIFOScheduler, TrialScheduler
    from ray.tune.search.optuna import OptunaSearch

    class Search(OptunaSearch):
        """OptunaSearch whose trials get the local backend's user attributes and states."""

        def on_trial_result(self, trial_id: str, result: dict) -> None:
            pass  # reported by the scheduler below, which also asks the pruner

        def on_trial_complete(self, trial_id: str, result: dict | None = None, error: bool = False) -> None:
            ot = self._ot_trials.get(trial_id)
            if ot is not None and result and "ibuvs_eval" in result and trial_id not in self._completed_trials:
                e = json.loads(result["ibuvs_eval"])
                ev = Evaluation(e["value"], e["constraints"], e["attrs"], step=e["step"])
                _record(ot, s, ev)
                if not result.get("final"):  # stopped by the scheduler: pruned
                    self._ot_study.tell(ot, None, state=optuna.trial.TrialState.PRUNED)
                    self._completed_trials.add(trial_id)
                    return
            super().on_trial_complete(trial_id, result, error)

    class Pruning(FIFOScheduler):
        """Reports each result to the Optuna trial and stops it when Optuna's pruner says so."""

        def __init__(self, search: Search) -> None:
            super().__init__()
            self.search = search

        def on_trial_result(self, tune_controller: Any, trial: Any, result: dict) -> str:
            ot = self.search._ot_trials.get(trial.trial_id)
            if ot is None or "objective" not in result or result.get("final"):
                return TrialScheduler.CONTINUE  # the last value is told, not reported (as locally)
            ot.report(float(result["objective"]), int(result["training_iteration"]))
            return TrialScheduler.STOP if ot.should_prune() else TrialScheduler.CONTINUE

    search = Search(
        space={p.key: p.distribution() for p in s.objective.params},
        metric="objective",
        mode="min" if s.objective.direction == "minimize" else "max",
        sampler=study.sampler,
        study_name=s.study_name,
        storage=study._storage,
    )
    search._ot_study.pruner = study.pruner  # OptunaSearch makes its study with a NopPruner
    if not ray.is_initialized():
        env = {"IBUVS_ROOT": os.environ.get("IBUVS_ROOT", repo_root())}
        if os.environ.get("RAY_ADDRESS"):
            # A running cluster (`ray start --head`, then RAY_ADDRESS=auto): its own CPUs.
            ray.init(address=os.environ["RAY_ADDRESS"], runtime_env={"env_vars": env}, log_to_driver=False)
        else:
            ray.init(num_cpus=max(1, workers), runtime_env={"env_vars": env}, log_to_driver=False,
                     include_dashboard=False)
    tuner = rtune.Tuner(
        rtune.with_resources(rtune.with_parameters(_ray_trainable, settings=s), {"cpu": 1}),
        tune_config=rtune.TuneConfig(search_alg=search, scheduler=Pruning(search), num_samples=n_trials,
                                     max_concurrent_trials=max(1, workers), time_budget_s=timeout),
        run_config=rtune.RunConfig(name=f"tune_{s.study_name}", storage_path=str((out_dir / "ray_results").resolve()),
                                   verbose=0),
    )
    tuner.fit()


def _trial_rows(study: optuna.Study, obj: Objective) -> tuple[list[str], list[dict[str, Any]]]:
    keys = [p.key for p in obj.params]
    for t in study.trials:
        for k in t.params:
            if k not in keys:
                keys.append(k)
    attr_keys: list[str] = []
    for t in study.trials:
        for k in (t.user_attrs.get("attrs") or {}):
            if k not in attr_keys:
                attr_keys.append(k)
    cols = ["number", "state", "value", "objective", "feasible", "duration_s", "steps"]
    cols += [f"params.{k}" for k in keys]
    cols += [f"constraint.{n}" for n in obj.constraint_names]
    cols += [f"attr.{k}" for k in attr_keys]
    cols += ["datetime_start"]
    rows = []
    for t in study.trials:
        c = t.user_attrs.get("constraints") or []
        attrs = t.user_attrs.get("attrs") or {}
        row: dict[str, Any] = {
            "number": t.number,
            "state": t.state.name,
            "value": t.value if t.values else "",
            "objective": t.user_attrs.get("objective", ""),
            "feasible": t.user_attrs.get("feasible", ""),
            "duration_s": t.duration.total_seconds() if t.duration else "",
            "steps": t.user_attrs.get("steps", ""),
            "datetime_start": t.datetime_start.isoformat() if t.datetime_start else "",
        }
        for k in keys:
            row[f"params.{k}"] = t.params.get(k, "")
        for i, n in enumerate(obj.constraint_names):
            row[f"constraint.{n}"] = c[i] if i < len(c) else ""
        for k in attr_keys:
            v = attrs.get(k)
            row[f"attr.{k}"] = "" if v is None else v
        rows.append(row)
    return cols, rows


def write_csv(study: optuna.Study, obj: Objective, path: str | os.PathLike[str]) -> Path:
    """Every trial of ``study`` as a CSV row (columns: the module doc)."""
    cols, rows = _trial_rows(study, obj)
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    with open(p, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        w.writerows(rows)
    return p


def write_plots(study: optuna.Study, prefix: str | os.PathLike[str]) -> list[Path]:
    """``PREFIX_history.png`` (optimization history) and ``PREFIX_importance.png`` (parameter
    importance: needs two finished trials; skipped, with a warning, otherwise)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import optuna
    from optuna.visualization import matplotlib as ovm

    out: list[Path] = []
    complete = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE]
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", optuna.exceptions.ExperimentalWarning)
        for name, plot, need in (("history", ovm.plot_optimization_history, 1),
                                 ("importance", ovm.plot_param_importances, 2)):
            if len(complete) < need:
                warnings.warn(f"ibuvs.tune: {name} plot skipped ({len(complete)} complete trials)", stacklevel=2)
                continue
            try:
                ax = plot(study)
            except (ValueError, RuntimeError) as e:  # e.g. importance of a parameter that never varied
                warnings.warn(f"ibuvs.tune: {name} plot skipped: {e}", stacklevel=2)
                continue
            fig = (ax[0] if hasattr(ax, "__len__") else ax).figure
            fig.set_size_inches(8, 5)
            fig.tight_layout()
            path = Path(f"{prefix}_{name}.png")
            fig.savefig(path, dpi=100)
            plt.close(fig)
            out.append(path)
    return out


def _best(study: optuna.Study, direction: str) -> optuna.trial.FrozenTrial | None:
    import optuna

    done = [t for t in study.trials if t.state == optuna.trial.TrialState.COMPLETE and t.value is not None]
    if not done:
        return None
    feasible = [t for t in done if t.user_attrs.get("feasible", True)]
    pool = feasible or done
    key = (lambda t: t.value) if direction == "minimize" else (lambda t: -t.value)
    return min(pool, key=key)


def tune(
    objective: Objective,
    *,
    trials: int = 20,
    name: str | None = None,
    sampler: SamplerName = "tpe",
    seed: int | None = 0,
    storage: str | None = None,
    out_dir: str | os.PathLike[str] | None = None,
    pruner: PrunerName = "median",
    constraints: ConstraintMode = "auto",
    startup_trials: int | None = None,
    prune_after: int = 3,
    warmup_steps: int = 2,
    workers: int = 1,
    ray: bool = False,
    timeout: float | None = None,
    enqueue: Sequence[Mapping[str, Any]] = (),
    plots: bool = True,
    verbose: bool = True,
) -> TuneResult:
    """Runs ``trials`` more trials of a search on ``objective`` (module doc).

    Args:
        objective: a :class:`ScenarioObjective`, :class:`BenchmarkObjective` or
            :class:`Table5Objective`.
        trials: trials to run in this call (a resumed study keeps its earlier ones).
        name: the study's name (default the objective's: scenario, ``SUITE_CONTROLLER``, study).
        sampler: ``"tpe"`` (default), ``"cmaes"`` or ``"random"``.
        seed: the sampler's seed (``None``: unseeded).
        storage: an Optuna storage URL (default ``sqlite:///OUT/tune_NAME.db``).
        out_dir: where the storage, CSV and plots go (default ``out/`` under the repository root).
        pruner: ``"median"`` (``MedianPruner``), ``"halving"`` (``SuccessiveHalvingPruner``) or
            ``"none"``.
        constraints: ``"sampler"``, ``"penalty"`` or ``"auto"`` (sampler for TPE, penalty for
            CMA-ES and random).
        startup_trials: the sampler's random start-up trials (default Optuna's: 10 for TPE).
        prune_after: ``MedianPruner(n_startup_trials=...)``: trials finished before any pruning.
        warmup_steps: the first step at which a trial may be pruned (steps count from 1; Optuna's
            ``n_warmup_steps``).
        workers: local processes (or Ray's concurrent trials with ``ray``).
        ray: Ray Tune trials instead of local ones.
        timeout: a wall-clock limit of the search (s).
        enqueue: parameter sets to try first (``study.enqueue_trial``).
        plots: write the PNGs.
        verbose: print progress and the best trial.
    """
    import optuna

    objective.check()
    if constraints == "auto":
        constraints = "sampler" if sampler == "tpe" else "penalty"
    if constraints not in ("sampler", "penalty"):
        raise ValueError(f"constraints {constraints!r}: expected auto, sampler or penalty")
    name = name or objective.default_name()
    out = Path(out_dir) if out_dir is not None else Path(repo_root()) / "out"
    out.mkdir(parents=True, exist_ok=True)
    url = storage or f"sqlite:///{(out / f'tune_{name}.db').resolve()}"
    s = _Settings(objective, name, url, sampler, seed, pruner, constraints, startup_trials, prune_after, warmup_steps)
    if not verbose:
        optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = _open_study(s, seed)
    before = len(study.trials)
    # A resumed study gets a sampler seeded seed + its trial count: reproducible, and not the
    # first call's random start-up trials again.
    call_seed = None if seed is None else seed + before
    if before:
        study.sampler = _make_sampler(s, call_seed)
    for params in enqueue:
        study.enqueue_trial(dict(params), skip_if_exists=False)
    t0 = time.perf_counter()
    if ray:
        _run_ray(s, study, trials, workers, out, timeout)
    else:
        _run_local(s, study, trials, workers, timeout, call_seed)
    wall = time.perf_counter() - t0
    study = optuna.load_study(study_name=name, storage=_storage(url))
    csv_path = write_csv(study, objective, out / f"tune_{name}_trials.csv")
    pngs = write_plots(study, out / f"tune_{name}") if plots else []
    best = _best(study, objective.direction)
    best_ctl = None
    if best is not None and isinstance(objective, BenchmarkObjective):
        best_ctl = out / f"tune_{name}_best.toml"
        vals = {p.key: best.params[p.key] for p in objective.params if p.key in best.params}
        best_ctl.write_text(objective.controller_text(vals, note=f"best trial {best.number} of study {name}: {best.value}"))
    res = TuneResult(
        study=study,
        best_number=best.number if best else None,
        best_value=best.value if best else None,
        best_params=dict(best.params) if best else {},
        best_feasible=bool(best.user_attrs.get("feasible", True)) if best else False,
        trials_run=len(study.trials) - before,
        wall_s=wall,
        storage=url,
        csv=csv_path,
        plots=pngs,
        best_controller=best_ctl,
    )
    if verbose:
        states = {st.name: sum(1 for t in study.trials if t.state == st) for st in optuna.trial.TrialState}
        print(f"tune {name}: {res.trials_run} trials in {wall:.1f} s ({'ray' if ray else 'local'}, "
              f"{workers} worker{'s' if workers != 1 else ''}); study: {len(study.trials)} trials "
              f"{ {k: v for k, v in states.items() if v} }", file=sys.stderr)
        if best is not None:
            print(f"best: trial {best.number}, value {best.value:.6g} {objective.unit}"
                  f"{'' if res.best_feasible else ' (no feasible trial)'}, params {best.params}", file=sys.stderr)
        print(f"storage: {url}\nCSV: {csv_path}" + "".join(f"\nplot: {p}" for p in pngs)
              + (f"\nbest controller: {best_ctl}" if best_ctl else ""), file=sys.stderr)
    return res


# --------------------------------------------------------------------------------------------
# Command line
# --------------------------------------------------------------------------------------------


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(prog="python -m ibuvs.tune", description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter,
                                 epilog="The objectives, values, constraints and files: pydoc ibuvs.tune")
    what = ap.add_argument_group("objective (one of)")
    what.add_argument("-s", "--scenario", help="scenario objective: a scenario name or path")
    what.add_argument("--suite", help="benchmark objective: a suite name (with --controller)")
    what.add_argument("--study", help="table5 objective: a Table 5 study name or path")
    ap.add_argument("--param", action="append", default=[], metavar="KEY=LOW:HIGH[:log][:int]",
                    help="a searched parameter (repeat)")
    sc = ap.add_argument_group("scenario objective")
    sc.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a fixed override of every run (value as JSON, else text)")
    sc.add_argument("--duration", type=float, metavar="S", help="run duration (s); table5: each run's")
    sc.add_argument("--max-speed-ratio", type=float, default=1.0, metavar="R",
                    help="constraint: peak |q̇_j| ≤ R × joint j's limit (default 1)")
    sc.add_argument("--max-final-error-px", type=float, default=10.0, metavar="PX",
                    help="constraint: final average error (default 10 px)")
    sc.add_argument("--penalty-s", type=float, metavar="S", help="penalty of an unconverged run (default the duration)")
    sc.add_argument("--slices", type=int, default=10, metavar="N", help="reports per run (pruning steps; default 10)")
    bm = ap.add_argument_group("benchmark objective")
    bm.add_argument("--controller", help="the controller file searched around (name or path)")
    bm.add_argument("--tasks", type=int, metavar="N", help="the suite's first N tasks (default all)")
    bm.add_argument("--chunk", type=int, metavar="N", help="tasks per step (default a quarter, at least 2)")
    bm.add_argument("--threads", type=int, metavar="N", help="Rust threads per chunk (default all cores)")
    t5 = ap.add_argument_group("table5 objective")
    t5.add_argument("--jobs", type=int, metavar="N", help="testbed table5 --jobs")
    se = ap.add_argument_group("search")
    se.add_argument("--trials", type=int, default=20, metavar="N", help="trials to run in this call (default 20)")
    se.add_argument("--name", help="study name (default from the objective)")
    se.add_argument("--sampler", choices=("tpe", "cmaes", "random"), default="tpe")
    se.add_argument("--seed", type=int, default=0, help="sampler seed (default 0)")
    se.add_argument("--storage", metavar="URL", help="Optuna storage (default sqlite:///out/tune_NAME.db)")
    se.add_argument("--out-dir", metavar="DIR", help="storage, CSV and plots (default out/)")
    se.add_argument("--pruner", choices=("median", "halving", "none"), default="median")
    se.add_argument("--constraints", choices=("auto", "sampler", "penalty"), default="auto")
    se.add_argument("--startup-trials", type=int, metavar="N", help="the sampler's random start-up trials")
    se.add_argument("--prune-after", type=int, default=3, metavar="N", help="finished trials before pruning (default 3)")
    se.add_argument("--warmup-steps", type=int, default=2, metavar="N",
                    help="the first step a trial may be pruned at (steps count from 1; default 2)")
    se.add_argument("--workers", type=int, default=1, metavar="N", help="local processes (Ray: concurrent trials)")
    se.add_argument("--ray", action="store_true", help="Ray Tune trials (needs ray[tune])")
    se.add_argument("--timeout", type=float, metavar="S", help="wall-clock limit of the search (s)")
    se.add_argument("--enqueue", action="append", default=[], metavar="JSON",
                    help='a parameter set to try first, e.g. \'{"controller.scheme.k_y": 14}\' (repeat)')
    se.add_argument("--no-plots", action="store_true")
    se.add_argument("-q", "--quiet", action="store_true")
    return ap


def objective_from_args(a: argparse.Namespace) -> Objective:
    """The objective the command line names (raises :class:`ParamError`)."""
    chosen = [x for x in (a.scenario, a.suite, a.study) if x]
    if len(chosen) != 1:
        raise ParamError("name one objective: --scenario, --suite (with --controller) or --study")
    params = parse_params(a.param)
    if a.scenario:
        return ScenarioObjective(a.scenario, params, duration=a.duration, overrides=_parse_sets(a.set),
                                 max_speed_ratio=a.max_speed_ratio, max_final_error_px=a.max_final_error_px,
                                 penalty_s=a.penalty_s, slices=a.slices)
    if a.suite:
        if not a.controller:
            raise ParamError("--suite needs --controller FILE")
        return BenchmarkObjective(a.suite, a.controller, params, tasks=a.tasks, chunk=a.chunk, threads=a.threads)
    return Table5Objective(a.study, params, duration=a.duration, jobs=a.jobs)


def main(argv: Sequence[str] | None = None) -> int:
    """``python -m ibuvs.tune``: the flags mirror :func:`tune` and the objectives' arguments."""
    ap = _parser()
    a = ap.parse_args(argv)
    try:
        obj = objective_from_args(a)
        enqueue = []
        for text in a.enqueue:
            try:
                point = json.loads(text)
            except ValueError as e:
                raise ParamError(f"--enqueue {text!r}: not JSON: {e}") from None
            if not isinstance(point, dict) or not set(point) <= {p.key for p in obj.params}:
                raise ParamError(f"--enqueue {text!r}: an object of --param keys ({', '.join(p.key for p in obj.params)})")
            enqueue.append(point)
        tune(obj, trials=a.trials, name=a.name, sampler=a.sampler, seed=a.seed, storage=a.storage,
             out_dir=a.out_dir, pruner=a.pruner, constraints=a.constraints, startup_trials=a.startup_trials,
             prune_after=a.prune_after, warmup_steps=a.warmup_steps, workers=a.workers, ray=a.ray,
             timeout=a.timeout, enqueue=enqueue, plots=not a.no_plots, verbose=not a.quiet)
    except ParamError as e:
        ap.error(str(e))
    except ModuleNotFoundError as e:
        ap.exit(2, f"{ap.prog}: error: {e}: install the tune extra (pip install './crates/python[tune]'"
                   f"{', and ray[tune] for --ray' if a.ray else ''})\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
