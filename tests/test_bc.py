"""``stage=bc``: behaviour cloning of the demonstrations on the Trainer, with no env frames."""

from __future__ import annotations

import pytest
import torch
from hydra import compose, initialize_config_dir
from tensordict import TensorDict

import fisher_rl
from fisher_rl.algos.bc import BC, BCConfig
from fisher_rl.algos.common import actor_nll
from fisher_rl.algos.learner import AgentSpecs
from fisher_rl.algos.registry import load_policy, read_checkpoint
from fisher_rl.config import CONF_DIR, register_configs
from fisher_rl.stages import LEARNERS, STAGES

from .helpers import short_expert_file

register_configs()
torch.set_num_threads(1)


def test_bc_stage_fits_the_demonstrations_and_costs_no_env_frame(tmp_path, monkeypatch):
    scen, path, td, _ = short_expert_file(tmp_path)
    monkeypatch.chdir(tmp_path)
    with initialize_config_dir(config_dir=str(CONF_DIR), version_base=None):
        cfg = compose(
            config_name="config",
            overrides=[
                "stage=bc",
                f"scenario='{scen}'",
                f"bc.expert_path='{path}'",
                "n_experts=2",
                "bc.algo.hidden=32",
                "bc.experiment.batch_size=64",
                "bc.algo.lr=1e-3",
                "bc.experiment.updates=300",
                "bc.experiment.eval_interval=100",
                "bc.experiment.eval_episodes=2",
                "bc.experiment.progress=false",
            ],
        )
    assert LEARNERS["bc"] == ("bc",)
    metrics = STAGES["bc"](cfg)
    assert metrics["updates"] == 300 and metrics["frames"] == 0
    total = metrics["budget"]["total"]
    assert (total["env_frames"], total["expert_episodes"], total["expert_frames"]) == (
        0,
        2,
        td.numel(),
    )
    assert [e["updates"] for e in metrics["history"]["evaluations"]] == [100, 200, 300]
    # the NLL of the demonstrations fell
    losses = [r["loss_bc"] for r in metrics["history"]["train"]]
    assert losses[-1] < losses[0] - 1.0
    env = fisher_rl.make_env(str(scen))
    kept = read_checkpoint(tmp_path / "policy.pt")
    assert kept["extra"]["algo"] == "bc" and kept["extra"]["selection"]["rule"] == "best"
    policy = load_policy(tmp_path / "policy.pt", env)
    out = policy(env.reset())
    assert out.get(("agents", "action")).shape == (1, 2, 2)


def test_the_bc_learner_lowers_the_nll_of_its_batch_and_refuses_bad_settings():
    torch.manual_seed(0)
    low, high = torch.tensor([0.0, -1.0]), torch.tensor([2.4, 1.0])
    learner = BC(BCConfig(hidden=16, lr=1e-2), AgentSpecs(2, 5, low, high))
    batch = TensorDict(
        {
            ("agents", "observation"): torch.randn(64, 2, 5),
            ("agents", "action"): low + (high - low) * torch.rand(64, 2, 2),
        },
        [64],
    )
    before = float(actor_nll(learner.actor, learner.to_unit, batch).detach())
    for _ in range(50):
        out = learner.update(batch)
    assert float(out["loss_bc"]) < before and learner.n_updates == 50
    for bad in ({"lr": 0.0}, {"hidden": 0}):
        with pytest.raises(ValueError):
            BCConfig(**bad)
