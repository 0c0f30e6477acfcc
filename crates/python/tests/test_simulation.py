"""Simulation from Python: the same summary and trace as the CLI, overrides, errors, state."""

import csv
import json
import socket

import numpy as np
import pytest

import ibuvs
from conftest import run_cli


def test_eth_cam2_summary_is_the_clis_to_the_last_digit(tmp_path):
    out = tmp_path / "cli.json"
    run_cli("--scenario", "eth_cam2", "--rerun", "none", "--summary-json", str(out))
    cli = json.loads(out.read_text())
    py = ibuvs.Simulation("eth_cam2", rerun="none").run()
    assert py["complete"] and py["steps"] == 49500
    assert ibuvs.comparable_summary(py) == ibuvs.comparable_summary(cli)
    # The comparison is not vacuous: the fields are there and carry numbers.
    assert py["convergent_time_s"] > 0 and py["final_error_px"] < 10 and len(py["peak_torque"]) == 6


@pytest.mark.parametrize("scenario,duration,rows", [("eth_cam2", 0.3, 43), ("rendered/eth_cam2", 0.1, 15)])
def test_trace_is_the_csv_trace(tmp_path, scenario, duration, rows):
    path = tmp_path / "t.csv"
    run_cli("--scenario", scenario, "--rerun", "none", "--duration", str(duration),
            "--trace", str(path), "--trace-every", "7")
    with open(path) as f:
        lines = list(csv.reader(f))
    header, body = lines[0], lines[1:]
    sim = ibuvs.Simulation(scenario, overrides={"duration": duration}, trace_every=7)
    sim.run()
    tr = sim.trace()
    assert list(tr) == header == sim.trace_columns
    for k, name in enumerate(header):
        cli = np.array([float(r[k]) if r[k] != "" else np.nan for r in body])
        np.testing.assert_array_equal(tr[name], cli, err_msg=name)
    assert len(body) == rows and np.isfinite(tr["err_avg_px"]).all()


def test_overrides_sweep_keys_and_fields():
    base = ibuvs.Simulation("eth_cam2", overrides={"duration": 0.2})
    assert base.rates["duration"] == 0.2 and base.rates["end_step"] == 200
    sim = ibuvs.Simulation("eth_cam2", overrides={"duration": 0.2, "k_y": 3.0, "sensor.noise_sigma_px": 0.5})
    c = sim.resolved["controller"]
    assert json.dumps(c).count('"k_y"') >= 1
    a, b = base.run(), sim.run()
    assert a["final_error_px"] != b["final_error_px"]
    # Integers for float fields, the seed, and validation with the field's name.
    assert ibuvs.Simulation("eth_cam2", overrides={"duration": 1}).rates["duration"] == 1.0
    assert ibuvs.Simulation("eth_cam2", seed=7).rates["seed"] == 7
    for bad, text in [
        ({"controller.scheme.k_yy": 1.0}, "k_yy"),
        ({"k_y": -1.0}, "controller.scheme.k_y"),
        ({"nothere.x": 1}, "no field `nothere`"),
        ({"duration": "long"}, "duration"),
        ({"lambda": "x"}, "expected a number"),
    ]:
        with pytest.raises(ibuvs.IbuvsError, match=text):
            ibuvs.Simulation("eth_cam2", overrides=bad)
    with pytest.raises(ibuvs.IbuvsError, match="no_such_scenario"):
        ibuvs.Simulation("no_such_scenario")
    with pytest.raises(ibuvs.IbuvsError, match="rerun mode"):
        ibuvs.Simulation("eth_cam2", rerun="tv")


def test_step_state_reset_and_save(tmp_path):
    rrd = tmp_path / "run.rrd"
    sim = ibuvs.Simulation("eth_cam2", overrides={"duration": 0.2}, rerun="save", rrd=str(rrd))
    assert sim.step() == "running" and sim.steps == 1
    assert sim.step(50) == "running" and sim.steps == 51
    st = sim.state()
    assert st["q"].shape == (6,) and st["pixels"].shape == (4, 2) and st["visible"].all()
    assert np.isfinite(st["true_pixels"]).all() and st["theta_k_hat"].size > 0
    assert st["image_jacobian_hat"].shape == (8, 6) and st["depths"].shape == (4,)
    s1 = sim.run()
    assert s1["complete"] and sim.done and sim.step() == "finished"
    assert rrd.exists() and rrd.stat().st_size > 0
    sim.reset()
    assert sim.steps == 0 and not sim.done
    s2 = sim.run()
    assert ibuvs.comparable_summary(s1) == ibuvs.comparable_summary(s2)


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_serve_hosts_rerun_grpc_server_that_resets_reuse(capfd):
    # rerun="serve" as the CLI's --rerun serve: the guide's two lines on stderr before the run,
    # naming the port; the server outlives the run (until the process exits) and a reset or a
    # later Simulation on the same address streams to it instead of binding again.
    port = _free_port()
    url = f"rerun+http://127.0.0.1:{port}/proxy"
    sim = ibuvs.Simulation("eth_cam2", overrides={"duration": 0.2}, rerun="serve",
                           serve_port=port, serve_bind="127.0.0.1", serve_memory_limit="200MB")
    err = capfd.readouterr().err.splitlines()
    assert f"  ssh -L {port}:localhost:{port} user@server" in err, err
    assert f"  rerun --connect {url}" in err, err
    assert any(f"on 127.0.0.1:{port}" in line and "200MB" in line for line in err), err
    assert sim.serve_url == url
    assert sim.run()["complete"]
    with socket.create_connection(("127.0.0.1", port), timeout=2):
        pass
    sim.reset()
    assert sim.run()["complete"]
    again = ibuvs.Simulation("eth_cam2", overrides={"duration": 0.1}, rerun="serve",
                             serve_port=port, serve_bind="127.0.0.1")
    assert again.run()["complete"]
    assert "rerun --connect" not in capfd.readouterr().err
    with socket.socket() as busy:
        busy.bind(("0.0.0.0", 0))
        busy.listen()
        taken = busy.getsockname()[1]
        with pytest.raises(ibuvs.IbuvsError, match=f"cannot serve the Rerun recording on 0.0.0.0:{taken}"):
            ibuvs.Simulation("eth_cam2", rerun="serve", serve_port=taken)
    with pytest.raises(ValueError, match="serve_bind"):
        ibuvs.Simulation("eth_cam2", rerun="serve", serve_bind="somewhere")
    with pytest.raises(ibuvs.IbuvsError, match="memory limit"):
        ibuvs.Simulation("eth_cam2", rerun="serve", serve_port=_free_port(), serve_memory_limit="lots")
    assert ibuvs.Simulation("eth_cam2").serve_url is None


def test_kinematics_is_consistent():
    kin = ibuvs.Simulation("eth_cam2").kinematics
    q = np.array([6.05, 2.2, 3.0, 2.95, 4.5, 4.0])
    J = kin.geometric_jacobian(q)
    h = 1e-6
    for j in range(kin.dof):
        dq = np.zeros(6)
        dq[j] = h
        dp = (kin.tool_pose(q + dq)[:3, 3] - kin.tool_pose(q - dq)[:3, 3]) / (2 * h)
        np.testing.assert_allclose(dp, J[:3, j], atol=1e-6)
    np.testing.assert_allclose(kin.unified_transform(q), kin.tool_pose(q))  # eye-to-hand: T = T_e^b
    assert kin.prior_image_jacobian(q).shape == (8, 6)
    assert kin.prior_intrinsics[0] == 700.0  # the prior's nominal camera, not the C920's 629.78
    assert kin.prior_gravity(q).shape == (6,) and kin.effort_limits.tolist() == [40, 80, 40, 20, 20, 20]
    with pytest.raises(ValueError, match="6 joints"):
        kin.tool_pose([0.0, 1.0])
    eih = ibuvs.Simulation("eih_pose1").kinematics
    assert eih.mounting == "eye_in_hand" and kin.mounting == "eye_to_hand"
    np.testing.assert_allclose(eih.unified_transform(q), np.linalg.inv(eih.tool_pose(q)), atol=1e-12)
    assert np.isfinite(eih.prior_image_jacobian(q)).all()
