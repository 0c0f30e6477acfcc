"""The Gymnasium environments."""

import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ibuvs.gym  # noqa: F401  (registers the ids)


@pytest.mark.parametrize("env_id", ["ibuvs/EyeToHand-v0", "ibuvs/EyeInHand-v0"])
def test_check_env_passes(env_id):
    env = gym.make(env_id)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    # The one recommendation left: the action Box is the URDF's effort limits, not [-1, 1].
    assert all("symmetric and normalized" in str(w.message) for w in caught), [str(w.message) for w in caught]
    env.close()


def test_episode_reward_termination_and_seeding():
    env = gym.make("ibuvs/EyeToHand-v0", max_duration=0.5)
    o1, info = env.reset(seed=3)
    o2, _ = env.reset(seed=3)
    for k in o1:
        np.testing.assert_array_equal(o1[k], o2[k])
    assert env.observation_space.contains(o1) and info["t"] == 0.0
    u = env.unwrapped
    steps, total = 0, 0.0
    while True:
        # Gravity of the dynamics prior, no image feedback.
        tau = u.simulation.kinematics.prior_gravity(u.simulation.state()["q"])
        obs, r, term, trunc, info = env.step(tau)
        assert env.observation_space.contains(obs)
        steps, total = steps + 1, total + r
        if term or trunc:
            break
    assert trunc and not term and steps == 16  # 33 ms per action, to t = 0.528 s ≥ 0.5 s
    # The prior's gravity is not the plant's: the arm sags and features leave the image; those
    # are reported as (−1, −1) with visible 0, inside the finite Box.
    assert -10.5 < total / steps < -0.5
    hidden = obs["visible"] == 0
    assert (obs["pixels"][hidden] == -1.0).all() and (obs["pixels"][~hidden] >= 0).all()
    # A NaN action is clipped into the Box, never refused silently: check the watchdog path.
    env.reset(seed=0)
    u.simulation.set_torque(np.full(6, np.nan))
    assert u.simulation.step(1) == "stopped"
    assert "τ1 = NaN" in u.simulation.summary()["stopped_early"]


def test_terminates_on_convergence_with_a_controller_in_the_loop():
    """The NumPy IBVS as the agent, on the observation only, one action per 10 ms."""
    from ibvs import BroydenIBVS

    env = gym.make("ibuvs/EyeToHand-v0", frame_skip=10)
    obs, _ = env.reset(seed=0)
    u = env.unwrapped
    ctrl = BroydenIBVS(u.simulation.kinematics, lam=1.5, kd=(15, 15, 15, 1, 1, 1), ki=3.0)

    class Inp:
        pass

    for _ in range(1000):
        st = u.simulation.state()
        i = Inp()
        i.t, i.dt, i.q, i.dq = st["t"], 10 * u.dt, obs["q"], obs["dq"]
        i.visible = obs["visible"] == 1
        i.pixels = np.where(i.visible[:, None], obs["pixels"], np.nan)
        i.pixel_age, i.new_frame = st["t"] - st["pixel_time"], True
        i.desired = {"y": obs["desired"], "dy": st["desired_velocity"]}
        obs, r, term, trunc, info = env.step(np.clip(ctrl.update(i), -u.effort, u.effort))
        if term or trunc:
            break
    assert term and not trunc and info["err_avg_px"] < 10 and info["stopped_early"] is None
    assert 1.0 < info["t"] < 6.0 and r > -0.2  # −e/100 above −0.1, a small torque penalty
