"""DAgger (Ross et al. 2011): behaviour cloning on the states the learner itself
reaches, labelled by the expert.

The reference for what online expert queries buy: BC's actor and loss
(:class:`~fisher_rl.algos.bc.BC`), trained off-policy on the one
:class:`~fisher_rl.train.trainer.Trainer`. The learner drives the training envs with its own
(stochastic) policy; at every step the sim2sim expert
(:class:`~fisher_rl.experts.demos.ExpertPolicy`, run in lock-step with the envs, re-anchored at
displaced AUVs) labels the state with the action it would take, and the labelled steps join a replay
buffer: DAgger's aggregate dataset, grown online rather than in rounds. Each update fits the NLL of
the expert's actions on a batch of the demonstrations and one of the labelled steps, weighted by
their sizes (the mean over the aggregate). ``bc_pretrain_updates`` steps on the demonstrations alone
come first (DAgger's first policy). Every label is an expert query: the run's budget counts
them (``expert_labels``).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torch import nn

from ..data import load_transitions
from .bc import BC, BCConfig
from .common import ACTION_KEY, OBS_KEY, actor_nll, check_finite
from .learner import AgentSpecs
from .registry import register_policy_loader

__all__ = ["DAggerConfig", "DAgger", "LabellingPolicy", "EXPERT_ACTION_KEY"]

#: the expert's label of a visited state, beside the action the learner took there
EXPERT_ACTION_KEY = ("agents", "expert_action")


@dataclass
class DAggerConfig(BCConfig):
    """BC's settings, and the demonstrations-only steps before the learner first drives."""

    bc_pretrain_updates: int = 2000

    @classmethod
    def associated_class(cls) -> type[DAgger]:
        return DAgger

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.bc_pretrain_updates < 0:
            raise ValueError(f"bc_pretrain_updates must be >= 0, got {self.bc_pretrain_updates}")


class LabellingPolicy(TensorDictModuleBase):
    """The collection policy: ``actor`` acts, ``expert`` (stateful, in lock-step with the envs)
    writes its own action for the same state into :data:`EXPERT_ACTION_KEY`."""

    def __init__(self, actor, expert):
        super().__init__()
        self.actor, self.expert = actor, expert
        self.in_keys = list(dict.fromkeys([*actor.in_keys, *expert.in_keys]))
        self.out_keys = [*actor.out_keys, EXPERT_ACTION_KEY]

    def forward(self, td: TensorDictBase) -> TensorDictBase:
        with torch.no_grad():
            label = self.expert(td.select(*self.expert.in_keys).clone()).get(ACTION_KEY)
        td = self.actor(td)
        td.set(EXPERT_ACTION_KEY, label)
        return td

    def state_in_flight(self) -> dict:
        """The expert's planner memory of the episodes in flight (what exact resume needs beside
        the envs' state; the collecting source saves it)."""
        return self.expert.planner.state()

    def load_state_in_flight(self, state: dict) -> None:
        self.expert.planner.load_state(dict(state))


class DAgger(BC):
    """BC's actor, trained on the demonstrations and the expert's labels of
    the learner's own states.

    ``experts``: the demonstrations' flat transitions; ``expert``: the expert policy bound to the
    training envs (its planner keeps one memory per env)."""

    ALGO = "dagger"
    SOURCE = "off_policy"
    EXPERTS = True
    PROGRESS_KEYS = (("loss_bc", "nll"),)

    def __init__(
        self,
        cfg: DAggerConfig,
        specs: AgentSpecs,
        experiment=None,
        *,
        experts: TensorDictBase,
        expert=None,
    ):
        super().__init__(cfg, specs, experiment)
        batch = int(getattr(experiment, "batch_size", 256))
        self.demos = load_transitions(
            experts.reshape(-1).select(OBS_KEY, ACTION_KEY), batch_size=batch, device=specs.device
        )
        self.n_demos = int(experts.numel())
        self.expert = expert
        self.register_buffer("labels", torch.zeros((), dtype=torch.long))  # expert queries so far

    def policy(self):
        return self.actor if self.expert is None else LabellingPolicy(self.actor, self.expert)

    def policy_modules(self) -> dict:
        return {"actor": self.actor}

    def validation_policies(self, tasks) -> dict:
        return {t: self.actor for t in tasks}

    def checkpoint_modules(self) -> dict:
        return {**super().checkpoint_modules(), "labels": _Counter(self)}

    def transitions(self, flat: TensorDictBase) -> TensorDictBase:
        """Visited states with the expert's labels as their actions (counted as expert queries)."""
        self.labels += flat.shape[0]
        return flat.select(OBS_KEY).set(ACTION_KEY, flat.get(EXPERT_ACTION_KEY))

    def budget_counts(self) -> dict:
        return {"expert_labels": int(self.labels)}

    def pretrain(self) -> dict:
        steps, out = int(self.cfg.bc_pretrain_updates), {}
        for step in range(steps):
            loss = actor_nll(self.actor, self.to_unit, self.demos.sample())
            check_finite({"BC pretraining loss": loss}, step)
            self.optim.zero_grad(set_to_none=True)
            loss.backward()
            if self.cfg.grad_clip > 0:
                nn.utils.clip_grad_norm_(self.actor.parameters(), self.cfg.grad_clip)
            self.optim.step()
            out = {"bc_pretrain_loss": loss.detach()}
        return out

    def update(self, batch: TensorDictBase) -> dict[str, torch.Tensor]:
        """One step on the aggregate: the NLL of a demonstration batch and of ``batch`` (labelled
        steps), weighted by the demonstrations' and the labelled steps' counts."""
        n_demo, n_lab = float(self.n_demos), float(self.labels)
        loss_demo = actor_nll(self.actor, self.to_unit, self.demos.sample())
        loss_lab = actor_nll(self.actor, self.to_unit, batch)
        loss = (n_demo * loss_demo + n_lab * loss_lab) / (n_demo + n_lab)
        self.n_updates += 1
        check_finite({"DAgger loss": loss}, self.n_updates)
        self.optim.zero_grad(set_to_none=True)
        loss.backward()
        if self.cfg.grad_clip > 0:
            nn.utils.clip_grad_norm_(self.actor.parameters(), self.cfg.grad_clip)
        self.optim.step()
        return {
            "loss_bc": loss.detach(),
            "loss_demos": loss_demo.detach(),
            "loss_labels": loss_lab.detach(),
        }


class _Counter(nn.Module):
    """A checkpoint entry for the learner's label count."""

    def __init__(self, owner: DAgger):
        super().__init__()
        self._owner = [owner]

    def state_dict(self, *args, **kwargs):
        return {"labels": self._owner[0].labels.clone()}

    def load_state_dict(self, state, strict: bool = True):
        self._owner[0].labels.copy_(state["labels"])


@register_policy_loader("dagger")
def policy_from_checkpoint(state: Mapping, env):
    """The actor of a DAgger checkpoint or policy file, for ``env``."""
    learner = BC(BCConfig.from_record(state["extra"]["config"]), AgentSpecs.of_env(env))
    learner.actor.load_state_dict(state["modules"]["actor"])
    return learner.actor
