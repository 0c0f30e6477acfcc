"""Environment steps per second (and per core) of the Gymnasium environments (issue 22).

One env step = one action held for ``frame_skip`` physics steps (default one camera period:
33 steps of 1 ms on eth_cam2). Measured, for zero and random actions (seeded), ``state`` and
``pixels`` (84 × 84) observations: the single environment (``gym.make``), the vector
environment (``gym.make_vec``, one Rust batch) at N = 1, 8, 64, Gymnasium's ``SyncVectorEnv``
over the single one (N = 8), and MuJoCo's ``Reacher-v5`` beside them (if ``mujoco`` is
installed). Episodes run at the scenario's duration (autoresets included where they happen).

Per core: steps / CPU seconds of this process (``time.process_time``: user + system time of
all its threads, the batch's rayon workers included), i.e. steps/s divided by the cores the
run actually kept busy; the busy cores (CPU s / wall s) are printed beside it, and
``--threads`` caps the batch's workers. On a machine shared with other jobs the wall-clock
rates fall with the load while the per-core rates hold better.

The package is the dev-profile build (``pip install ./crates/python``: the workspace's
dependencies at opt-level 3, the workspace crates at opt-level 1).

Then MuJoCo stepping the same MICO in the same session (``mujoco_anchor.py`` beside
this file: ``mj_step`` from Python, median of 5 × ``--anchor-steps``) and, per case, the CPU time
per physics step (env step ÷ frame_skip) and its ratio to that anchor.

With ``--md PATH`` it writes the results page's table itself (``docs/gym/throughput.md``, included
by docs/results/gym.md): a provenance line (date, commit, ``uname -m``, cores, CPU model, load
average), env steps per CPU second per case, the throughput goals against their targets and the
plant's share of an env step.

Run: python crates/python/bench/throughput.py [--seconds 3] [--threads N] [--only TEXT] [--json PATH] [--md PATH]
     python crates/python/bench/throughput.py --profile 8 --threads 1 [--obs pixels]  (one step's parts)
"""

from __future__ import annotations

import argparse
import json
import os
import time
from collections.abc import Callable
from typing import Any

import sys

import gymnasium as gym
import numpy as np

import ibuvs  # noqa: F401  (registers the ids)

ENV_ID = "ibuvs/EyeToHand-v0"
sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))  # mujoco_anchor.py beside it


def measure(
    make: Callable[[], Any], vector: bool, action: str, seconds: float, warmup: int = 3
) -> dict[str, float]:
    """Steps/s, CPU s per wall s and steps per CPU s of `make()`'s env over about `seconds`."""
    env = make()
    n = env.num_envs if vector else 1
    env.reset(seed=0)
    space = env.action_space
    space.seed(0)
    zero = np.zeros(space.shape, dtype=space.dtype)
    pick = (lambda: zero) if action == "zero" else space.sample
    for _ in range(warmup):
        _step(env, vector, pick())
    steps, wall0, cpu0 = 0, time.perf_counter(), time.process_time()
    while True:
        _step(env, vector, pick())
        steps += n
        wall = time.perf_counter() - wall0
        if wall >= seconds:
            break
    cpu = time.process_time() - cpu0
    env.close()
    return {"steps": steps, "wall_s": wall, "cpu_s": cpu, "steps_per_s": steps / wall, "cores": cpu / wall,
            "steps_per_core_s": steps / cpu}


def _step(env: Any, vector: bool, a: Any) -> None:
    if vector:
        env.step(a)
        return
    _, _, term, trunc, _ = env.step(a)
    if term or trunc:
        env.reset()


def profile(n: int, seconds: float, threads: int | None, obs: str = "state") -> None:
    """Where one env step's time goes: the batch's profile (the loop's stages summed over the
    environments, the observation rows, the parallel section) and the Python around it
    (``IbuvsVectorEnv.step``'s wall time less the Rust call's), per env step."""
    vec = gym.make_vec(ENV_ID, num_envs=n, profile=True, observation_mode=obs,
                       **({} if threads is None else {"num_threads": threads}))
    vec.reset(seed=0)
    a = np.zeros(vec.action_space.shape, dtype=vec.action_space.dtype)
    for _ in range(3):
        vec.step(a)
    b = vec.unwrapped.batch
    b.reset_profile()
    steps, wall0, cpu0 = 0, time.perf_counter(), time.process_time()
    while time.perf_counter() - wall0 < seconds:
        vec.step(a)
        steps += 1
    wall, cpu = time.perf_counter() - wall0, time.process_time() - cpu0
    p = b.profile()
    env_steps = steps * n
    us = 1e6 / env_steps
    print(f"\nprofile: IbuvsVectorEnv N={n} ({obs}, zero actions), {b.num_threads} batch threads, {steps} vector steps, "
          f"{p['physics_steps']} physics steps; CPU {cpu / wall:.2f} cores busy; per env step (µs; thread time summed over envs):")
    rows = [(k, v) for k, v in p["stages"].items()]
    stage_sum = sum(v for _, v in rows)
    for k, v in rows:
        print(f"  {k:54s} {v * us:9.1f}   ({v * 1e6 / max(p['physics_steps'], 1):6.2f} µs per physics step)")
    print(f"  {'= stepping the simulations (frame_skip physics steps)':54s} {p['stepping_s'] * us:9.1f}   (stages {stage_sum * us:.1f})")
    print(f"  {'command from action + observation/reward/info rows':54s} {p['writing_s'] * us:9.1f}")
    print(f"  {'image observation (render, resize, copy)':54s} {p['image_s'] * us:9.1f}")
    print(f"  {'resets (models compiled, run built)':54s} {p['reset_s'] * us:9.1f}   ({p['resets']} resets)")
    par, call = p["parallel_s"], p["call_s"]
    print(f"  {'wall, parallel section of BatchSimulation.step':54s} {par * 1e6 / steps / n:9.1f}   (× {b.num_threads} threads)")
    work = p["stepping_s"] + p["writing_s"] + p["image_s"] + p["reset_s"]
    print(f"  {'  of which not in an environment (hand-off, waits)':54s} {(par - work / b.num_threads) * 1e6 / steps / n:9.1f}")
    print(f"  {'wall, rest of BatchSimulation.step (args, borrows)':54s} {(call - par) * 1e6 / steps / n:9.1f}")
    print(f"  {'wall, Python of IbuvsVectorEnv.step around it':54s} {(wall - call) * 1e6 / steps / n:9.1f}")
    print(f"  {'wall per env step (all of it)':54s} {wall * 1e6 / steps / n:9.1f}   CPU per env step {cpu * 1e6 / env_steps:.1f}")
    vec.close()


def cases(threads: int | None) -> dict[str, tuple[Callable[[], Any], bool, str]]:
    """name → (maker, is a vector env, observation mode)."""
    vec_kw: dict[str, Any] = {} if threads is None else {"num_threads": threads}
    out: dict[str, tuple[Callable[[], Any], bool, str]] = {}
    for obs in ("state", "pixels"):
        out[f"single IbuvsEnv ({obs})"] = (lambda obs=obs: gym.make(ENV_ID, observation_mode=obs), False, obs)
        for n in (1, 8, 64):
            out[f"vector IbuvsVectorEnv N={n} ({obs})"] = (
                lambda n=n, obs=obs: gym.make_vec(ENV_ID, num_envs=n, observation_mode=obs, **vec_kw),
                True,
                obs,
            )
        out[f"SyncVectorEnv N=8 over IbuvsEnv ({obs})"] = (
            lambda obs=obs: gym.make_vec(ENV_ID, num_envs=8, vectorization_mode="sync", observation_mode=obs),
            True,
            obs,
        )
    try:
        import mujoco  # noqa: F401

        gym.make("Reacher-v5").close()  # its renderer's imports too (imageio)
        out["MuJoCo Reacher-v5 (gym.make, state)"] = (lambda: gym.make("Reacher-v5"), False, "state")
        out["MuJoCo Reacher-v5 SyncVectorEnv N=8"] = (
            lambda: gym.make_vec("Reacher-v5", num_envs=8, vectorization_mode="sync"),
            True,
            "state",
        )
    except ImportError as e:
        print(f"MuJoCo Reacher-v5 not measured: {e}")
    return out


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--seconds", type=float, default=3.0, help="wall seconds per measurement")
    p.add_argument("--threads", type=int, default=None, help="the vector env's worker threads (default: rayon's)")
    p.add_argument("--only", default=None, help="only the cases whose name contains this")
    p.add_argument("--actions", default="zero,random", help="zero, random or both")
    p.add_argument("--json", default=None, help="write the results here")
    p.add_argument("--md", default=None, help="write the Markdown table of the results page here")
    p.add_argument("--profile", type=int, default=0, metavar="N",
                   help="only the profile of one env step (IbuvsVectorEnv of N envs)")
    p.add_argument("--obs", default="state", help="the profile's observation mode")
    p.add_argument("--anchor-steps", type=int, default=100_000, metavar="N",
                   help="MuJoCo on the same MICO, median of 5 × N steps, and the ratios to it (0: skip)")
    args = p.parse_args()
    if args.profile:
        profile(args.profile, args.seconds, args.threads, args.obs)
        return
    cores = len(os.sched_getaffinity(0))
    load0 = os.getloadavg()[0]
    probe = gym.make_vec(ENV_ID, num_envs=1)
    print(
        f"{ENV_ID}: frame_skip {probe.unwrapped.frame_skip} physics steps of {probe.unwrapped.dt * 1e3:g} ms per env step; "
        f"{cores} cores available to this process, batch threads {probe.unwrapped.batch.num_threads if args.threads is None else args.threads}; "
        f"load average {os.getloadavg()[0]:.1f}"
    )
    probe.close()
    header = f"{'case':48s} {'actions':>7s} {'steps/s':>9s} {'busy cores':>10s} {'steps/s/core':>12s} {'µs/step·core':>12s}"
    print(header)
    results = []
    for name, (make, vector, _obs) in cases(args.threads).items():
        if args.only and args.only not in name:
            continue
        for action in args.actions.split(","):
            r = measure(make, vector, action, args.seconds)
            results.append({"case": name, "actions": action, **r})
            print(
                f"{name:48s} {action:>7s} {r['steps_per_s']:9.0f} {r['cores']:10.2f} {r['steps_per_core_s']:12.0f}"
                f" {1e6 / r['steps_per_core_s']:12.0f}",
                flush=True,
            )
    anchor = mujoco_anchor(args.anchor_steps) if args.anchor_steps else None
    if anchor is not None:
        skip = probe_frame_skip()
        print(f"\nMuJoCo {anchor['mujoco']} stepping the same MICO (mujoco_anchor.py, median of 5 × {args.anchor_steps}): "
              f"mj_step from Python {anchor['python_us']:.2f} µs/step, C loop {anchor['c_us']:.2f} µs/step")
        print(f"{'case':48s} {'actions':>7s} {'CPU µs per physics step':>24s} {'/ anchor':>9s}")
        for r in results:
            if "IbuvsVectorEnv" in r["case"] or "IbuvsEnv" in r["case"]:
                us = 1e6 / r["steps_per_core_s"] / skip
                print(f"{r['case']:48s} {r['actions']:>7s} {us:24.2f} {us / anchor.get('python_cpu_us', anchor['python_us']):9.2f}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump({"cores_available": cores, "results": results, "mujoco_anchor": anchor}, f, indent=1)
    if args.md:
        write_md(args.md, results, anchor, load0, os.getloadavg()[0], sys.argv[1:])


# The throughput goals: (case, observation, env steps per CPU second at least).
TARGETS = [
    ("vector IbuvsVectorEnv N=8 (state)", "`make_vec(num_envs=8)`, `state`", 5000),
    ("vector IbuvsVectorEnv N=8 (pixels)", "`make_vec(num_envs=8)`, `pixels` 84 × 84", 1000),
    ("single IbuvsEnv (state)", "single `make`, `state`", 4000),
]


def provenance(load0: float, load1: float) -> str:
    """Date, commit, machine (``uname -m``, cores, CPU model) and the load average."""
    import platform
    import subprocess
    from datetime import datetime, timezone

    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True,
                                text=True, check=True).stdout.strip()
        if subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                          capture_output=True, text=True).stdout.strip():
            commit += " with uncommitted changes"
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    model = "unknown CPU"
    try:
        with open("/proc/cpuinfo") as f:
            model = next((ln.split(":", 1)[1].strip() for ln in f if ln.startswith("model name")), model)
    except OSError:
        pass
    when = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return (f"{when}; commit `{commit}`; {platform.machine()}, {os.cpu_count()} logical cores, {model}; "
            f"load average {load0:.1f} at the start, {load1:.1f} at the end")


def write_md(path: str, results: list[dict], anchor: dict | None, load0: float, load1: float,
             argv: list[str]) -> None:
    """The results page's table, from this run's `results`."""
    by = {(r["case"], r["actions"]): r for r in results}
    actions = sorted({r["actions"] for r in results}, key=["zero", "random"].index)
    names = list(dict.fromkeys(r["case"] for r in results))
    skip = probe_frame_skip()
    lines = [
        f"Written by `python crates/python/bench/throughput.py {' '.join(argv)}` (do not edit by hand); the pip "
        "package as installed (build it in release for these figures: "
        "`MATURIN_PEP517_ARGS=\"--profile release\" pip install --no-build-isolation ./crates/python`).",
        "",
        f"- {provenance(load0, load1)}",
        f"- one env step = {skip} physics steps of 1 ms; per CPU second = env steps / the process's CPU time "
        "(all its threads)",
        "",
        f"| case | {' | '.join(f'{a} actions, env steps per CPU s' for a in actions)} | busy cores |",
        f"|---|{'---:|' * len(actions)}---:|",
    ]
    for name in names:
        cells = [f"{by[(name, a)]['steps_per_core_s']:,.0f}" if (name, a) in by else "—" for a in actions]
        cores = max(by[(name, a)]["cores"] for a in actions if (name, a) in by)
        lines.append(f"| {name} | {' | '.join(cells)} | {cores:.2f} |")
    lines += ["", "| goal | target | measured (zero actions) | met |", "|---|---:|---:|---|"]
    for case, label, target in TARGETS:
        r = by.get((case, "zero"))
        if r is None:
            lines.append(f"| {label} | ≥ {target:,} | not measured | — |")
            continue
        v = r["steps_per_core_s"]
        met = "yes" if v >= target else f"no ({v / target:.2f} of it)"
        lines.append(f"| {label} | ≥ {target:,} | {v:,.0f} | {met} |")
    if anchor is not None:
        lines += ["", f"MuJoCo {anchor['mujoco']} stepping the same MICO in this run (`mujoco_anchor.py`): "
                  f"`mj_step` from Python {anchor['python_us']:.2f} µs per step wall ({anchor.get('python_cpu_us', float('nan')):.2f} µs CPU, the ratios' denominator), its C loop {anchor['c_us']:.2f} µs wall. "
                  "CPU µs per physics step (env step ÷ frame_skip) and the ratio to the first:", "",
                  "| case | CPU µs per physics step | / anchor |", "|---|---:|---:|"]
        for name in names:
            r = by.get((name, "zero"))
            if r is not None and "Ibuvs" in name:
                us = 1e6 / r["steps_per_core_s"] / skip
                lines.append(f"| {name} | {us:.2f} | {us / anchor.get('python_cpu_us', anchor['python_us']):.2f} |")
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")
    print(f"throughput: wrote {path}")


def probe_frame_skip() -> int:
    env = gym.make_vec(ENV_ID, num_envs=1)
    skip = int(env.unwrapped.frame_skip)
    env.close()
    return skip


def mujoco_anchor(steps: int) -> dict[str, Any] | None:
    """MuJoCo stepping the MICO in this session (``mujoco_anchor.py``): wall and CPU µs per
    step, or None without ``mujoco``."""
    try:
        import mujoco_anchor as ma
    except ImportError as e:
        print(f"MuJoCo anchor not measured: {e}")
        return None
    m = ma.model()
    d = ma.mujoco.MjData(m)
    ma.python_loop(m, d, 2000)
    py, py_cpu, c = [], [], []
    for _ in range(5):
        wall, cpu = ma.python_loop(m, d, steps)
        py.append(wall)
        py_cpu.append(cpu)
        c.append(ma.c_loop(m, d, steps))
    import statistics

    return {
        "mujoco": ma.mujoco.__version__,
        "python_us": statistics.median(py),
        "python_cpu_us": statistics.median(py_cpu),
        "c_us": statistics.median(c),
    }


if __name__ == "__main__":
    main()
