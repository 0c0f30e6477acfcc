"""The gain search (``python -m ibuvs.tune``, issue 20): a tiny scenario search writes its
SQLite storage and CSV and resumes, a constraint violation is recorded as infeasible, the pruner
stops a hopeless trial, a bad ``--param`` is named, a tiny benchmark search writes its best
controller file, and a sequential Ray Tune search gives the local search's trials."""

import csv
import json
import os
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

optuna = pytest.importorskip("optuna")
pytest.importorskip("matplotlib")

import ibuvs  # noqa: E402
from ibuvs.tune import (  # noqa: E402
    BenchmarkObjective,
    ParamError,
    ScenarioObjective,
    Table5Objective,
    main,
    parse_param,
    parse_params,
    toml_dumps,
    tune,
)

KY = "controller.scheme.k_y"
LAM = "controller.scheme.gain.lambda"
ROOT = Path(ibuvs.repo_root()).resolve()


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


def test_import_ibuvs_needs_no_optuna():
    code = "import sys, ibuvs, ibuvs.tune; assert 'optuna' not in sys.modules and 'matplotlib' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_a_scenario_search_writes_its_storage_and_csv_and_resumes(tmp_path):
    args = ["--scenario", "eth_cam2", "--duration", "1.5", "--slices", "3", "--param", f"{KY}=4:30:log",
            "--param", f"{LAM}=0.3:1.5", "--seed", "5", "--pruner", "none", "--out-dir", str(tmp_path), "-q"]
    assert main([*args, "--trials", "3"]) == 0
    db, table = tmp_path / "tune_eth_cam2.db", tmp_path / "tune_eth_cam2_trials.csv"
    assert db.exists() and (tmp_path / "tune_eth_cam2_history.png").exists()
    assert (tmp_path / "tune_eth_cam2_importance.png").exists()
    first = rows(table)
    assert [r["number"] for r in first] == ["0", "1", "2"]
    assert all(r["state"] == "COMPLETE" and float(r["duration_s"]) > 0 for r in first)
    for r in first:
        assert 4 <= float(r[f"params.{KY}"]) <= 30 and 0.3 <= float(r[f"params.{LAM}"]) <= 1.5
        assert {"constraint.stopped", "constraint.speed", "constraint.final_error", "attr.peak_speed_ratio"} <= set(r)
        assert float(r["value"]) == float(r["objective"])  # TPE: the constraints go to the sampler
        assert r["steps"] == "3"
    # The same storage: the study continues, its numbering too, with new start-up points.
    assert main([*args, "--trials", "1"]) == 0
    again = rows(table)
    assert [r["number"] for r in again] == ["0", "1", "2", "3"]
    assert again[:3] == first
    assert again[3][f"params.{KY}"] != first[0][f"params.{KY}"]
    study = optuna.load_study(study_name="eth_cam2", storage=f"sqlite:///{db}")
    assert len(study.trials) == 4


def test_a_constraint_violation_is_recorded_as_infeasible(tmp_path):
    obj = ScenarioObjective("eth_cam2", parse_params([f"{LAM}=0.3:1.5"]), duration=1.0, slices=2,
                            max_speed_ratio=0.01)  # 1 % of the velocity limits: no run keeps it
    res = tune(obj, trials=2, seed=1, pruner="none", out_dir=tmp_path, plots=False, verbose=False)
    assert not res.best_feasible and res.best_number is not None
    for r in rows(res.csv):
        assert r["feasible"] == "False" and float(r["constraint.speed"]) > 0
        assert float(r["constraint.speed"]) == pytest.approx(float(r["attr.peak_speed_ratio"]) / 0.01 - 1)
    for t in res.study.trials:
        assert t.user_attrs["feasible"] is False and t.user_attrs["constraints"][1] > 0
        if hasattr(optuna.Trial, "set_constraint"):  # Optuna 5: the sampler reads these
            assert t.constraints["speed"] > 0
    # The penalty mode (CMA-ES's) tells the value plus the penalty.
    pen = tune(obj, trials=1, seed=1, pruner="none", constraints="penalty", name="penalty", out_dir=tmp_path,
               plots=False, verbose=False)
    t = pen.study.trials[0]
    assert t.value > t.user_attrs["objective"]


def test_the_pruner_stops_a_hopeless_trial(tmp_path):
    # Two trials that converge within the speed limits, then λ = 0.01, still 20 px off at 2 s.
    obj = ScenarioObjective("eth_cam2", parse_params([f"{LAM}=0.01:1.5"]), duration=2.0, slices=4)
    enqueue = [{LAM: 0.8}, {LAM: 0.5}, {LAM: 0.01}]
    res = tune(obj, trials=3, seed=0, enqueue=enqueue, prune_after=2, warmup_steps=2, out_dir=tmp_path,
               plots=False, verbose=False)
    states = [t.state.name for t in res.study.trials]
    assert states == ["COMPLETE", "COMPLETE", "PRUNED"]
    hopeless = rows(res.csv)[2]
    assert hopeless["state"] == "PRUNED" and int(hopeless["steps"]) < 4
    assert float(hopeless["attr.simulated_s"]) < 2.0
    assert res.best_feasible and res.best_params[LAM] in (0.8, 0.5)


def test_a_bad_param_is_named(tmp_path, capsys):
    for text, why in (("k_y=1", "LOW:HIGH"), ("k_y=a:b", "numbers"), ("k_y=3:1", "below"),
                      ("k_y=0:1:log", "LOW > 0"), ("k_y=1:2:cubic", "cubic"), ("=1:2", "KEY=")):
        with pytest.raises(ParamError, match=why) as e:
            parse_param(text)
        assert repr(text) in str(e.value)
    with pytest.raises(ParamError, match="given twice"):
        parse_params([f"{KY}=1:2", f"{KY}=2:3"])
    with pytest.raises(SystemExit) as e:
        main(["--scenario", "eth_cam2", "--param", "k_y=1", "--out-dir", str(tmp_path)])
    assert e.value.code == 2 and "'k_y=1'" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--scenario", "eth_cam2", "--param", "controller.scheme.bogus=1:2", "--out-dir", str(tmp_path)])
    err = capsys.readouterr().err
    assert "--param controller.scheme.bogus" in err and "bogus" in err
    with pytest.raises(SystemExit):
        main(["--suite", "smoke", "--controller", "ibuvs_f", "--param", "gain.lambda=1:2", "--out-dir", str(tmp_path)])
    assert "--param gain.lambda" in capsys.readouterr().err
    assert not (tmp_path / "tune_eth_cam2.db").exists()  # refused before any study


def test_a_benchmark_search_scores_the_controller_file_with_the_trial_values(tmp_path):
    obj = BenchmarkObjective("smoke", "ibuvs_f", parse_params(["scheme.gain.lambda=0.5:2", "scheme.k_y=4:20:log"]),
                             tasks=2, chunk=1, threads=2)
    text = obj.controller_text({"scheme.gain.lambda": 1.5, "scheme.k_y": 9.0})
    data = tomllib.loads(text)
    assert data["controller"]["scheme"]["gain"]["lambda"] == 1.5 and data["controller"]["scheme"]["k_y"] == 9.0
    # ibuvs_f.toml's eye-in-hand overrides of k_y and λ would hide the trial's values there.
    assert "k_y" not in data["eye_in_hand"]["scheme"] and "lambda" not in data["eye_in_hand"]["scheme"]["gain"]
    only = tomllib.loads(BenchmarkObjective("smoke", "ibuvs_f", parse_params(["eye_in_hand.scheme.k_y=1:8"]))
                         .controller_text({"eye_in_hand.scheme.k_y": 3.0}))
    assert only["eye_in_hand"]["scheme"]["k_y"] == 3.0 and only["controller"]["scheme"]["k_y"] == 14.0

    res = tune(obj, trials=2, seed=2, out_dir=tmp_path, verbose=False)
    table = rows(res.csv)
    assert [r["state"] for r in table] == ["COMPLETE", "COMPLETE"]
    for r in table:
        rate = float(r["attr.success_rate"])
        assert r["attr.tasks_scored"] == "2" and r["steps"] == "2"
        assert rate - 0.25 <= float(r["value"]) <= rate  # the time term only breaks ties (w = 1/(2N))
    assert res.best_controller is not None
    best = tomllib.loads(res.best_controller.read_text())
    assert best["controller"]["scheme"]["gain"]["lambda"] == res.best_params["scheme.gain.lambda"]
    bm = ibuvs.Benchmark("smoke", 2)
    again = bm.run(str(res.best_controller), 2)  # the best file is a controller file
    assert sum(r["metrics"]["success"] for r in again) == round(float(table[res.best_number]["attr.success_rate"]) * 2)


def test_controller_and_study_files_survive_the_toml_writer():
    files = sorted((ROOT / "benchmarks" / "controllers").glob("*.toml")) + [ROOT / "scenarios" / "table5.toml"]
    for path in files:
        data = tomllib.loads(path.read_text())
        assert tomllib.loads(toml_dumps(data)) == data, path


def test_a_table5_trial_runs_the_modified_study(tmp_path):
    obj = Table5Objective("table5", parse_params(["scheme.k_y=0.003:0.3:log", "ibuvs_f.alpha1=0.55:0.9"]), duration=1.0)
    study = tomllib.loads(obj.study_text({"scheme.k_y": 0.05, "ibuvs_f.alpha1": 0.7}))
    assert [study[s]["k_y"] for s in ("ibuvs_a", "ibuvs_aag", "ibuvs_f")] == [0.05] * 3
    assert study["ibuvs_f"]["alpha1"] == 0.7 and study["ibuvs_a"]["alpha1"] == 1.0
    fig = obj.figures([{"scheme": "IBUVS-A", "group": "1", "paper_s": "4.0", "convergent_time_s": "5.0", "error": ""},
                       {"scheme": "IBUVS-F", "group": "2", "paper_s": "0.5", "convergent_time_s": "", "error": ""}])
    assert fig.value == pytest.approx(1.0) and fig.attrs["worst_cell"] == "IBUVS-F group 2"  # 1 s run: max(1, |1/0.5 − 1|)
    if not (os.environ.get("IBUVS_TESTBED") or (ROOT / "target" / "debug" / "testbed").exists()):
        pytest.skip("no testbed binary built (cargo build --bin testbed)")
    res = tune(obj, trials=1, seed=0, out_dir=tmp_path, plots=False, verbose=False)
    r = rows(res.csv)[0]
    assert r["state"] == "COMPLETE" and r["attr.cells"] == "21" and float(r["value"]) >= 0.0


def test_ray_tune_gives_the_local_trials(tmp_path):
    pytest.importorskip("ray.tune")
    import ray

    obj = ScenarioObjective("eth_cam2", parse_params([f"{KY}=2:30:log", f"{LAM}=0.01:1.5"]), duration=2.0, slices=4)
    enqueue = [{KY: 14.0, LAM: 0.8}, {KY: 14.0, LAM: 0.5}, {KY: 14.0, LAM: 0.01}]
    got = {}
    for backend in ("local", "ray"):
        res = tune(obj, trials=5, seed=3, startup_trials=2, prune_after=2, enqueue=enqueue, ray=backend == "ray",
                   out_dir=tmp_path / backend, plots=False, verbose=False)
        got[backend] = [(t.number, t.state.name, t.params, t.value, t.intermediate_values, t.user_attrs["constraints"])
                        for t in res.study.trials]
    ray.shutdown()
    assert got["ray"] == got["local"]
    assert "PRUNED" in {t[1] for t in got["local"]}  # the pruning decisions too
    assert json.dumps(got["local"][3][2]) != json.dumps(got["local"][4][2])  # TPE's own trials after the start-up
