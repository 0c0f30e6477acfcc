"""Convergence by evidence: a search as independent restarts, its stopping rule and its boxes.

A search runs as ``n`` restarts (:func:`plan`), each with its own sampler (Optuna's TPE and
CMA-ES in turn, :func:`make_sampler`), its own seed and its own storage: they share nothing but
the search space. The search is done (:func:`verdict`) when

- the restarts' best objectives agree within ``tol`` (10 %) relative: (max − min) / min ≤ tol,
  the spread measured against the lowest best, so that a restart stuck at twice the others'
  value cannot hide behind a large denominator; and
- no restart's best lies within ``edge`` (5 %) of a box edge on its own scale (log for a log
  box), :func:`edge_hits`. A best at an edge widens that box (:func:`widen`) and the search
  continues; the box's edges that are the quantity's own bounds (``hard``) are never widened
  and never count as a hit.

Nothing here runs a trial: ``tests/test_restarts.py`` checks the rule and the widening on a
cheap synthetic objective, and :mod:`ibuvs.table5_search` applies it to the Table 5 searches."""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any

#: The samplers the restarts take in turn.
SAMPLERS = ("tpe", "cmaes")
#: Relative agreement of the restarts' bests.
TOL = 0.10
#: Distance from an edge (fraction of the box on its own scale) that counts as at the edge.
EDGE = 0.05


@dataclass(frozen=True)
class Restart:
    """One independent restart: its index, sampler and seed; ``tag`` names its storage."""

    index: int
    sampler: str
    seed: int

    @property
    def tag(self) -> str:
        return f"r{self.index}_{self.sampler}"


def plan(n: int, samplers: Sequence[str] = SAMPLERS, seed: int = 20) -> list[Restart]:
    """``n`` restarts taking ``samplers`` in turn, seeds ``seed + 1000·i`` (all different)."""
    if n < 1 or not samplers:
        raise ValueError("a search needs at least one restart and one sampler")
    for s in samplers:
        if s not in ("tpe", "cmaes", "random"):
            raise ValueError(f"unknown sampler {s!r} (tpe, cmaes, random)")
    return [Restart(i, samplers[i % len(samplers)], seed + 1000 * i) for i in range(n)]


def make_sampler(name: str, seed: int) -> Any:
    """Optuna's sampler ``name``, seeded: TPE (20 random start-up trials), CMA-ES (its
    categorical and conditional parameters drawn by a seeded TPE, as Optuna's CMA-ES handles
    only the floats every trial shares), or random."""
    import optuna

    if name == "tpe":
        return optuna.samplers.TPESampler(seed=seed, n_startup_trials=20)
    if name == "cmaes":
        return optuna.samplers.CmaEsSampler(
            seed=seed, n_startup_trials=1,
            independent_sampler=optuna.samplers.TPESampler(seed=seed + 1, n_startup_trials=20),
            warn_independent_sampling=False)
    if name == "random":
        return optuna.samplers.RandomSampler(seed=seed)
    raise ValueError(f"unknown sampler {name!r}")


def make_pruner(name: str) -> Any:
    """Optuna's pruner ``name`` over a trial's steps (its fit groups in order, cheapest first):
    ``halving`` (SuccessiveHalving, min resource 1 step, reduction factor 3), ``hyperband``
    (min resource 1, max 4 steps, reduction factor 3) or ``none``."""
    import optuna

    if name == "halving":
        return optuna.pruners.SuccessiveHalvingPruner(min_resource=1, reduction_factor=3)
    if name == "hyperband":
        return optuna.pruners.HyperbandPruner(min_resource=1, max_resource=4, reduction_factor=3)
    if name == "none":
        return optuna.pruners.NopPruner()
    raise ValueError(f"unknown pruner {name!r} (halving, hyperband, none)")


def spread(bests: Sequence[float]) -> float:
    """(max − min) / min of the restarts' bests (inf for fewer than two, or a best ≤ 0 where
    they differ)."""
    xs = [float(b) for b in bests]
    if len(xs) < 2 or not all(math.isfinite(x) for x in xs):
        return math.inf
    lo, hi = min(xs), max(xs)
    if hi == lo:
        return 0.0
    return (hi - lo) / lo if lo > 0 else math.inf


def position(x: float, lo: float, hi: float, log: bool) -> float:
    """Where ``x`` lies in ``[lo, hi]`` (0 at lo, 1 at hi) on the box's own scale."""
    if log:
        return (math.log(x) - math.log(lo)) / (math.log(hi) - math.log(lo))
    return (x - lo) / (hi - lo)


def edge_hits(params: Mapping[str, Any], boxes: Mapping[str, tuple[float, float]],
              log: Mapping[str, bool], hard: Sequence[str] = (), edge: float = EDGE) -> list[tuple[str, str]]:
    """The ``(parameter, "low"|"high")`` of every float in ``params`` within ``edge`` of its
    box's edge; the parameters in ``hard`` (whose edges are their own bounds) never hit."""
    out = []
    for p, x in params.items():
        if p not in boxes or p in hard or isinstance(x, (str, bool)):
            continue
        lo, hi = boxes[p]
        u = position(float(x), lo, hi, log.get(p, True))
        if u <= edge:
            out.append((p, "low"))
        elif u >= 1.0 - edge:
            out.append((p, "high"))
    return out


def widen(boxes: Mapping[str, tuple[float, float]], hits: Sequence[tuple[str, str]],
          log: Mapping[str, bool], factor: float = 0.5) -> dict[str, tuple[float, float]]:
    """``boxes`` with every hit side moved out by ``factor`` × the box's width on its own
    scale (a log box 1e-3-1e1, hit low: 1e-5-1e1); the others as they were."""
    out = dict(boxes)
    for p, side in hits:
        lo, hi = out[p]
        if log.get(p, True):
            w = factor * (math.log(hi) - math.log(lo))
            lo, hi = (math.exp(math.log(lo) - w), hi) if side == "low" else (lo, math.exp(math.log(hi) + w))
        else:
            w = factor * (hi - lo)
            lo, hi = (lo - w, hi) if side == "low" else (lo, hi + w)
        out[p] = (lo, hi)
    return out


@dataclass
class Verdict:
    """Whether a search is done, with its evidence."""

    done: bool
    spread: float
    bests: list[float]
    hits: dict[str, list[tuple[str, str]]]
    reason: str


def verdict(bests: Mapping[str, float], params: Mapping[str, Mapping[str, Any]],
            boxes: Mapping[str, tuple[float, float]], log: Mapping[str, bool], hard: Sequence[str] = (),
            tol: float = TOL, edge: float = EDGE, min_restarts: int = 3) -> Verdict:
    """The stopping rule over the restarts' ``bests`` (tag → best objective) and their best
    ``params`` (tag → parameters): done when at least ``min_restarts`` restarts agree within
    ``tol`` and no best is within ``edge`` of an edge of ``boxes``."""
    hits = {t: h for t, p in params.items() if (h := edge_hits(p, boxes, log, hard, edge))}
    s = spread(list(bests.values()))
    if len(bests) < min_restarts:
        return Verdict(False, s, list(bests.values()), hits, f"{len(bests)} restarts, at least {min_restarts} needed")
    if hits:
        return Verdict(False, s, list(bests.values()), hits,
                       "best at a box edge: " + "; ".join(f"{t}: {', '.join(f'{p} {side}' for p, side in h)}"
                                                          for t, h in hits.items()))
    if s > tol:
        return Verdict(False, s, list(bests.values()), hits, f"bests spread {s:.1%} > {tol:.0%}")
    return Verdict(True, s, list(bests.values()), hits, f"bests agree within {s:.1%} (≤ {tol:.0%}); no best at an edge")


def stored_boxes(storage: str | None, name: str) -> dict[str, tuple[float, float]] | None:
    """The boxes the latest generation of restart ``name`` in ``storage`` searches (None: no
    study yet)."""
    import optuna

    if storage is None:
        return None
    names = set(optuna.get_all_study_names(storage))
    g = 0
    if f"{name}.g0" not in names:
        return None
    while f"{name}.g{g + 1}" in names:
        g += 1
    have = optuna.load_study(study_name=f"{name}.g{g}", storage=storage).user_attrs.get("boxes") or {}
    return {p: (float(b[0]), float(b[1])) for p, b in have.items()}


def union(a: Mapping[str, tuple[float, float]], b: Mapping[str, tuple[float, float]]) -> dict[str, tuple[float, float]]:
    """The smallest boxes holding both ``a`` and ``b``, parameter by parameter."""
    out = dict(a)
    for p, (lo, hi) in b.items():
        out[p] = (min(lo, out[p][0]), max(hi, out[p][1])) if p in out else (lo, hi)
    return out


def _rewritten(t: Any, boxes: Mapping[str, tuple[float, float]]) -> Any:
    """Trial ``t`` with each float parameter's distribution set to its box in ``boxes`` (the
    value lies inside: a widened box contains the old one)."""
    import optuna
    from optuna.distributions import FloatDistribution

    dists = dict(t.distributions)
    for p, d in dists.items():
        if p in boxes and isinstance(d, FloatDistribution):
            lo, hi = boxes[p]
            dists[p] = FloatDistribution(min(lo, t.params[p]), max(hi, t.params[p]), log=d.log)
    return optuna.trial.create_trial(params=t.params, distributions=dists, value=t.value, state=t.state,
                                     intermediate_values=t.intermediate_values, user_attrs=t.user_attrs,
                                     system_attrs={})


def open_generation(storage: str | None, name: str, boxes: Mapping[str, tuple[float, float]], sampler: Any,
                    pruner: Any = None, direction: str = "minimize") -> tuple[Any, int]:
    """The study of restart ``name`` in ``storage`` searching ``boxes``, and its generation.

    Generation 0 is ``NAME.g0``. When the latest generation's boxes (its user attribute
    ``boxes``) are not ``boxes`` (widened), generation g + 1 is created holding every trial of
    generation g, their float distributions rewritten to the wider boxes, so the sampler sees the
    whole history in the space it now searches (Optuna's CMA-ES drops a parameter whose
    distribution changes between trials; a fresh study does not). Stopped runs resume from the
    latest generation."""
    import optuna

    names = set(optuna.get_all_study_names(storage)) if storage is not None else set()
    g = 0
    while f"{name}.g{g + 1}" in names:
        g += 1
    want = {p: [float(lo), float(hi)] for p, (lo, hi) in boxes.items()}
    st = optuna.create_study(direction=direction, study_name=f"{name}.g{g}", storage=storage,
                             load_if_exists=True, sampler=sampler, pruner=pruner)
    have = st.user_attrs.get("boxes")
    if have is None:
        st.set_user_attr("boxes", want)
        return st, g
    if have == want or all(p in have and have[p][0] <= lo and hi <= have[p][1] for p, (lo, hi) in want.items()):
        # The same boxes, or narrower ones (a search resumed from its first boxes after a
        # widening): a box is never narrowed, the latest generation goes on.
        return st, g
    old = [t for t in st.get_trials(deepcopy=False)
           if t.state in (optuna.trial.TrialState.COMPLETE, optuna.trial.TrialState.PRUNED)]
    new = optuna.create_study(direction=direction, study_name=f"{name}.g{g + 1}", storage=storage,
                              sampler=sampler, pruner=pruner)
    for k, v in st.user_attrs.items():
        if k != "boxes":
            new.set_user_attr(k, v)
    new.set_user_attr("boxes", want)
    new.add_trials([_rewritten(t, boxes) for t in old])
    return new, g + 1


@dataclass
class Round:
    """One round of a converging search: the trials each restart holds, their bests, the boxes
    searched and the verdict after it."""

    trials: int
    bests: dict[str, float]
    params: dict[str, dict[str, Any]]
    boxes: dict[str, tuple[float, float]]
    verdict: Verdict


def converge(run: Any, restarts: Sequence[Restart], boxes: Mapping[str, tuple[float, float]],
             log: Mapping[str, bool], hard: Sequence[str] = (), round_trials: int = 50, max_trials: int = 1000,
             tol: float = TOL, edge: float = EDGE, on_round: Any = None) -> list[Round]:
    """Runs ``restarts`` in rounds until :func:`verdict` says done or each holds ``max_trials``.

    ``run(restart, boxes, n)`` continues one restart (resumably: from its own storage) until it
    holds ``n`` trials in ``boxes`` and returns its best ``(value, params)`` (``params`` a list
    of parameter sets where a restart holds several studies, each checked against the edges).
    ``on_round(round)``, if given, is called after each round (to write the state so far). Each
    round adds
    ``round_trials`` to every restart; a best at an edge widens that box (:func:`widen`) for
    every restart (they search one space) and the search continues. Returns every round."""
    boxes = dict(boxes)
    rounds: list[Round] = []
    n = 0
    while n < max_trials:
        n = min(n + round_trials, max_trials)
        bests, params = {}, {}
        for r in restarts:
            bests[r.tag], p = run(r, boxes, n)
            if isinstance(p, Mapping):
                params[r.tag] = dict(p)
            else:
                params.update({f"{r.tag}/{i}": dict(x) for i, x in enumerate(p)})
        v = verdict(bests, params, boxes, log, hard, tol, edge, min_restarts=min(3, len(restarts)))
        rounds.append(Round(n, bests, params, dict(boxes), v))
        if on_round is not None:
            on_round(rounds[-1])
        if v.done:
            break
        if v.hits:
            boxes = widen(boxes, sorted({h for hs in v.hits.values() for h in hs}), log)
    return rounds
