"""Convergence by evidence (``ibuvs._restarts``) on a cheap synthetic objective: the stopping
rule (restarts agree within 10 %, no best at a box edge), the edge widening, restarts that share
nothing (their own storages, samplers and seeds) and resume."""

import math

import pytest

optuna = pytest.importorskip("optuna")
pytest.importorskip("cmaes")

from ibuvs import _restarts as rs  # noqa: E402


def test_the_plan_takes_two_samplers_and_different_seeds():
    p = rs.plan(4)
    assert [r.sampler for r in p] == ["tpe", "cmaes", "tpe", "cmaes"]
    assert len({r.seed for r in p}) == 4 and len({r.tag for r in p}) == 4
    with pytest.raises(ValueError):
        rs.plan(3, ["nope"])


def test_the_stopping_rule_needs_three_restarts_agreeing_within_ten_percent_and_no_edge():
    boxes, log = {"x": (1e-3, 1e3), "a": (0.05, 0.99)}, {"x": True, "a": False}
    inside = {"x": 1.0, "a": 0.5}
    params = {t: inside for t in ("r0", "r1", "r2")}
    assert rs.verdict({"r0": 1.0, "r1": 1.05, "r2": 1.09}, params, boxes, log).done
    # 11 % apart: not done; the spread is measured against the lowest best.
    v = rs.verdict({"r0": 1.0, "r1": 1.05, "r2": 1.11}, params, boxes, log)
    assert not v.done and v.spread == pytest.approx(0.11) and "spread" in v.reason
    # Two restarts are not evidence.
    assert not rs.verdict({"r0": 1.0, "r1": 1.0}, {"r0": inside, "r1": inside}, boxes, log).done
    # A best within 5 % of an edge on the log scale: 10^(−3 + 0.29) is 4.8 % of the way up.
    edge = {**params, "r1": {"x": 10 ** (-3 + 0.29), "a": 0.5}}
    v = rs.verdict({"r0": 1.0, "r1": 1.0, "r2": 1.0}, edge, boxes, log)
    assert not v.done and v.hits == {"r1": [("x", "low")]}
    assert not rs.edge_hits({"x": 10 ** (-3 + 0.31)}, boxes, log)  # 5.2 %: inside
    # An edge that is the quantity's own bound (α1 < 1) never counts.
    at_bound = {**params, "r2": {"x": 1.0, "a": 0.985}}
    assert not rs.verdict({"r0": 1.0, "r1": 1.0, "r2": 1.0}, at_bound, boxes, log).done
    assert rs.verdict({"r0": 1.0, "r1": 1.0, "r2": 1.0}, at_bound, boxes, log, hard=["a"]).done


def test_widening_moves_the_hit_side_out_on_the_boxs_own_scale():
    w = rs.widen({"x": (1e-3, 1e1), "a": (0.0, 1.0), "y": (1.0, 2.0)}, [("x", "low"), ("a", "high")],
                 {"x": True, "a": False, "y": True})
    assert w["x"][0] == pytest.approx(1e-5) and w["x"][1] == 1e1
    assert w["a"] == (0.0, 1.5) and w["y"] == (1.0, 2.0)


def _synthetic(storage_dir):
    """A restart runner on f(x, y) = 1 + (log10 x − 3)² + (y − 0.3)²: its minimum (x = 1000) lies
    outside the first box (x ≤ 100), so every restart's best first sits at the high edge."""
    evals = []

    def run(r, boxes, n):
        url = f"sqlite:///{storage_dir / (r.tag + '.db')}"
        st, _ = rs.open_generation(url, f"synthetic_{r.tag}", boxes, None)
        st.sampler = rs.make_sampler(r.sampler, r.seed + 7919 * len(st.trials))

        def f(t):
            x = t.suggest_float("x", *boxes["x"], log=True)
            y = t.suggest_float("y", *boxes["y"])
            evals.append(r.tag)
            return 1.0 + (math.log10(x) - 3.0) ** 2 + (y - 0.3) ** 2

        left = n - len(st.get_trials(states=(optuna.trial.TrialState.COMPLETE,)))
        if left > 0:
            st.optimize(f, n_trials=left)
        return st.best_value, st.best_params

    return run, evals


def test_a_search_whose_best_is_at_an_edge_widens_and_converges(tmp_path):
    optuna.logging.set_verbosity(optuna.logging.WARNING)
    run, evals = _synthetic(tmp_path)
    restarts = rs.plan(3, seed=5)
    boxes, log = {"x": (1e-2, 1e2), "y": (-1.0, 1.0)}, {"x": True, "y": False}
    rounds = rs.converge(run, restarts, boxes, log, round_trials=40, max_trials=400)
    first, last = rounds[0], rounds[-1]
    # First round: every best at the high edge of x (the minimum is outside), so the box widens.
    assert first.verdict.hits and all(("x", "high") in h for h in first.verdict.hits.values())
    assert rounds[1].boxes["x"][1] > 1e2
    # Done by the evidence: the restarts agree within 10 % and no best is at an edge.
    assert last.verdict.done and last.verdict.spread <= 0.10 and not last.verdict.hits
    assert all(abs(math.log10(p["x"]) - 3.0) < 0.5 for p in last.params.values())
    # Each restart ran its own trials in its own storage.
    assert {f.name for f in tmp_path.iterdir()} == {r.tag + ".db" for r in restarts}
    assert all(evals.count(r.tag) == last.trials for r in restarts)
    # Resumable: run again over the same storages, nothing more is evaluated, the same bests.
    n = len(evals)
    again = rs.converge(run, restarts, last.boxes, log, round_trials=last.trials, max_trials=last.trials)
    assert len(evals) == n and again[-1].bests == last.bests


def test_a_widened_generation_holds_the_whole_history_in_the_wider_box(tmp_path):
    url = f"sqlite:///{tmp_path / 'g.db'}"
    st, g = rs.open_generation(url, "s", {"x": (1.0, 10.0)}, optuna.samplers.RandomSampler(seed=1))
    st.optimize(lambda t: t.suggest_float("x", 1.0, 10.0, log=True), n_trials=5)
    same, g1 = rs.open_generation(url, "s", {"x": (1.0, 10.0)}, None)
    assert g1 == 0 and len(same.trials) == 5
    wide, g2 = rs.open_generation(url, "s", {"x": (0.1, 10.0)}, None)
    assert g2 == 1 and [t.value for t in wide.trials] == [t.value for t in st.trials]
    assert all(t.distributions["x"].low == 0.1 for t in wide.trials)
    assert rs.open_generation(url, "s", {"x": (0.1, 10.0)}, None)[1] == 1
    # Resumed from the first (narrower) box, the widened generation goes on: a box never narrows.
    back, g3 = rs.open_generation(url, "s", {"x": (1.0, 10.0)}, None)
    assert g3 == 1 and back.user_attrs["boxes"] == {"x": [0.1, 10.0]}
    assert rs.stored_boxes(url, "s") == {"x": (0.1, 10.0)} and rs.stored_boxes(url, "t") is None
    assert rs.union({"x": (1.0, 10.0)}, {"x": (0.1, 5.0), "y": (0.0, 1.0)}) == {"x": (0.1, 10.0), "y": (0.0, 1.0)}
