#!/usr/bin/env python3
"""The F/A map of issue 11: t_F / t_A over K_y, the image unit and alpha1.

Reads two `testbed sweep` CSVs of the same base scenario and grid over k_y and image_unit_px:
one of IBUVS-A (alpha1 = 1, lambda = the group's A gain) and one of IBUVS-F (alpha1 swept,
lambda = the group's F gain). Writes the joined table (one row per k_y x unit x alpha1, with
t_A, t_F and their ratio) as CSV and a PNG with one heat map per alpha1.

Produce the inputs and the map (the paper's protocol, Table 5's group 4 gains), from the
repository root:

    cargo build --bin testbed
    ./target/debug/testbed sweep -s table5_base --param alpha1=1 --param lambda=0.23 \
        --param k_y=0.003,0.01,0.03,0.1,0.3 --param image_unit_px=1,70,700,7000 \
        --csv docs/fa_map_a.csv
    ./target/debug/testbed sweep -s table5_base --param alpha1=0.5,0.6,0.8 --param lambda=0.05 \
        --param k_y=0.003,0.01,0.03,0.1,0.3 --param image_unit_px=1,70,700,7000 \
        --csv docs/fa_map_f.csv
    python3 -m pip install matplotlib   # once
    python3 scripts/fa_map.py docs/fa_map_a.csv docs/fa_map_f.csv docs/fa_map

which writes docs/fa_map.csv and docs/fa_map.png. A run that never converges within the sweep's
duration has no time; its ratio is written empty and drawn hatched (F never: ratio > duration /
t_A; A never: ratio < t_F / duration).
"""

import csv
import math
import sys


def read(path):
    """Rows of a sweep CSV, keyed by (k_y, image_unit_px, alpha1)."""
    out = {}
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            key = (float(r["k_y"]), float(r["image_unit_px"]), float(r["alpha1"]))
            t = r["convergent_time_s"]
            ok = r["stopped_early"] == "" and r["error"] == ""
            out[key] = {
                "t": float(t) if t and ok else None,
                "final": float(r["final_error_px"]) if r["final_error_px"] else math.nan,
                "vel": float(r["max_velocity_ratio"]) if r["max_velocity_ratio"] else math.nan,
                "sim": float(r["simulated_s"]) if r["simulated_s"] else math.nan,
                "stopped": r["stopped_early"],
            }
    return out


def main():
    if len(sys.argv) != 4:
        sys.exit(__doc__)
    a_path, f_path, stem = sys.argv[1:]
    a = read(a_path)
    f = read(f_path)
    kys = sorted({k[0] for k in f})
    units = sorted({k[1] for k in f})
    alphas = sorted({k[2] for k in f})
    rows = []
    for al in alphas:
        for ky in kys:
            for u in units:
                ra = a.get((ky, u, 1.0))
                rf = f.get((ky, u, al))
                ta = ra["t"] if ra else None
                tf = rf["t"] if rf else None
                ratio = tf / ta if ta and tf else None
                rows.append(
                    {
                        "k_y": ky,
                        "image_unit_px": u,
                        "alpha1": al,
                        "t_A_s": ta,
                        "t_F_s": tf,
                        "ratio_tF_over_tA": ratio,
                        "A_max_velocity_ratio": ra["vel"] if ra else None,
                        "F_max_velocity_ratio": rf["vel"] if rf else None,
                        "A_final_error_px": ra["final"] if ra else None,
                        "F_final_error_px": rf["final"] if rf else None,
                        "F_stopped_early": rf["stopped"] if rf else "",
                    }
                )
    with open(stem + ".csv", "w", newline="") as out:
        w = csv.DictWriter(out, fieldnames=list(rows[0].keys()))
        w.writeheader()
        for r in rows:
            w.writerow({k: ("" if v is None else v) for k, v in r.items()})

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np
    from matplotlib.colors import LogNorm

    fig, axes = plt.subplots(1, len(alphas), figsize=(4.2 * len(alphas), 4.2), squeeze=False)
    norm = LogNorm(vmin=0.1, vmax=10.0)
    im = None
    for ax, al in zip(axes[0], alphas):
        grid = np.full((len(kys), len(units)), np.nan)
        for r in rows:
            if r["alpha1"] != al:
                continue
            i, j = kys.index(r["k_y"]), units.index(r["image_unit_px"])
            if r["ratio_tF_over_tA"] is not None:
                grid[i, j] = r["ratio_tF_over_tA"]
        im = ax.imshow(grid, origin="lower", cmap="RdBu_r", norm=norm, aspect="auto")
        for r in rows:
            if r["alpha1"] != al:
                continue
            i, j = kys.index(r["k_y"]), units.index(r["image_unit_px"])
            if r["ratio_tF_over_tA"] is not None:
                txt = f"{r['ratio_tF_over_tA']:.2f}"
            elif r["t_F_s"] is None and r["t_A_s"] is not None:
                txt = "F never"
            elif r["t_A_s"] is None and r["t_F_s"] is not None:
                txt = "A never"
            else:
                txt = "both never"
            if r["ratio_tF_over_tA"] is None:
                ax.add_patch(
                    plt.Rectangle((j - 0.5, i - 0.5), 1, 1, fill=False, hatch="//", lw=0)
                )
            ax.text(j, i, txt, ha="center", va="center", fontsize=8)
        ax.set_xticks(range(len(units)), [f"{u:g}" for u in units])
        ax.set_yticks(range(len(kys)), [f"{k:g}" for k in kys])
        ax.set_xlabel("image unit (px)")
        if al == alphas[0]:
            ax.set_ylabel("K_y (in the prior's 700 px unit)")
        ax.set_title(f"t_F / t_A, alpha1 = {al:g}")
    fig.colorbar(im, ax=axes[0].tolist(), label="t_F / t_A (< 1: IBUVS-F faster)")
    fig.suptitle(
        "IBUVS-F vs IBUVS-A, paper protocol (30 Hz, torque held), Table 5 group 4 gains "
        "(lambda_A 0.23, lambda_F 0.05);\nimage unit 700 px = the prior's nominal focal length, K_y converted with the unit (IBUVS-A unchanged)",
        fontsize=10,
        y=1.06,
    )
    fig.savefig(stem + ".png", dpi=110, bbox_inches="tight")
    print(f"wrote {stem}.csv and {stem}.png")


if __name__ == "__main__":
    main()
