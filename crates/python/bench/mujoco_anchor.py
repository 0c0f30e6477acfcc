"""MuJoCo stepping the MICO (issue 32): the anchor the plant step is measured against.

The same URDF as the plant (assets/robots/mico/m1n6s200.urdf) with its visual and collision
geometry stripped (the meshes are Collada, which MuJoCo does not read, and contacts are off
anyway): the links' URDF inertials, the shipped armature, dt = 1 ms, contacts disabled, held at
eth_cam2's initial pose by ``qfrc_applied = qfrc_bias`` (gravity and Coriolis compensated each
step), reset there every 1000 steps as ``cargo run -p vs-plant --example plant_step`` does.

Two figures, each the median of ``--repeats`` runs of ``--steps`` steps:
  python  ``mujoco.mj_step(m, d)`` called from Python every step, ``qfrc_applied`` set first;
  c       ``mujoco.mj_step(m, d, nstep=1000)``: MuJoCo's C loop without Python's (the bias
          force then held over each 1000 steps).

Run: python crates/python/bench/mujoco_anchor.py [--steps 100000] [--repeats 5] [--json PATH]
Needs ``pip install mujoco``. Prints one JSON object (µs per step) on the last line.
"""

from __future__ import annotations

import argparse
import json
import re
import statistics
import time
from pathlib import Path

import mujoco
import numpy as np

ROOT = Path(__file__).resolve().parents[3]
URDF = ROOT / "assets/robots/mico/m1n6s200.urdf"
Q0 = [6.05, 2.20, 3.00, 2.95, 4.50, 4.00]  # eth_cam2's initial_q
ARMATURE = [0.03, 0.03, 0.03, 0.01, 0.01, 0.01]  # the shipped scenarios'
RESET_EVERY = 1000


def model() -> mujoco.MjModel:
    text = re.sub(r"<!--.*?-->", "", URDF.read_text(), flags=re.S)
    text = re.sub(r"<(visual|collision)\b.*?</\1>", "", text, flags=re.S)
    m = mujoco.MjModel.from_xml_string(text)
    assert m.nv == 6, f"expected the MICO's 6 joints, MuJoCo built {m.nv}"
    m.opt.timestep = 0.001
    m.opt.disableflags |= mujoco.mjtDisableBit.mjDSBL_CONTACT
    m.dof_armature[:] = ARMATURE
    return m


def reset(m: mujoco.MjModel, d: mujoco.MjData) -> None:
    mujoco.mj_resetData(m, d)
    d.qpos[:] = Q0
    mujoco.mj_forward(m, d)


def python_loop(m: mujoco.MjModel, d: mujoco.MjData, steps: int) -> tuple[float, float]:
    """µs per step, ``mj_step`` called from Python each step: (wall, CPU). The CPU figure is
    the one to compare with other CPU figures on a loaded machine."""
    reset(m, d)
    step, applied, bias = mujoco.mj_step, d.qfrc_applied, d.qfrc_bias
    t0, c0 = time.perf_counter(), time.process_time()
    for k in range(steps):
        if k % RESET_EVERY == 0:
            reset(m, d)
        applied[:] = bias
        step(m, d)
    return (time.perf_counter() - t0) * 1e6 / steps, (time.process_time() - c0) * 1e6 / steps


def c_loop(m: mujoco.MjModel, d: mujoco.MjData, steps: int) -> float:
    """µs per step, MuJoCo's own loop (``nstep``), one reset per 1000 steps."""
    reset(m, d)
    t0 = time.perf_counter()
    for _ in range(steps // RESET_EVERY):
        reset(m, d)
        d.qfrc_applied[:] = d.qfrc_bias
        mujoco.mj_step(m, d, nstep=RESET_EVERY)
    return (time.perf_counter() - t0) * 1e6 / (steps // RESET_EVERY * RESET_EVERY)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=100_000)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", type=Path)
    args = ap.parse_args()
    m = model()
    d = mujoco.MjData(m)
    python_loop(m, d, 2000)  # warm-up
    py, py_cpu, c = [], [], []
    for _ in range(args.repeats):  # alternating, so load changes hit both alike
        wall, cpu = python_loop(m, d, args.steps)
        py.append(wall)
        py_cpu.append(cpu)
        c.append(c_loop(m, d, args.steps))
    drift = float(np.max(np.abs(d.qpos - Q0)))
    out = {
        "mujoco": mujoco.__version__,
        "steps": args.steps,
        "repeats": args.repeats,
        "python_us": statistics.median(py),
        "python_us_runs": py,
        "python_cpu_us": statistics.median(py_cpu),
        "python_cpu_us_runs": py_cpu,
        "c_us": statistics.median(c),
        "c_us_runs": c,
        "max_drift_rad": drift,
    }
    print(f"MuJoCo {mujoco.__version__}, MICO, dt 1 ms, contacts off, median of {args.repeats} × "
          f"{args.steps} steps: mj_step from Python {out['python_us']:.2f} µs/step "
          f"({', '.join(f'{x:.2f}' for x in py)}), C loop {out['c_us']:.2f} µs/step "
          f"({', '.join(f'{x:.2f}' for x in c)}); held within {drift:.1e} rad of q0")
    if args.json:
        args.json.write_text(json.dumps(out, indent=1) + "\n")
    print(json.dumps(out))


if __name__ == "__main__":
    main()
