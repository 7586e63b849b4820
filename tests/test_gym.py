"""The Gymnasium interface (:mod:`fisher_rl.envs.gym_env`)."""

from __future__ import annotations

import warnings

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.error import ResetNeeded
from gymnasium.utils.env_checker import check_env
from torchrl.envs.utils import step_mdp

from fisher_rl.envs import make_env
from fisher_rl.envs.gym_env import ENV_ID, TrackingGymEnv, register_gymnasium
from fisher_rl.envs.observation import observation_size

JITTER = dict(start_jitter=2.0, heading_jitter_deg=10.0, speed_jitter=0.1)


def _line_scenario(length: float, max_steps: int | None = None) -> dict:
    """No obstacle; the target swims a straight line of ``length`` m."""
    return {
        "name": "short",
        "target": {"start": [0.0, 0.0], "path": [{"kind": "line", "length": length}]},
        "max_steps": max_steps,
    }


def _actions(space: gymnasium.spaces.Box, n: int, seed: int = 0) -> list[np.ndarray]:
    space.seed(seed)
    return [space.sample() for _ in range(n)]


@pytest.fixture(scope="module", autouse=True)
def _registered():
    register_gymnasium()


# --------------------------------------------------------------------------- API conformance
@pytest.mark.parametrize("scenario", [1, 4])
@pytest.mark.parametrize("n_agents", [2, 3])
def test_check_env_passes(scenario, n_agents):
    env = gymnasium.make(ENV_ID, scenario=scenario, n_agents=n_agents)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check_env(env.unwrapped)
    env.close()
    # the only warnings left are Box(-inf, inf) bounds, which the observation space requires
    unexpected = [
        str(w.message)
        for w in caught
        if not issubclass(w.category, (DeprecationWarning, FutureWarning))
        and "infinity" not in str(w.message)
    ]
    assert unexpected == []


def test_register_is_idempotent():
    register_gymnasium()
    register_gymnasium()
    spec = gymnasium.spec(ENV_ID)
    assert spec.entry_point == "fisher_rl.envs.gym_env:TrackingGymEnv"


def test_make_scenario_1_and_spaces():
    env = gymnasium.make(ENV_ID, scenario=1)
    inner = env.unwrapped
    assert isinstance(inner, TrackingGymEnv)
    n, obs_dim = 2, observation_size(2, inner.torchrl_env.cfg.n_obstacles_observed)
    assert env.observation_space.shape == (n, obs_dim)
    assert env.observation_space.dtype == np.float32
    assert env.action_space.shape == (n, 2)
    assert env.action_space.dtype == np.float32
    cfg = inner.torchrl_env.cfg
    low = np.tile(np.float32([0.0, -cfg.omega_max]), (n, 1))
    high = np.tile(np.float32([cfg.v_max, cfg.omega_max]), (n, 1))
    np.testing.assert_array_equal(env.action_space.low, low)
    np.testing.assert_array_equal(env.action_space.high, high)
    obs, info = env.reset(seed=0)
    assert obs.shape == (n, obs_dim) and obs.dtype == np.float32
    assert obs in env.observation_space
    obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert obs in env.observation_space
    assert isinstance(reward, float)
    assert terminated is False and truncated is False
    assert info["agent_rewards"].shape == (n,)
    assert reward == pytest.approx(float(info["agent_rewards"].mean()), abs=1e-6)
    assert info["auv_position"].shape == (n, 2)
    assert info["auv_heading"].shape == (n,)
    assert info["target_position"].shape == (2,)
    env.close()


def test_kwargs_reach_make_env():
    env = TrackingGymEnv(scenario=4, n_agents=3, v_max=1.5, omega_max=0.5, n_obstacles_observed=1)
    assert env.observation_space.shape == (3, observation_size(3, 1))
    np.testing.assert_array_equal(env.action_space.high, np.tile(np.float32([1.5, 0.5]), (3, 1)))
    with pytest.raises(ValueError):
        TrackingGymEnv(scenario=1, num_envs=2)
    with pytest.raises(ValueError):
        TrackingGymEnv(scenario=1, render_mode="human")


# --------------------------------------------------------------------------- seeding
def _rollout(env: TrackingGymEnv, seed, actions):
    obs, _ = env.reset(seed=seed)
    traj = [obs]
    for a in actions:
        obs, reward, terminated, truncated, info = env.step(a)
        traj.append(obs)
        traj.append(np.array([reward]))
        traj.append(info["auv_position"])
        if terminated or truncated:
            break
    return traj


def test_seeded_resets_are_repeatable():
    e1 = TrackingGymEnv(scenario=4, n_agents=3, sensor_noise=0.1, **JITTER)
    e2 = TrackingGymEnv(scenario=4, n_agents=3, sensor_noise=0.1, **JITTER)
    actions = _actions(e1.action_space, 20)
    t1, t2 = _rollout(e1, 7, actions), _rollout(e2, 7, actions)
    assert len(t1) == len(t2)
    for a, b in zip(t1, t2, strict=True):
        np.testing.assert_array_equal(a, b)
    # the same env reseeded repeats itself, also the unseeded resets that follow
    again = _rollout(e1, 7, actions)
    for a, b in zip(t1, again, strict=True):
        np.testing.assert_array_equal(a, b)
    np.testing.assert_array_equal(e1.reset()[0], e2.reset()[0])
    # another seed starts elsewhere
    o7, _ = e1.reset(seed=7)
    o8, _ = e1.reset(seed=8)
    assert not np.array_equal(o7, o8)
    i7 = e2.reset(seed=7)[1]
    i8 = e2.reset(seed=8)[1]
    assert not np.array_equal(i7["auv_position"], i8["auv_position"])


def test_unseeded_resets_differ_with_jitter():
    env = TrackingGymEnv(scenario=1, **JITTER)
    o1, _ = env.reset(seed=3)
    o2, _ = env.reset()
    assert not np.array_equal(o1, o2)


# --------------------------------------------------------------------------- episode ends
def test_truncated_at_scenario_max_steps():
    env = TrackingGymEnv(scenario=_line_scenario(50.0, max_steps=5))
    env.reset(seed=0)
    a = np.tile([1.2, 0.0], (2, 1)).astype(np.float32)
    flags = [env.step(a)[2:4] for _ in range(5)]
    assert flags[:-1] == [(False, False)] * 4
    assert flags[-1] == (False, True)


def test_truncated_at_path_end():
    env = TrackingGymEnv(scenario=_line_scenario(1.2))  # 1 s of target motion
    env.reset(seed=0)
    a = np.tile([1.2, 0.0], (2, 1)).astype(np.float32)
    steps, truncated = 0, False
    while not truncated and steps < env.torchrl_env.max_steps:
        _, _, terminated, truncated, info = env.step(a)
        steps += 1
        assert not terminated
    assert truncated
    assert steps >= 12  # 1.2 m at 1.2 m/s and dt = 0.08 s is 12.5 steps
    assert info["target_position"][0] == pytest.approx(1.2, abs=1e-5)


def test_terminated_on_collision():
    env = TrackingGymEnv(scenario=1, collision_distance=100.0)  # AUVs start 16 m apart
    env.reset(seed=0)
    _, _, terminated, truncated, _ = env.step(env.action_space.low)
    assert terminated is True and truncated is False


# --------------------------------------------------------------------------- actions
def test_actions_are_clipped():
    e1, e2 = TrackingGymEnv(scenario=4, n_agents=3), TrackingGymEnv(scenario=4, n_agents=3)
    e1.reset(seed=1)
    e2.reset(seed=1)
    wild = np.array([[10.0, -5.0], [-3.0, 5.0], [1.0, 0.2]])  # float64, out of the box
    clipped = np.clip(wild, e1.action_space.low, e1.action_space.high)
    o1, r1, *_ = e1.step(wild)
    o2, r2, *_ = e2.step(clipped)
    assert o1.dtype == np.float32 and o1 in e1.observation_space
    np.testing.assert_array_equal(o1, o2)
    assert r1 == r2


def test_bad_actions_raise():
    env = TrackingGymEnv(scenario=1)
    with pytest.raises(ResetNeeded):
        env.step(env.action_space.sample())
    env.reset(seed=0)
    bad = env.action_space.sample()
    bad[1, 0] = np.nan
    with pytest.raises(ValueError, match="non-finite"):
        env.step(bad)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(4, dtype=np.float32))


# --------------------------------------------------------------------------- equivalence
@pytest.mark.parametrize("scenario,n_agents", [(1, 2), (4, 3)])
def test_gym_path_matches_torchrl_step(scenario, n_agents):
    kw = dict(sensor_noise=0.2, **JITTER)
    genv = TrackingGymEnv(scenario=scenario, n_agents=n_agents, **kw)
    tenv = make_env(scenario, num_envs=1, n_agents=n_agents, **kw)
    actions = _actions(genv.action_space, 60, seed=2)
    actions[5] = actions[5] * 3.0 - 1.0  # partly outside the box: both paths clip

    obs, info = genv.reset(seed=11)
    tenv.set_seed(11)
    td = tenv.reset()
    np.testing.assert_array_equal(obs, td["agents", "observation"][0].numpy())
    np.testing.assert_array_equal(info["auv_position"], td["agents", "position"][0].numpy())
    for a in actions:
        obs, reward, terminated, truncated, info = genv.step(a)
        td["agents", "action"] = torch.as_tensor(a).unsqueeze(0)
        td = tenv.step(td)
        nxt = td["next"]
        np.testing.assert_array_equal(obs, nxt["agents", "observation"][0].numpy())
        np.testing.assert_array_equal(
            info["agent_rewards"], nxt["agents", "reward"][0, :, 0].numpy()
        )
        assert reward == pytest.approx(float(nxt["agents", "reward"].mean()), abs=1e-6)
        np.testing.assert_array_equal(info["auv_position"], nxt["agents", "position"][0].numpy())
        np.testing.assert_array_equal(
            info["auv_heading"], nxt["agents", "heading"][0, :, 0].numpy()
        )
        np.testing.assert_array_equal(info["target_position"], nxt["target", "position"][0].numpy())
        assert terminated == bool(nxt["terminated"]) and truncated == bool(nxt["truncated"])
        td = step_mdp(td)
        if terminated or truncated:
            break


def test_returned_arrays_are_copies():
    env = TrackingGymEnv(scenario=1)
    _, info0 = env.reset(seed=0)
    pos0 = info0["auv_position"].copy()
    info0["auv_position"][:] = 1e6  # must not reach the simulator
    _, _, _, _, info1 = env.step(np.tile([1.0, 0.0], (2, 1)).astype(np.float32))
    assert np.abs(info1["auv_position"] - pos0).max() < 1.0


# --------------------------------------------------------------------------- rendering
def test_render_rgb_array():
    env = gymnasium.make(ENV_ID, scenario=4, n_agents=3, render_mode="rgb_array")
    env.reset(seed=0)
    for _ in range(3):
        env.step(env.action_space.sample())
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert env.metadata["render_fps"] == 12.5
    env.close()
    plain = TrackingGymEnv(scenario=1)
    plain.reset(seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        assert plain.render() is None
