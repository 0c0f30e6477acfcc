"""The image observation's two paths compared: rendered at the camera's resolution then resized
(``camera_image(w, h, oversample=0)``, the old path) against rendered at the observation's size
(``oversample=1``, the default) or at k × it then resized (``oversample=k``).

Along one run of ``ibuvs/EyeToHand-v0`` (seeded random actions, ``--steps`` env steps), every
env step renders the same state by each path, and the script prints per path: the time per
frame (CPU), the frames' mean and standard deviation (over all pixels and channels, averaged
over the frames), and against the full-resolution path: the mean absolute pixel difference,
the largest, and the histogram distance (total variation of the 256-bin histograms of all the
run's pixel values, per channel, the largest of the three; 0 identical, 1 disjoint).

Run: python crates/python/bench/pixel_paths.py [--steps 150] [--size 84] [--md PATH]
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import time
from datetime import datetime, timezone

import gymnasium as gym
import numpy as np

import ibuvs  # noqa: F401  (registers the ids)

ENV_ID = "ibuvs/EyeToHand-v0"


def provenance() -> str:
    root = os.path.dirname(os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], cwd=root, capture_output=True,
                                text=True, check=True).stdout.strip()
        if subprocess.run(["git", "status", "--porcelain", "--untracked-files=no"], cwd=root,
                          capture_output=True, text=True).stdout.strip():
            commit += " with uncommitted changes"
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    model = "unknown"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    model = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    when = datetime.now(timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    return (f"{when}; commit `{commit}`; {platform.machine()}, {os.cpu_count()} logical cores, {model}; "
            f"load average {os.getloadavg()[0]:.1f}")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--steps", type=int, default=150, help="env steps of the run (one frame per path each)")
    p.add_argument("--size", type=int, default=84, help="the observation's side (px)")
    p.add_argument("--paths", default="0,1,2,4", help="the oversample factors compared (0: the full frame)")
    p.add_argument("--md", default=None, help="write the table as Markdown here")
    args = p.parse_args()
    paths = [int(x) for x in args.paths.split(",")]
    env = gym.make(ENV_ID, observation_mode="state")
    env.reset(seed=0)
    env.action_space.seed(0)
    sim = env.unwrapped._sim
    frames: dict[int, list[np.ndarray]] = {k: [] for k in paths}
    cpu = {k: 0.0 for k in paths}
    for k in paths:  # each renderer made before timing
        sim.camera_image(args.size, args.size, oversample=k)
    for _ in range(args.steps):
        _, _, term, trunc, _ = env.step(env.action_space.sample())
        for k in paths:
            t0 = time.process_time()
            img = sim.camera_image(args.size, args.size, oversample=k)
            cpu[k] += time.process_time() - t0
            frames[k].append(img)
        if term or trunc:
            env.reset()
    env.close()
    full = np.stack(frames[0]).astype(np.float64) if 0 in frames else None
    rows = []
    for k in paths:
        f = np.stack(frames[k]).astype(np.float64)
        means = f.reshape(len(f), -1).mean(axis=1)
        stds = f.reshape(len(f), -1).std(axis=1)
        label = {0: "full frame, resized (the old path)", 1: "at the size (the default)"}.get(k, f"{k} × the size, resized")
        row = {"path": label,
               "ms": 1e3 * cpu[k] / args.steps, "mean": means.mean(), "std": stds.mean()}
        if full is not None:
            d = np.abs(f - full)
            tv = 0.0
            for c in range(3):
                ha = np.bincount(f[..., c].astype(np.int64).ravel(), minlength=256) / f[..., c].size
                hb = np.bincount(full[..., c].astype(np.int64).ravel(), minlength=256) / full[..., c].size
                tv = max(tv, 0.5 * float(np.abs(ha - hb).sum()))
            fm = full.reshape(len(full), -1)
            row.update(mad=d.mean(), max=d.max(), tv=tv,
                       dmean=np.abs(means - fm.mean(axis=1)).max(), dstd=np.abs(stds - fm.std(axis=1)).max())
        rows.append(row)
    head = (f"| path ({args.size} × {args.size}) | CPU ms per frame | mean | std | largest per-frame Δmean | "
            "largest per-frame Δstd | mean abs. pixel diff. | largest pixel diff. | histogram distance |")
    lines = [head, "|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for r in rows:
        lines.append(f"| {r['path']} | {r['ms']:.2f} | {r['mean']:.2f} | {r['std']:.2f} | {r.get('dmean', 0):.3f} | "
                     f"{r.get('dstd', 0):.3f} | {r.get('mad', 0):.3f} | {r.get('max', 0):.0f} | {r.get('tv', 0):.4f} |")
    text = "\n".join(lines)
    print(text)
    if args.md:
        with open(args.md, "w") as fh:
            fh.write(f"Written by `python crates/python/bench/pixel_paths.py --steps {args.steps} --size {args.size}` "
                     f"(do not edit by hand): {ENV_ID}, seeded random actions, one frame per path at each of "
                     f"{args.steps} env steps; differences against the full-frame path over the same states.\n\n")
            fh.write(f"- {provenance()}\n\n{text}\n")


if __name__ == "__main__":
    main()
