"""A complete learner in one module: REINFORCE on the env reward (docs/architecture.md,
"How to add a learner")."""

from dataclasses import dataclass, field

import torch

from fisher_rl.algos import AgentSpecs, AlgorithmConfig, Learner
from fisher_rl.algos.common import ACTION_KEY, REWARD_KEY, make_actor
from fisher_rl.algos.registry import register_policy_loader
from fisher_rl.stages.training import register_learner
from fisher_rl.train import ExperimentConfig
from fisher_rl.train.config import experiment


@dataclass
class ReinforceConfig(AlgorithmConfig):
    # the algorithm's own settings, and the class they configure
    lr: float = 1e-3
    hidden: int = 16

    @classmethod
    def associated_class(cls):
        return Reinforce


@dataclass
class ReinforceStage:  # its stage's settings, at the root key named after it: cfg.reinforce
    algo: ReinforceConfig = field(default_factory=ReinforceConfig)
    experiment: ExperimentConfig = experiment(frames_per_batch=40, total_frames=120, select="last")


class Reinforce(Learner):
    ALGO = "reinforce"
    SOURCE = "on_policy"  # the collector's batch is the update's input

    def __init__(self, cfg: ReinforceConfig, specs: AgentSpecs, experiment=None):
        super().__init__()
        self.cfg = cfg
        self.actor = make_actor(
            specs.obs_dim,
            specs.n_agents,
            specs.action_low,
            specs.action_high,
            hidden=cfg.hidden,
            return_log_prob=True,
        )
        self.optim = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)

    def update(self, batch):
        # batch [num_envs, T]: one gradient step, advantage = reward - batch mean
        reward = batch.get(("next", *REWARD_KEY)).squeeze(-1)
        log_prob = self.actor.get_dist(batch).log_prob(batch.get(ACTION_KEY))
        loss = -(log_prob * (reward - reward.mean())).mean()
        self.optim.zero_grad()
        loss.backward()
        self.optim.step()
        self.n_updates += 1
        return {"loss": loss.detach()}

    def checkpoint_modules(self):
        return {"actor": self.actor, "optim": self.optim}


# stage=reinforce, on the one training stage
register_learner("reinforce", ReinforceStage, as_config=True)


@register_policy_loader("reinforce")
def policy_from_checkpoint(state, env):
    learner = Reinforce(
        ReinforceConfig.from_record(state["extra"]["config"]), AgentSpecs.of_env(env)
    )
    learner.actor.load_state_dict(state["modules"]["actor"])
    return learner.actor
