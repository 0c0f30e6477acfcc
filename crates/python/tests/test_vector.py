"""The vector environments (``gym.make_vec``): one Rust batch against N single environments."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.vector import AutoresetMode, SyncVectorEnv, VectorEnv
from gymnasium.vector.utils import batch_space, iterate

import ibuvs
import ibuvs.gym
from ibuvs.gym import ACTION_MODES, IbuvsEnv, IbuvsVectorEnv

N = 8
#: A short episode (10 steps of 33 ms), so that 40 steps see several truncations and autoresets.
SHORT = 0.3


def single_rollout(
    kwargs: dict[str, Any], n: int, seed: int, actions: np.ndarray
) -> list[tuple[Any, ...]]:
    """n single IbuvsEnvs stepped by hand as Gymnasium's NEXT_STEP autoreset does: reset(seed + i)
    first, and after a termination or truncation the next step is reset() (reward 0)."""
    envs = [IbuvsEnv(**kwargs) for _ in range(n)]
    first = [env.reset(seed=seed + i) for i, env in enumerate(envs)]
    out: list[tuple[Any, ...]] = [tuple(first)]
    done = [False] * n
    for a in actions:
        row = []
        for i, env in enumerate(envs):
            if done[i]:
                obs, info = env.reset()
                row.append((obs, 0.0, False, False, info))
            else:
                row.append(env.step(a[i]))
            done[i] = bool(row[-1][2] or row[-1][3])
        out.append(tuple(row))
    return out


def assert_same_obs(batched: Any, single: Any, i: int) -> None:
    if isinstance(batched, dict):
        assert set(batched) == set(single)
        for k in batched:
            np.testing.assert_array_equal(batched[k][i], single[k], err_msg=k, strict=True)
    else:
        np.testing.assert_array_equal(batched[i], single, strict=True)


def same(a: Any, b: Any) -> bool:
    """Equal bit for bit, types, dtypes and shapes included, NaN equal to NaN (Gymnasium's
    ``data_equivalence(exact=True)`` takes NaN ≠ NaN, and the error is NaN before a first truth
    evaluation)."""
    if type(a) is not type(b):
        return False
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, np.ndarray):
        if a.dtype != b.dtype or a.shape != b.shape:
            return False
        if a.dtype == object:
            return all(same(x, y) for x, y in zip(a.ravel(), b.ravel()))
        return bool(np.array_equal(a, b, equal_nan=a.dtype.kind in "fc"))
    if isinstance(a, float):
        return a == b or (np.isnan(a) and np.isnan(b))
    return bool(a == b)


def random_actions(space: gym.Space, steps: int, seed: int) -> np.ndarray:
    """Seeded random actions in (a little beyond) the batched Box: the clip is exercised too."""
    rng = np.random.default_rng(seed)
    low, high = space.low, space.high
    span = high - low
    a = low - 0.1 * span + 1.2 * span * rng.random((steps, *space.shape))
    return a.astype(space.dtype)


CASES = [
    ("ibuvs/EyeToHand-v0", {"action_mode": "normalized"}),
    ("ibuvs/EyeToHand-v0", {"action_mode": "torque"}),
    ("ibuvs/EyeInHand-v0", {"action_mode": "gravity_compensated"}),
    ("ibuvs/EyeToHand-v0", {"action_mode": "joint_velocity"}),
    # The scenario's controller with a small residual: converges, so episodes terminate too.
    ("ibuvs/EyeToHand-v0", {"action_mode": "residual", "convergence_px": 60.0}),
    ("ibuvs/EyeInHand-v0", {"action_mode": "normalized", "torque_penalty": 0.5}),
]


@pytest.mark.parametrize(("env_id", "kwargs"), CASES, ids=[f"{e[6:]}-{k['action_mode']}" for e, k in CASES])
def test_vector_env_gives_the_single_envs_trajectories_bit_for_bit(env_id: str, kwargs: dict[str, Any]) -> None:
    kwargs = {**kwargs, "max_duration": SHORT}
    steps, seed = 40, 7
    vec = gym.make_vec(env_id, num_envs=N, vectorization_mode="vector_entry_point", **kwargs)
    assert isinstance(vec.unwrapped, IbuvsVectorEnv)
    actions = random_actions(vec.action_space, steps, seed=123)
    obs, info = vec.reset(seed=seed)
    scenario = ibuvs.GYM_ENV_IDS[env_id]
    expected = single_rollout({"scenario": scenario, **kwargs}, N, seed, actions)
    for i in range(N):
        assert_same_obs(obs, expected[0][i][0], i)
        assert info["t"][i] == expected[0][i][1]["t"]
    resets = terminations = 0
    for k in range(steps):
        obs, rew, term, trunc, info = vec.step(actions[k])
        assert rew.dtype == np.float64 and term.dtype == np.bool_ and trunc.dtype == np.bool_
        for i in range(N):
            e_obs, e_rew, e_term, e_trunc, e_info = expected[k + 1][i]
            assert_same_obs(obs, e_obs, i)
            assert rew[i] == e_rew, (k, i, rew[i], e_rew)
            assert (term[i], trunc[i]) == (e_term, e_trunc), (k, i)
            assert info["t"][i] == e_info["t"]
            np.testing.assert_array_equal(info["err_avg_px"][i], e_info["err_avg_px"])
            np.testing.assert_array_equal(info["true_pixels"][i], e_info["true_pixels"])
            assert info["stopped_early"][i] == e_info["stopped_early"]
        resets += int(np.sum(info["t"] == 0.0))
        terminations += int(np.sum(term))
    assert resets >= N, "no autoreset seen: the test would not check it"
    if kwargs.get("convergence_px"):
        assert terminations > 0, "no termination seen"
    vec.close()


def test_vector_pixels_match_the_single_envs() -> None:
    kwargs = {"observation_mode": "state+pixels", "max_duration": 0.1, "image_size": (64, 48)}
    n, steps = 3, 8
    vec = gym.make_vec("ibuvs/EyeToHand-v0", num_envs=n, **kwargs)
    assert vec.single_observation_space["image"].shape == (48, 64, 3)
    actions = random_actions(vec.action_space, steps, seed=5)
    obs, _ = vec.reset(seed=3)
    expected = single_rollout({"scenario": "eth_cam2", **kwargs}, n, 3, actions)
    for i in range(n):
        assert_same_obs(obs, expected[0][i][0], i)
    for k in range(steps):
        obs, rew, term, trunc, _ = vec.step(actions[k])
        for i in range(n):
            assert_same_obs(obs, expected[k + 1][i][0], i)
            assert rew[i] == expected[k + 1][i][1]
    # The image observation alone, at the camera's resolution, and render().
    vec = gym.make_vec(
        "ibuvs/EyeInHand-v0", num_envs=2, observation_mode="pixels", image_size=None, render_mode="rgb_array"
    )
    obs, _ = vec.reset(seed=0)
    single = IbuvsEnv("eih_pose1", observation_mode="pixels", image_size=None, render_mode="rgb_array")
    s_obs, _ = single.reset(seed=1)
    assert obs.shape == (2, 480, 640, 3) and obs.dtype == np.uint8
    np.testing.assert_array_equal(obs[1], s_obs)
    frames = vec.render()
    assert isinstance(frames, tuple) and len(frames) == 2
    np.testing.assert_array_equal(frames[1], single.render())


def test_vector_env_matches_sync_vector_env() -> None:
    """make_vec's "sync" mode (Gymnasium's SyncVectorEnv over gym.make'd single environments)
    still works, and gives the same steps, infos included."""
    kwargs = {"max_duration": SHORT}
    vec = gym.make_vec("ibuvs/EyeToHand-v0", num_envs=4, **kwargs)
    sync = gym.make_vec("ibuvs/EyeToHand-v0", num_envs=4, vectorization_mode="sync", **kwargs)
    assert isinstance(sync, SyncVectorEnv) and isinstance(vec, IbuvsVectorEnv)
    assert vec.single_observation_space == sync.single_observation_space
    assert vec.observation_space == sync.observation_space
    assert vec.action_space == sync.action_space
    assert vec.metadata["autoreset_mode"] == sync.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    actions = random_actions(vec.action_space, 25, seed=9)
    assert same(vec.reset(seed=11), sync.reset(seed=11))
    for a in actions:
        assert same(vec.step(a), sync.step(a))
    # A reset with a mask, then steps again.
    mask = np.array([True, False, True, False])
    assert same(vec.reset(options={"reset_mask": mask.copy()}), sync.reset(options={"reset_mask": mask.copy()}))
    for a in actions[:5]:
        assert same(vec.step(a), sync.step(a))
    vec.close()
    sync.close()


@pytest.mark.parametrize("observation_mode", ibuvs.gym.OBSERVATION_MODES)
@pytest.mark.parametrize("env_id", ["ibuvs/EyeToHand-v0", "ibuvs/EyeInHand-v0"])
def test_vector_env_api(env_id: str, observation_mode: str) -> None:
    """What Gymnasium's vector API asks (Gymnasium 1.4 has no vector env checker): the spaces
    batched from the single ones, reset/step types, shapes and dtypes, every observation in the
    space, seeding determinism, returned arrays not reused."""
    n = 3
    vec = gym.make_vec(env_id, num_envs=n, observation_mode=observation_mode, max_duration=0.2, image_size=(32, 24))
    assert isinstance(vec, VectorEnv) and vec.num_envs == n
    single = gym.make(env_id, observation_mode=observation_mode, max_duration=0.2, image_size=(32, 24))
    assert vec.single_observation_space == single.observation_space
    assert vec.single_action_space == single.action_space
    assert vec.observation_space == batch_space(single.observation_space, n)
    assert vec.action_space == batch_space(single.action_space, n)
    assert vec.metadata["autoreset_mode"] == AutoresetMode.NEXT_STEP
    assert vec.metadata["render_fps"] == single.metadata["render_fps"]

    obs, info = vec.reset(seed=0)
    assert vec.observation_space.contains(obs)
    assert isinstance(info, dict) and all(isinstance(v, np.ndarray) for v in info.values())
    for key in ibuvs.gym.INFO_KEYS:
        assert info[f"_{key}"].shape == (n,) and info[f"_{key}"].all()
    assert same((obs, info), vec.reset(seed=0))
    vec.action_space.seed(0)
    previous = None
    for _ in range(10):
        obs, rew, term, trunc, info = vec.step(vec.action_space.sample())
        assert vec.observation_space.contains(obs)
        for o in iterate(vec.observation_space, obs):
            assert vec.single_observation_space.contains(o)
        for x, dtype in ((rew, np.float64), (term, np.bool_), (trunc, np.bool_)):
            assert isinstance(x, np.ndarray) and x.shape == (n,) and x.dtype == dtype
        assert info["t"].shape == (n,) and info["true_pixels"].shape == (n, vec.unwrapped.nf, 2)
        if previous is not None:  # copy=True: the arrays returned are not the ones Rust writes
            for p, o in zip(iterate(vec.observation_space, previous), iterate(vec.observation_space, obs)):
                arrays = zip(p.values(), o.values()) if isinstance(p, dict) else [(p, o)]
                assert not any(np.shares_memory(x, y) for x, y in arrays)
        previous = obs
    # np_random per environment, as SyncVectorEnv's.
    assert len(vec.np_random) == n and len(set(vec.np_random_seed)) == n
    vec.close()
    single.close()


def test_batch_simulation_checks_its_arguments() -> None:
    b = ibuvs.BatchSimulation("eth_cam2", 2, frame_skip=5)
    assert (b.num_envs, b.frame_skip, len(b)) == (2, 5, 2)
    assert b.external == "torque"
    out = {"q": np.zeros((2, 6)), "reward": np.zeros(2)}
    with pytest.raises(RuntimeError, match="reset"):
        b.step(np.zeros((2, 6)), np.full(2, -1), out)
    b.reset([1, 2], out)
    assert b.seeds == [1, 2] and b.times == [0.0, 0.0]
    b.step(np.zeros((2, 6)), np.full(2, -1), out)
    assert b.times == pytest.approx([0.005, 0.005])
    with pytest.raises(ValueError, match="shape"):
        b.step(np.zeros((3, 6)), np.full(2, -1), out)
    with pytest.raises(ValueError, match="shape"):
        b.step(np.zeros((2, 6)), np.full(2, -1), {"q": np.zeros((2, 5))})
    with pytest.raises(ValueError, match="unknown key"):
        b.step(np.zeros((2, 6)), np.full(2, -1), {"qq": np.zeros((2, 6))})
    with pytest.raises(ValueError, match="writable NumPy array"):
        b.step(np.zeros((2, 6)), np.full(2, -1), {"q": np.zeros((2, 6), dtype=np.float32)})
    # A reset through step (seed ≥ 0) leaves the other environment running.
    b.step(np.zeros((2, 6)), np.array([9, -1]), out)
    assert b.seeds == [9, 2] and b.times == pytest.approx([0.0, 0.010])
    with pytest.raises(ValueError, match="num_envs"):
        ibuvs.BatchSimulation("eth_cam2", 0)
    with pytest.raises(ValueError, match="external"):
        ibuvs.BatchSimulation("eth_cam2", 1, external="nope")
    assert ibuvs.BatchSimulation("eth_cam2", 1, num_threads=1).num_threads == 1


def test_vector_env_reset_overrides_and_threads() -> None:
    vec = gym.make_vec("ibuvs/EyeToHand-v0", num_envs=2, num_threads=2, max_duration=SHORT)
    q0 = [6.0, 2.3, 3.1, 2.9, 4.4, 4.1]
    obs, _ = vec.reset(seed=1, options={"overrides": {"robot.initial_q": q0}})
    np.testing.assert_allclose(obs["q"], [q0, q0])
    single = IbuvsEnv("eth_cam2", max_duration=SHORT)
    s_obs, _ = single.reset(seed=2, options={"overrides": {"robot.initial_q": q0}})
    assert_same_obs(obs, s_obs, 1)
    with pytest.raises(ValueError, match="reset_mask"):
        vec.reset(options={"overrides": {}, "reset_mask": np.array([True, False])})
    # make_vec with the vector entry point by default; the id's spec is kept.
    assert vec.spec is not None and vec.spec.id == "ibuvs/EyeToHand-v0"
    assert set(ACTION_MODES) >= {"normalized", "torque", "gravity_compensated"}
    vec.close()


def test_one_worker_and_one_env_run_inline_with_the_same_results() -> None:
    """num_threads=1 and num_envs=1 step on the calling thread: the same numbers as the pool."""
    kwargs = {"max_duration": SHORT}
    pooled = gym.make_vec("ibuvs/EyeToHand-v0", num_envs=3, **kwargs)
    inline = gym.make_vec("ibuvs/EyeToHand-v0", num_envs=3, num_threads=1, **kwargs)
    alone = [gym.make_vec("ibuvs/EyeToHand-v0", num_envs=1, **kwargs) for _ in range(3)]
    assert inline.unwrapped.batch.num_threads == 1
    actions = random_actions(pooled.action_space, 15, seed=4)
    first = pooled.reset(seed=5)
    assert same(first, inline.reset(seed=5))
    singles = [env.reset(seed=5 + i) for i, env in enumerate(alone)]
    for i in range(3):
        assert_same_obs(first[0], {k: v[0] for k, v in singles[i][0].items()}, i)
    for a in actions:
        step = pooled.step(a)
        assert same(step, inline.step(a))
        for i, env in enumerate(alone):
            obs, rew, term, trunc, _ = env.step(a[i : i + 1])
            assert_same_obs(step[0], {k: v[0] for k, v in obs.items()}, i)
            assert (rew[0], term[0], trunc[0]) == (step[1][i], step[2][i], step[3][i])
