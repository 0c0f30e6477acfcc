"""Ray sweeps: the rows of testbed sweep for the same specification and seeds."""

import csv
import io

import pytest

import ibuvs
import ibuvs.sweep
from conftest import run_cli

SPEC = ["--param", "k_y=10,14", "--monte-carlo", "4", "--camera-sigma-m", "0.01",
        "--camera-sigma-rad", "0.005", "--noise-px", "0.3", "--duration", "0.5"]


def rows(text):
    return [{k: v for k, v in r.items() if k not in ibuvs.sweep.WALL_CLOCK_COLUMNS}
            for r in csv.DictReader(io.StringIO(text))]


def test_ray_sweep_rows_are_testbed_sweeps(tmp_path):
    ray = pytest.importorskip("ray")
    cli_csv = tmp_path / "cli.csv"
    run_cli("sweep", "--scenario", "eth_cam2", *SPEC, "--csv", str(cli_csv))
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    try:
        plan = ibuvs.sweep.plan("eth_cam2", ["k_y=10,14"], monte_carlo=4, camera_sigma_m=0.01,
                                camera_sigma_rad=0.005, noise_px=0.3, duration=0.5)
        assert len(plan) == 8 and plan.seeds == [2, 3, 4, 5] * 2
        py_csv = tmp_path / "ray.csv"
        lines = ibuvs.sweep.run(plan, csv=py_csv, progress=False)
    finally:
        ray.shutdown()
    assert len(lines) == 9 and py_csv.read_text() == "".join(lines)
    a, b = rows(cli_csv.read_text()), rows(py_csv.read_text())
    assert len(a) == 8 and a == b
    assert len({r["final_error_px"] for r in a}) == 8  # eight different runs


def test_sweep_errors_are_the_clis():
    with pytest.raises(ibuvs.IbuvsError, match="unknown sweep parameter `nope`"):
        ibuvs.sweep.plan("eth_cam2", ["nope=1"])
    with pytest.raises(ibuvs.IbuvsError, match="controller.scheme.k_y"):
        ibuvs.sweep.plan("eth_cam2", ["k_y=-1"])
