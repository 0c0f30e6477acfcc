"""Issue 20's Table 5 searches (``python -m ibuvs.table5_search``): the study a candidate
writes (its gains in every scheme section or one, the fit groups only, the readings), the first
trial being the shipped configuration, the deviation of an unconverged cell, the stopping rule,
and a two-trial race through the testbed binary that writes its trial CSV, plot and summary."""

import csv
import json
import math
import os
import time
import tomllib
from pathlib import Path

import pytest

pytest.importorskip("optuna")
pytest.importorskip("matplotlib")

from ibuvs import table5_search as ts  # noqa: E402

ROOT = Path(__file__).resolve().parents[3]


def test_a_shared_candidate_writes_every_scheme_and_the_fit_groups_only():
    g = {"k_y": 0.2, "k_s_scale": 2.0, "image_scale": 900.0, "alpha1": 0.7, "reference": "fractional",
         "joint_speed_unit": "deg/s", "gain_argument": "joint_reference", "criterion": "largest"}
    base = tomllib.loads((ROOT / "scenarios" / "table5.toml").read_text())
    study = tomllib.loads(ts.study_text("table5", {s: g for s in ts.SCHEMES}, ts.FIT_GROUPS, "largest"))
    assert study["criterion"] == "largest"
    assert [x["paper_s"] for x in study["groups"]] == [base["groups"][i - 1]["paper_s"] for i in ts.FIT_GROUPS]
    for s in ts.SCHEMES:
        assert study[s]["k_y"] == 0.2 and study[s]["image_scale"] == 900.0
        assert study[s]["k_s"] == [2.0 * k for k in base[s]["k_s"]]
        assert study[s]["joint_speed_unit"] == "deg/s"
    # α1 is F's alone; (66)'s argument is AAG's alone (refused on a constant gain).
    assert study["ibuvs_a"]["alpha1"] == 1.0 and study["ibuvs_f"]["alpha1"] == 0.7
    assert study["ibuvs_aag"]["gain_argument"] == "joint_reference"
    assert "gain_argument" not in study["ibuvs_a"] and "gain_argument" not in study["ibuvs_f"]
    # ẏ_r's reading is F's (for α1 = 1 both forms are one law); its base value stays elsewhere.
    assert study["ibuvs_f"]["reference"] == "fractional" and "reference" not in study["ibuvs_a"]
    # (66)'s error unit goes into AAG's gain table; the implicit law and its armature are F's.
    g2 = {**g, "error_unit_px": 30.0, "discretization": "implicit", "prior_armature": 0.02}
    study = tomllib.loads(ts.study_text("table5", {s: g2 for s in ts.SCHEMES}, ts.FIT_GROUPS))
    assert study["ibuvs_aag"]["gain"]["error_unit_px"] == 30.0 and "error_unit_px" not in study["ibuvs_a"]["gain"]
    assert study["ibuvs_f"]["discretization"] == "implicit" and study["ibuvs_f"]["prior_armature"] == [0.02] * 6
    assert "discretization" not in study["ibuvs_a"] and "prior_armature" not in study["ibuvs_aag"]


def test_the_first_trial_is_the_shipped_configuration():
    v = ts.shipped("table5", None, race=False)
    study = tomllib.loads((ROOT / "scenarios" / "table5.toml").read_text())
    a = study["ibuvs_a"]
    assert v["k_y"] == a["k_y"] and v["k_s_scale"] == 1.0 and v["sigma_threshold"] == a["sigma_threshold"]
    assert v["image_scale"] == 700.0  # "prior": √(fx·fy) of table5_base's prior, never the C920's
    assert v["error_unit_px"] == 700.0 and v["discretization"] == "explicit" and "prior_armature" not in v
    assert (v["reference"], v["joint_speed_unit"], v["gain_argument"], v["criterion"]) == \
        ("printed", "rad/s", "image_error", "average")
    r = ts.shipped("table5", "ibuvs_aag", race=True)
    g = study["groups"][0]["aag"]
    assert r["lambda_inf"] == g[0] and r["lambda_inf"] * r["lambda_ratio"] == pytest.approx(g[1])


def test_an_unconverged_cell_counts_the_cap_and_the_way_left():
    c = ts.Cell(group=1, scheme="ibuvs_f", paper_s=4.0, t=None, initial_px=100.0, final_px=10.0 * math.sqrt(10.0),
                stopped=False, damped=1.0, speed=0.1)
    assert c.deviation(2.0, 10.0) == pytest.approx(1.5)  # cap − 1 + half the log-way from 100 to 10 px
    c.t = 6.0
    assert c.deviation(2.0, 10.0) == pytest.approx(0.5)


def test_the_stopping_rule_needs_the_minimum_and_a_stale_last_third():
    log = ts.SearchLog({"a": [3.0, 2.0, 1.0] + [1.5] * 3})
    assert not log.converged(10) and log.converged(6) and log.last_improvement() == 2
    log.values["a"].append(0.5)  # a new best in the last third
    assert not log.converged(6) and log.last_improvement() == 6
    log.values["b"] = [1.0] * 7  # every study must be stale
    assert not log.converged(6) and log.last_improvement() == 6


def test_a_two_trial_race_writes_its_files(tmp_path):
    if not (os.environ.get("IBUVS_TESTBED") or (ROOT / "target" / "debug" / "testbed").exists()
            or (ROOT / "target" / "release" / "testbed").exists()):
        pytest.skip("no testbed binary built (cargo build --bin testbed)")
    assert ts.main(["--protocol", "hold", "--search", "race", "--min-trials", "2", "--max-trials", "2",
                    "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader((tmp_path / "hold_race_trials.csv").open()))
    assert len(rows) == 6 and {r["study"] for r in rows} == set(ts.SCHEMES)
    summary = json.loads((tmp_path / "hold_race.json").read_text())
    assert summary["trials"] == 2 and set(summary["compare"]) == {"table5_start", "eth_cam2"}
    # Trial 0 is the shipped configuration: IBUVS-A group 1 converges under the paper's protocol.
    a0 = next(r for r in rows if r["study"] == "ibuvs_a" and r["trial"] == "0")
    assert float(a0["convergent_time_s"]) < ts.RACE_DURATION and a0["feasible"] == "True"
    assert (tmp_path / "hold_race_progress.png").stat().st_size > 0
    assert set(summary["importance"]) == set(ts.SCHEMES)


def _fake_runs(calls):
    """A stand-in for ``testbed table5``: each scheme's group-1 run converges in 1/λ s."""

    def run(text, cap, stop_at_convergence=True, duration=None, groups=ts.FIT_GROUPS):
        calls.append(text)
        study = tomllib.loads(text)
        g = study["groups"][0]
        lam = {"ibuvs_a": g["a_lambda"], "ibuvs_aag": g["aag"][0], "ibuvs_f": g["f_lambda"]}
        return [ts.Cell(group=1, scheme=s, paper_s=g["paper_s"], t=1.0 / lam[s], initial_px=100.0, final_px=1.0,
                        stopped=False, damped=0.5, speed=0.5) for s in ts.SCHEMES]

    return run


def test_a_search_in_a_storage_resumes_where_it_stopped(tmp_path, monkeypatch):
    calls: list[str] = []
    monkeypatch.setattr(ts, "run_study", _fake_runs(calls))
    url = f"sqlite:///{tmp_path / 'hold_race.db'}"
    first = ts.search("hold", "race", 20, min_trials=100, max_trials=3, cap=2.0, storage=url)
    assert first["trials"] == 3 and first["resumed_at"] == 0 and first["stop"].startswith("max_trials")
    again = ts.search("hold", "race", 20, min_trials=100, max_trials=5, cap=2.0, storage=url)
    assert again["resumed_at"] == 3 and again["trials"] == 5 and len(calls) == 5
    rows, before = again["log"].rows, first["log"].rows
    assert [r["trial"] for r in rows] == [n for n in range(5) for _ in ts.SCHEMES]
    # The stored trials come back with their values, parameters and figures.
    assert rows[:9] == before
    assert all(r["feasible"] is True and r["convergent_time_s"] == r["value"] for r in rows)
    # Trial 0 is still the shipped configuration, enqueued once.
    shipped = ts.shipped("table5", "ibuvs_a", race=True)
    assert rows[0]["params_lambda"] == shipped["lambda"]
    # A storage that already holds max_trials runs nothing more, and reports the same bests.
    done = ts.search("hold", "race", 20, min_trials=100, max_trials=5, cap=2.0, storage=url)
    assert len(calls) == 5 and done["trials"] == 5 and done["best"] == again["best"]
    assert done["search_wall_s"] >= again["search_wall_s"] >= first["search_wall_s"] > 0.0
    # Importances over the stored trials: one per searched parameter, normalised.
    imp = done["importance"]["ibuvs_a"]
    assert set(imp) == {k[len("params_"):] for k in rows[0] if k.startswith("params_")}
    assert min(imp.values()) >= 0.0 and sum(imp.values()) == pytest.approx(1.0, abs=1e-3)


def test_a_search_stopped_by_hand_keeps_its_trials_and_its_time(tmp_path, monkeypatch):
    calls: list[str] = []
    fake = _fake_runs(calls)

    def run(*args, **kwargs):
        if len(calls) == 3:
            raise KeyboardInterrupt  # Ctrl-C during the fourth trial's runs
        time.sleep(0.05)
        return fake(*args, **kwargs)

    monkeypatch.setattr(ts, "run_study", run)
    url = f"sqlite:///{tmp_path / 'hold_race.db'}"
    with pytest.raises(KeyboardInterrupt):
        ts.search("hold", "race", 20, min_trials=100, max_trials=10, cap=2.0, storage=url)
    monkeypatch.setattr(ts, "run_study", fake)
    # Resumed without new trials: the three finished trials and the time they took are stored.
    done = ts.search("hold", "race", 20, min_trials=100, max_trials=3, cap=2.0, storage=url)
    assert done["resumed_at"] == 3 and done["trials"] == 3 and len(calls) == 3
    assert done["search_wall_s"] >= 0.1


def test_the_comparisons_run_each_studys_best_feasible_trial(monkeypatch):
    rows = [{"trial": 0, "study": "ibuvs_a", "value": 2.0, "feasible": True, "params_lambda": 0.5},
            {"trial": 1, "study": "ibuvs_a", "value": 1.0, "feasible": False, "params_lambda": 1.0},
            {"trial": 2, "study": "ibuvs_a", "value": 1.5, "feasible": True, "params_lambda": 0.7},
            {"trial": 3, "study": "ibuvs_a", "value": 1.5, "feasible": True, "params_lambda": 0.9},
            {"trial": 0, "study": "ibuvs_f", "value": 3.0, "feasible": False, "params_lambda": 2.0}]
    feas = ts.best_feasible(rows, ["ibuvs_a", "ibuvs_f"])
    # The lowest feasible value, the earlier trial of a tie (as Optuna's best); None where none held.
    assert feas == {"ibuvs_a": {"value": 1.5, "trial": 2, "params": {"lambda": 0.7}}, "ibuvs_f": None}
    best = {s: {"value": 1.0, "trial": 1, "params": ts.shipped("table5", s, race=True)} for s in ts.SCHEMES}
    best["ibuvs_a"]["params"]["lambda"] = 1.0
    feasible = {**feas, "ibuvs_aag": None}
    feasible["ibuvs_a"]["params"] = {**best["ibuvs_a"]["params"], "lambda": 0.7}
    result = {"protocol": "hold", "search": "race", "best": best, "best_feasible": feasible}
    c = ts.chosen(result)
    assert (c["ibuvs_a"]["trial"], c["ibuvs_a"]["feasible"]) == (2, True)
    assert (c["ibuvs_f"]["trial"], c["ibuvs_f"]["feasible"]) == (1, False)
    # The race comparison runs λ 0.7 (the feasible trial's), not the best's 1.0.
    calls: list[str] = []
    monkeypatch.setattr(ts, "run_study", _fake_runs(calls))
    ts.race_compare(result)
    assert len(calls) == 2 and all(tomllib.loads(t)["groups"][0]["a_lambda"] == 0.7 for t in calls)


def test_a_storage_rebuilt_from_the_trial_csv_resumes_as_the_original(tmp_path, monkeypatch):
    calls: list[str] = []
    monkeypatch.setattr(ts, "run_study", _fake_runs(calls))
    orig, rebuilt, out = (f"sqlite:///{tmp_path / 'orig.db'}", f"sqlite:///{tmp_path / 'rebuilt.db'}",
                          tmp_path / "out")
    # Past TPE's 20 start-up trials, so that the resumed trials are the model's, not random.
    ts.write_outputs(ts.search("hold", "race", 20, min_trials=100, max_trials=24, cap=2.0, storage=orig), out)
    assert ts.rebuild_storage("hold", "race", 20, out, rebuilt) == 24
    # The rebuilt storage writes the same CSV, byte for byte, and holds the same bests.
    again = ts.search("hold", "race", 20, min_trials=100, max_trials=24, cap=2.0, storage=rebuilt)
    assert len(calls) == 24 and again["resumed_at"] == 24
    ts.write_outputs(dict(again), tmp_path / "again")
    assert (tmp_path / "again" / "hold_race_trials.csv").read_bytes() == (out / "hold_race_trials.csv").read_bytes()
    assert again["best"] == json.loads((out / "hold_race.json").read_text())["best"]
    # Both continue with the same trials: the sampler sees what it saw in the original storage.
    cont = ts.search("hold", "race", 20, min_trials=100, max_trials=28, cap=2.0, storage=orig)
    cont2 = ts.search("hold", "race", 20, min_trials=100, max_trials=28, cap=2.0, storage=rebuilt)

    def strip(rows):
        return [{k: v for k, v in r.items() if k not in ("wall_s", "cpu_s", "search_process_cpu_s")} for r in rows]

    assert len(calls) == 32 and strip(cont2["log"].rows) == strip(cont["log"].rows)
    assert cont2["search_wall_s"] > again["search_wall_s"]
    # A storage is rebuilt once, with the seed it was searched with, from rows in trial order.
    with pytest.raises(ValueError, match="already holds trials"):
        ts.rebuild_storage("hold", "race", 20, out, rebuilt)
    with pytest.raises(ValueError, match=r"hold_race\.json: seed 20 was searched, --seed is 21"):
        ts.rebuild_storage("hold", "race", 21, out, f"sqlite:///{tmp_path / 'x.db'}")
    lines = (out / "hold_race_trials.csv").read_text().splitlines()
    (out / "hold_race_trials.csv").write_text("\n".join([lines[0], lines[4], *lines[1:4], *lines[5:]]) + "\n")
    with pytest.raises(ValueError, match=r"hold_race_trials\.csv: row 2: trial '1' of ibuvs_a, expected 0"):
        ts.rebuild_storage("hold", "race", 20, out, f"sqlite:///{tmp_path / 'y.db'}")


def _fake_full_runs(calls):
    """A stand-in for ``testbed table5`` that behaves as the binary does with respect to the
    duration: every run converges at 1 s; stopped at convergence it ends there, else it runs to
    ``duration`` (the study's when None), and after 2 s its error rises above the threshold again
    and its joint speed peaks at 1.5 × the limit (what a controller does after convergence)."""

    def run(text, cap, stop_at_convergence=True, duration=None, groups=ts.FIT_GROUPS):
        calls.append({"cap": cap, "stop_at_convergence": stop_at_convergence, "duration": duration})
        study = tomllib.loads(text)
        end = 1.0 if stop_at_convergence else (duration or study["duration"])
        late = end > 2.0
        return [ts.Cell(group=groups[i], scheme=s, paper_s=g["paper_s"][k], t=1.0, initial_px=100.0,
                        final_px=20.0 if late else 5.0, stopped=False, damped=0.0,
                        speed=1.5 if late else 0.5, settled=None if late else 1.0, simulated_s=end)
                for i, g in enumerate(study["groups"]) for k, s in enumerate(ts.SCHEMES)]

    return run


def test_held_out_and_race_comparison_runs_are_run_to_the_end_and_judged_over_all_of_it(monkeypatch):
    calls: list[dict] = []
    monkeypatch.setattr(ts, "run_study", _fake_full_runs(calls))
    duration = ts.study_duration("table5")
    shared = {"protocol": "hold", "study": "table5", "search": "shared",
              "best": {"shared": {"value": 0.1, "trial": 0, "params": ts.shipped("table5", None, race=False)}}}
    h = ts.held_out(shared)
    # Run to the study's full duration: no cap, no stop at convergence.
    assert calls == [{"cap": None, "stop_at_convergence": False, "duration": duration}]
    assert h["full_duration"] and all(r["simulated_s"] == duration for r in h["cells"])
    # What the runs did after converging is judged: over the limit and back above the threshold.
    assert not h["feasible"] and h["peak_speed_ratio"] == 1.5 and h["not_staying_below"] == 21
    race = {"protocol": "hold", "study": "table5", "search": "race",
            "best": {s: {"value": 1.0, "trial": 0, "params": ts.shipped("table5", s, race=True)} for s in ts.SCHEMES}}
    calls.clear()
    c = ts.race_compare(race)
    assert calls == [{"cap": None, "stop_at_convergence": False, "duration": duration}] * 2
    for start in ("table5_start", "eth_cam2"):
        assert c[start]["winner"] is None  # converged at 1 s, but none held its constraints to the end
        assert all(r["full_duration"] and not r["feasible"] for r in c[start]["runs"].values())


def test_judge_needs_every_constraint_over_the_whole_run():
    ok = ts.Cell(group=1, scheme="ibuvs_a", paper_s=4.0, t=3.0, initial_px=100.0, final_px=2.0, stopped=False,
                 damped=0.0, speed=0.9, settled=3.0, simulated_s=49.5, period2_nm=0.0)
    assert ts.judge(ok, 10.0, 49.5)["feasible"]
    for change in ({"simulated_s": 3.0}, {"stopped": True}, {"speed": 1.01}, {"settled": 7.0}, {"settled": None},
                   {"period2_nm": 2e-3}, {"t": None, "settled": None}):
        bad = ts.Cell(**{**ok.__dict__, **change})
        assert not ts.judge(bad, 10.0, 49.5)["feasible"], change
    assert ts.period2_amplitude("j3@update=3.7e-2/3.9e-2;j6@update=-/2.6e-3") == pytest.approx(3.9e-2)
    assert ts.period2_amplitude("") == 0.0


def test_a_real_run_stopped_at_convergence_is_told_from_one_run_to_the_end():
    if not (os.environ.get("IBUVS_TESTBED") or (ROOT / "target" / "debug" / "testbed").exists()
            or (ROOT / "target" / "release" / "testbed").exists()):
        pytest.skip("no testbed binary built (cargo build --bin testbed)")
    text = ts.study_text("table5", {}, (1,))
    thr = ts._threshold("table5")
    # Group 1's IBUVS-A converges in about 4 s (paper 3.85 s); 6 s is past it.
    full = ts.run_judged(text, (1,), thr, 6.0)
    assert all(j["simulated_s"] == pytest.approx(6.0) and j["full_duration"] for _, j in full)
    early = ts.run_study(text, None, stop_at_convergence=True, duration=6.0, groups=(1,))
    a = next(c for c in early if c.scheme == "ibuvs_a")
    assert a.t is not None and a.simulated_s < 6.0 and not ts.judge(a, thr, 6.0)["full_duration"]


def _fake_fits(calls):
    """A stand-in for ``testbed table5`` on fit studies: every cell converges at the paper's time
    × (1 + 0.2·|log10(k_y / 0.01)|), so the objective is 0.2·|log10(k_y / 0.01)| (k_y read from
    IBUVS-A's section)."""

    def run(text, cap, stop_at_convergence=True, duration=None, groups=ts.FIT_GROUPS):
        calls.append(groups)
        study = tomllib.loads(text)
        f = 1.0 + 0.2 * abs(math.log10(study["ibuvs_a"]["k_y"] / 0.01))
        return [ts.Cell(group=groups[i], scheme=s, paper_s=g["paper_s"][k], t=f * g["paper_s"][k], initial_px=100.0,
                        final_px=5.0, stopped=False, damped=0.0, speed=0.5, settled=f * g["paper_s"][k], simulated_s=1.0)
                for i, g in enumerate(study["groups"]) for k, s in enumerate(ts.SCHEMES)]

    return run


def test_a_converging_search_runs_independent_restarts_with_pruning_and_resumes(tmp_path, monkeypatch):
    calls: list = []
    monkeypatch.setattr(ts, "run_study", _fake_fits(calls))
    out, db = tmp_path / "out", tmp_path / "db"
    r = ts.converge_search("hold", "shared", 3, ("tpe", "cmaes"), 20, db, round_trials=12, max_trials=24,
                           pruner="halving", out_dir=out)
    tags = [x["tag"] for x in r["restarts"]]
    assert tags == ["r0_tpe", "r1_cmaes", "r2_tpe"] and len({x["seed"] for x in r["restarts"]}) == 3
    # Each its own storage and trial CSV; every restart holds the round's trials.
    assert sorted(p.name for p in db.iterdir()) == sorted(f"hold_shared_{t}.db" for t in tags)
    assert all((out / f"hold_shared_{t}_trials.csv").exists() for t in tags)
    assert all(x["trials"] == r["rounds"][-1]["trials"] for x in r["restarts"])
    # Multi-fidelity: some trials stopped after fewer than the four fit groups, and are counted.
    assert sum(x["pruned"] for x in r["restarts"]) > 0 and any(g != (7,) for g in calls)
    assert sum(1 for g in calls if g == (1,)) > sum(1 for g in calls if g == (7,))
    # The verdict is stated with each restart's best beside the others.
    saved = json.loads((out / "hold_shared_restarts.json").read_text())
    assert saved["rounds"][-1]["bests"] == {x["tag"]: x["objective"] for x in r["restarts"]}
    assert isinstance(saved["done"], bool) and saved["reason"]
    # Resumed over the same storages: nothing is run again.
    n = len(calls)
    again = ts.converge_search("hold", "shared", 3, ("tpe", "cmaes"), 20, db, round_trials=24, max_trials=24,
                               pruner="halving", out_dir=out)
    assert len(calls) == n and again["rounds"][-1]["bests"] == r["rounds"][-1]["bests"]
    # The best restart judged to the end from the file its last round left.
    full: list[dict] = []
    monkeypatch.setattr(ts, "run_study", _fake_full_runs(full))
    judged = ts.judge_restarts(out / "hold_shared_restarts.json")
    best = min(r["restarts"], key=lambda x: x["objective"])
    assert judged["best_restart"] == best["tag"]
    assert full == [{"cap": None, "stop_at_convergence": False, "duration": ts.study_duration("table5")}]
    assert judged["held_out"]["full_duration"] and "held_out" in json.loads((out / "hold_shared_restarts.json").read_text())
    page = tmp_path / "page.md"
    page.write_text("# Page\n\ntext\n")
    ts.write_results_section(page, out)
    ts.write_results_section(page, out)  # rewritten in place, not appended twice
    text = page.read_text()
    assert text.count(ts.REPORT_BEGIN) == 1 and "| hold | shared | r1_cmaes | cmaes |" in text
    assert "restarts agree: " in text and "every run to its 49.5 s" in text
