"""The search space of issue 20's Table 5 searches (items 3 and 4): what the paper leaves
unstated, as Optuna suggestions. Used by :mod:`ibuvs.table5_search` for its trials and when it
rebuilds a storage from a trial CSV."""

from __future__ import annotations

from typing import Any


def suggest_gains(trial: Any, scheme: str | None) -> dict[str, Any]:
    """The gains, units, safeguards and readings of one candidate (``scheme`` None: shared).

    Ranges (log-uniform unless noted), each around the shipped studies' values:
    ``k_y`` 1e-3-30 (controller units; the studies use 0.01-14.8); ``k_s_scale`` 0.05-20 × the
    protocol's K_s vector (its per-joint shape kept); Ψ_d⁻¹ 1e-5-0.1 (on: the issue asks for
    dynamics adaptation wherever the protocol allows it), Ψ_k⁻¹ 1e-3-1, Ψ_z⁻¹ 1e-4-0.1;
    ``image_scale`` 100-5000 px per unit (the prior's 700 inside); Q̂⁺ damping
    ``sigma_threshold`` 1e-5-0.05 and ``mu_max`` 1e-5-0.1; F's α1 0.3-0.95 (uniform); the
    readings: ``reference`` (printed / fractional ẏ_r), ``joint_speed_unit`` (rad/s / deg/s),
    ``gain_argument`` ((66)'s x: ‖Δy‖∞ / ViSP's ‖L⁺e‖∞)."""
    v: dict[str, Any] = {
        "k_y": trial.suggest_float("k_y", 1e-3, 30.0, log=True),
        "k_s_scale": trial.suggest_float("k_s_scale", 0.05, 20.0, log=True),
        "psi_d_inv": trial.suggest_float("psi_d_inv", 1e-5, 0.1, log=True),
        "psi_k_inv": trial.suggest_float("psi_k_inv", 1e-3, 1.0, log=True),
        "psi_z_inv": trial.suggest_float("psi_z_inv", 1e-4, 0.1, log=True),
        "image_scale": trial.suggest_float("image_scale", 100.0, 5000.0, log=True),
        "sigma_threshold": trial.suggest_float("sigma_threshold", 1e-5, 0.05, log=True),
        "mu_max": trial.suggest_float("mu_max", 1e-5, 0.1, log=True),
    }
    if scheme in (None, "ibuvs_f"):
        v["alpha1"] = trial.suggest_float("alpha1", 0.3, 0.95)
        v["reference"] = trial.suggest_categorical("reference", ["printed", "fractional"])
        v["joint_speed_unit"] = trial.suggest_categorical("joint_speed_unit", ["rad/s", "deg/s"])
    if scheme in (None, "ibuvs_aag"):
        v["gain_argument"] = trial.suggest_categorical("gain_argument", ["image_error", "joint_reference"])
    if scheme is None:
        v["criterion"] = trial.suggest_categorical("criterion", ["average", "largest"])
    return v


def suggest_lambdas(trial: Any, scheme: str) -> dict[str, float]:
    """The race's λ: A and F a constant λ 0.02-5 /s; AAG λ(∞) 0.02-5, λ(0) = λ(∞) × 1-20,
    λ'(0) 0.1-100 (log-uniform each)."""
    if scheme == "ibuvs_aag":
        inf = trial.suggest_float("lambda_inf", 0.02, 5.0, log=True)
        return {"lambda_inf": inf, "lambda_zero": inf * trial.suggest_float("lambda_ratio", 1.0, 20.0, log=True),
                "slope_zero": trial.suggest_float("slope_zero", 0.1, 100.0, log=True)}
    return {"lambda": trial.suggest_float("lambda", 0.02, 5.0, log=True)}
