#!/usr/bin/env python3
"""The figures of the experiment pages (docs/experiments/figures/), plotted from the traces of
real runs: each of the paper's single-run scenarios is run with the testbed as shipped (its
whole duration, no viewer, a trace row every 10 physics steps), then plotted as the paper plots
it: the image trajectories of the four features (measured and desired), the average pixel
error, and the joint torques. Writes NAME.png per scenario and provenance.md (date, commit,
machine, the commands).

Usage: python3 scripts/docs/experiment_figures.py [--testbed PATH] [SCENARIO...]
Needs matplotlib (the `tune` extra has it) and a built testbed (default target/release/testbed,
else target/debug/testbed).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "docs" / "experiments" / "figures"
SCENARIOS = ["eih_pose1", "eih_pose2", "eih_pose3", "eth_cam1", "eth_cam2"]


def testbed(explicit: str | None) -> str:
    if explicit:
        return explicit
    for profile in ("release", "debug"):
        p = ROOT / "target" / profile / "testbed"
        if p.exists():
            return str(p)
    sys.exit("no target/{release,debug}/testbed: build it with cargo build --release --bin testbed")


def read_trace(path: Path) -> dict[str, list[float]]:
    with path.open() as f:
        rows = list(csv.DictReader(f))
    cols: dict[str, list[float]] = {k: [] for k in rows[0]}
    for r in rows:
        for k, v in r.items():
            cols[k].append(float(v) if v not in ("", None) else float("nan"))
    return cols


def plot(name: str, tr: dict[str, list[float]], summary: dict, png: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    t = tr["t"]
    fig, axes = plt.subplots(1, 3, figsize=(13, 4))
    ax = axes[0]
    colours = ["tab:red", "tab:green", "tab:blue", "tab:orange"]
    for i in range(1, 5):
        if f"u{i}" not in tr:
            continue
        ax.plot(tr[f"u{i}_des"], tr[f"v{i}_des"], "--", color=colours[i - 1], lw=0.8)
        ax.plot(tr[f"u{i}"], tr[f"v{i}"], "-", color=colours[i - 1], lw=1.0, label=f"feature {i}")
        ax.plot(tr[f"u{i}"][0], tr[f"v{i}"][0], "o", color=colours[i - 1], ms=4)
    ax.invert_yaxis()
    ax.set_xlabel("u (px)")
    ax.set_ylabel("v (px)")
    ax.set_title("image trajectories (solid measured, dashed desired)", fontsize=9)
    ax.legend(fontsize=7)
    ax.set_aspect("equal", adjustable="datalim")
    ax = axes[1]
    ax.plot(t, tr["err_avg_px"], color="k", lw=1)
    ax.axhline(10, color="tab:red", ls=":", lw=0.8, label="10 px (the paper's convergence)")
    ax.set_yscale("log")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("average pixel error (px)")
    ct = summary.get("convergent_time_s")
    ax.set_title(f"average error; convergent time {ct:.3f} s" if ct is not None else "average error", fontsize=9)
    ax.legend(fontsize=7)
    ax = axes[2]
    for j in range(1, 7):
        ax.plot(t, tr[f"tau{j}"], lw=0.8, label=f"τ{j}")
    ax.set_xlabel("t (s)")
    ax.set_ylabel("joint torque (N·m)")
    ax.set_title("joint torques", fontsize=9)
    ax.legend(fontsize=7, ncol=2)
    fig.suptitle(f"{name}: {summary.get('description', '')}", fontsize=10)
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--testbed", help="the testbed binary")
    ap.add_argument("scenarios", nargs="*", default=SCENARIOS)
    args = ap.parse_args()
    exe = testbed(args.testbed)
    OUT.mkdir(parents=True, exist_ok=True)
    work = ROOT / "out" / "experiment_figures"
    work.mkdir(parents=True, exist_ok=True)
    commands, lines = [], []
    for name in args.scenarios:
        trace, summ = work / f"{name}.csv", work / f"{name}.summary.json"
        cmd = [exe, "--scenario", name, "--rerun", "none", "--trace", str(trace), "--trace-every", "10",
               "--summary-json", str(summ)]
        t0 = time.perf_counter()
        subprocess.run(cmd, cwd=ROOT, check=True, capture_output=True)
        summary = json.loads(summ.read_text())
        desc = subprocess.run([exe, "list"], cwd=ROOT, capture_output=True, text=True).stdout
        summary["description"] = next((l.split(None, 1)[1].strip() for l in desc.splitlines()
                                       if l.split(None, 1)[:1] == [name]), "")
        plot(name, read_trace(trace), summary, OUT / f"{name}.png")
        rel = os.path.relpath(exe, ROOT)
        commands.append(f"{rel} --scenario {name} --rerun none --trace out/experiment_figures/{name}.csv --trace-every 10")
        ct = summary.get("convergent_time_s")
        lines.append(f"| {name} | {ct:.3f} s |" if ct is not None else f"| {name} | not converged |")
        lines[-1] += f" {summary.get('final_error_px', float('nan')):.2f} px | {time.perf_counter() - t0:.1f} s |"
        print(f"{name}: {lines[-1]}")
    commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True).stdout.strip()
    cpu = next((l.split(":", 1)[1].strip() for l in Path("/proc/cpuinfo").read_text().splitlines()
                if l.startswith("model name")), platform.machine()) if Path("/proc/cpuinfo").exists() else platform.machine()
    (OUT / "provenance.md").write_text(
        f"Figures written by `python3 scripts/docs/experiment_figures.py` on "
        f"{time.strftime('%Y-%m-%d', time.gmtime())} at commit {commit}, with `{os.path.relpath(exe, ROOT)}`, "
        f"on {cpu} ({len(os.sched_getaffinity(0))} cores). Each from one run of the shipped scenario:\n\n"
        "| scenario | convergent time | final error | wall (run and plot) |\n|---|---|---|---|\n"
        + "\n".join(lines) + "\n\n```text\n" + "\n".join(commands) + "\n```\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
