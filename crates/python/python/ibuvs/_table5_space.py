"""The search space of the Table 5 searches: every unit, reading and gain the three schemes'
runs depend on, in one table (:data:`SPACE`), and the Optuna suggestions drawn from it.

Each :class:`Entry` names the scheme sections it enters (A, AAG, F), where it is written in a
study's scheme section, its box (log-uniform unless ``log`` is False) and why the box is what it
is. ``tests/test_table5_space.py`` checks, entry by entry, that changing the value changes a run.
A box a search finds its best near (within 5 % of an edge on its own scale) is widened by
:func:`ibuvs._restarts.widen` and the search continues; ``hard`` edges are the quantity's own
bounds (α1 in (0, 1)), never widened.

Calibration-free: every number here is one the search chooses for the controller (its image
unit, (66)'s error unit, its prior armature for the implicit law), never the plant's truth; the
shipped first trial takes each from the controller's prior (the prior's nominal focal length,
700 px), not from the simulated camera or arm.

What the runs also depend on but the space holds fixed (:data:`HELD`): set-up facts, not gains
(the depth bounds of the room, the stale-pixel age, the observer switch), and the warning level,
which changes no command."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

A, AAG, F = "ibuvs_a", "ibuvs_aag", "ibuvs_f"
ALL = (A, AAG, F)


@dataclass(frozen=True)
class Entry:
    """One searched quantity.

    Attributes:
        name: the Optuna parameter name.
        schemes: the scheme sections whose runs it enters.
        key: where it goes in a scheme section (``gain.error_unit_px``: the gain table's key);
            ``k_s_scale`` multiplies the protocol's K_s vector.
        low, high: the box (floats); None for a categorical.
        choices: a categorical's values.
        log: log-uniform (else uniform).
        hard: the box's edges are the quantity's own bounds (never widened).
        depends: ``(parameter, value)``: drawn only where that parameter has that value.
        what: what it is and why its box.
    """

    name: str
    schemes: tuple[str, ...]
    key: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] = ()
    log: bool = True
    hard: bool = False
    depends: tuple[str, str] | None = None
    what: str = ""


#: Every searched quantity (the order is the suggestion order).
SPACE: tuple[Entry, ...] = (
    Entry("k_y", ALL, "k_y", 1e-4, 100.0,
          what="K_y = k_y·I of (36), in the controller's image unit; the studies ship 0.01-14.8"),
    Entry("k_s_scale", ALL, "k_s", 0.01, 100.0,
          what="a factor on the protocol's K_s vector of (36) (its per-joint shape kept)"),
    Entry("psi_d_inv", ALL, "psi_d_inv", 1e-6, 0.3,
          what="Ψ_d⁻¹ of (44), the dynamics adaptation rate"),
    Entry("psi_k_inv", ALL, "psi_k_inv", 1e-4, 10.0, what="Ψ_k⁻¹ of (45), the kinematic adaptation rate"),
    Entry("psi_z_inv", ALL, "psi_z_inv", 1e-5, 1.0, what="Ψ_z⁻¹ of (46), the depth adaptation rate"),
    Entry("image_scale", ALL, "image_scale", 10.0, 1e5,
          what="pixels per controller image unit (the prior's 700 px inside); the law runs on y / unit"),
    Entry("sigma_threshold", ALL, "sigma_threshold", 1e-6, 0.5,
          what="Q̂⁺ damping (34): the singular value below which it damps"),
    Entry("mu_max", ALL, "mu_max", 1e-6, 1.0, what="Q̂⁺ damping (34): the largest damping factor"),
    Entry("ddq_r_filter_tau", ALL, "ddq_r_filter_tau", 1e-3, 1.0,
          what="time constant of the q̈_r filter (s) the regressor of (36) reads"),
    Entry("alpha1", (F,), "alpha1", 0.05, 0.99, log=False, hard=True,
          what="α1 of (36), 0 < α1 < 1 (α2 = 2α1/(1 + α1)); its edges are the law's own"),
    Entry("reference", (F,), "reference", choices=("printed", "fractional"),
          what="ẏ_r of (31): as printed, or ẏ_d − λ sig(Δy)^α1 (for α1 = 1, A and AAG, one law)"),
    Entry("joint_speed_unit", ALL, "joint_speed_unit", choices=("rad/s", "deg/s"),
          what="the unit of s_q in K_s sig(s_q)^α2 (for α2 = 1, A and AAG, a factor of 57.3 on K_s)"),
    Entry("discretization", (F,), "discretization", choices=("explicit", "implicit"),
          what="the fractional terms of (36): the paper's literal explicit law or backward Euler "
               "(for α = 1, A and AAG, both are the same law)"),
    Entry("prior_armature", (F,), "prior_armature", 1e-4, 1.0, depends=("discretization", "implicit"),
          what="the controller's belief of every joint's rotor inertia (kg·m², one number for all six: "
               "no per-joint shape from the plant), read by the implicit law only"),
    Entry("gain_argument", (AAG,), "gain_argument", choices=("image_error", "joint_reference"),
          what="x of (66): ‖Δy‖∞ / error unit (the paper's sentence) or ViSP's ‖L⁺e‖∞"),
    Entry("error_unit_px", (AAG,), "gain.error_unit_px", 1.0, 1e4, depends=("gain_argument", "image_error"),
          what="the unit of x in (66) (px); the paper states none; the prior's 700 px inside"),
)

#: Study-level options a shared search also draws (not a scheme's).
STUDY_SPACE: tuple[Entry, ...] = (
    Entry("criterion", ALL, "criterion", choices=("average", "largest"),
          what="the convergence criterion: the average or the largest feature error below the threshold"),
)

#: What the runs depend on that the space holds at the study's value, and why.
HELD: dict[str, str] = {
    "depth_min, depth_max": "the room's depth bounds on ẑ (m): a set-up fact, not a gain",
    "max_pixel_age": "stale-pixel age (s); above the 30 Hz frame period it changes nothing in these runs",
    "predict_pixels": "the observer switch: off (every update has a fresh frame, the paper has no observer)",
    "residual_warning": "a warning level: it changes no command",
    "λ (per group)": "the paper's, per group (Table 5); free in the race only (suggest_lambdas)",
}

#: A box per float entry: (low, high).
Boxes = Mapping[str, tuple[float, float]]


def default_boxes() -> dict[str, tuple[float, float]]:
    """Every float entry's shipped box."""
    return {e.name: (float(e.low), float(e.high)) for e in SPACE if e.low is not None}


def entry(name: str) -> Entry:
    """The entry called ``name``."""
    return next(e for e in (*SPACE, *STUDY_SPACE) if e.name == name)


def _draw(trial: Any, e: Entry, boxes: Boxes) -> Any:
    if e.choices:
        return trial.suggest_categorical(e.name, list(e.choices))
    lo, hi = boxes.get(e.name, (e.low, e.high))
    return trial.suggest_float(e.name, float(lo), float(hi), log=e.log)


def suggest_gains(trial: Any, scheme: str | None, boxes: Boxes | None = None) -> dict[str, Any]:
    """The gains, units, safeguards and readings of one candidate (``scheme`` None: shared by
    the three schemes, with the study's criterion): every :data:`SPACE` entry that enters the
    scheme (or any scheme, shared), in ``boxes`` where given (widened), else the entry's box."""
    boxes = boxes or {}
    v: dict[str, Any] = {}
    for e in SPACE:
        if scheme is not None and scheme not in e.schemes:
            continue
        if e.depends is not None and v.get(e.depends[0]) != e.depends[1]:
            continue
        v[e.name] = _draw(trial, e, boxes)
    if scheme is None:
        for e in STUDY_SPACE:
            v[e.name] = _draw(trial, e, boxes)
    return v


def apply(template: dict[str, Any], gains: Mapping[str, Any], scheme: str) -> None:
    """Writes ``gains`` into one scheme section of a study: each :data:`SPACE` entry where it
    enters this scheme (``k_s_scale`` multiplies K_s, ``prior_armature`` one number for every
    joint, ``gain.KEY`` into the gain table); the race's λ's and the study's criterion are not
    a section's. A key of no entry is written as it is (a scheme key the caller names)."""
    known = {e.name: e for e in SPACE}
    lam = ("lambda", "lambda_inf", "lambda_ratio", "slope_zero", "criterion")
    for k, x in gains.items():
        e = known.get(k)
        if k in lam:
            continue
        if e is None:
            template[k] = x
        elif scheme not in e.schemes:
            continue
        elif k == "k_s_scale":
            template["k_s"] = [float(x) * float(k_s) for k_s in template["k_s"]]
        elif k == "prior_armature":
            template["prior_armature"] = [float(x)] * len(template["k_s"])
        elif e.key.startswith("gain."):
            template.setdefault("gain", {})[e.key[len("gain."):]] = x
        else:
            template[e.key] = x


def suggest_lambdas(trial: Any, scheme: str) -> dict[str, float]:
    """The race's λ: A and F a constant λ 0.02-5 /s; AAG λ(∞) 0.02-5, λ(0) = λ(∞) × 1-20,
    λ'(0) 0.1-100 (log-uniform each)."""
    if scheme == "ibuvs_aag":
        inf = trial.suggest_float("lambda_inf", 0.02, 5.0, log=True)
        return {"lambda_inf": inf, "lambda_zero": inf * trial.suggest_float("lambda_ratio", 1.0, 20.0, log=True),
                "slope_zero": trial.suggest_float("slope_zero", 0.1, 100.0, log=True)}
    return {"lambda": trial.suggest_float("lambda", 0.02, 5.0, log=True)}
