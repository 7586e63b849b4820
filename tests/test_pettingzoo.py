"""The PettingZoo interface (:mod:`fisher_rl.envs.pettingzoo_env`), checked by PettingZoo's own
API and seed tests."""

from __future__ import annotations

import warnings

import numpy as np
import pytest

pytest.importorskip("pettingzoo")
from pettingzoo.test import parallel_api_test, parallel_seed_test  # noqa: E402

import fisher_rl  # noqa: E402
from fisher_rl.envs.gym_env import TrackingGymEnv  # noqa: E402

#: a 60-step straight line: PettingZoo's tests play several whole episodes in a second
SHORT = {
    "name": "short",
    "target": {"start": [0.0, 0.0], "path": [{"kind": "line", "length": 100.0}]},
    "max_steps": 60,
}


@pytest.mark.parametrize("n_agents", [2, 3])
def test_parallel_api_test_passes_without_warnings(n_agents):
    env = fisher_rl.pettingzoo_env(SHORT, n_agents=n_agents)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        parallel_api_test(env, num_cycles=200)
    assert [
        str(w.message)
        for w in caught
        if not issubclass(w.category, (DeprecationWarning, FutureWarning))
    ] == []


def test_parallel_seed_test_passes():
    parallel_seed_test(
        lambda: fisher_rl.pettingzoo_env(SHORT, start_jitter=2.0, sensor_noise=0.1), num_cycles=100
    )


def test_agents_see_their_own_rows_of_the_joint_env():
    env = fisher_rl.pettingzoo_env(4, n_agents=3, start_jitter=1.0)
    joint = TrackingGymEnv(4, n_agents=3, start_jitter=1.0)
    assert env.possible_agents == ["auv_0", "auv_1", "auv_2"]
    assert env.observation_space("auv_1").shape == (joint.obs_dim,)
    assert np.array_equal(env.action_space("auv_2").high, joint.action_space.high[2])
    obs, infos = env.reset(seed=5)
    jobs, _ = joint.reset(seed=5)
    assert all(np.array_equal(obs[f"auv_{i}"], jobs[i]) for i in range(3))
    rng = np.random.default_rng(0)
    for _ in range(20):
        act = rng.uniform(joint.action_space.low, joint.action_space.high).astype(np.float32)
        obs, rew, term, trunc, infos = env.step({f"auv_{i}": act[i] for i in range(3)})
        jobs, jrew, *_, jinfo = joint.step(act)
        assert all(np.array_equal(obs[f"auv_{i}"], jobs[i]) for i in range(3))
        assert [rew[f"auv_{i}"] for i in range(3)] == pytest.approx(
            jinfo["agent_rewards"].tolist(), abs=0
        )
        assert np.mean(list(rew.values())) == pytest.approx(jrew, rel=1e-6)
    state = env.state()
    assert env.state_space.contains(state) and state.shape == (6 * 3 + 4,)
    assert np.allclose(state[:2], jinfo["auv_position"][0]) and np.allclose(
        state[-4:-2], jinfo["target_position"]
    )


def test_the_team_ends_together_and_bad_actions_are_named():
    env = fisher_rl.pettingzoo_env(SHORT)
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"missing \['auv_1'\], unknown \['auv_9'\]"):
        env.step({"auv_0": [1.0, 0.0], "auv_9": [1.0, 0.0]})
    with pytest.raises(ValueError, match="unknown agent 'auv_7'"):
        env.observation_space("auv_7")
    steps = 0
    while env.agents:
        _, _, term, trunc, _ = env.step({a: np.array([1.2, 0.0], np.float32) for a in env.agents})
        steps += 1
    assert steps == 60 and all(trunc.values()) and not any(term.values())  # the path's end
    with pytest.raises(ValueError, match="episode has ended"):
        env.step({})
