"""The searches of Table 5: ``python -m ibuvs.table5_search``.

Three searches per protocol (``hold``: scenarios/table5.toml, the paper's 30 Hz loop with the
torque held; ``split``: table5_split.toml; ``1khz``: table5_1khz.toml), each with Optuna's TPE
sampler (seeded), the same stopping rule and the same trial cap:

- **shared** (a): one set of gains, units, safeguards and readings for all three schemes, only
  λ (the paper's per group; (66) for AAG) and F's α1 differing between them, as the paper's
  Table 5 implies. Objective: the largest ``|t / t_paper − 1|`` over the fit groups' 12 cells,
  under the constraints every search holds its runs to (no early stop, the peak joint speed
  within the URDF limit on every joint; :func:`fit_value`).
- **per_scheme** (b): each scheme its own gains (three Optuna studies asked and told in lockstep,
  one study file per trial holding the three candidates, so a trial costs what a shared one
  does). Each study's objective is the largest deviation over its own scheme's 4 fit cells; the
  search's objective is the largest of the three bests.
- **race** (c): each scheme tuned for its own fastest convergence from Table 5's start, λ free,
  under the same constraints for all: no early stop (watchdog, failure), peak joint speed at most
  the URDF limit on every joint, final error at most the threshold at the end of the run. Three
  lockstep studies again; a trial runs one group. The tuned gains are then compared on Table
  5's start and on eth_cam2 (the same start tracking a circle) under the same protocol.

Every search fits groups 1, 3, 5, 7 (:data:`FIT_GROUPS`); :func:`held_out` runs the best
parameters on all seven and reports groups 2, 4, 6. The objectives hold the constraints as a soft
penalty, so a study's best can break one by a little; the held-out runs and race comparisons run
each study's best feasible trial (:func:`best_feasible`), and the summary keeps both. A search stops once it has run at least
``min_trials`` trials and its best objective has not improved over the last third of them, or at
``max_trials`` (the summary says which).

The runs go through ``testbed table5 --stop-at-convergence --cap CAP`` as a local process
(``IBUVS_TESTBED`` names the binary; ``cargo build --release --bin testbed`` for speed): a run
stops at its convergent time, or at ``CAP`` × the paper's time of its cell, where it is at least
``CAP − 1`` off the paper whatever it would do later; such a cell counts ``CAP − 1`` plus the
fraction of the way (in log error) it still had to go, so that the sampler can tell two trials
apart. Calibration-free: the searched image unit is a number the search chooses (never the true
camera's), as K_y is.

Outputs (``--out``, default ``docs/table5``): ``PROTOCOL_SEARCH_trials.csv`` (every trial: its
number, value, params and figures; per_scheme and race: one row per scheme's trial),
``PROTOCOL_SEARCH_progress.png`` (best value against trials), ``PROTOCOL_SEARCH_importance.png``
(each study's parameter importances, PED-ANOVA), ``PROTOCOL_SEARCH.json`` (best params, best value,
trials, stop reason, wall time (``search_wall_s``: over every session of a resumed search),
importances; held-out and race comparisons). With ``--storage
DIR`` every trial is also kept in ``DIR/PROTOCOL_SEARCH.db`` (Optuna SQLite), and a search that
finds its file resumes from it; ``--from-csv`` first rebuilds a missing file from ``OUT``'s trial
CSV (:func:`rebuild_storage`), so the shipped searches continue on any machine.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
import tempfile
import time
import tomllib
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ibuvs._csv_storage import read_trials, rebuild, row_params
from ibuvs._ibuvs import repo_root
from ibuvs._table5_space import apply as space_apply
from ibuvs._table5_space import suggest_gains, suggest_lambdas
from ibuvs.tune import _testbed as tune_testbed
from ibuvs.tune import toml_dumps

#: Protocol: (Table 5 study, eth_cam2 under the same loop).
PROTOCOLS: dict[str, tuple[str, str]] = {
    "hold": ("table5", "race/eth_cam2_hold"),
    "split": ("table5_split", "race/eth_cam2_split"),
    "1khz": ("table5_1khz", "eth_cam2"),
}
SCHEMES = ("ibuvs_a", "ibuvs_aag", "ibuvs_f")
NAMES = {"ibuvs_a": "IBUVS-A", "ibuvs_aag": "IBUVS-AAG", "ibuvs_f": "IBUVS-F"}
#: The groups every search fits (1-based) and those it holds out.
FIT_GROUPS = (1, 3, 5, 7)
HELD_OUT = (2, 4, 6)
#: The race's run: Table 5's start for this long (s).
RACE_DURATION = 20.0
#: Runs at once per ``testbed table5`` call (``--jobs``; one worker on a shared machine).
JOBS = 2


def _testbed() -> list[str]:
    """:func:`ibuvs.tune._testbed`, a release build first (the searches run thousands of runs)."""
    return tune_testbed(("release", "debug"))


# The search space (suggest_gains, suggest_lambdas) is in ibuvs._table5_space.


def _apply(template: dict[str, Any], gains: Mapping[str, Any], scheme: str) -> None:
    """Writes ``gains`` into one scheme section of a study (:func:`ibuvs._table5_space.apply`)."""
    space_apply(template, gains, scheme)


def study_text(study: str, gains: Mapping[str, Mapping[str, Any]], groups: tuple[int, ...],
               criterion: str = "average", base: str | None = None,
               lambdas: Mapping[str, Mapping[str, float]] | None = None) -> str:
    """The study file ``study`` with each scheme's ``gains`` (keys: SCHEMES), only ``groups``
    (1-based), the convergence ``criterion``, optionally another ``base`` scenario and, for the
    race, each scheme's λ (one group)."""
    root = Path(repo_root())
    data = tomllib.loads((root / "scenarios" / f"{study}.toml").read_text())
    data["base"] = str(root / "scenarios" / f"{base or data['base']}.toml")
    data["criterion"] = criterion
    for s in SCHEMES:
        _apply(data[s], gains.get(s, {}), s)
    data["groups"] = [g for i, g in enumerate(data["groups"], 1) if i in groups]
    if lambdas is not None:
        g = data["groups"][0]
        g["a_lambda"] = lambdas["ibuvs_a"]["lambda"]
        g["f_lambda"] = lambdas["ibuvs_f"]["lambda"]
        aag = lambdas["ibuvs_aag"]
        g["aag"] = [aag["lambda_inf"], aag["lambda_zero"], aag["slope_zero"]]
    return toml_dumps(data)


@dataclass
class Cell:
    """One run of a study: its group (1-based, as in the full study), scheme and figures."""

    group: int
    scheme: str
    paper_s: float
    t: float | None
    initial_px: float
    final_px: float
    stopped: bool
    damped: float
    speed: float
    settled: float | None = None
    simulated_s: float = math.nan
    period2_nm: float = 0.0

    def deviation(self, cap: float | None, threshold: float) -> float:
        """``|t / t_paper − 1|``; a run that did not converge by the cap: ``cap − 1`` plus the
        log-error fraction still to go (1 + that without a cap)."""
        if self.t is not None and not self.stopped:
            return abs(self.t / self.paper_s - 1.0)
        e0, e = max(self.initial_px, threshold * 1.0001), self.final_px
        left = 1.0 if not math.isfinite(e) else min(1.0, max(0.0, math.log(max(e, threshold) / threshold)
                                                          / math.log(e0 / threshold)))
        return (cap - 1.0 if cap else 1.0) + left


def run_study(text: str, cap: float | None, stop_at_convergence: bool = True,
              duration: float | None = None, groups: tuple[int, ...] = FIT_GROUPS) -> list[Cell]:
    """Runs a study text through ``testbed table5``; the cells with their full-study group."""
    with tempfile.TemporaryDirectory(prefix="ibuvs_t5s_") as d:
        path, out = Path(d) / "study.toml", Path(d) / "t5.csv"
        path.write_text(text)
        cmd = [*_testbed(), "table5", "--study", str(path), "--csv", str(out), "--jobs", str(JOBS)]
        if stop_at_convergence:
            cmd.append("--stop-at-convergence")
        if cap is not None:
            cmd += ["--cap", str(cap)]
        if duration is not None:
            cmd += ["--duration", str(duration)]
        proc = subprocess.run(cmd, cwd=repo_root(), capture_output=True, text=True)
        if proc.returncode != 0 or not out.exists():
            raise RuntimeError(f"testbed table5 failed ({proc.returncode}): {proc.stderr.strip()[-1500:]}")
        rows = list(csv.DictReader(out.open()))
    num = lambda r, k: float(r[k]) if r.get(k, "").strip() else math.nan  # noqa: E731
    by_name = {v: k for k, v in NAMES.items()}
    return [Cell(group=groups[int(r["group"]) - 1], scheme=by_name[r["scheme"]], paper_s=float(r["paper_s"]),
                 t=float(r["convergent_time_s"]) if r["convergent_time_s"].strip() else None,
                 initial_px=num(r, "initial_error_px"), final_px=num(r, "final_error_px"),
                 stopped=bool(r["stopped_early"].strip() or r["error"].strip()),
                 damped=num(r, "pinv_damped_fraction"), speed=num(r, "peak_speed_ratio"),
                 settled=float(r["settled_time_s"]) if r.get("settled_time_s", "").strip() else None,
                 simulated_s=num(r, "simulated_s"), period2_nm=period2_amplitude(r.get("period2", "")))
            for r in rows]


#: The period-2 amplitude above which a judged run fails (N·m): the discretization study's
#: ``cycle_amplitude_nm`` (scenarios/discretization/study.toml), 0.005 % of the wrist's 20 N·m.
PERIOD2_LIMIT_NM = 1e-3


def period2_amplitude(text: str) -> float:
    """The largest amplitude (N·m) of the period-2 torque cycles in a CSV ``period2`` field
    (``jJ@SAMPLED=LAST/LARGEST;...``; empty: none, 0)."""
    out = 0.0
    for item in filter(None, (x.strip() for x in text.split(";"))):
        out = max(out, float(item.rsplit("/", 1)[1]))
    return out


def study_duration(study: str) -> float:
    """The duration of a study's runs (s), from its file."""
    return float(tomllib.loads((Path(repo_root()) / "scenarios" / f"{study}.toml").read_text())["duration"])


def judge(c: Cell, threshold: float, duration: float) -> dict[str, Any]:
    """The constraints a reported run is judged by, over its whole run (issue's "judged to the
    end"): it ran its full ``duration`` (not stopped at convergence, no watchdog or other early
    stop); its peak joint speed at most the URDF limit on every joint over all of it; once
    converged its error stayed below ``threshold`` to the end (``settled_time_s`` equal to the
    convergent time); no period-2 torque cycle above :data:`PERIOD2_LIMIT_NM`. Each figure and
    ``feasible`` (all of them held)."""
    full = math.isfinite(c.simulated_s) and c.simulated_s >= duration - 1e-6 and not c.stopped
    stays = c.t is not None and c.settled is not None and abs(c.settled - c.t) <= 1e-9
    figs = {"simulated_s": c.simulated_s, "full_duration": full, "peak_speed_ratio": c.speed,
            "speed_ok": math.isfinite(c.speed) and c.speed <= 1.0, "settled_time_s": c.settled,
            "stays_below": stays, "watchdog_or_stop": c.stopped, "period2_max_nm": c.period2_nm,
            "period2_ok": c.period2_nm <= PERIOD2_LIMIT_NM}
    figs["feasible"] = bool(full and figs["speed_ok"] and stays and figs["period2_ok"])
    return figs


def run_judged(text: str, groups: tuple[int, ...], threshold: float, duration: float) -> list[tuple[Cell, dict[str, Any]]]:
    """A reported study run to its end: no cap, no stop at convergence, the full ``duration``
    (given explicitly, so a study's shorter default cannot cut it); each cell with
    :func:`judge`'s figures. A run that did not reach the duration is reported as such."""
    cells = run_study(text, None, stop_at_convergence=False, duration=duration, groups=groups)
    return [(c, judge(c, threshold, duration)) for c in cells]


# --------------------------------------------------------------------------------------------
# The searches
# --------------------------------------------------------------------------------------------


@dataclass
class SearchLog:
    """What a search ran: per study (shared: one, else one per scheme) its values in order."""

    values: dict[str, list[float]] = field(default_factory=dict)
    rows: list[dict[str, Any]] = field(default_factory=list)

    def best_curve(self, key: str) -> list[float]:
        out, best = [], math.inf
        for v in self.values[key]:
            best = min(best, v)
            out.append(best)
        return out

    def converged(self, min_trials: int) -> bool:
        """At least ``min_trials`` and no study's best improved over the last third."""
        for vals in self.values.values():
            n = len(vals)
            if n < min_trials or n < 3 or min(vals[n - n // 3:]) < min(vals[: n - n // 3]):
                return False
        return True

    def last_improvement(self) -> int:
        """The last trial (0-based) at which some study's best improved."""
        return max(max(i for i, (a, b) in enumerate(zip(c, [math.inf, *c])) if a < b)
                   for c in map(self.best_curve, self.values))


def shipped(study: str, scheme: str | None, race: bool) -> dict[str, Any]:
    """The study file's own values as a first trial (the search starts from the shipped
    configuration): its template's gains (scheme None: IBUVS-A's, shared by all three there),
    ``k_s_scale`` 1, the image unit and (66)'s error unit of ``"prior"`` (the base's prior focal
    length √(fx·fy)), every float raised to its box's floor where below it (Ψ_d⁻¹ 0), the paper's
    readings and the explicit law; for the race, group 1's λ. Only the entries the scheme draws
    (:func:`ibuvs._table5_space.suggest_gains`)."""
    from ibuvs._table5_space import SPACE, STUDY_SPACE, default_boxes

    root = Path(repo_root())
    data = tomllib.loads((root / "scenarios" / f"{study}.toml").read_text())
    base = tomllib.loads((root / "scenarios" / f"{data['base']}.toml").read_text())
    fx, fy = base["controller"]["prior"]["intrinsics"][:2]
    prior = math.sqrt(fx * fy)
    t = data[scheme or "ibuvs_a"]
    unit = data["ibuvs_aag"]["gain"].get("error_unit_px", "prior")
    full: dict[str, Any] = {
        "k_y": t["k_y"], "k_s_scale": 1.0, "psi_d_inv": t["psi_d_inv"], "psi_k_inv": t["psi_k_inv"],
        "psi_z_inv": t["psi_z_inv"], "image_scale": prior if t["image_scale"] == "prior" else t["image_scale"],
        "sigma_threshold": t["sigma_threshold"], "mu_max": t["mu_max"], "ddq_r_filter_tau": t["ddq_r_filter_tau"],
        "alpha1": data["ibuvs_f"]["alpha1"], "reference": "printed", "joint_speed_unit": "rad/s",
        "discretization": data["ibuvs_f"].get("discretization", "explicit"),
        "prior_armature": (data["ibuvs_f"].get("prior_armature") or [1e-4])[0],
        "gain_argument": "image_error", "error_unit_px": prior if unit == "prior" else unit,
        "criterion": "average"}
    boxes = default_boxes()
    v: dict[str, Any] = {}
    for e in (*SPACE, *(STUDY_SPACE if scheme is None else ())):
        if scheme is not None and scheme not in e.schemes:
            continue
        if e.depends is not None and v.get(e.depends[0]) != e.depends[1]:
            continue
        x = full[e.name]
        v[e.name] = min(max(x, boxes[e.name][0]), boxes[e.name][1]) if e.name in boxes else x
    if race:
        g = data["groups"][0]
        if scheme == "ibuvs_aag":
            v.update(lambda_inf=g["aag"][0], lambda_ratio=g["aag"][1] / g["aag"][0], slope_zero=g["aag"][2])
        else:
            v["lambda"] = g["a_lambda"] if scheme == "ibuvs_a" else g["f_lambda"]
    return v


def _threshold(study: str) -> float:
    return float(tomllib.loads((Path(repo_root()) / "scenarios" / f"{study}.toml").read_text())["threshold_px"])


def _study_names(protocol: str, kind: str, tag: str | None = None) -> dict[str, str]:
    """The search's study keys (``shared``, or one per scheme) and their Optuna study names
    (a restart's ``tag`` appended)."""
    keys = ["shared"] if kind == "shared" else list(SCHEMES)
    return {k: f"{protocol}_{kind}_{k}" + (f"_{tag}" if tag else "") for k in keys}


def _suggest(trial: Any, kind: str, key: str,
             boxes: Mapping[str, tuple[float, float]] | None = None) -> tuple[dict[str, Any], dict[str, float] | None]:
    """One study's candidate: its gains (in ``boxes`` where widened), and its λ's in the race
    (else None)."""
    gains = suggest_gains(trial, None if key == "shared" else key, boxes)
    return gains, suggest_lambdas(trial, key) if kind == "race" else None


def _trial_value(t: Any) -> float:
    """A stored trial's value: its objective, or for a pruned trial its last reported one (a
    lower bound of the objective: the fit's worst cell over the groups it ran)."""
    if t.value is not None:
        return float(t.value)
    return float(t.intermediate_values[max(t.intermediate_values)])


def _open_studies(protocol: str, kind: str, seed: int, study: str,
                  storage: str | None, sampler: str = "tpe", tag: str | None = None,
                  boxes: Mapping[str, tuple[float, float]] | None = None, pruner: Any = None,
                  first: bool = True) -> tuple[dict[str, Any], SearchLog]:
    """The search's Optuna studies (one per key of the log) and the trials they already hold.

    ``storage`` None: in memory. Otherwise an Optuna storage URL (``sqlite:///FILE``): every
    trial is kept there with its figures (user attributes), so a stopped search resumes where it
    stopped. The studies are told in lockstep, so they hold the same number of complete trials; a
    trial that was running when the search stopped is marked failed (the sampler ignores it). A
    resumed sampler is seeded with ``seed`` and the trial count, so a resume is reproducible from
    its resume point, though not the trials an unstopped search would have drawn."""
    import optuna
    from optuna.trial import TrialState

    from ibuvs._restarts import make_sampler, open_generation

    names = _study_names(protocol, kind, tag)
    keys = list(names)
    studies, done = {}, {}
    for i, (k, name) in enumerate(names.items()):
        if tag is None:
            st = optuna.create_study(direction="minimize", study_name=name, storage=storage, load_if_exists=True,
                                     pruner=pruner)
        else:
            st, _ = open_generation(storage, name, boxes or {}, None, pruner)
        for t in st.get_trials(deepcopy=False, states=(TrialState.RUNNING, TrialState.WAITING)):
            if t.state == TrialState.RUNNING:
                st.tell(t.number, state=TrialState.FAIL)
        done[k] = st.get_trials(deepcopy=False, states=(TrialState.COMPLETE, TrialState.PRUNED))
        st.sampler = make_sampler(sampler, seed + i + 7919 * len(done[k]))
        if not done[k] and first and not st.get_trials(deepcopy=False, states=(TrialState.WAITING,)):
            st.enqueue_trial(shipped(study, None if k == "shared" else k, kind == "race"))
        studies[k] = st
    counts = {k: len(v) for k, v in done.items()}
    if len(set(counts.values())) > 1:
        raise RuntimeError(f"{storage}: the studies of {protocol}/{kind} hold different numbers of complete "
                           f"trials ({counts}); they are told in lockstep, so this storage was not written by "
                           "one search (start it again with a new storage file)")
    log = SearchLog({k: [_trial_value(t) for t in done[k]] for k in keys})
    for n in range(counts[keys[0]]):
        for k in keys:
            t = done[k][n]
            log.rows.append({"trial": n, "study": k, "value": _trial_value(t), "wall_s": t.user_attrs.get("wall_s"),
                             **{f"params_{p}": x for p, x in t.params.items()}, **t.user_attrs.get("figures", {})})
    return studies, log


def rebuild_storage(protocol: str, kind: str, seed: int, out_dir: Path, storage: str) -> int:
    """Rebuilds a search's storage from ``OUT/PROTOCOL_SEARCH_trials.csv`` and its JSON
    (:mod:`ibuvs._csv_storage`); the JSON's seed must be ``seed``, as a resume draws from it."""
    stem = out_dir / f"{protocol}_{kind}"
    summary = json.loads(stem.with_suffix(".json").read_text())
    if summary.get("seed") != seed:
        raise ValueError(f"{stem}.json: seed {summary.get('seed')} was searched, --seed is {seed}")
    n = rebuild(Path(f"{stem}_trials.csv"), storage, _study_names(protocol, kind),
                lambda trial, k: _suggest(trial, kind, k), summary.get("search_wall_s"))
    print(f"[{protocol}/{kind}] {storage}: rebuilt from {stem}_trials.csv ({n} trials)", file=sys.stderr)
    return n


def best_feasible(rows: list[Mapping[str, Any]], keys: list[str]) -> dict[str, dict[str, Any] | None]:
    """Each study's best trial among those whose runs held every constraint (figure
    ``feasible``): its value, params and trial, or None where no trial did. The objective's
    constraints are a soft penalty, so its best can break one by a little (a speed limit by
    0.02 %); the held-out runs and race comparisons are of this trial (:func:`chosen`)."""
    out: dict[str, dict[str, Any] | None] = {}
    for k in keys:
        ok = [r for r in rows if r["study"] == k and r.get("feasible") is True]
        r = min(ok, key=lambda r: (r["value"], r["trial"])) if ok else None
        out[k] = None if r is None else {
            "value": r["value"], "trial": r["trial"],
            "params": row_params(r)}
    return out


def chosen(result: Mapping[str, Any]) -> dict[str, dict[str, Any]]:
    """The trial of each study that the held-out runs and race comparisons run: its best feasible
    trial (:func:`best_feasible`), or its best where no trial was feasible; ``feasible`` says which."""
    feas = result.get("best_feasible") or {}
    return {k: ({**feas[k], "feasible": True} if feas.get(k) else {**b, "feasible": False})
            for k, b in result["best"].items()}


def _children_cpu() -> float:
    """CPU seconds (user + system) of this process's finished children: the testbed runs."""
    import resource

    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def search(protocol: str, kind: str, seed: int, min_trials: int, max_trials: int, cap: float,
           storage: str | None = None, sampler: str = "tpe", tag: str | None = None,
           boxes: Mapping[str, tuple[float, float]] | None = None, pruner: str = "none",
           first: bool = True, stop_rule: bool = True) -> dict[str, Any]:
    """Runs one search (module doc), or resumes it from ``storage`` (:func:`_open_studies`);
    returns its summary (and the trials in ``["log"]``).

    A restart of a converging search (:func:`converge_search`) names its ``sampler`` and
    ``tag`` (its own studies), searches ``boxes`` (widened where a best reached an edge) and runs
    to ``max_trials`` (``stop_rule`` False: the restarts' agreement decides, not the stale-third
    rule); only the ``first`` restart starts from the shipped configuration. ``pruner``
    (``halving``, ``hyperband``, ``none``; fits only) runs a trial's fit groups one at a time,
    cheapest first, reports the worst cell so far after each and stops the trial when every
    study's pruner says so (the studies stay in lockstep): the trial is PRUNED with that lower
    bound as its value. Each trial's wall and CPU time are kept (``cpu_s`` the testbed's runs,
    children of this process; ``search_process_cpu_s`` this process's: the sampler, the
    storage); the search's sums over every session are ``search_wall_s`` and ``search_cpu_s``
    (both CPU figures)."""
    import optuna
    from optuna.trial import TrialState

    from ibuvs._restarts import make_pruner

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    study = PROTOCOLS[protocol][0]
    thr = _threshold(study)
    prune = pruner != "none" and kind != "race"
    studies, log = _open_studies(protocol, kind, seed, study, storage, sampler, tag, boxes,
                                 make_pruner(pruner) if prune else None, first)
    keys = list(log.values)
    start = time.time()
    resumed = len(log.values[keys[0]])
    # The search's time over all its sessions, kept in the storage beside its trials and written
    # after every trial, so a search stopped by hand keeps the time it spent.
    head = studies[keys[0]]
    earlier = float(head.user_attrs.get("search_wall_s", 0.0))
    earlier_cpu = float(head.user_attrs.get("search_cpu_s", 0.0))
    cpu_total = 0.0
    for n in range(resumed, max_trials):
        if stop_rule and log.converged(min_trials):
            break
        p0 = time.process_time()
        trials = {k: s.ask() for k, s in studies.items()}
        drawn = {k: _suggest(trials[k], kind, k, boxes) for k in keys}
        if kind == "shared":
            g = drawn["shared"][0]
            gains, crit, lambdas = {s: g for s in SCHEMES}, g["criterion"], None
        else:
            gains = {s: drawn[s][0] for s in SCHEMES}
            crit = "average"
            lambdas = {s: drawn[s][1] for s in SCHEMES} if kind == "race" else None
        t0, c0 = time.time(), _children_cpu()
        pruned_at: int | None = None
        if kind == "race":
            text = study_text(study, gains, (1,), crit, lambdas=lambdas)
            cells = run_study(text, None, stop_at_convergence=False, duration=RACE_DURATION, groups=(1,))
        elif not prune:
            cells = run_study(study_text(study, gains, FIT_GROUPS, crit), cap)
        else:
            cells = []
            for step, grp in enumerate(FIT_GROUPS):
                cells += run_study(study_text(study, gains, (grp,), crit), cap, groups=(grp,))
                if step == len(FIT_GROUPS) - 1:
                    break
                for k in keys:
                    mine = [c for c in cells if k == "shared" or c.scheme == k]
                    trials[k].report(fit_value(mine, cap, thr)[0], step)
                if all(trials[k].should_prune() for k in keys):
                    pruned_at = step
                    break
        wall, cpu = time.time() - t0, _children_cpu() - c0
        own = time.process_time() - p0  # the sampler's and this process's share of the trial
        cpu_total += cpu + own
        for k in keys:
            mine = [c for c in cells if k == "shared" or c.scheme == k]
            if kind == "race":
                value, figs = race_value(mine[0], thr)
            else:
                value, figs = fit_value(mine, cap, thr)
            figs["damped_fraction_max"] = max(c.damped for c in mine)
            figs["cpu_s"] = round(cpu, 3)
            figs["search_process_cpu_s"] = round(own, 3)
            if prune:
                figs["pruned_after_groups"] = None if pruned_at is None else pruned_at + 1
                figs["feasible"] = figs["feasible"] and pruned_at is None
            trials[k].set_user_attr("figures", figs)
            trials[k].set_user_attr("wall_s", round(wall, 3))
            if pruned_at is None:
                studies[k].tell(trials[k], value)
            else:
                studies[k].tell(trials[k], state=TrialState.PRUNED)
            log.values[k].append(value)
            log.rows.append({"trial": n, "study": k, "value": value, "wall_s": round(wall, 3),
                             **{f"params_{p}": x for p, x in trials[k].params.items()}, **figs})
        head.set_user_attr("search_wall_s", round(earlier + time.time() - start, 1))
        head.set_user_attr("search_cpu_s", round(earlier_cpu + cpu_total, 1))
        # The best complete trial (a pruned trial's value is a lower bound of its objective).
        best = {k: min((r["value"] for r in log.rows if r["study"] == k and r.get("pruned_after_groups") is None),
                       default=math.inf) for k in keys}
        print(f"[{protocol}/{kind}{'/' + tag if tag else ''}] trial {n}: "
              f"{json.dumps({k: round(v, 4) for k, v in best.items()})} ({wall:.1f} s"
              f"{', pruned after ' + str(pruned_at + 1) + ' groups' if pruned_at is not None else ''})",
              file=sys.stderr, flush=True)
    total = earlier + (time.time() - start)
    head.set_user_attr("search_wall_s", round(total, 1))
    head.set_user_attr("search_cpu_s", round(earlier_cpu + cpu_total, 1))
    n = len(log.values[keys[0]])
    if not stop_rule:
        stop_reason = f"{n} trials (the restarts' agreement decides when the search is done)"
    elif log.converged(min_trials):
        stop_reason = f"best not improved over the last third of {n} trials (at least {min_trials})"
    else:
        stop_reason = f"max_trials ({max_trials}) reached before the best stopped improving"
    rows0 = [r for r in log.rows if r["study"] == keys[0]]
    out: dict[str, Any] = {"protocol": protocol, "search": kind, "study": study, "seed": seed, "cap": cap,
                           "sampler": sampler, "tag": tag, "pruner": pruner if prune else "none",
                           "trials": n, "stop": stop_reason,
                           "wall_s": round(time.time() - start, 1), "search_wall_s": round(total, 1),
                           "search_cpu_s": round(earlier_cpu + cpu_total, 1),
                           "resumed_at": resumed,
                           "last_improvement": log.last_improvement(),
                           "trials_wall_s": round(sum(r["wall_s"] or 0.0 for r in rows0), 1),
                           "pruned": sum(r.get("pruned_after_groups") is not None for r in rows0),
                           "best": {}}
    for k, s in studies.items():
        # The trial's place in the lockstep order (Optuna's number also counts failed trials).
        complete = [i for i, r in enumerate(r for r in log.rows if r["study"] == k)
                    if r.get("pruned_after_groups") is None]
        out["best"][k] = {"value": s.best_value, "params": s.best_params,
                          "trial": min(complete, key=lambda i: (log.values[k][i], i))}
    out["objective"] = max(b["value"] for b in out["best"].values())
    out["best_feasible"] = best_feasible(log.rows, keys)
    out["importance"] = importances(studies)
    out["log"] = log
    return out


def converge_search(protocol: str, kind: str, n_restarts: int = 3, samplers: tuple[str, ...] = ("tpe", "cmaes"),
                    seed: int = 20, storage_dir: Path | None = None, round_trials: int = 50, max_trials: int = 1000,
                    cap: float = 2.0, pruner: str = "halving", out_dir: Path | None = None) -> dict[str, Any]:
    """A search converged by evidence (:mod:`ibuvs._restarts`): ``n_restarts`` independent
    restarts (samplers in turn, seeds ``seed + 1000·i``, each its own storage
    ``STORAGE/PROTOCOL_SEARCH_rI_SAMPLER.db``, resumable), run in rounds of ``round_trials``
    until their best objectives agree within 10 % and no best lies within 5 % of a box edge (a
    best at an edge widens the box for every restart), or ``max_trials`` each. After every round
    ``OUT/PROTOCOL_SEARCH_restarts.json`` holds each restart's best, trials, pruned trials, wall
    and CPU time, the boxes and the verdict, and each restart's trials are in
    ``OUT/PROTOCOL_SEARCH_TAG_trials.csv``. Returns the best restart's summary with the rounds."""
    from ibuvs import _restarts as rs
    from ibuvs._table5_space import SPACE, default_boxes

    plan = rs.plan(n_restarts, samplers, seed)
    log_scale = {e.name: e.log for e in SPACE if e.low is not None}
    hard = [e.name for e in SPACE if e.hard]
    results: dict[str, dict[str, Any]] = {}
    t0 = time.time()

    def run(r: Any, boxes: Mapping[str, tuple[float, float]], n: int) -> tuple[float, list[dict[str, Any]]]:
        url = None
        if storage_dir is not None:
            storage_dir.mkdir(parents=True, exist_ok=True)
            url = f"sqlite:///{(storage_dir / f'{protocol}_{kind}_{r.tag}.db').resolve()}"
        res = search(protocol, kind, r.seed, 0, n, cap, url, sampler=r.sampler, tag=r.tag, boxes=boxes,
                     pruner=pruner, first=r.index == 0, stop_rule=False)
        if out_dir is not None:
            _write_trials(res["log"], out_dir / f"{protocol}_{kind}_{r.tag}_trials.csv")
        results[r.tag] = {k: v for k, v in res.items() if k != "log"}
        return res["objective"], [b["params"] for b in res["best"].values()]

    def state(rounds: list[Any]) -> dict[str, Any]:
        last = rounds[-1]
        return {"protocol": protocol, "search": kind, "study": PROTOCOLS[protocol][0], "cap": cap,
                "pruner": pruner, "round_trials": round_trials, "max_trials": max_trials,
                "restarts": [{"tag": r.tag, "sampler": r.sampler, "seed": r.seed,
                              **{k: results[r.tag][k] for k in ("trials", "objective", "pruned", "search_wall_s",
                                                                 "search_cpu_s", "best", "best_feasible")}}
                             for r in plan if r.tag in results],
                "rounds": [{"trials": x.trials, "bests": x.bests, "boxes": x.boxes, "done": x.verdict.done,
                            "spread": x.verdict.spread, "reason": x.verdict.reason} for x in rounds],
                "done": last.verdict.done, "spread": last.verdict.spread, "reason": last.verdict.reason,
                "boxes": last.boxes, "session_wall_s": round(time.time() - t0, 1)}

    rounds: list[Any] = []

    def on_round(x: Any) -> None:
        rounds.append(x)
        if out_dir is not None:
            out_dir.mkdir(parents=True, exist_ok=True)
            (out_dir / f"{protocol}_{kind}_restarts.json").write_text(
                json.dumps(state(rounds), indent=1, default=str) + "\n")
        print(f"[{protocol}/{kind}] round at {x.trials} trials: bests {x.bests}; {x.verdict.reason}",
              file=sys.stderr, flush=True)

    # A resumed search starts from the widest boxes its restarts already search (a box is never
    # narrowed by a resume).
    boxes = default_boxes()
    if storage_dir is not None:
        for r in plan:
            url = f"sqlite:///{(storage_dir / f'{protocol}_{kind}_{r.tag}.db').resolve()}"
            if (storage_dir / f"{protocol}_{kind}_{r.tag}.db").exists():
                for name in _study_names(protocol, kind, r.tag).values():
                    boxes = rs.union(boxes, rs.stored_boxes(url, name) or {})
    rs.converge(run, plan, boxes, log_scale, hard, round_trials, max_trials, on_round=on_round)
    out = state(rounds)
    best_tag = min(results, key=lambda t: results[t]["objective"])
    out["best_restart"] = best_tag
    out["best_summary"] = results[best_tag]
    return out


def measure_budget(protocol: str, kind: str, n: int, seed: int, cap: float) -> dict[str, Any]:
    """CPU and wall seconds per trial of one search at full fidelity (no pruning): ``n`` trials
    drawn at random from the whole space (Optuna's RandomSampler, ``seed``), in memory. The
    first is the shipped configuration; the trials are what a search's start-up draws."""
    r = search(protocol, kind, seed, 0, n, cap, None, sampler="random", tag="budget", pruner="none",
               stop_rule=False)
    rows = [x for x in r["log"].rows if x["study"] == next(iter(r["best"]))]
    cpu = sorted(float(x["cpu_s"]) for x in rows)
    wall = sorted(float(x["wall_s"]) for x in rows)
    import os
    import platform

    return {"protocol": protocol, "search": kind, "trials": n, "seed": seed, "cap": cap, "jobs": JOBS,
            "binary": " ".join(_testbed()), "machine": f"{platform.machine()} {platform.system()}, "
            f"{len(os.sched_getaffinity(0))} cores", "cpu_s": cpu, "wall_s": wall,
            "cpu_s_mean": sum(cpu) / len(cpu), "cpu_s_median": cpu[len(cpu) // 2],
            "wall_s_mean": sum(wall) / len(wall)}


#: The plan's assumption of trials per restart to convergence, bracketing the earlier searches'
#: stop points (100-121 shared, 428-1,406 per scheme, 110-7,148 race).
PLAN_TRIALS = (300, 1000, 3000)


def budget_plan(b: Mapping[str, Any], restarts: int = 3) -> list[str]:
    """The Markdown budget plan from a :func:`measure_budget` result: CPU hours for trials ×
    restarts × protocols × searches at the measured CPU seconds per trial."""
    c = b["cpu_s_mean"]
    profile = ("the dev profile (dependencies at opt-level 3, the workspace's crates at opt-level 1; the release "
               "build was not measured)" if "/debug/" in b["binary"] else
               "the release profile" if "/release/" in b["binary"] else "this binary")
    lines = [f"Measured: {b['trials']} trials of the {b['protocol']} {b['search']} search at full fidelity "
             f"(random draws from the whole space, seed {b['seed']}, cap {b['cap']}), `testbed` built in "
             f"{profile}, with `--jobs {b['jobs']}` on {b['machine']}: CPU {c:.2f} s per trial (mean; median "
             f"{b['cpu_s_median']:.2f} s, range {b['cpu_s'][0]:.2f}-{b['cpu_s'][-1]:.2f} s), wall "
             f"{b['wall_s_mean']:.2f} s per trial on the shared machine.", "",
             f"The plan takes that figure for every search of every protocol (per-scheme trials run the same "
             f"12 runs; the race's one group runs 3, and the 1 kHz and split protocols cost more per simulated "
             f"second: an estimate, not a measurement), {restarts} restarts, and trials per restart to "
             "convergence bracketed by the earlier searches' stop points. Multi-fidelity (pruning) lowers "
             "each figure by what the pruned trials did not run (measured per search below).", "",
             "Order, where the budget cannot cover every protocol: the 30 Hz hold shared search first (the "
             "paper's own protocol, and the shared-gains claim in question), then hold per scheme (the "
             "per-scheme ≤ shared consistency check), then split and 1 kHz, the race last. The searches this "
             "page lists are the ones run; every other protocol and search is not searched to convergence.", "",
             "| trials per restart | one search (CPU h) | one protocol: shared + per scheme + race (CPU h) | "
             "three protocols (CPU h) | three protocols on 2 cores (wall h, ideal) |", "|---|---|---|---|---|"]
    for t in PLAN_TRIALS:
        one = t * restarts * c / 3600
        lines.append(f"| {t} | {one:.1f} | {3 * one:.1f} | {9 * one:.1f} | {9 * one / 2:.1f} |")
    return lines


def pruning_saved(path: Path) -> float | None:
    """What multi-fidelity saved a restart (CPU s, an estimate): over its pruned trials, the mean
    testbed CPU of its complete trials minus each pruned trial's own (from its trial CSV)."""
    if not path.exists():
        return None
    rows = list(csv.DictReader(path.open()))
    full = [float(r["cpu_s"]) for r in rows if r.get("cpu_s") and not r.get("pruned_after_groups")]
    cut = [float(r["cpu_s"]) for r in rows if r.get("cpu_s") and r.get("pruned_after_groups")]
    if not full:
        return None
    mean = sum(full) / len(full)
    return sum(max(0.0, mean - x) for x in cut)


def convergence_report(out_dir: Path) -> list[str]:
    """The Markdown of the converging searches in ``out_dir`` (``*_restarts.json``) and the
    budget plan (``*_budget.json``): each restart's best beside the others, the verdict, each
    search's wall and CPU time and what pruning saved."""
    from ibuvs._table5_space import HELD, SPACE, STUDY_SPACE

    names = {"ibuvs_a": "A", "ibuvs_aag": "AAG", "ibuvs_f": "F"}
    lines = ["## The search space", "",
             "Every unit, reading and gain the schemes' runs depend on (`ibuvs._table5_space.SPACE`; "
             "`tests/test_table5_space.py` checks that each changes the runs of the schemes named and no "
             "other's). Boxes log-uniform unless marked linear; the boxes a search widened are named in its verdict below.",
             "", "| entry | schemes | box or choices | drawn when | what it is |", "|---|---|---|---|---|"]
    for e in (*SPACE, *STUDY_SPACE):
        box = (", ".join(e.choices) if e.choices else
               f"{_fmt(e.low)}-{_fmt(e.high)}{'' if e.log else ' (linear)'}{' (its own bounds)' if e.hard else ''}")
        when = f"{e.depends[0]} = {e.depends[1]}" if e.depends else "always"
        lines.append(f"| `{e.name}` | {'/'.join(names[x] for x in e.schemes)} | {box} | {when} | {e.what} |")
    lines += ["", "Held at the study's value: " + "; ".join(f"{k}: {v}" for k, v in HELD.items()) + ".", "",
              "## Budget plan", ""]
    budgets = sorted(out_dir.glob("*_budget.json"))
    if not budgets:
        lines.append("No budget measured yet (`python -m ibuvs.table5_search --measure N`).")
    for f in budgets:
        lines += budget_plan(json.loads(f.read_text()))
    lines += ["", "## Convergence by evidence", "",
              "Each search runs as independent restarts (samplers in turn, seeds seed + 1000·i, each its own "
              "storage), in rounds, until the restarts' bests agree within 10 % ((max − min) / min) and no best "
              "lies within 5 % of a box edge on its own scale; a best at an edge widens that box. Pruned trials "
              "stopped after fewer than the four fit groups (Optuna's pruner over the groups, cheapest first).", "",
              "| protocol | search | restart | sampler | seed | trials | pruned | best objective | wall (s) | "
              "CPU (s) | CPU per trial (s) | CPU saved by pruning (s, est.) |",
              "|---|---|---|---|---|---|---|---|---|---|---|---|"]
    found = sorted(out_dir.glob("*_restarts.json"))
    verdicts = []
    for f in found:
        r = json.loads(f.read_text())
        for x in r["restarts"]:
            per = x["search_cpu_s"] / x["trials"] if x["trials"] else math.nan
            stem = "_".join((r["protocol"], r["search"], x["tag"], "trials.csv"))
            lines.append(f"| {r['protocol']} | {r['search']} | {x['tag']} | {x['sampler']} | {x['seed']} | "
                         f"{x['trials']} | {x['pruned']} | {_fmt(x['objective'], 4)} | {x['search_wall_s']} | "
                         f"{x['search_cpu_s']} | {_fmt(per)} | "
                         f"{_fmt(pruning_saved(out_dir / stem), 4)} |")
        bests = r["rounds"][-1]["bests"] if r["rounds"] else {}
        widened = [f"{p} to {_fmt(b[0])}-{_fmt(b[1])}" for p, b in r["boxes"].items()
                   if r["rounds"] and tuple(b) != tuple(r["rounds"][0]["boxes"][p])]
        verdicts.append(f"- {r['protocol']} {r['search']}: restarts agree: {'yes' if r['done'] else 'no'} "
                        f"({r['reason']}); bests {', '.join(f'{t} {_fmt(v, 4)}' for t, v in bests.items())}; "
                        f"spread {_fmt(100 * r['spread'], 3)} %; boxes widened: {', '.join(widened) or 'none'}; "
                        f"{len(r['rounds'])} rounds of {r['round_trials']} trials, pruner {r['pruner']}.")
        best_params = (r.get("best_summary") or {}).get("best", {})
        disc = sorted({str(b["params"].get("discretization")) for k, b in best_params.items()
                       if "discretization" in b.get("params", {})})
        if disc:
            verdicts.append(f"  - IBUVS-F's fractional terms in the best restart: {', '.join(disc)} "
                            "(the paper's literal law is explicit)")
        if "held_out" in r:
            h = r["held_out"]
            w = h["within_25_of_7"]
            verdicts.append(f"  - best restart {r.get('best_restart')} on all seven groups, every run to its "
                            f"{h['duration_s']} s: worst fit cell {_fmt(h['worst_fit'])}, worst held-out "
                            f"{_fmt(h['worst_held_out'])}, within 25 % A/AAG/F {w['IBUVS-A']}/{w['IBUVS-AAG']}/"
                            f"{w['IBUVS-F']}, feasible to the end {h['feasible']} (peak speed / limit "
                            f"{_fmt(h['peak_speed_ratio'])}, period-2 max {_fmt(h['period2_max_nm'])} N·m, runs "
                            f"not staying below the threshold {h['not_staying_below']}, stopped {h['stopped_runs']}); "
                            "claims (a) F faster than A, (b) AAG faster than A, (c) F faster than AAG in 3-7, (d) A's "
                            "law: " + ", ".join(claims(h["cells"], r["study"]).values()) + ".")
    if not found:
        lines.append("| — | — | — | — | — | — | — | — | — | — | — |")
    lines += ["", *verdicts]
    # The consistency check every protocol's tables must pass: each scheme's own gains fit at
    # least as well as one shared set (the per-scheme space holds every shared candidate).
    checks = []
    for proto in PROTOCOLS:
        obj = {}
        for kind in ("shared", "per_scheme"):
            f = out_dir / f"{proto}_{kind}_restarts.json"
            if f.exists():
                r = json.loads(f.read_text())
                obj[kind] = min(x["objective"] for x in r["restarts"]) if r["restarts"] else None
        if obj.get("shared") is not None and obj.get("per_scheme") is not None:
            ok = obj["per_scheme"] <= obj["shared"]
            checks.append(f"- {proto}: per-scheme best {_fmt(obj['per_scheme'], 4)} "
                          f"{'≤' if ok else '>'} shared best {_fmt(obj['shared'], 4)}: "
                          f"{'consistent' if ok else 'INCONSISTENT (the per-scheme search is not converged)'}")
        else:
            checks.append(f"- {proto}: not checked (searched: {', '.join(obj) or 'none'})")
    lines += ["", "Consistency (per-scheme fit at least as good as the shared fit):", *checks]
    return lines


REPORT_BEGIN = "<!-- table5_search --report: begin -->"
REPORT_END = "<!-- table5_search --report: end -->"


def write_results_section(page: Path, out_dir: Path) -> None:
    """Rewrites the block between :data:`REPORT_BEGIN` and :data:`REPORT_END` of ``page`` (the
    results page) with :func:`convergence_report` of ``out_dir``; appends the block if absent."""
    text = page.read_text()
    block = "\n".join([REPORT_BEGIN, "", provenance(), "", *convergence_report(out_dir), "", REPORT_END])
    if REPORT_BEGIN in text and REPORT_END in text:
        a, b = text.index(REPORT_BEGIN), text.index(REPORT_END) + len(REPORT_END)
        text = text[:a] + block + text[b:]
    else:
        text = text.rstrip("\n") + "\n\n" + block + "\n"
    page.write_text(text)


def judge_restarts(path: Path) -> dict[str, Any]:
    """Judges a converging search's best restart to the end (from its ``_restarts.json``, as
    written after its last round): the restart with the lowest best objective, its chosen trial
    (:func:`chosen`) on all seven groups (:func:`held_out`) or, for the race, the comparisons
    (:func:`race_compare`); both run every cell to the study's full duration. Writes the result
    back into the file and returns it."""
    r = json.loads(path.read_text())
    best = min(r["restarts"], key=lambda x: x["objective"])
    summary = {"protocol": r["protocol"], "search": r["search"], "study": r["study"],
               "best": best["best"], "best_feasible": best["best_feasible"]}
    r["best_restart"], r["best_summary"] = best["tag"], summary
    if r["search"] == "race":
        r["compare"] = race_compare(summary)
    else:
        r["held_out"] = held_out(summary)
    path.write_text(json.dumps(r, indent=1, default=str) + "\n")
    return r


def _write_trials(log: SearchLog, path: Path) -> None:
    """A search's trials as CSV (one row per study's trial)."""
    cols: list[str] = []
    for r in log.rows:
        cols += [c for c in r if c not in cols]
    path.parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        w.writerows(log.rows)


def importances(studies: Mapping[str, Any]) -> dict[str, dict[str, float]]:
    """Each study's parameter importances over the search's trials: Optuna's default evaluator
    (PED-ANOVA, deterministic, no scikit-learn), normalised to sum to 1."""
    import optuna

    out: dict[str, dict[str, float]] = {}
    for k, st in studies.items():
        try:
            imp = optuna.importance.get_param_importances(
                st, evaluator=optuna.importance.PedAnovaImportanceEvaluator())
        except (RuntimeError, ValueError):  # fewer than two complete trials, or one parameter value only
            imp = {}
        out[k] = {p: round(float(x), 4) for p, x in imp.items()}
    return out


def _violations(cells: list[Cell]) -> dict[str, float]:
    """The constraints every search holds its runs to (≤ 0 feasible): no early stop (watchdog,
    failure), the peak joint speed at most the URDF limit on every joint."""
    speeds = [c.speed for c in cells]
    speed = max(speeds) - 1.0 if all(math.isfinite(x) for x in speeds) else 1.0
    return {"stopped": float(sum(c.stopped for c in cells)), "speed": speed}


def fit_value(cells: list[Cell], cap: float, threshold: float) -> tuple[float, dict[str, Any]]:
    """The fit's value: the largest deviation over ``cells``, plus Σ log(1 + violation) of the
    constraints (:func:`_violations`): a fit whose arm exceeds its speed limits or trips the
    watchdog is not a reproduction of the paper's experiment."""
    devs = [c.deviation(cap, threshold) for c in cells]
    worst = cells[devs.index(max(devs))]
    cons = _violations(cells)
    value = max(devs) + sum(math.log1p(max(0.0, x)) for x in cons.values())
    return value, {"max_deviation": max(devs), "worst_cell": f"{NAMES[worst.scheme]} group {worst.group}",
                   "within_25": sum(d <= 0.25 for d in devs), "cells": len(devs),
                   "feasible": all(x <= 0 for x in cons.values()),
                   "peak_speed_ratio": max(c.speed for c in cells), "stopped_runs": cons["stopped"]}


def race_value(c: Cell, threshold: float) -> tuple[float, dict[str, Any]]:
    """The race's value of a run: its convergent time, or the duration plus the log-error
    fraction still to go times the duration; plus the duration × Σ log(1 + violation) of the
    constraints (early stop, peak speed over the limit, final error over the threshold)."""
    d = RACE_DURATION
    if c.t is not None and not c.stopped:
        value = c.t
    else:
        value = d + d * (c.deviation(None, threshold) - 1.0)
    cons = {"stopped": 1.0 if c.stopped else 0.0, "speed": c.speed - 1.0 if math.isfinite(c.speed) else 1.0,
            "final_error": c.final_px / threshold - 1.0 if math.isfinite(c.final_px) else 1.0}
    value += d * sum(math.log1p(max(0.0, x)) for x in cons.values())
    feasible = all(x <= 0 for x in cons.values())
    return value, {"convergent_time_s": c.t, "feasible": feasible, "peak_speed_ratio": c.speed,
                   "final_error_px": c.final_px}


def gains_of(best: Mapping[str, Any], kind: str) -> dict[str, dict[str, Any]]:
    """Each scheme's gains from a search's best params (``k_s_scale`` etc. as suggested)."""
    lam = ("lambda", "lambda_inf", "lambda_ratio", "slope_zero")
    if kind == "shared":
        p = dict(best["shared"]["params"])
        return {s: p for s in SCHEMES}
    return {s: {k: x for k, x in best[s]["params"].items() if k not in lam} for s in SCHEMES}


def held_out(result: Mapping[str, Any]) -> dict[str, Any]:
    """The chosen parameters (:func:`chosen`) on all seven groups, every run to the study's full
    duration (no cap, no stop at convergence: :func:`run_judged`) and judged over all of it
    (:func:`judge`): every cell's deviation and constraint figures, the fit and held-out groups'
    worst, and ``feasible`` only where every run held every constraint to its end."""
    study = result["study"]
    best = chosen(result)
    gains = gains_of(best, result["search"])
    crit = best.get("shared", {}).get("params", {}).get("criterion", "average")
    thr, dur = _threshold(study), study_duration(study)
    judged = run_judged(study_text(study, gains, tuple(range(1, 8)), crit), tuple(range(1, 8)), thr, dur)
    rows = [{"group": c.group, "scheme": NAMES[c.scheme], "paper_s": c.paper_s, "t": c.t, "initial_px": c.initial_px,
             "deviation": c.deviation(None, thr), "damped_fraction": c.damped, **j}
            for c, j in judged]

    def worst(gs: tuple[int, ...]) -> float:
        return max(r["deviation"] for r in rows if r["group"] in gs)
    within = {NAMES[s]: sum(r["deviation"] <= 0.25 for r in rows if r["scheme"] == NAMES[s]) for s in SCHEMES}
    return {"cells": rows, "worst_fit": worst(FIT_GROUPS), "worst_held_out": worst(HELD_OUT),
            "within_25_of_7": within, "feasible": all(r["feasible"] for r in rows),
            "duration_s": dur, "full_duration": all(r["full_duration"] for r in rows),
            "peak_speed_ratio": max(r["peak_speed_ratio"] for r in rows),
            "period2_max_nm": max(r["period2_max_nm"] for r in rows),
            "stopped_runs": sum(r["watchdog_or_stop"] for r in rows),
            "not_staying_below": sum(not r["stays_below"] for r in rows)}


def race_compare(result: Mapping[str, Any]) -> dict[str, Any]:
    """Each scheme's tuned race gains (:func:`chosen`) on Table 5's start and on eth_cam2 (same
    protocol), each run to the study's full duration (not the race's 20 s, not stopped at
    convergence) and judged over all of it (:func:`judge`); the winner is the fastest run that
    held every constraint."""
    study, eth = PROTOCOLS[result["protocol"]]
    thr, dur = _threshold(study), study_duration(study)
    best = chosen(result)
    gains = gains_of(best, "race")
    lambdas = {}
    for s in SCHEMES:
        p = best[s]["params"]
        lambdas[s] = ({"lambda_inf": p["lambda_inf"], "lambda_zero": p["lambda_inf"] * p["lambda_ratio"],
                       "slope_zero": p["slope_zero"]} if s == "ibuvs_aag" else {"lambda": p["lambda"]})
    out: dict[str, Any] = {}
    for name, base in (("table5_start", None), ("eth_cam2", eth)):
        judged = run_judged(study_text(study, gains, (1,), "average", base=base, lambdas=lambdas), (1,), thr, dur)
        rows = {NAMES[c.scheme]: {"convergent_time_s": c.t, "final_error_px": c.final_px,
                                  "damped_fraction": c.damped, **j}
                for c, j in judged}
        ok = {k: r for k, r in rows.items() if r["feasible"] and r["convergent_time_s"] is not None}
        out[name] = {"runs": rows, "duration_s": dur,
                     "winner": min(ok, key=lambda k: ok[k]["convergent_time_s"]) if ok else None}
    return out


def write_outputs(result: dict[str, Any], out_dir: Path) -> dict[str, Any]:
    """The trial CSV, the progress plot and the JSON summary of a search."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir.mkdir(parents=True, exist_ok=True)
    stem = f"{result['protocol']}_{result['search']}"
    log: SearchLog = result.pop("log")
    cols: list[str] = []
    for r in log.rows:
        cols += [c for c in r if c not in cols]
    with open(out_dir / f"{stem}_trials.csv", "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=cols)
        w.writeheader()
        w.writerows(log.rows)
    fig, ax = plt.subplots(figsize=(6, 3.5))
    for k, vals in log.values.items():
        ax.plot(vals, ".", alpha=0.35, label=f"{k} trials")
        ax.plot(log.best_curve(k), "-", label=f"{k} best")
    ax.set_xlabel("trial")
    ax.set_ylabel("objective (s)" if result["search"] == "race" else "max |t/t_paper − 1|")
    ax.set_yscale("log")
    ax.set_title(f"{stem}: {result['trials']} trials")
    ax.legend(fontsize=6)
    fig.tight_layout()
    fig.savefig(out_dir / f"{stem}_progress.png", dpi=110)
    plt.close(fig)
    imp = result.get("importance") or {}
    if any(imp.values()):
        params = sorted({p for v in imp.values() for p in v})
        fig, ax = plt.subplots(figsize=(6, 0.12 * len(params) * len(imp) + 1.5))
        h = 0.8 / len(imp)
        for i, (k, v) in enumerate(imp.items()):
            ax.barh([j + i * h for j in range(len(params))], [v.get(p, 0.0) for p in params], h, label=k)
        ax.set_yticks([j + 0.4 - h / 2 for j in range(len(params))], params, fontsize=7)
        ax.set_xlabel("importance (PED-ANOVA, normalised)")
        ax.set_title(f"{stem}: parameter importance over {result['trials']} trials", fontsize=9)
        ax.legend(fontsize=6)
        fig.tight_layout()
        fig.savefig(out_dir / f"{stem}_importance.png", dpi=110)
        plt.close(fig)
    (out_dir / f"{stem}.json").write_text(json.dumps(result, indent=1, default=str) + "\n")
    return result


def claims(cells: list[Mapping[str, Any]], study: str) -> dict[str, str]:
    """Claims (a)-(d) of the paper on a full study's cells, as ``testbed table5`` states them:
    (a) F faster than A in every group, (b) AAG faster than A in every group, (c) F faster than
    AAG in groups 3-7, (d) t_A within 25 % of ln(e0/threshold)/λ_A in every group."""
    data = tomllib.loads((Path(repo_root()) / "scenarios" / f"{study}.toml").read_text())
    thr = float(data["threshold_px"])
    t = {(c["group"], c["scheme"]): c["t"] for c in cells}
    e0 = {c["group"]: c.get("initial_px") for c in cells if c["scheme"] == "IBUVS-A"}

    def faster(x: str, y: str, groups: range) -> str:
        n = sum(t[(g, x)] is not None and (t[(g, y)] is None or t[(g, x)] < t[(g, y)]) for g in groups)
        return f"{n}/{len(groups)}"

    law: int | str = 0
    for g in range(1, 8):
        if e0.get(g) is None:
            law = "—"
            break
        pred = math.log(e0[g] / thr) / data["groups"][g - 1]["a_lambda"]
        law += t[(g, "IBUVS-A")] is not None and abs(t[(g, "IBUVS-A")] / pred - 1.0) <= 0.25
    return {"a": faster("IBUVS-F", "IBUVS-A", range(1, 8)), "b": faster("IBUVS-AAG", "IBUVS-A", range(1, 8)),
            "c": faster("IBUVS-F", "IBUVS-AAG", range(3, 8)), "d": f"{law}/7" if law != "—" else "—"}


def _fmt(x: Any, nd: int = 3) -> str:
    return "—" if x is None or (isinstance(x, float) and not math.isfinite(x)) else f"{x:.{nd}g}"


def provenance() -> str:
    """When, at which commit and on what machine a report is written."""
    import os
    import platform

    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                check=True, cwd=repo_root()).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    return (f"Report written {time.strftime('%Y-%m-%d', time.gmtime())} at commit {commit} on "
            f"{platform.machine()} {platform.system()} ({len(os.sched_getaffinity(0))} cores); each "
            "search's own wall time is in its JSON (`search_wall_s`).")


def report(out_dir: Path) -> str:
    """The Markdown summary of every search in ``out_dir`` (``README.md`` there)."""
    lines = ["# Table 5 searches", "", provenance(), "",
             "Written by `python -m ibuvs.table5_search --report`; every figure from the JSON and "
             "trial CSV files beside it. Fit groups 1, 3, 5, 7; held out 2, 4, 6; (a)-(d) the paper's "
             "claims on all seven groups under the best parameters (paper: (a) 6/7, (b) 7/7, (c) 5/5). "
             "The objectives hold the constraints as a soft penalty, so a study's best trial can break one; "
             "the held-out runs and race comparisons run each study's best feasible trial (listed below "
             "where it is not its best).", "",
             "## Fits (a) shared and (b) per scheme", "",
             "| protocol | search | trials | stop rule met | last new best | best objective | worst fit cell | "
             "worst held-out | within 25 % of 7 (A/AAG/F) | feasible to the end | peak speed / limit | "
             "full duration (s) | runs not staying below | period-2 max (N·m) | claims a, b, c, d |",
             "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    # Every search's summary, read once: (protocol, search, summary) in the tables' order.
    found = [(proto, kind, json.loads(f.read_text())) for proto in PROTOCOLS
             for kind in ("shared", "per_scheme", "race") if (f := out_dir / f"{proto}_{kind}.json").exists()]

    def met(r: Mapping[str, Any]) -> str:
        return "yes" if r["stop"].startswith("best not improved") else f"no (stopped at {r['trials']})"

    for proto, kind, r in found:
        if kind == "race":
            continue
        h = r["held_out"]
        w = h["within_25_of_7"]
        c = claims(h["cells"], r["study"])
        lines.append(f"| {proto} | {kind} | {r['trials']} | {met(r)} | {r.get('last_improvement', '—')} | "
                     f"{_fmt(r['objective'])} | "
                     f"{_fmt(h['worst_fit'])} | {_fmt(h['worst_held_out'])} | "
                     f"{w['IBUVS-A']}/{w['IBUVS-AAG']}/{w['IBUVS-F']} | {h['feasible']} | "
                     f"{_fmt(h['peak_speed_ratio'])} | "
                     f"{_fmt(h.get('duration_s')) if h.get('full_duration') else 'no: stopped at convergence'} | "
                     f"{h.get('not_staying_below', '—')} | {_fmt(h.get('period2_max_nm'))} | "
                     f"{c['a']}, {c['b']}, {c['c']}, {c['d']} |")
    lines += ["", "Held-out runs: every cell run to the study's full duration (no cap, no stop at convergence) and "
              "judged over all of it: the peak joint speed within the limit, the error staying below the "
              f"threshold once converged, no watchdog stop, no period-2 torque cycle above {PERIOD2_LIMIT_NM:g} N·m. "
              "A summary written before runs were judged to the end says so in its full-duration column.", "",
              "## (c) the fair race: each scheme tuned for its own fastest convergence", "",
              "| protocol | trials | stop rule met | last new best | start | IBUVS-A t (speed, final px) | "
              "IBUVS-AAG t (speed, final px) | IBUVS-F t (speed, final px) | winner |",
              "|---|---|---|---|---|---|---|---|---|"]
    for r in (r for _, kind, r in found if kind == "race"):
        for start, v in r["compare"].items():
            cells = []
            for n in NAMES.values():
                x = v["runs"][n]
                broke = [n for k, n in (("full_duration", "not to the end"), ("speed_ok", "over the speed limit"),
                                        ("stays_below", "not staying below"), ("period2_ok", "period-2 cycle"))
                         if x.get(k) is False]
                flag = "" if x["feasible"] else " infeasible" + (f" ({', '.join(broke)})" if broke else "")
                cells.append(f"{_fmt(x['convergent_time_s'])} s ({_fmt(x['peak_speed_ratio'], 2)}, "
                             f"{_fmt(x['final_error_px'], 2)}){flag}")
            lines.append(f"| {r['protocol']} | {r['trials']} | {met(r)} | {r.get('last_improvement', '—')} | {start} | "
                         + " | ".join(cells)
                         + f" | {v['winner'] or 'none feasible'} |")
    lines += ["", "## Best trials that break a constraint", "",
              "Where a study's best trial broke a constraint (its peak joint speed over the limit, an early "
              "stop, a final error over the threshold), the tables above run its best feasible trial instead.", "",
              "| protocol | search | study | best trial (value, peak speed / limit) | best feasible trial (value) |",
              "|---|---|---|---|---|"]
    broken = 0
    for proto, kind, r in found:
        for k, c in chosen(r).items():
            b = r["best"][k]
            if c["trial"] == b["trial"]:
                continue
            broken += 1
            trials = read_trials(out_dir / f"{proto}_{kind}_trials.csv", list(r["best"]))
            speed = trials[k][b["trial"]].get("peak_speed_ratio")
            alt = f"{c['trial']} ({_fmt(c['value'])})" if c["feasible"] else "none feasible"
            lines.append(f"| {proto} | {kind} | {k} | {b['trial']} ({_fmt(b['value'])}, {_fmt(speed, 5)}) | {alt} |")
    if not broken:
        lines.append("| — | — | — | every best trial is feasible | — |")
    lines += ["", "## Progress and parameter importance", "",
              "| protocol | search | trials | search wall time (s, 2 cores) | progress | importance | "
              "most important parameters |", "|---|---|---|---|---|---|---|"]
    for proto, kind, r in found:
        stem = f"{proto}_{kind}"
        imp = r.get("importance") or {}
        top = "; ".join(f"{k}: " + ", ".join(f"{p} {x:.2f}" for p, x in sorted(v.items(), key=lambda i: -i[1])[:3])
                        for k, v in imp.items() if v)
        pic = f"![]({stem}_importance.png)" if (out_dir / f"{stem}_importance.png").exists() else "—"
        lines.append(f"| {proto} | {kind} | {r['trials']} | {r.get('search_wall_s', r['wall_s'])} | "
                     f"![]({stem}_progress.png) | {pic} | {top or '—'} |")
    lines += ["", "## Best parameters", ""]
    def params(b: Mapping[str, Any]) -> str:
        return ", ".join(f"{p} {_fmt(x) if isinstance(x, float) else x}" for p, x in b["params"].items())

    for proto, kind, r in found:
        for (k, b), c in zip(r["best"].items(), chosen(r).values()):
            lines.append(f"- {proto} {kind} {k} (trial {b['trial']}, {_fmt(b['value'])}): {params(b)}")
            if c["trial"] != b["trial"] and c["feasible"]:
                lines.append(f"  - best feasible (trial {c['trial']}, {_fmt(c['value'])}): {params(c)}")
    text = "\n".join(lines) + "\n"
    if found:  # a folder of converging searches only has no such summaries: its page is the results page's section
        (out_dir / "README.md").write_text(text)
    return text


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(prog="python -m ibuvs.table5_search", description=__doc__.split("\n\n")[0])
    ap.add_argument("--protocol", choices=sorted(PROTOCOLS), action="append", default=[])
    ap.add_argument("--search", choices=["shared", "per_scheme", "race"], action="append", default=[])
    ap.add_argument("--report", action="store_true", help="write OUT/README.md from the searches in OUT")
    ap.add_argument("--rerun-best", action="store_true",
                    help="rerun the held-out runs and race comparisons of the searches in OUT with this testbed, "
                         "of each study's best feasible trial (from its trial CSV)")
    ap.add_argument("--seed", type=int, default=20)
    ap.add_argument("--min-trials", type=int, default=100)
    ap.add_argument("--max-trials", type=int, default=300)
    ap.add_argument("--cap", type=float, default=2.0, help="testbed table5 --cap (default 2)")
    ap.add_argument("--out", type=Path, default=Path(repo_root()) / "docs" / "table5")
    ap.add_argument("--storage", metavar="DIR",  type=Path,
                    help="keep every trial in DIR/PROTOCOL_SEARCH.db (Optuna SQLite); a search whose file "
                         "exists resumes from it")
    ap.add_argument("--from-csv", action="store_true",
                    help="a storage file that does not exist is first rebuilt from OUT's trial CSV and JSON "
                         "(the shipped docs/table5 searches continue on any machine)")
    ap.add_argument("--jobs", type=int, default=2, help="runs at once per testbed call (default 2)")
    ap.add_argument("--restarts", type=int, default=0,
                    help="converge by evidence: this many independent restarts (at least 3; samplers in turn), "
                         "each its own storage under --storage, in rounds of --round-trials until the bests agree "
                         "within 10 %% and none is at a box edge, or --max-trials each")
    ap.add_argument("--samplers", default="tpe,cmaes", help="the restarts' samplers in turn (default tpe,cmaes)")
    ap.add_argument("--round-trials", type=int, default=50)
    ap.add_argument("--pruner", choices=["halving", "hyperband", "none"], default="halving",
                    help="multi-fidelity over the fit groups for --restarts (default halving)")
    ap.add_argument("--measure", type=int, default=0, metavar="N",
                    help="measure CPU seconds per trial over N full-fidelity trials of each --protocol/--search "
                         "(OUT/PROTOCOL_SEARCH_budget.json)")
    ap.add_argument("--results-page", type=Path, default=Path(repo_root()) / "docs" / "results" / "table5-search.md",
                    help="--report also writes the budget plan and the converging searches into this page")
    ap.add_argument("--judge", action="store_true",
                    help="run the best restart's held-out groups (race: comparisons) to the end, after --restarts "
                         "or alone on OUT/PROTOCOL_SEARCH_restarts.json as its last round left it")
    a = ap.parse_args(argv)
    global JOBS
    JOBS = a.jobs
    if a.measure:
        for protocol in a.protocol:
            for kind in a.search:
                b = measure_budget(protocol, kind, a.measure, a.seed, a.cap)
                a.out.mkdir(parents=True, exist_ok=True)
                (a.out / f"{protocol}_{kind}_budget.json").write_text(json.dumps(b, indent=1) + "\n")
                print(json.dumps({k: b[k] for k in ("protocol", "search", "trials", "cpu_s_mean", "wall_s_mean")}))
        a.protocol = []
    if a.restarts:
        if a.storage is None:
            ap.error("--restarts needs --storage (each restart's own resumable storage)")
        for protocol in a.protocol:
            for kind in a.search:
                r = converge_search(protocol, kind, a.restarts, tuple(a.samplers.split(",")), a.seed, a.storage,
                                    a.round_trials, a.max_trials, a.cap, a.pruner, a.out)
                path = a.out / f"{protocol}_{kind}_restarts.json"
                path.write_text(json.dumps(r, indent=1, default=str) + "\n")
                if a.judge:
                    r = judge_restarts(path)
                print(json.dumps({k: r[k] for k in ("protocol", "search", "done", "spread", "reason")}))
        a.protocol = []
    elif a.judge:
        for protocol in a.protocol:
            for kind in a.search:
                r = judge_restarts(a.out / f"{protocol}_{kind}_restarts.json")
                print(json.dumps({k: r[k] for k in ("protocol", "search", "best_restart", "done")}))
        a.protocol = []
    for protocol in a.protocol:
        for kind in a.search:
            url = None
            if a.storage is not None:
                a.storage.mkdir(parents=True, exist_ok=True)
                db = (a.storage / f"{protocol}_{kind}.db").resolve()
                url = f"sqlite:///{db}"
                if a.from_csv and not db.exists():
                    rebuild_storage(protocol, kind, a.seed, a.out, url)
            r = search(protocol, kind, a.seed, a.min_trials, a.max_trials, a.cap, url)
            if kind == "race":
                r["compare"] = race_compare(r)
            else:
                r["held_out"] = held_out(r)
            write_outputs(r, a.out)
            print(json.dumps({k: r[k] for k in ("protocol", "search", "trials", "objective", "stop", "wall_s")}))
    if a.rerun_best:
        for f in sorted(a.out.glob("*.json")):
            if f.name.endswith(("_restarts.json", "_budget.json")):
                continue
            r = json.loads(f.read_text())
            if "search" in r:
                keys = list(_study_names(r["protocol"], r["search"]))
                trials = read_trials(a.out / f"{r['protocol']}_{r['search']}_trials.csv", keys)
                r["best_feasible"] = best_feasible([row for k in keys for row in trials[k]], keys)
            if r.get("search") == "race":
                r["compare"] = race_compare(r)
            elif "search" in r:
                r["held_out"] = held_out(r)
            f.write_text(json.dumps(r, indent=1, default=str) + "\n")
    if a.report:
        print(report(a.out))
        if a.results_page.exists():
            write_results_section(a.results_page, a.out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
