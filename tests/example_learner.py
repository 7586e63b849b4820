"""A complete learner in one module: REINFORCE on the env reward (docs/architecture.md, "How to add a learner")."""

from dataclasses import dataclass, field

import torch
from omegaconf import OmegaConf

from fisher_rl.algos.common import ACTION_KEY, REWARD_KEY, make_actor
from fisher_rl.algos.registry import register_policy_loader
from fisher_rl.choices import Selection
from fisher_rl.stages.common import env_from_config, run_dir, training_stage
from fisher_rl.stages.registry import register_stage
from fisher_rl.train import Learner, LoopConfig, OnPolicySource, Trainer, base_env, training_env


@dataclass
class ReinforceConfig(LoopConfig):  # the Trainer's keys (budget, validation, checkpoints) and the learner's own
    lr: float = 1e-3
    hidden: int = 16
    frames_per_batch: int = 40
    total_frames: int | None = 120
    select: Selection = Selection.last


@dataclass
class ReinforceStage:  # its settings, at the root key named after the stage: cfg.reinforce
    algo: ReinforceConfig = field(default_factory=ReinforceConfig)


class Reinforce(Learner):
    ALGO = "reinforce"

    def __init__(self, cfg, env):
        super().__init__()
        self.actor = make_actor(env.obs_dim, env.n_agents, env._act_low, env._act_high, hidden=cfg.hidden,
                                return_log_prob=True)
        self.optim = torch.optim.Adam(self.actor.parameters(), lr=cfg.lr)

    def update(self, batch):  # batch [num_envs, T]: one gradient step, advantage = reward - batch mean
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


@register_stage("reinforce", ReinforceStage, algos=("reinforce",), as_config=True)
@training_stage
def run_reinforce(cfg):
    algo = OmegaConf.to_object(cfg.reinforce.algo)
    torch.manual_seed(cfg.seed)
    env = env_from_config(cfg)
    learner = Reinforce(algo, env)
    source = OnPolicySource(training_env(env), learner.actor, algo.frames_per_batch)
    return Trainer(learner, source, algo, base_env(env), out_dir=run_dir(), seed=cfg.seed).run()


@register_policy_loader("reinforce")
def policy_from_checkpoint(state, env):
    learner = Reinforce(ReinforceConfig(**state["extra"]["config"]), env)
    learner.actor.load_state_dict(state["modules"]["actor"])
    return learner.actor
