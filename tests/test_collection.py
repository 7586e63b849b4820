"""The collector adapter (``train.collection``): a collector rebuilt from a saved carrier and env
state continues every episode in flight exactly as the collector that was never stopped."""

from __future__ import annotations

import pytest
import torch

import fisher_rl
from fisher_rl.algos.common import make_actor
from fisher_rl.train.collection import carrier_state, make_collector, restore_carrier
from fisher_rl.train.episodes import training_env


def _setup(seed=0):
    env = training_env(fisher_rl.make_env("1", num_envs=3, seed=seed, start_jitter=0.5))
    torch.manual_seed(1)
    actor = make_actor(
        env.base_env.obs_dim, 2, env.base_env.action_low, env.base_env.action_high, hidden=8
    )
    return env, actor


def test_a_restored_collector_continues_the_episodes_in_flight():
    env, actor = _setup()
    whole = make_collector(env, actor, frames_per_batch=30)
    it = iter(whole)
    torch.manual_seed(5)
    batches = [next(it) for _ in range(4)]  # 4 batches of 10 steps per env: mid-episode throughout
    whole.shutdown()

    env2, actor2 = _setup()
    first = make_collector(env2, actor2, frames_per_batch=30)
    it2 = iter(first)
    torch.manual_seed(5)
    head = [next(it2) for _ in range(2)]
    carrier, sim, rng = (
        carrier_state(first),
        env2.base_env.simulation_state(),
        torch.get_rng_state(),
    )
    first.shutdown()
    assert bool((carrier.get("step_count") > 0).all())  # every env is mid-episode

    # another seed: everything that matters comes from the saved state
    env3, actor3 = _setup(seed=99)
    # building it resets the envs: restore after
    resumed = make_collector(env3, actor3, frames_per_batch=30)
    env3.base_env.load_simulation_state(sim)
    restore_carrier(resumed, carrier)
    torch.set_rng_state(rng)
    it3 = iter(resumed)
    tail = [next(it3) for _ in range(2)]
    resumed.shutdown()
    for got, want in zip(head + tail, batches, strict=True):
        assert torch.equal(got.get(("agents", "observation")), want.get(("agents", "observation")))
        assert torch.equal(got.get("step_count"), want.get("step_count"))
    # the env state alone is not enough: a collector without the carrier restarts every episode
    env4, actor4 = _setup(seed=99)
    restarted = make_collector(env4, actor4, frames_per_batch=30)
    env4.base_env.load_simulation_state(sim)
    torch.set_rng_state(rng)
    again = next(iter(restarted))
    restarted.shutdown()
    assert not torch.equal(again.get("step_count"), batches[2].get("step_count"))


def test_restoring_refuses_another_number_of_envs():
    env, actor = _setup()
    collector = make_collector(env, actor, frames_per_batch=30)
    carrier = carrier_state(collector)
    other_env = training_env(fisher_rl.make_env("1", num_envs=2))
    other = make_collector(other_env, actor, frames_per_batch=20)
    with pytest.raises(ValueError, match="resume with the same num_envs"):
        restore_carrier(other, carrier)
    collector.shutdown()
    other.shutdown()
