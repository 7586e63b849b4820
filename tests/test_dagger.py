"""DAgger: the learner drives, the sim2sim expert labels every state it reaches, and the labels
(expert queries) are counted in the budget."""

from __future__ import annotations

import pytest
import torch
from hydra import compose, initialize_config_dir

import fisher_rl
from fisher_rl.algos.common import ACTION_KEY, OBS_KEY, actor_nll
from fisher_rl.algos.dagger import EXPERT_ACTION_KEY, DAgger, DAggerConfig, LabellingPolicy
from fisher_rl.algos.learner import AgentSpecs
from fisher_rl.config import CONF_DIR, register_configs
from fisher_rl.data import read_dataset
from fisher_rl.experts.demos import ExpertPolicy
from fisher_rl.stages import STAGES
from fisher_rl.train import ExperimentConfig

from .helpers import ideal_tracker, short_expert_file

register_configs()
torch.set_num_threads(1)


@pytest.fixture(scope="module")
def short(tmp_path_factory):
    scen, path, td, _ = short_expert_file(tmp_path_factory.mktemp("dagger"))
    return scen, path, td


def test_the_labels_are_the_experts_actions_in_the_states_the_learner_reaches(short):
    scen, _, _ = short
    env = fisher_rl.make_env(str(scen), num_envs=2, seed=1, start_jitter=0.5)
    specs = AgentSpecs.of_env(env)
    torch.manual_seed(0)
    learner = DAgger(
        DAggerConfig(hidden=8),
        specs,
        experts=read_dataset(short[1]),
        expert=ExpertPolicy.for_env(env, tracker=ideal_tracker),
    )
    # the same expert, fed the same states
    shadow = ExpertPolicy.for_env(env, tracker=ideal_tracker)
    policy = learner.policy()
    assert isinstance(policy, LabellingPolicy)
    td = env.reset()
    for _ in range(5):
        td = policy(td)
        want = shadow(td.select(*shadow.in_keys).clone()).get(ACTION_KEY)
        assert torch.equal(td.get(EXPERT_ACTION_KEY), want)
        assert not torch.equal(td.get(ACTION_KEY), want)  # the learner's own action is what runs
        td = env.step(td)["next"]
    flat = torch.stack([policy(env.reset())], 0).reshape(-1)
    rows = learner.transitions(flat)
    assert torch.equal(rows.get(ACTION_KEY), flat.get(EXPERT_ACTION_KEY))
    assert learner.budget_counts() == {"expert_labels": 2}


def test_an_update_weighs_the_demonstrations_and_the_labels_by_their_counts(short):
    scen, path, demos = short
    env = fisher_rl.make_env(str(scen))
    torch.manual_seed(0)
    learner = DAgger(
        DAggerConfig(hidden=8),
        AgentSpecs.of_env(env),
        ExperimentConfig(batch_size=16),
        experts=read_dataset(path),
    )
    batch = demos[:16].select(OBS_KEY, ACTION_KEY)
    learner.labels.fill_(3 * demos.numel())  # three times as many labels as demonstration steps
    torch.manual_seed(5)
    demo_batch = learner.demos.sample()
    with torch.no_grad():
        want = (
            actor_nll(learner.actor, learner.to_unit, demo_batch)
            + 3 * actor_nll(learner.actor, learner.to_unit, batch)
        ) / 4
    torch.manual_seed(5)
    out = learner.update(batch)
    assert float(out["loss_bc"]) == pytest.approx(float(want), rel=1e-6)


def test_the_dagger_stage_counts_every_label_as_an_expert_query(tmp_path, monkeypatch, short):
    scen, path, _ = short
    monkeypatch.chdir(tmp_path)
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose(
            config_name="config",
            overrides=[
                "stage=dagger",
                "num_envs=2",
                f"scenario='{scen}'",
                f"dagger.expert_path='{path}'",
                "n_experts=2",
                "dagger.algo.hidden=16",
                "dagger.algo.bc_pretrain_updates=10",
                "dagger.experiment.frames_per_batch=40",
                "dagger.experiment.batch_size=16",
                "dagger.experiment.total_frames=240",
                "dagger.experiment.eval_interval=2",
                "dagger.experiment.eval_episodes=2",
                "dagger.experiment.progress=false",
            ],
        )
    m = STAGES["dagger"](cfg)
    total = m["budget"]["total"]
    assert m["frames"] == 240 and total["expert_labels"] == 240 and total["env_frames"] == 240
    assert total["expert_episodes"] == 2
    assert m["updates"] == 60 and m["history"]["pretrain"]["bc_pretrain_loss"] > 0
