"""The Gymnasium environments: their action and observation modes, rendering, registration."""

from __future__ import annotations

import subprocess
import sys
import warnings

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env

import ibuvs
import ibuvs.gym
from ibuvs.gym import ACTION_MODES, OBSERVATION_MODES

#: check_env's one remark on the torque Box (the URDF's effort limits, not [−1, 1]).
TORQUE_BOX_REMARK = "symmetric and normalized"


def checked(env: gym.Env) -> list[str]:
    """check_env with its render checks; the warnings it gave."""
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped, skip_render_check=False)
    return [str(w.message) for w in caught]


@pytest.mark.parametrize("env_id", ["ibuvs/EyeToHand-v0", "ibuvs/EyeInHand-v0"])
def test_check_env_passes(env_id: str) -> None:
    # The defaults: normalised torques, the state, no render mode (check_env still renders
    # each declared mode through the spec).
    env = gym.make(env_id, max_duration=0.5)
    assert env.unwrapped.action_mode == "normalized" and env.unwrapped.observation_mode == "state"
    assert env.action_space == gym.spaces.Box(-1.0, 1.0, shape=(6,), dtype=np.float32)
    assert env.metadata["render_modes"] == ["rgb_array"]
    assert checked(env) == []
    env.close()


@pytest.mark.parametrize("observation_mode", OBSERVATION_MODES)
@pytest.mark.parametrize("action_mode", list(ACTION_MODES))
def test_check_env_passes_in_every_mode(action_mode: str, observation_mode: str) -> None:
    env = gym.make(
        "ibuvs/EyeToHand-v0",
        action_mode=action_mode,
        observation_mode=observation_mode,
        max_duration=0.5,
        render_mode="rgb_array",
    )
    caught = checked(env)
    if action_mode == "torque":
        # The one recommendation left: the action Box is the URDF's effort limits, not [-1, 1].
        assert all(TORQUE_BOX_REMARK in m for m in caught) and caught, caught
    else:
        assert caught == [], caught
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    frame = env.render()
    assert frame.dtype == np.uint8 and frame.shape == (480, 640, 3)
    env.close()


@pytest.mark.parametrize("action_mode", list(ACTION_MODES))
def test_check_env_passes_eye_in_hand(action_mode: str) -> None:
    env = gym.make(
        "ibuvs/EyeInHand-v0", action_mode=action_mode, observation_mode="state+pixels", max_duration=0.5
    )
    caught = checked(env)
    assert all(TORQUE_BOX_REMARK in m for m in caught) if action_mode == "torque" else caught == [], caught
    env.close()


def test_normalized_actions_map_to_the_effort_limits() -> None:
    env = gym.make("ibuvs/EyeToHand-v0", frame_skip=1)
    u = env.unwrapped
    effort = u.simulation.kinematics.effort_limits
    np.testing.assert_array_equal(effort, [40, 80, 40, 20, 20, 20])
    env.reset(seed=0)
    for a, tau in [(1.0, effort), (-1.0, -effort), (0.5, 0.5 * effort), (3.0, effort)]:
        env.step(np.full(6, a, dtype=np.float32))
        # The torque the plant got at the step's update (after the clamp to the limits).
        np.testing.assert_allclose(u.simulation.state()["tau"], tau, rtol=0, atol=1e-12)
    np.testing.assert_array_equal(u.command_of(np.ones(6))[0], effort)
    # The torque mode keeps the N·m Box of the limits.
    te = gym.make("ibuvs/EyeToHand-v0", action_mode="torque").unwrapped
    np.testing.assert_array_equal(te.action_space.high, effort)
    np.testing.assert_array_equal(te.command_of(effort * 2)[0], effort)


def test_gravity_compensated_uses_the_priors_gravity() -> None:
    env = gym.make("ibuvs/EyeToHand-v0", action_mode="gravity_compensated", frame_skip=1)
    u = env.unwrapped
    env.reset(seed=0)
    kin = u.simulation.kinematics
    for a in (0.0, 0.25):
        q = u.simulation.state()["q"]
        env.step(np.full(6, a))
        want = kin.prior_gravity(q) + a * kin.effort_limits
        np.testing.assert_allclose(u.simulation.state()["tau"], want, rtol=0, atol=1e-12)
    assert u.simulation.rates["steps_per_control"] == 1  # the base's loop: every physics step


def joint_drift(action_mode: str, seconds: float = 1.0, overrides: dict | None = None) -> float:
    """‖q(seconds) − q(0)‖ (rad) with the action 0 held."""
    env = gym.make("ibuvs/EyeToHand-v0", action_mode=action_mode, overrides=overrides)
    obs, _ = env.reset(seed=0)
    sim = env.unwrapped.simulation
    sim.set_command(np.zeros(6))
    sim.run(seconds)
    return float(np.linalg.norm(sim.state()["q"] - obs["q"]))


def test_gravity_compensated_with_zero_action_holds_the_arm_far_better_than_zero_torque() -> None:
    falls, held = joint_drift("torque"), joint_drift("gravity_compensated")
    # Zero torque: the arm falls (joint 2 to its limit, the wrist spins): 17.6 rad. The prior's
    # gravity (θ̂_d 20 % low, no board): 3.8 rad, the arm sags on what the prior misses.
    assert falls > 10.0 and held < 5.0 and falls / held > 4.0, (falls, held)
    # With an exact prior (the plant the URDF, dynamics_scale 1) it holds the arm still.
    exact = {"controller.prior.dynamics_scale": 1.0, "plant.as_built.link_mass_scale": [1.0] * 6,
             "plant.as_built.mounted": []}
    assert joint_drift("gravity_compensated", overrides=exact) < 1e-9
    assert joint_drift("torque", overrides=exact) > 5.0


def test_residual_with_zero_action_is_the_scenarios_own_controller() -> None:
    env = gym.make("ibuvs/EyeToHand-v0", action_mode="residual")
    u = env.unwrapped
    assert u.simulation.controller_name == "IBUVS-F + external residual"
    np.testing.assert_allclose(u.action_scale, 0.1 * u.effort)
    env.reset(seed=0)
    while True:
        obs, r, term, trunc, info = env.step(np.zeros(6))
        if term or trunc:
            break
    assert term and not trunc and info["err_avg_px"] < 10.0 and info["stopped_early"] is None
    own = ibuvs.Simulation("eth_cam2")
    own.step(u.simulation.steps)
    # The same run: q bit for bit, converged (below 10 px) within the frame before the env saw it.
    np.testing.assert_array_equal(own.state()["q"], u.simulation.state()["q"])
    t_own = own.summary()["convergent_time_s"]
    assert t_own <= info["t"] < t_own + u.frame_skip * u.dt, (t_own, info["t"])
    # A residual moves it off the scenario's run.
    env.reset(seed=0)
    env.step(np.ones(6))
    assert not np.array_equal(u.simulation.state()["tau"], own.state()["tau"])


def test_joint_velocity_tracks_a_constant_small_command() -> None:
    env = gym.make("ibuvs/EyeToHand-v0", action_mode="joint_velocity")
    u = env.unwrapped
    np.testing.assert_array_equal(u.velocity_gain, [40, 40, 40, 10, 10, 10])
    a = np.array([0.2, 0.1, -0.1, 0.2, -0.2, 0.2])
    target = a * u.velocity_limits  # rad/s
    env.reset(seed=0)
    sim = u.simulation
    dq = []
    for _ in range(30):  # 1 s
        env.step(a)
        dq.append(sim.state()["dq"])
    late = np.array(dq[9:])  # after 0.3 s
    err = late - target
    # A P loop on the prior's gravity: a bias of the prior's gravity error over K_v (at most
    # 0.05 rad/s, joint 2), no oscillation; the commanded joint 1 exactly.
    assert np.abs(err.mean(axis=0)).max() < 0.06, err.mean(axis=0)
    assert err.std(axis=0).max() < 0.005 and abs(err[:, 0]).max() < 1e-3
    # Zero command: the arm held to within that bias (zero torque lets it fall).
    env.reset(seed=0)
    obs0 = sim.state()["q"]
    sim.set_command(np.zeros(6))
    sim.run(1.0)
    assert np.linalg.norm(sim.state()["q"] - obs0) < 0.1
    with pytest.raises(RuntimeError, match="joint velocity"):
        sim.set_torque(np.zeros(6))
    with pytest.raises(ValueError, match="velocity_gain"):
        gym.make("ibuvs/EyeToHand-v0", action_mode="torque", velocity_gain=[1.0] * 6)


def test_pixels_observation_has_its_shape_and_is_an_image() -> None:
    env = gym.make("ibuvs/EyeToHand-v0", observation_mode="pixels")
    assert env.observation_space == gym.spaces.Box(0, 255, shape=(84, 84, 3), dtype=np.uint8)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (84, 84, 3) and obs.dtype == np.uint8 and env.observation_space.contains(obs)
    # The background, the board, the four squares and the arm: many colours, not one.
    assert len(np.unique(obs.reshape(-1, 3), axis=0)) > 20 and obs.std() > 10
    obs2, *_ = env.step(np.zeros(6))
    assert obs2.shape == (84, 84, 3) and not np.array_equal(obs, obs2)  # the arm moved
    both = gym.make("ibuvs/EyeInHand-v0", observation_mode="state+pixels", image_size=(64, 48))
    o, _ = both.reset(seed=0)
    assert set(o) == {"pixels", "visible", "desired", "q", "dq", "image"}
    assert o["image"].shape == (48, 64, 3) and both.observation_space.contains(o)


def test_camera_image_of_analytic_and_rendered_scenarios() -> None:
    sim = ibuvs.Simulation("eth_cam2")
    full = sim.camera_image()
    assert full.shape == (480, 640, 3) and full.dtype == np.uint8
    np.testing.assert_array_equal(full, sim.camera_image())  # the same state, the same image
    assert sim.camera_image(84).shape == (63, 84, 3)  # the aspect ratio kept
    assert sim.camera_image(height=120).shape == (120, 160, 3)
    assert sim.camera_image(84, 84).shape == (84, 84, 3)
    sim.step(1)  # a frame measured: the marks drawn over it
    marked = sim.camera_image(mark_features=True)
    assert (marked != sim.camera_image()).any(axis=2).sum() > 50
    with pytest.raises(ibuvs.IbuvsError, match="width and height"):
        sim.camera_image(0, 10)
    # The rendered sensor's scenario: its own renderer settings, the same true camera and scene.
    rendered = ibuvs.Simulation(f"{ibuvs.repo_root()}/scenarios/rendered/eth_cam2.toml")
    img = rendered.camera_image()
    assert img.shape == (480, 640, 3) and len(np.unique(img.reshape(-1, 3), axis=0)) > 20


def test_render_rgb_array_marks_the_features() -> None:
    env = gym.make("ibuvs/EyeToHand-v0", render_mode="rgb_array", render_size=(320, 240))
    env.reset(seed=0)
    env.step(np.zeros(6))
    frame = env.render()
    assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
    plain = env.unwrapped.camera_image((320, 240))
    assert (frame != plain).any()
    none = gym.make("ibuvs/EyeToHand-v0")
    none.reset(seed=0)
    assert none.render() is None
    with pytest.raises(ValueError, match="render_mode"):
        ibuvs.gym.IbuvsEnv(render_mode="human")  # (gym.make wraps rgb_array in HumanRendering)
    with pytest.raises(ValueError, match="action_mode"):
        ibuvs.gym.IbuvsEnv(action_mode="velocity")
    with pytest.raises(ValueError, match="observation_mode"):
        ibuvs.gym.IbuvsEnv(observation_mode="image")


def test_gym_make_after_a_plain_import_ibuvs() -> None:
    code = (
        "import sys, gymnasium as gym, ibuvs\n"
        "assert 'ibuvs.gym' not in sys.modules\n"  # registered without importing the envs
        "env = gym.make('ibuvs/EyeToHand-v0', max_duration=0.1)\n"
        "env.reset(seed=0)\n"
        "assert type(env.unwrapped).__name__ == 'IbuvsEnv'\n"
        "print(env.spec.id, env.unwrapped.scenario, gym.make('ibuvs/EyeInHand-v0').unwrapped.scenario)\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["ibuvs/EyeToHand-v0", "eth_cam2", "eih_pose1"]
    # Without gymnasium (blocked), `import ibuvs` works and imports nothing of it.
    code = (
        "import sys, warnings\n"
        "sys.modules['gymnasium'] = None\n"
        "warnings.simplefilter('error')\n"
        "import ibuvs\n"
        "print(sorted(m for m in sys.modules if m.startswith(('gymnasium.', 'ibuvs.gym'))))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0 and out.stdout.strip() == "[]", out.stderr


def test_episode_reward_termination_and_seeding() -> None:
    env = gym.make("ibuvs/EyeToHand-v0", action_mode="torque", max_duration=0.5)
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
    px = obs["pixels"].reshape(-1, 2)
    assert (px[hidden] == -1.0).all() and (px[~hidden] >= 0).all()
    # A NaN action is clipped into the Box, never refused silently: check the watchdog path.
    env.reset(seed=0)
    u.simulation.set_torque(np.full(6, np.nan))
    assert u.simulation.step(1) == "stopped"
    assert "τ1 = NaN" in u.simulation.summary()["stopped_early"]


def test_terminates_on_convergence_with_a_controller_in_the_loop() -> None:
    """The NumPy IBVS as the agent, on the observation only, one action per 10 ms."""
    from ibvs import BroydenIBVS

    env = gym.make("ibuvs/EyeToHand-v0", action_mode="torque", frame_skip=10)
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
        i.pixels = np.where(i.visible[:, None], obs["pixels"].reshape(-1, 2), np.nan)
        i.pixel_age, i.new_frame = st["t"] - st["pixel_time"], True
        i.desired = {"y": obs["desired"].reshape(-1, 2), "dy": st["desired_velocity"]}
        obs, r, term, trunc, info = env.step(np.clip(ctrl.update(i), -u.effort, u.effort))
        if term or trunc:
            break
    assert term and not trunc and info["err_avg_px"] < 10 and info["stopped_early"] is None
    assert 1.0 < info["t"] < 6.0 and r > -0.2  # −e/100 above −0.1, a small torque penalty
