"""A residual policy on IBUVS-F, learnt with Stable-Baselines3's PPO.

The environment is ``ibuvs/EyeInHand-v0`` in the ``"residual"`` action mode: the torque is
IBUVS-F's (benchmarks/controllers/ibuvs_f.toml, calibration-free, run in Rust at 1 kHz) plus
a · 0.1 · τ_max, a ∈ [−1, 1]⁶ the policy's action, held for one camera frame. Episodes are the
``standard`` benchmark suite's eye-in-hand tasks (each reset draws one: start, goal, prior,
sensor); the policy is trained on the tasks with index ≥ 100 and scored on the eye-in-hand
tasks among the first 100, which it never saw, by the benchmark's own scoring
(:func:`ibuvs.benchmark.score_policy`), beside IBUVS-F alone on the same tasks.

Reward: the environment's, −e/100 − 0.1 · mean(a²) per frame (e the average true pixel error);
no termination on convergence (``convergence_px=0``), so the policy is paid for reaching the
goal fast and for staying there; episodes are ``--episode-s`` long (default 4 s, 120 frames).

Writes under ``--out`` (default docs/rl): ``monitor.csv`` (every training episode: return,
length, time), ``reward_curve.png`` (the training returns against steps; the deterministic
policy's mean return on 30 fixed evaluation episodes of the training tasks, about every
twelfth of the budget; IBUVS-F alone, a = 0, on the same 30 episodes), ``results.json`` (the
settings, the wall time, the evaluation returns, both benchmark reports with Wilson and
bootstrap intervals), ``results.md`` (the table) and the model (``ppo_residual.zip``, with its
``vecnormalize.pkl``).

Needs the optional extra: ``pip install './crates/python[rl]'`` (stable-baselines3, torch,
matplotlib, pandas); every import is checked before anything starts, and the results are written
before the plot is drawn. ``--smoke`` runs the whole pipeline at a tiny budget (CI, in a venv
holding only the ``rl`` extra): its figures mean nothing.

Run: python examples/sb3_residual.py [--timesteps 60000] [--seed 0] [--out docs/rl]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time
from pathlib import Path
from collections.abc import Callable
from typing import Any

import importlib.util
import subprocess
import sys

#: What the script imports (some only at its end, for the plot): all checked before it starts.
NEEDS = ("gymnasium", "numpy", "torch", "stable_baselines3", "matplotlib", "pandas", "ibuvs")


def check_imports() -> None:
    """Exit at once, naming what is missing, rather than after the training."""
    missing = [m for m in NEEDS if importlib.util.find_spec(m) is None]
    if missing:
        sys.exit(f"sb3_residual.py: missing {', '.join(missing)}: "
                 "install the rl extra, python3 -m pip install './crates/python[rl]'")


check_imports()

import gymnasium as gym  # noqa: E402
import numpy as np  # noqa: E402

import ibuvs  # noqa: E402, F401  (registers the ids)
from ibuvs.benchmark import benchmark, score_policy  # noqa: E402

ENV_ID = "ibuvs/EyeInHand-v0"
SUITE = "standard"
CONTROLLER = "ibuvs_f"
#: Tasks below this index are held out for scoring; the policy trains on the rest.
HELD_OUT_BELOW = 100


def env_kwargs(indices: list[int], episode_s: float) -> dict[str, Any]:
    """The environment every training and baseline episode uses."""
    return dict(
        action_mode="residual",
        suite=SUITE,
        suite_setup="eye_in_hand",
        suite_controller=CONTROLLER,
        suite_indices=indices,
        convergence_px=0.0,
        max_duration=episode_s,
    )


def split(smoke: bool) -> tuple[list[int], list[int]]:
    """(training task indices, held-out eye-in-hand task indices) of the suite."""
    bm = ibuvs.Benchmark(SUITE)
    eih = [i for i in range(len(bm)) if bm.factors(i)["setup"] == "eye_in_hand"]
    train = [i for i in eih if i >= HELD_OUT_BELOW]
    held = [i for i in eih if i < HELD_OUT_BELOW]
    return (train[:8], held[:2]) if smoke else (train, held)


def returns(env: gym.Env, act: Callable[[dict[str, np.ndarray]], np.ndarray], seeds: list[int]) -> list[float]:
    """The returns of `act` on the episodes reset with `seeds` (each draws its task and its
    scenario seed from its own reset seed: the same episodes for every `act`)."""
    out = []
    for s in seeds:
        obs, _ = env.reset(seed=s)
        total, done = 0.0, False
        while not done:
            obs, r, term, trunc, _ = env.step(act(obs))
            total += float(r)
            done = term or trunc
        out.append(total)
    return out


def plot(monitor_csv: Path, evals: list[tuple[int, float]], baseline: list[float], png: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    df = pd.read_csv(monitor_csv, skiprows=1)
    steps = df["l"].cumsum()
    fig, ax = plt.subplots(figsize=(7, 4))
    ax.plot(steps, df["r"], ".", ms=2, alpha=0.25, color="tab:blue", label="training episode (stochastic policy)")
    window = max(1, min(50, len(df) // 5))
    ax.plot(steps, df["r"].rolling(window, min_periods=1).mean(), color="tab:blue", alpha=0.6,
            label=f"training, mean of {window} episodes")
    if evals:
        x, y = zip(*evals)
        ax.plot(x, y, "o-", color="tab:green", label=f"deterministic policy, the {len(baseline)} evaluation episodes")
    m = float(np.mean(baseline))
    ax.axhline(m, color="tab:red", ls="--", label=f"IBUVS-F alone (a = 0), the same episodes: {m:.2f}")
    ax.set_xlabel("environment steps (frames of 33 ms)")
    ax.set_ylabel("episode return")
    ax.set_title(title)
    ax.legend(loc="lower right", fontsize=8)
    fig.tight_layout()
    fig.savefig(png, dpi=120)
    plt.close(fig)


def row(label: str, rep: dict[str, Any]) -> str:
    o = rep["overall"]
    lo, hi = o["success_ci"]
    t, tl, th = o["median_time_s"] or (float("nan"),) * 3
    e, el, eh = o["median_final_error_px"] or (float("nan"),) * 3
    return (f"| {label} | {o['successes']}/{o['tasks']} = {100 * o['success_rate']:.1f} % "
            f"[{100 * lo:.1f}, {100 * hi:.1f}] | {t:.2f} s [{tl:.2f}, {th:.2f}] | {e:.2f} px [{el:.2f}, {eh:.2f}] |")


def provenance() -> str:
    """Date, commit and machine of this run, for the results page."""
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                check=True, cwd=Path(__file__).resolve().parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        commit = "unknown"
    return (f"Written by `python examples/sb3_residual.py` on {time.strftime('%Y-%m-%d', time.gmtime())} "
            f"at commit {commit}, {len(os.sched_getaffinity(0))} cores, {platform.machine()} "
            f"{platform.system()}, torch threads as set.")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    p.add_argument("--timesteps", type=int, default=60_000, help="PPO's training budget (env steps)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--envs", type=int, default=4, help="environments in SB3's DummyVecEnv")
    p.add_argument("--episode-s", type=float, default=4.0, help="episode length (s)")
    p.add_argument("--threads", type=int, default=2, help="torch threads")
    p.add_argument("--out", type=Path, default=Path("docs/rl"))
    p.add_argument("--smoke", action="store_true", help="a tiny budget: the pipeline only (CI)")
    args = p.parse_args()

    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.vec_env import DummyVecEnv, VecMonitor, VecNormalize

    torch.set_num_threads(args.threads)
    if args.smoke:
        args.timesteps, args.envs = 256, 2
    args.out.mkdir(parents=True, exist_ok=True)
    train, held = split(args.smoke)
    kwargs = env_kwargs(train, args.episode_s)

    t0 = time.perf_counter()
    # Environment k's resets are seeded seed + k by PPO (DummyVecEnv.seed).
    venv = DummyVecEnv([lambda: gym.make(ENV_ID, **kwargs)] * args.envs)
    venv = VecMonitor(venv, filename=str(args.out / "monitor.csv"))
    # Pixels are hundreds, joint speeds tenths: running normalisation of the observation's
    # continuous keys (not the MultiBinary `visible`) and of the reward.
    venv = VecNormalize(venv, norm_obs_keys=["pixels", "desired", "q", "dq"], gamma=0.98)
    n_steps = 64 if args.smoke else 512
    model = PPO(
        "MultiInputPolicy",
        venv,
        n_steps=n_steps,
        batch_size=min(256, n_steps * args.envs),
        n_epochs=10,
        gamma=0.98,
        gae_lambda=0.95,
        learning_rate=3e-4,
        clip_range=0.2,
        ent_coef=0.0,
        # A small initial exploration (σ = e^−1.5 ≈ 0.22 of the residual's half-width): IBUVS-F
        # already converges, and a σ of 1 would shake the arm by 10 % of τ_max every frame.
        policy_kwargs=dict(log_std_init=-1.5, net_arch=dict(pi=[64, 64], vf=[64, 64])),
        seed=args.seed,
        device="cpu",
        verbose=0,
    )
    def policy(obs: dict[str, np.ndarray]) -> np.ndarray:
        return model.predict(venv.normalize_obs(obs), deterministic=True)[0]

    # Evaluation episodes: training tasks (the held-out ones are for the final score only),
    # fixed reset seeds, so every evaluation and IBUVS-F alone see the same episodes.
    eval_env = gym.make(ENV_ID, **kwargs)
    seeds = [10_000 + args.seed + k for k in range(2 if args.smoke else 30)]
    zero = np.zeros(eval_env.action_space.shape, dtype=np.float32)
    base = returns(eval_env, lambda obs: zero, seeds)
    evals: list[tuple[int, float]] = []
    eval_every = max(n_steps * args.envs, args.timesteps // 12)

    class Evaluate(BaseCallback):
        def _on_step(self) -> bool:
            if self.num_timesteps // eval_every > len(evals) - 1:
                evals.append((self.num_timesteps, float(np.mean(returns(eval_env, policy, seeds)))))
            return True

    model.learn(total_timesteps=args.timesteps, callback=Evaluate())
    evals.append((model.num_timesteps, float(np.mean(returns(eval_env, policy, seeds)))))
    train_s = time.perf_counter() - t0
    model.save(args.out / "ppo_residual.zip")
    venv.save(str(args.out / "vecnormalize.pkl"))
    venv.training = False

    t1 = time.perf_counter()
    env = gym.make(ENV_ID, **kwargs)
    learnt = score_policy(policy, env, SUITE, held, controller=CONTROLLER, name="PPO residual on IBUVS-F")
    alone = benchmark(SUITE, CONTROLLER, indices=held)
    score_s = time.perf_counter() - t1

    table = "\n".join([
        f"Held-out tasks: the {len(held)} eye-in-hand tasks among `{SUITE}`'s first {HELD_OUT_BELOW} "
        f"(training drew from the {len(train)} eye-in-hand tasks with index ≥ {HELD_OUT_BELOW}).",
        "",
        "| Controller | success (Wilson 95 %) | median convergent time (bootstrap 95 %) | median final error |",
        "|---|---|---|---|",
        row("PPO residual on IBUVS-F", learnt.report),
        row("IBUVS-F alone", alone.report),
    ])
    results = {
        "env": ENV_ID, "env_kwargs": {k: (list(v) if isinstance(v, range) else v) for k, v in kwargs.items()
                                      if k != "suite_indices"},
        "train_tasks": len(train), "held_out_tasks": held,
        "timesteps": args.timesteps, "seed": args.seed, "envs": args.envs, "smoke": args.smoke,
        "train_wall_s": train_s, "score_wall_s": score_s,
        "cores": len(os.sched_getaffinity(0)), "torch_threads": args.threads,
        "machine": platform.platform(), "torch": torch.__version__,
        "training_episodes": int(sum(1 for _ in open(args.out / "monitor.csv")) - 2),
        "eval_episodes": len(seeds), "ibuvs_f_eval_return_mean": float(np.mean(base)),
        "eval_returns": [{"steps": n, "mean_return": r} for n, r in evals],
        "policy": learnt.report, "ibuvs_f": alone.report,
    }
    (args.out / "results.json").write_text(json.dumps(results, indent=1))
    (args.out / "results.md").write_text(provenance() + "\n\n" + table + "\n")
    # The plot last: the results above are written whatever happens to it.
    plot(args.out / "monitor.csv", evals, base, args.out / "reward_curve.png",
         f"PPO residual on IBUVS-F, {ENV_ID}, seed {args.seed}")
    print(f"trained {args.timesteps} steps in {train_s:.0f} s on {results['cores']} cores (evaluations included); "
          f"scored in {score_s:.0f} s")
    print(f"evaluation return (the same {len(seeds)} episodes): IBUVS-F alone {np.mean(base):.3f}; policy "
          + ", ".join(f"{r:.3f} @ {n}" for n, r in evals))
    print(table)


if __name__ == "__main__":
    main()
