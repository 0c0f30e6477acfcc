"""Cost of the Python boundary: a Python controller per update and Simulation.step() from Python,
against the Rust loop. eth_cam2 (1 kHz physics and control, Rerun off), dev build of the package.
Run: python crates/python/bench/bench.py [seconds_simulated]"""

import sys
import time
from pathlib import Path

import numpy as np

import ibuvs

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
from ibvs import BroydenIBVS  # noqa: E402

T = float(sys.argv[1]) if len(sys.argv) > 1 else 5.0
OV = {"duration": T}


def timed_run(controller=None, repeat=3):
    """Best wall time of run() over `repeat` runs, and the updates per run."""
    best, sim = float("inf"), None
    for _ in range(repeat):
        sim = ibuvs.Simulation("eth_cam2", overrides=OV, controller=controller)
        t0 = time.perf_counter()
        s = sim.run()
        best = min(best, time.perf_counter() - t0)
    return best, s["steps"]


class Held:
    """A Python controller doing nothing but return a fixed torque: the boundary alone."""

    name = "held"

    def __init__(self, kin):
        self.tau = kin.prior_gravity(np.array([6.05, 2.20, 3.00, 2.95, 4.50, 4.00]))

    def update(self, inp):
        return self.tau


def main():
    rows = []
    ext, n = timed_run("external")
    rows.append(("Rust loop, held torque (Rust)", ext, n))
    held, _ = timed_run(Held)
    rows.append(("Python controller returning a held torque", held, n))
    native, _ = timed_run(None)
    rows.append(("Rust loop, IBUVS-F (Rust)", native, n))
    via, _ = timed_run(lambda kin: ibuvs.RustController("eth_cam2"))
    rows.append(("IBUVS-F through Python (RustController)", via, n))
    ibvs, _ = timed_run(BroydenIBVS)
    rows.append(("NumPy Broyden IBVS (Python)", ibvs, n))
    # step() from Python, one physics step per call.
    best = float("inf")
    for _ in range(3):
        sim = ibuvs.Simulation("eth_cam2", overrides=OV)
        t0 = time.perf_counter()
        for _ in range(n):
            sim.step()
        best = min(best, time.perf_counter() - t0)
    rows.append(("IBUVS-F, Simulation.step() per physics step from Python", best, n))

    print(f"eth_cam2, {T} s simulated = {n} physics steps = {n} control updates (1 kHz), best of 3")
    print(f"{'':58} {'µs/step':>9} {'× Rust':>7}")
    for label, wall, k in rows:
        base = native if "IBUVS-F" in label else ext
        print(f"  {label:<56} {1e6 * wall / k:9.2f} {wall / base:7.2f}")
    print(f"  Python boundary per update (held torque, Python − Rust):  {1e6 * (held - ext) / n:6.2f} µs")
    print(f"  Python boundary per update (IBUVS-F via Python − Rust):   {1e6 * (via - native) / n:6.2f} µs")
    print(f"  NumPy IBVS update (minus the held-torque loop):           {1e6 * (ibvs - ext) / n:6.2f} µs")
    print(f"  step() call overhead from Python (step() − Rust loop):    {1e6 * (best - native) / n:6.2f} µs")


if __name__ == "__main__":
    main()
