#!/usr/bin/env python3
"""Results pages measured from whole runs of the shipped scenarios, written by this script (never
copied by hand): each page section runs `testbed --scenario ... --rerun none --summary-json` for
every scenario it compares, then writes a Markdown table of the summaries' figures under
docs/results/generated/, opened by the command, date, commit and machine.

  as-built   each of the paper's five single-run scenarios as shipped (the arm as built:
             link masses off the URDF's, the colour board mounted) and on the URDF's own
             inertials (an overlay: every link-mass scale 1, nothing mounted), with the same
             controller and prior: what the plant's truth changes.
  rendered   the rendered camera: what its tracking tests print (crates/render/tests/
             render_track.rs: accuracy against the exact centroids, occlusion, leaving the
             image, noise), and eth_cam2 and eih_pose1 with the analytic and the rendered
             sensor (the closed loop, and its cost in simulated seconds per CPU second).
  rendered-table5
             Table 5 under the paper's protocol with either sensor (`testbed table5 --page`).

Usage: python3 scripts/docs/results_pages.py [--testbed PATH] [--jobs N] {as-built,rendered,rendered-table5,all}
Needs a built testbed (default target/release/testbed, else target/debug/testbed).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import tempfile
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
OUT = ROOT / "docs" / "results" / "generated"
PAPER_SCENARIOS = ["eth_cam1", "eth_cam2", "eih_pose1", "eih_pose2", "eih_pose3"]

# The URDF plant: the shipped scenario with the as-built table at its identity.
URDF_OVERLAY = """extends = "{base}"
description = "{name} on the URDF's inertials (results_pages.py: link-mass scale 1, nothing mounted)"

[plant.as_built]
link_mass_scale = [1.0, 1.0, 1.0, 1.0, 1.0, 1.0]
mounted = []
"""


def testbed(explicit: str | None) -> Path:
    """The testbed binary: `explicit`, else the release build, else the dev build."""
    if explicit:
        return Path(explicit)
    for profile in ("release", "debug"):
        p = ROOT / "target" / profile / "testbed"
        if p.exists():
            return p
    sys.exit("no target/{release,debug}/testbed: build it with cargo build --release --bin testbed")


def git(*args: str) -> str:
    """A git command's output in the repository, or "unknown"."""
    try:
        return subprocess.run(
            ["git", *args], cwd=ROOT, capture_output=True, text=True, check=True
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return "unknown"


def provenance(command: str, wall_s: float, binary: Path) -> str:
    """The line a generated page opens with: command, date, commit, machine, build, time."""
    dirty = " + changes" if git("status", "--porcelain", "--untracked-files=no") else ""
    cpu = platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    load = os.getloadavg()
    return (
        f"Written by `{command}` on {time.strftime('%Y-%m-%d', time.gmtime())} from commit "
        f"{git('rev-parse', '--short=10', 'HEAD')}{dirty} on {os.cpu_count()} cores ({cpu}), "
        f"{binary.parent.name} build, load average {load[0]:.1f} at the end: {wall_s:.0f} s wall."
    )


def run(binary: Path, scenario: str | Path) -> dict:
    """One whole run of `scenario` (no viewer), its summary JSON, with the process's CPU seconds
    (user + system) as `cpu_s`: a cost figure that other work on the machine does not inflate."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "summary.json"
        cmd = [str(binary), "--scenario", str(scenario), "--rerun", "none", "--summary-json", str(out)]
        r = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        if r.returncode != 0:
            sys.exit(f"{' '.join(cmd)} failed ({r.returncode}):\n{r.stderr[-2000:]}")
        summary = json.loads(out.read_text())
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    summary["cpu_s"] = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    return summary


def fmt_time(s: dict) -> str:
    t = s.get("convergent_time_s")
    return "—" if t is None else f"{t:.3f}"


def speed_excursions(s: dict) -> str:
    """The joints over their velocity limit: steps and peak speed."""
    parts = [
        f"{j['name']}: {j['steps_over_velocity_limit']} steps, peak {j['max_abs_velocity']:.3f} rad/s"
        for j in s["limits"]["joints"]
        if j["steps_over_velocity_limit"] > 0
    ]
    return "; ".join(parts) or "none"


def period2(s: dict) -> int:
    return sum(v for k, v in s.get("warnings", {}).items() if "period" in k.lower())


def as_built(binary: Path, jobs: int) -> tuple[str, float]:
    t0 = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        overlays = {}
        for name in PAPER_SCENARIOS:
            p = Path(tmp) / f"{name}_urdf.toml"
            p.write_text(URDF_OVERLAY.format(base=ROOT / "scenarios" / f"{name}.toml", name=name))
            overlays[name] = p
        todo = [(n, v, n if v == "as built" else overlays[n]) for n in PAPER_SCENARIOS for v in ("as built", "URDF")]
        with ThreadPoolExecutor(jobs) as pool:
            results = list(pool.map(lambda a: run(binary, a[2]), todo))
    by = {(n, v): r for (n, v, _), r in zip(todo, results)}
    lines = [
        "| scenario | convergent time (s): URDF plant → as built | final error (px) | RMS error (px) | period-2 warnings | joints over their velocity limit, as built |",
        "|---|---|---|---|---|---|",
    ]
    for n in PAPER_SCENARIOS:
        u, b = by[(n, "URDF")], by[(n, "as built")]
        lines.append(
            f"| {n} | {fmt_time(u)} → {fmt_time(b)} | {u['final_error_px']:.2f} → {b['final_error_px']:.2f} "
            f"| {u['rms_error_px']:.2f} → {b['rms_error_px']:.2f} | {period2(u)} → {period2(b)} | {speed_excursions(b)} |"
        )
    return "\n".join(lines) + "\n", time.time() - t0


def rendered(binary: Path, jobs: int) -> tuple[str, float]:
    t0 = time.time()
    todo = [(n, sensor, n if sensor == "analytic" else f"rendered/{n}") for n in ("eth_cam2", "eih_pose1") for sensor in ("analytic", "rendered")]
    # One at a time: the real-time factor is a cost figure.
    results = [run(binary, a[2]) for a in todo]
    lines = [
        "| scenario | sensor | convergent time (s) | final error (px) | RMS (px) | RMS last 10 s (px) | features lost | simulated s per CPU s (process start included) |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for (n, sensor, _), s in zip(todo, results):
        rt = s["simulated_s"] / s["cpu_s"] if s["cpu_s"] > 0 else float("nan")
        lines.append(
            f"| {n} | {sensor} | {fmt_time(s)} | {s['final_error_px']:.3f} | {s['rms_error_px']:.3f} "
            f"| {s['rms_error_last_10s_px']:.3f} | {s['features_lost']} | {rt:.1f} |"
        )
    tests = subprocess.run(
        ["cargo", "test", "-q", "-p", "vs-render", "--test", "render_track", "--", "--nocapture", "--test-threads", "1"],
        cwd=ROOT,
        capture_output=True,
        text=True,
    )
    if tests.returncode != 0:
        sys.exit(f"render_track failed:\n{tests.stdout[-2000:]}\n{tests.stderr[-2000:]}")
    printed = [
        l for l in tests.stdout.splitlines()
        if l.strip() and not l.startswith(("running ", "test ", "test result", "successes", "failures"))
    ]
    text = (
        "What `cargo test -q -p vs-render --test render_track -- --nocapture --test-threads 1` printed:\n\n"
        "```text\n" + "\n".join(printed) + "\n```\n\n"
        "The closed loop, one run at a time (49.5 s simulated):\n\n" + "\n".join(lines) + "\n"
    )
    return text, time.time() - t0


def rendered_table5(binary: Path, jobs: int) -> tuple[str, float]:
    """Table 5 under the paper's protocol with the rendered and the analytic sensor: the
    page `testbed table5 --page` writes, which this command then opens with its own line."""
    t0 = time.time()
    with tempfile.TemporaryDirectory() as tmp:
        page = Path(tmp) / "table5.md"
        subprocess.run(
            [str(binary), "table5", "--study", "rendered/table5", "--study", "table5", "--jobs", str(jobs), "--page", str(page)],
            cwd=ROOT, check=True, capture_output=True,
        )
        # Its first line is testbed's own provenance, naming the temporary file: this page's
        # first line (main) names this command instead.
        return page.read_text().split("\n", 1)[1].lstrip("\n"), time.time() - t0


PAGES = {"as-built": as_built, "rendered": rendered, "rendered-table5": rendered_table5}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("page", choices=[*PAGES, "all"])
    ap.add_argument("--testbed", help="the testbed binary (default: target/release, else target/debug)")
    ap.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="runs at a time where cost is not measured")
    a = ap.parse_args()
    binary = testbed(a.testbed)
    OUT.mkdir(parents=True, exist_ok=True)
    for name in PAGES if a.page == "all" else [a.page]:
        table, wall = PAGES[name](binary, a.jobs)
        command = f"python3 scripts/docs/results_pages.py {name}"
        page = OUT / f"{name}.md"
        page.write_text(f"{provenance(command, wall, binary)}\n\n{table}")
        print(f"wrote {page.relative_to(ROOT)}\n{table}")


if __name__ == "__main__":
    main()
