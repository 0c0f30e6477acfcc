"""Controllers written in Python: convergence of the NumPy IBVS, clean stops on an exception, a
NaN torque or a wrong length, the Rust controller through Python."""

import numpy as np
import pytest

import ibuvs
from ibvs import BroydenIBVS


def test_python_ibvs_converges_on_eth_cam2():
    sim = ibuvs.Simulation("eth_cam2", overrides={"duration": 6.0}, controller=BroydenIBVS)
    s = sim.run()
    assert s["controller"] == "python:Broyden IBVS" and s["complete"] and s["stopped_early"] is None
    assert s["convergent_time_s"] is not None and s["convergent_time_s"] < 4.0, s["convergent_time_s"]
    assert s["settled_time_s"] is not None and s["final_error_px"] < ibuvs.CONVERGENCE_PX / 5
    assert s["initial_error_px"] > 90  # from eth_cam2's 92.5 px
    assert isinstance(sim.controller, BroydenIBVS)


class Raises:
    name = "raises"

    def __init__(self, kin):
        self.kin = kin

    def update(self, inp):
        if inp.t >= 0.1:
            raise RuntimeError(f"controller bug at t = {inp.t:.3f}")
        return self.kin.prior_gravity(inp.q)


def test_an_exception_stops_the_run_with_the_traceback():
    sim = ibuvs.Simulation("eth_cam2", overrides={"duration": 1.0}, controller=Raises)
    s = sim.run()
    assert not s["complete"] and not s["interrupted"]
    why = s["stopped_early"]
    assert why.startswith("controller failure: controller `python:raises`"), why
    assert "Traceback (most recent call last)" in why and "RuntimeError: controller bug at t = 0.100" in why
    assert "in update" in why and "test_controllers.py" in why
    assert abs(s["simulated_s"] - 0.1) < 1e-9 and sim.state()["stopped_early"] == why
    assert sim.step() == "stopped"


class ReturnsNaN:
    name = "nan"

    def __init__(self, kin):
        self.kin = kin

    def update(self, inp):
        tau = np.array(self.kin.prior_gravity(inp.q))
        if inp.t >= 0.05:
            tau[2] = np.nan
        return tau


def test_a_nan_torque_is_refused_by_the_watchdog():
    sim = ibuvs.Simulation("eth_cam2", overrides={"duration": 1.0}, controller=ReturnsNaN)
    s = sim.run()
    assert not s["complete"]
    assert s["watchdog"] is not None, s
    assert "the controller returned τ3 = NaN N·m" in s["stopped_early"], s["stopped_early"]
    assert abs(s["simulated_s"] - 0.05) < 1e-9
    st = sim.state()
    assert np.isfinite(st["tau"]).all() and np.isfinite(st["q"]).all()  # never reached the plant


def test_a_wrong_torque_length_stops_cleanly():
    class Short:
        def update(self, inp):
            return [0.0, 0.0]

    s = ibuvs.Simulation("eth_cam2", overrides={"duration": 0.1}, controller=Short()).run()
    assert "returned 2 torques for 6 joints" in s["stopped_early"]
    with pytest.raises(TypeError, match="update"):
        ibuvs.Simulation("eth_cam2", controller=lambda kin: object())


def test_the_input_is_what_a_rust_controller_gets():
    seen = []

    class Spy:
        def __init__(self, kin):
            self.kin = kin

        def update(self, inp):
            seen.append((inp.t, inp.dt, inp.q.copy(), inp.pixels.copy(), inp.visible.copy(),
                         inp.pixel_age, inp.new_frame, inp.desired["y"].copy()))
            return self.kin.prior_gravity(inp.q)

    sim = ibuvs.Simulation("eth_cam2", overrides={"duration": 0.1}, controller=Spy)
    sim.run()
    assert len(seen) == 100  # the scenario's 1 kHz control rate
    t, dt, q, px, vis, age, new, yd = seen[0]
    assert t == 0.0 and dt == 0.001 and new and age == 0.0 and vis.all() and px.shape == (4, 2)
    assert sum(s[6] for s in seen) == 3  # frames at 0, 33.3, 66.7 ms (30 Hz)
    # Zero-order hold between frames: the pixels and their age, growing by dt.
    assert not seen[40][6] and 0 < seen[40][5] < 1 / 30
    np.testing.assert_allclose(seen[41][5] - seen[40][5], 0.001, atol=1e-12)
    np.testing.assert_array_equal(seen[41][3], seen[40][3])


def test_rust_ibuvs_f_through_python_matches_the_rust_loop():
    native = ibuvs.Simulation("eth_cam2", overrides={"duration": 2.0}).run()
    via = ibuvs.Simulation("eth_cam2", overrides={"duration": 2.0},
                           controller=ibuvs.RustController("eth_cam2")).run()
    assert native["controller"] == "IBUVS-F" and via["controller"] == "python:IBUVS-F"
    for k in ["convergent_time_s", "final_error_px", "rms_error_px", "peak_torque", "steps", "frames"]:
        assert native[k] == via[k], k


def test_reset_restarts_a_python_controller():
    rc = ibuvs.RustController("eth_cam2")
    sim = ibuvs.Simulation("eth_cam2", overrides={"duration": 0.5}, controller=rc)
    first = sim.run()
    moved = rc.estimates()["theta_k"].copy()
    sim.reset()  # calls rc.reset(): the estimates back at the prior
    assert not np.array_equal(moved, rc.estimates()["theta_k"])
    assert ibuvs.comparable_summary(sim.run()) == ibuvs.comparable_summary(first)
    ibvs = ibuvs.Simulation("eth_cam2", overrides={"duration": 0.5}, controller=BroydenIBVS)
    a = ibvs.run()
    ibvs.reset(seed=2)  # a factory: a new controller
    assert ibuvs.comparable_summary(ibvs.run()) == ibuvs.comparable_summary(a)


def test_the_kinematics_holds_nothing_of_the_truth(tmp_path, root):
    """Change the TRUE camera (fx, fy × 1.2, principal point + 20 px) and the TRUE dynamics (link
    masses × 1.2): what a Python controller gets at construction does not move by a bit."""
    cam = (root / "assets" / "cameras" / "c920.toml").read_text()
    for k, f in [("fx", lambda v: v * 1.2), ("fy", lambda v: v * 1.2), ("u0", lambda v: v + 20), ("v0", lambda v: v + 20)]:
        line = next(ln for ln in cam.splitlines() if ln.startswith(f"{k} ="))
        v = float(line.split("=")[1].split("#")[0])
        cam = cam.replace(line, f"{k} = {f(v)!r}")
    (tmp_path / "cam.toml").write_text(cam)
    q = np.array([6.05, 2.2, 3.0, 2.95, 4.5, 4.0])
    base = ibuvs.Simulation("eth_cam2").kinematics
    other_sim = ibuvs.Simulation("eth_cam2", overrides={
        "camera.file": str(tmp_path / "cam.toml"), "plant.as_built.link_mass_scale": [1.2] * 6})
    other = other_sim.kinematics
    assert other_sim.resolved["camera"]["fx"] == 629.78 * 1.2  # the truth did change
    for f in ["prior_image_jacobian", "prior_gravity", "tool_pose", "geometric_jacobian"]:
        np.testing.assert_array_equal(getattr(base, f)(q), getattr(other, f)(q), err_msg=f)
    assert base.prior_intrinsics == other.prior_intrinsics == [700.0, 700.0, 320.0, 240.0]
