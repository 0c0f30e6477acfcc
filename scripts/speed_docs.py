"""Measures the plant and the loop before and after the rapier patch (issue 32), beside MuJoCo
stepping the same MICO, in one session, and writes docs/speed/README.md from what it measured.

Before = the published rapier3d-f64 0.36.1 (cargo's `--config patch.crates-io...` points the
workspace at the pristine crate in the cargo registry instead of vendor/rapier3d-f64); after =
the vendored, patched crate. Both builds come from the same commit, so the rapier patch is the
only difference. Measurements alternate between the two so that the load of a shared machine
hits both alike; every figure is the median of `--rounds` rounds.

  plant step     `plant_step` example (release), µs per step over 100,000 steps
  closed loop    `testbed --scenario eth_cam2 --rerun none --duration 20` (release), process
                 start included, µs per simulated ms
  MuJoCo         crates/python/bench/mujoco_anchor.py: mj_step from Python each step (the anchor)
                 and MuJoCo's C loop, median of 5 × 100,000 steps
  bench          `testbed bench` of the patched build (its own MuJoCo ratios)
  gym            crates/python/bench/throughput.py (state N = 8, pixels N = 8, single state), if
                 the `ibuvs` package is installed in $VS_PYTHON

Run: python3 scripts/speed_docs.py [--out docs/speed] [--rounds 5] [--no-build] [--skip-gym]
Env: VS_PYTHON (python with mujoco, and ibuvs for the gym figures), CARGO_TARGET_DIR.
"""

from __future__ import annotations

import argparse
import glob
import json
import os
import platform
import statistics
import subprocess
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGET = Path(os.environ.get("CARGO_TARGET_DIR", ROOT / "target"))
WORK = TARGET / "speed_docs"
PYTHON = os.environ.get("VS_PYTHON", sys.executable)
NICE = ["nice", "-n", "10"]


def pristine() -> str:
    home = os.environ.get("CARGO_HOME", str(Path.home() / ".cargo"))
    hits = glob.glob(f"{home}/registry/src/*/rapier3d-f64-0.36.1")
    if not hits:
        subprocess.run(["scripts/rapier-patch.sh", "--check"], cwd=ROOT)  # fetches it
        hits = glob.glob(f"{home}/registry/src/*/rapier3d-f64-0.36.1")
    if not hits:
        sys.exit("speed_docs: rapier3d-f64-0.36.1 not in the cargo registry")
    return hits[0]


def cargo(args: list[str], published: bool) -> None:
    cmd = NICE + ["cargo"] + args
    if published:
        cmd += ["--config", f'patch.crates-io.rapier3d-f64.path="{pristine()}"']
    print("speed_docs:", " ".join(cmd), flush=True)
    subprocess.run(cmd, cwd=ROOT, check=True)


def build() -> None:
    WORK.mkdir(parents=True, exist_ok=True)
    for published, tag in ((True, "published"), (False, "patched")):
        cargo(["build", "--release", "-p", "vs-plant", "--example", "plant_step"], published)
        (WORK / f"plant_step_{tag}").write_bytes((TARGET / "release/examples/plant_step").read_bytes())
        cargo(["build", "--release", "--bin", "testbed"], published)
        (WORK / f"testbed_{tag}").write_bytes((TARGET / "release/testbed").read_bytes())
    for f in WORK.iterdir():
        f.chmod(0o755)


def plant_step(tag: str) -> float:
    out = subprocess.run(NICE + [str(WORK / f"plant_step_{tag}"), "100000"], capture_output=True,
                         text=True, check=True, cwd=ROOT).stdout
    return float(out.split()[0])


def closed_loop(tag: str) -> float:
    t0 = time.perf_counter()
    subprocess.run(NICE + [str(WORK / f"testbed_{tag}"), "--scenario", "eth_cam2", "--rerun", "none",
                           "--duration", "20"], cwd=ROOT, check=True, stdout=subprocess.DEVNULL)
    return (time.perf_counter() - t0) * 1e6 / 20_000


def mujoco() -> dict | None:
    path = WORK / "mujoco.json"
    r = subprocess.run(NICE + [PYTHON, "crates/python/bench/mujoco_anchor.py", "--json", str(path)],
                       cwd=ROOT, capture_output=True, text=True)
    if r.returncode != 0:
        print(r.stderr, file=sys.stderr)
        return None
    return json.loads(path.read_text())


def bench() -> str:
    r = subprocess.run(NICE + [str(WORK / "testbed_patched"), "bench", "--seconds", "1"], cwd=ROOT,
                       capture_output=True, text=True, check=True,
                       env={**os.environ, "VS_PYTHON": PYTHON})
    return r.stdout


def gym() -> list[dict] | None:
    probe = subprocess.run([PYTHON, "-c", "import ibuvs, gymnasium"], capture_output=True)
    if probe.returncode != 0:
        return None
    results = []
    for only in ("vector IbuvsVectorEnv N=8 (state)", "vector IbuvsVectorEnv N=8 (pixels)",
                 "single IbuvsEnv (state)"):
        path = WORK / "gym.json"
        subprocess.run(NICE + [PYTHON, "crates/python/bench/throughput.py", "--seconds", "3", "--only", only,
                               "--actions", "zero", "--json", str(path)], cwd=ROOT, check=True)
        results += [r for r in json.loads(path.read_text())["results"] if r["case"] == only]
    return results


def sh(cmd: list[str]) -> str:
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True).stdout.strip()


def machine() -> str:
    model = next((line.split(":", 1)[1].strip() for line in Path("/proc/cpuinfo").read_text().splitlines()
                  if line.startswith("model name")), platform.processor())
    return f"{platform.machine()}, {model}, {os.cpu_count()} logical cores, {platform.system()} {platform.release()}"


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--out", type=Path, default=ROOT / "docs/speed")
    ap.add_argument("--rounds", type=int, default=5)
    ap.add_argument("--no-build", action="store_true", help="reuse the binaries of the last run")
    ap.add_argument("--skip-gym", action="store_true")
    ap.add_argument("--build-only", action="store_true", help="build the four binaries, measure nothing")
    args = ap.parse_args()
    if not args.no_build:
        build()
    if args.build_only:
        return
    start = datetime.now(timezone.utc)
    load0 = os.getloadavg()
    plant = {"published": [], "patched": []}
    loop = {"published": [], "patched": []}
    for k in range(args.rounds):
        order = ("published", "patched") if k % 2 == 0 else ("patched", "published")
        for tag in order:
            plant[tag].append(plant_step(tag))
            loop[tag].append(closed_loop(tag))
        print(f"speed_docs: round {k + 1}: plant {plant['published'][-1]:.2f} / {plant['patched'][-1]:.2f} µs, "
              f"loop {loop['published'][-1]:.2f} / {loop['patched'][-1]:.2f} µs per sim. ms", flush=True)
    mj = mujoco()
    bench_text = bench()
    gym_results = None if args.skip_gym else gym()
    load1 = os.getloadavg()
    med = {k: {t: statistics.median(v) for t, v in d.items()} for k, d in (("plant", plant), ("loop", loop))}
    write(args.out, start, (load0, load1), plant, loop, med, mj, bench_text, gym_results, args.rounds)


def write(out: Path, start, loads, plant, loop, med, mj, bench_text, gym_results, rounds) -> None:
    commit = sh(["git", "rev-parse", "--short", "HEAD"])
    dirty = " (with uncommitted changes)" if sh(["git", "status", "--porcelain", "--untracked-files=no"]) else ""
    L = []
    L.append("# Speed: the plant and the loop beside MuJoCo\n")
    L.append("Written by `python3 scripts/speed_docs.py` (do not edit by hand): every figure below was "
             "measured by that run.\n")
    L.append(f"- date: {start:%Y-%m-%d %H:%M} UTC; commit `{commit}`{dirty}")
    L.append(f"- machine: {machine()}; load average {loads[0][0]:.1f} at the start, {loads[1][0]:.1f} at the end "
             "(a shared machine: absolute times move with the load, the ratios of alternating runs less)")
    L.append("- before: the published rapier3d-f64 0.36.1; after: the patched vendor/rapier3d-f64 (vendor/README.md); "
             f"the same commit otherwise; medians of {rounds} alternating rounds\n")
    p, lp = med["plant"], med["loop"]
    L.append("| stage | before | after | after / before |")
    L.append("|---|---:|---:|---:|")
    L.append(f"| plant step (`plant_step` example, release), µs | {p['published']:.2f} | {p['patched']:.2f} | "
             f"{p['patched'] / p['published']:.2f} |")
    L.append(f"| closed loop (`testbed --scenario eth_cam2 --rerun none --duration 20`, release, process start "
             f"included), µs per simulated ms | {lp['published']:.2f} | {lp['patched']:.2f} | "
             f"{lp['patched'] / lp['published']:.2f} |")
    L.append("")
    L.append("Rounds (before / after): plant " + "; ".join(f"{a:.2f} / {b:.2f}" for a, b in zip(plant["published"], plant["patched"]))
             + "; closed loop " + "; ".join(f"{a:.2f} / {b:.2f}" for a, b in zip(loop["published"], loop["patched"])) + ".\n")
    if mj:
        a = mj["python_us"]
        L.append(f"MuJoCo {mj['mujoco']} on the same URDF (visual and collision geometry stripped, contacts off, dt 1 ms, "
                 f"the shipped armature, `qfrc_applied = qfrc_bias`; `crates/python/bench/mujoco_anchor.py`), median of "
                 f"{mj['repeats']} × {mj['steps']:,} steps: `mj_step` from Python each step **{a:.2f} µs** (the anchor; runs "
                 + ", ".join(f"{x:.2f}" for x in mj["python_us_runs"]) + f"), MuJoCo's C loop {mj['c_us']:.2f} µs.\n")
        L.append("| ratio to the anchor | before | after | target |")
        L.append("|---|---:|---:|---:|")
        L.append(f"| plant step | {p['published'] / a:.2f} | {p['patched'] / a:.2f} | ≤ 1.5 |")
        L.append(f"| closed loop per simulated ms | {lp['published'] / a:.2f} | {lp['patched'] / a:.2f} | ≤ 2.5 |")
        L.append(f"| plant step / MuJoCo's C loop | {p['published'] / mj['c_us']:.2f} | {p['patched'] / mj['c_us']:.2f} | — |")
        L.append("")
    else:
        L.append("MuJoCo: not measured (`pip install mujoco` into $VS_PYTHON).\n")
    L.append("## What studies cost on 2 cores (estimated from the closed loop above)\n")
    L.append("Simulated time × the closed loop's µs per simulated ms, over 2 cores (`--jobs 2`, taken as 2× one "
             "core; measured 1.47-1.94× in the README); eth_cam2's cost stands in for every task's.\n")
    L.append("| run | simulated | before | after |")
    L.append("|---|---:|---:|---:|")
    for name, sim_s in (("Table 5 study (21 runs × 49.5 s, `testbed table5`'s first study)", 21 * 49.5),
                        ("`standard` benchmark, one controller (500 tasks × 10 s)", 500 * 10.0)):
        b, a2 = sim_s * lp["published"] / 1e3 / 2, sim_s * lp["patched"] / 1e3 / 2
        L.append(f"| {name} | {sim_s:,.0f} s | {b:.0f} s | {a2:.0f} s |")
    L.append("")
    if gym_results:
        L.append("## Gymnasium environments (after; `crates/python/bench/throughput.py`, zero actions, 3 s each)\n")
        L.append("| environment | env steps/s | busy cores | env steps per CPU s | target |")
        L.append("|---|---:|---:|---:|---:|")
        targets = {"vector IbuvsVectorEnv N=8 (state)": "≥ 5,000", "vector IbuvsVectorEnv N=8 (pixels)": "≥ 1,000",
                   "single IbuvsEnv (state)": "≥ 4,000"}
        for r in gym_results:
            L.append(f"| {r['case']} | {r['steps_per_s']:,.0f} | {r['cores']:.2f} | {r['steps_per_core_s']:,.0f} | "
                     f"{targets.get(r['case'], '')} |")
        L.append("")
    else:
        L.append("Gymnasium environments: not measured (no `ibuvs` package in $VS_PYTHON, or `--skip-gym`).\n")
    L.append("## `testbed bench` (after, release, `--seconds 1`)\n")
    L.append("```\n" + bench_text.rstrip() + "\n```\n")
    out.mkdir(parents=True, exist_ok=True)
    (out / "README.md").write_text("\n".join(L))
    (out / "speed.json").write_text(json.dumps({"plant_us": plant, "loop_us_per_sim_ms": loop, "mujoco": mj,
                                                "gym": gym_results}, indent=1) + "\n")
    print(f"speed_docs: wrote {out / 'README.md'}")


if __name__ == "__main__":
    main()
