"""Cost of the Python boundary: a Python controller per update and Simulation.step() from Python,
against the Rust loop. eth_cam2 (1 kHz physics and control, Rerun off), dev build of the package.
Run: python crates/python/bench/bench.py [seconds_simulated [repetitions]]"""

import sys
import time
from pathlib import Path

import numpy as np

import ibuvs

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples"))
from ibvs import BroydenIBVS  # noqa: E402

T = float(sys.argv[1]) if len(sys.argv) > 1 else 5.0
OV = {"duration": T}
REPEAT = int(sys.argv[2]) if len(sys.argv) > 2 else 5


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


def timed_steps(n):
    """Wall time of n calls of Simulation.step() (IBUVS-F), one physics step each."""
    sim = ibuvs.Simulation("eth_cam2", overrides=OV)
    t0 = time.perf_counter()
    for _ in range(n):
        sim.step()
    return time.perf_counter() - t0


CASES = {
    "Rust loop, held torque (Rust)": lambda: timed_run("external", 1),
    "Python controller returning a held torque": lambda: timed_run(Held, 1),
    "Rust loop, IBUVS-F (Rust)": lambda: timed_run(None, 1),
    "IBUVS-F through Python (RustController)": lambda: timed_run(lambda kin: ibuvs.RustController("eth_cam2"), 1),
    "NumPy Broyden IBVS (Python)": lambda: timed_run(BroydenIBVS, 1),
    "IBUVS-F, Simulation.step() per physics step from Python": lambda: (timed_steps(round(T * 1000)), round(T * 1000)),
}


def main(repeat=REPEAT):
    # Interleaved repetitions, the best of each: the machine's other load hits every case alike.
    best = {k: float("inf") for k in CASES}
    n = 0
    for _ in range(repeat):
        for label, case in CASES.items():
            wall, n = case()
            best[label] = min(best[label], wall)
    rows = [(label, best[label], n) for label in CASES]
    ext, held = best["Rust loop, held torque (Rust)"], best["Python controller returning a held torque"]
    native, via = best["Rust loop, IBUVS-F (Rust)"], best["IBUVS-F through Python (RustController)"]
    ibvs, steps = best["NumPy Broyden IBVS (Python)"], best["IBUVS-F, Simulation.step() per physics step from Python"]
    best = steps
    print(f"eth_cam2, {T} s simulated = {n} physics steps = {n} control updates (1 kHz), best of {REPEAT}, interleaved")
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
