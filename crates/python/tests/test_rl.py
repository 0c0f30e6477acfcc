"""Learning on the environments (issue 22): Stable-Baselines3's checker, episodes drawn from a
benchmark suite, a residual policy scored on the benchmark, the training example's smoke run.

Stable-Baselines3 (and torch) are optional (``pip install ./crates/python[rl]``); CI installs
them, so these tests run there. Without them the SB3 tests are skipped, never passed.
"""

from __future__ import annotations

import subprocess
import sys
import warnings
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest

import ibuvs  # noqa: F401  (registers the ids)
from ibuvs.benchmark import benchmark, score_policy

ROOT = Path(__file__).resolve().parents[3]


@pytest.mark.parametrize("env_id", ["ibuvs/EyeToHand-v0", "ibuvs/EyeInHand-v0"])
def test_sb3_check_env_gives_no_warning_on_the_default_mode(env_id: str) -> None:
    env_checker = pytest.importorskip("stable_baselines3.common.env_checker")
    env = gym.make(env_id, max_duration=0.5)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env_checker.check_env(env.unwrapped, warn=True, skip_render_check=True)
    assert [str(w.message) for w in caught] == []


def test_suite_resets_draw_its_tasks_seeded_and_within_the_indices() -> None:
    kw = dict(suite="smoke", suite_setup="eye_in_hand", suite_indices=range(0, 20))
    a, b = gym.make("ibuvs/EyeInHand-v0", **kw), gym.make("ibuvs/EyeInHand-v0", **kw)
    pool = set(a.unwrapped.tasks.indices)
    # smoke's tasks are half eye-in-hand, drawn in turn with eye-to-hand by weight 1 : 1.
    assert 4 <= len(pool) <= 16 and pool <= set(range(20))
    drawn = []
    for s in range(8):
        oa, ia = a.reset(seed=s)
        ob, ib = b.reset(seed=s)
        assert ia["task"] == ib["task"] and ia["task"] in pool
        np.testing.assert_array_equal(oa["q"], ob["q"])
        drawn.append(ia["task"])
    assert len(set(drawn)) > 1
    # The episode starts where the task starts: the suite's scenario text, its initial q.
    bm = ibuvs.Benchmark("smoke")
    obs, info = a.reset(seed=3)
    text = bm.scenario_text(info["task"], "ibuvs_f")
    assert "benchmarks/controllers/ibuvs_f" in text
    q0 = [float(x) for x in text.split("initial_q = [", 1)[1].split("]", 1)[0].split(",")]
    np.testing.assert_allclose(obs["q"], q0, atol=1e-12)


def test_suite_options_are_checked() -> None:
    with pytest.raises(ValueError, match="suite_setup"):
        gym.make("ibuvs/EyeInHand-v0", suite="smoke")  # smoke draws both set-ups
    with pytest.raises(ValueError, match="outside suite"):
        gym.make("ibuvs/EyeInHand-v0", suite="smoke", suite_setup="eye_in_hand", suite_indices=[99])
    with pytest.raises(ValueError, match="only with suite"):
        gym.make("ibuvs/EyeInHand-v0", suite_setup="eye_in_hand")
    with pytest.raises(ValueError, match="vectorization_mode='sync'"):
        gym.make_vec("ibuvs/EyeInHand-v0", num_envs=2, suite="smoke")


def test_zero_residual_policy_scores_what_its_controller_scores() -> None:
    """The residual's baseline: with a = 0 the policy path is the controller file's run."""
    env = gym.make("ibuvs/EyeInHand-v0", action_mode="residual", suite="smoke", suite_setup="eye_in_hand")
    idx = env.unwrapped.tasks.indices[:3]
    zero = np.zeros(6, dtype=np.float32)
    pol = score_policy(lambda obs: zero, env, "smoke", idx, name="zero residual")
    ref = benchmark("smoke", "ibuvs_f", indices=idx)
    for p, r in zip(pol.rows, ref.rows, strict=True):
        assert p["task"] == r["task"]
        assert p["metrics"]["success"] == r["metrics"]["success"]
        assert p["metrics"]["final_error_px"] == pytest.approx(r["metrics"]["final_error_px"], rel=1e-9, abs=1e-9)
    # A large residual is felt: a saturating constant action changes the final errors.
    full = score_policy(lambda obs: np.ones(6, dtype=np.float32), env, "smoke", idx[:1], name="push")
    assert full.rows[0]["metrics"]["final_error_px"] != pytest.approx(ref.rows[0]["metrics"]["final_error_px"])


def test_training_example_smoke(tmp_path: Path) -> None:
    """examples/sb3_residual.py end to end at a tiny budget (CI's smoke run; not a result)."""
    pytest.importorskip("stable_baselines3")
    out = tmp_path / "rl"
    run = subprocess.run(
        [sys.executable, str(ROOT / "examples" / "sb3_residual.py"), "--smoke", "--out", str(out)],
        capture_output=True, text=True, timeout=600,
    )
    assert run.returncode == 0, run.stdout[-3000:] + run.stderr[-3000:]
    for name in ("reward_curve.png", "results.json", "monitor.csv"):
        assert (out / name).is_file(), name
