"""The Table 5 search space (``ibuvs._table5_space``): every entry of the table changes a run of
the schemes it names and no other's, the boxes hold the shipped configuration inside, and the
shipped first trial takes its units from the controller's prior, never the plant's truth."""

import math
import os
import tomllib
from pathlib import Path

import pytest

from ibuvs import _table5_space as sp
from ibuvs import table5_search as ts

ROOT = Path(__file__).resolve().parents[3]


def _binary() -> bool:
    return bool(os.environ.get("IBUVS_TESTBED") or (ROOT / "target" / "debug" / "testbed").exists()
                or (ROOT / "target" / "release" / "testbed").exists())


def _figures(c: ts.Cell) -> tuple:
    return (c.t, c.final_px, c.speed, c.damped, c.settled, c.period2_nm)


def _values(e: sp.Entry, shipped: dict) -> list:
    """Two values of an entry: a categorical's two choices; a float's shipped value × 1/3 and × 3
    (inside its box)."""
    if e.choices:
        return list(e.choices[:2])
    lo, hi = sp.default_boxes()[e.name]
    x = shipped.get(e.name, math.sqrt(lo * hi) if e.log else (lo + hi) / 2)
    return [min(max(x / 3, lo), hi), min(max(x * 3, lo), hi)] if e.log else [max(x - 0.2, lo), min(x + 0.2, hi)]


@pytest.mark.parametrize("e", [*sp.SPACE, *sp.STUDY_SPACE], ids=lambda e: e.name)
def test_changing_an_entry_changes_the_runs_of_its_schemes_and_only_theirs(e):
    if not _binary():
        pytest.skip("no testbed binary built (cargo build --bin testbed)")
    base = ts.shipped("table5", None, race=False)
    if e.depends is not None:
        base[e.depends[0]] = e.depends[1]
    # Group 1, 3 s (20 s for the criterion, which only moves the convergent time: F converges at 18.7 s).
    duration = 20.0 if e.name == "criterion" else 3.0
    runs = []
    for x in _values(e, base):
        g = {**base, e.name: x}
        text = ts.study_text("table5", {s: g for s in ts.SCHEMES}, (1,), g.get("criterion", "average"))
        runs.append({c.scheme: _figures(c) for c in ts.run_study(text, None, stop_at_convergence=False,
                                                                  duration=duration, groups=(1,))})
    for s in ts.SCHEMES:
        if s in e.schemes:
            assert runs[0][s] != runs[1][s], f"{e.name} did not change {s}'s run: {runs[0][s]}"
        else:
            assert runs[0][s] == runs[1][s], f"{e.name} changed {s}'s run, which the table says it does not enter"


def test_the_boxes_hold_the_shipped_configuration_of_every_protocol_inside():
    boxes = sp.default_boxes()
    for study in ("table5", "table5_split", "table5_1khz"):
        data = tomllib.loads((ROOT / "scenarios" / f"{study}.toml").read_text())
        for s in ts.SCHEMES:
            t = data[s]
            for k in ("k_y", "psi_k_inv", "psi_z_inv", "sigma_threshold", "mu_max", "ddq_r_filter_tau"):
                lo, hi = boxes[k]
                assert lo < t[k] < hi, (study, s, k, t[k])
    # Every float entry has a box, every categorical its choices; every scheme's names are unique.
    for e in sp.SPACE:
        assert (e.low is not None and e.low < e.high) or e.choices, e.name
    assert len({e.name for e in sp.SPACE}) == len(sp.SPACE)


def test_the_units_come_from_the_controllers_prior_not_the_plants_truth():
    study = tomllib.loads((ROOT / "scenarios" / "table5.toml").read_text())
    base = tomllib.loads((ROOT / "scenarios" / f"{study['base']}.toml").read_text())
    fx, fy = base["controller"]["prior"]["intrinsics"][:2]
    v = ts.shipped("table5", None, race=False)
    assert v["image_scale"] == v["error_unit_px"] == pytest.approx(math.sqrt(fx * fy))
    # The implicit law's armature is one number the search draws for every joint: the plant's
    # per-joint armature (0.03 on j1-j3, 0.01 on j4-j6) never enters the study.
    g = {**v, "discretization": "implicit", "prior_armature": 0.02}
    f = tomllib.loads(ts.study_text("table5", {s: g for s in ts.SCHEMES}, (1,)))["ibuvs_f"]
    assert f["prior_armature"] == [0.02] * 6
