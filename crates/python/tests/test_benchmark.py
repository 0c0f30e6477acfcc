"""The benchmark from Python: the same tasks and figures as Rust, a Python controller wrapping the
Rust one scoring the same per-task figures, a Gymnasium policy scored, the report's intervals."""

import numpy as np
import pytest

import ibuvs
from ibuvs.benchmark import Benchmark, PolicyController, benchmark

FIGURES = ("success", "failure", "convergent_time_s", "settled_time_s", "final_error_px", "rms_error_px",
           "effort", "peak_speed_ratio", "velocity_excursion_s", "position_limit_s", "simulated_s")


class Wrapped:
    """A Python controller that calls a Rust one."""

    name = "wrapped"

    def __init__(self, rust: ibuvs.RustController) -> None:
        self.rust = rust

    def update(self, inp):
        return self.rust.update(inp)


def figures(row):
    return {k: row["metrics"][k] for k in FIGURES}


def test_a_python_wrapper_of_the_rust_controller_scores_the_same_figures():
    bm = Benchmark("smoke", 3)
    assert len(bm) == 3 and bm.name == "smoke" and bm.version >= 1
    rust = bm.run("ibuvs_f", 2)
    assert [r["task"] for r in rust] == [0, 1, 2]
    for i, r in enumerate(rust):
        py = bm.score(i, Wrapped(bm.rust_controller(i, "ibuvs_f")))
        assert py["controller"] == "python:wrapped"
        assert figures(py) == figures(r), i
        assert py["factors"] == r["factors"]
    assert any(r["metrics"]["success"] for r in rust)


def test_tasks_are_the_cli_tasks_and_the_report_has_intervals(tmp_path):
    bm = Benchmark("smoke", 4)
    paths = bm.export(str(tmp_path))
    assert len(paths) == 4
    assert open(paths[2]).read() == bm.scenario_text(2)
    assert "benchmark smoke v" in bm.scenario_text(0)
    res = benchmark("smoke", "ibuvs_f", tasks=4, threads=2)
    o = res.report["overall"]
    assert o["tasks"] == 4 and 0.0 <= o["success_ci"][0] <= o["success_rate"] <= o["success_ci"][1] <= 1.0
    factors = {b["factor"] for b in res.report["by_factor"]}
    assert {"setup", "noise_px", "calibration_level", "occluder"} <= factors
    for r in res.rows:
        m = r["metrics"]
        assert m["success"] or m["failure"] in {"setup_error", "watchdog", "controller_failure", "timeout",
                                                 "left_image", "occluded", "joint_limit", "late",
                                                 "did_not_stay", "did_not_converge"}


def test_a_gymnasium_policy_is_scored_and_a_bad_controller_is_refused():
    gym = pytest.importorskip("gymnasium")
    import ibuvs.gym  # noqa: F401

    env = gym.make("ibuvs/EyeToHand-v0")
    zero = PolicyController(lambda obs: np.zeros(env.action_space.shape), env)
    res = benchmark("smoke", zero, tasks=1)
    m = res.rows[0]["metrics"]
    assert res.rows[0]["controller"] == "python:policy"
    assert not m["success"] and m["failure"] is not None  # zero torque: the arm falls
    with pytest.raises(TypeError):
        Benchmark("smoke", 1).score(0, 3.0)
    with pytest.raises(ibuvs.IbuvsError, match="smoke_missing"):
        Benchmark("smoke_missing")


def test_ray_gives_the_rows_of_the_rust_run():
    ray = pytest.importorskip("ray")
    rust = benchmark("smoke", "ibuvs_f", tasks=4, threads=2)
    started = not ray.is_initialized()
    try:
        ray_res = benchmark("smoke", "ibuvs_f", tasks=4, backend="ray", chunk=2)
    finally:
        if started:  # the Ray this test started stops with it (test_sweep starts its own)
            ray.shutdown()
    assert [r["task"] for r in ray_res.rows] == [0, 1, 2, 3]
    assert [figures(r) for r in ray_res.rows] == [figures(r) for r in rust.rows]
    assert ray_res.report["overall"]["successes"] == rust.report["overall"]["successes"]
    with pytest.raises(ValueError, match="backend"):
        benchmark("smoke", "ibuvs_f", tasks=1, backend="dask")
