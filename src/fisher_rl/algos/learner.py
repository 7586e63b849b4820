"""What an algorithm is: its config, the specs it is built from, and the :class:`Learner` protocol.

The split after BenchMARL's (``benchmarl/algorithms/common.py``): an algorithm's config holds its
own settings only and names its class (:meth:`AlgorithmConfig.associated_class`); everything about
the run (budget, collection, validation, selection, checkpoints, logging) is the experiment's
(:class:`~fisher_rl.train.config.ExperimentConfig`), defined once. A learner is built from the
env's specs (:class:`AgentSpecs`), that experiment and the data its stage hands it (the expert
demonstrations, an offline dataset's statistics), and gives the
:class:`~fisher_rl.train.trainer.Trainer`:

* ``SOURCE``: where its batches come from (``off_policy``: a collector and a replay buffer;
  ``on_policy``: the collector's batch; ``offline``: a dataset its stage reads;
  ``demonstrations``: the expert demonstrations), with ``transitions(flat)`` (env steps -> replay
  rows) and ``step_signals(flat)`` for the online ones and ``offline_batch(sample)`` for the others;
* ``update(batch) -> {name: loss}``: one update, counting its gradient steps in ``n_updates``;
* ``policy()``: the env policy it trains; ``policy_modules()``: what a policy file stores;
* ``state_dict()`` / ``load_state_dict(state)``: every network, optimiser and counter a checkpoint
  needs to resume exactly (:meth:`Learner.checkpoint_modules` names them);

and optionally ``pretrain()`` (updates before the first batch, e.g. behaviour cloning),
``provenance()``, ``diagnostics()`` (what it measures of itself at each validation evaluation),
``metrics()`` (what ``metrics.json`` adds), ``PROGRESS_KEYS`` (what the progress bar shows),
``validation_policies(tasks)`` and ``after_validation(row)``.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any, ClassVar

import torch
from tensordict import TensorDictBase
from torch import nn

__all__ = ["AlgorithmConfig", "AgentSpecs", "Learner", "SOURCES"]

#: where a learner's batches come from
SOURCES = ("off_policy", "on_policy", "offline", "demonstrations")


@dataclass
class AlgorithmConfig:
    """Base of every algorithm's config: its own settings, and the class they configure."""

    @classmethod
    def associated_class(cls) -> type[Learner]:
        """The :class:`Learner` this config builds."""
        raise NotImplementedError(f"{cls.__name__} names no learner class")

    @classmethod
    def from_record(cls, record: Mapping[str, Any]):
        """The config a checkpoint recorded (its ``extra["config"]``), keeping this class's fields
        only: records written before the experiment's keys moved out of the algorithms' configs
        also hold those, which no longer belong here."""
        names = {f.name for f in fields(cls)}
        return cls(**{k: v for k, v in dict(record).items() if k in names})

    def learner(self, specs: AgentSpecs, experiment, **data) -> Learner:
        """The learner of this config for ``specs`` (BenchMARL's ``get_algorithm``)."""
        return self.associated_class()(self, specs, experiment, **data)


@dataclass(frozen=True)
class AgentSpecs:
    """What a learner's networks are sized by: the AUVs, their observation, their action box."""

    n_agents: int
    obs_dim: int
    action_low: torch.Tensor  # [act_dim]
    action_high: torch.Tensor
    device: torch.device = torch.device("cpu")

    @classmethod
    def of_env(cls, env) -> AgentSpecs:
        """Read from an env's specs: ``("agents", "observation")`` ``[*, N, obs]`` of a multi-AUV
        env (``"observation"`` ``[*, obs]`` of a single-AUV one) and its action bounds
        (``action_low`` / ``action_high``)."""
        keys = env.observation_spec.keys(True, True)
        multi = ("agents", "observation") in keys
        shape = env.observation_spec[("agents", "observation") if multi else "observation"].shape
        return cls(
            n_agents=int(shape[-2]) if multi else 1,
            obs_dim=int(shape[-1]),
            action_low=env.action_low.clone(),
            action_high=env.action_high.clone(),
            device=env.device,
        )

    @property
    def act_dim(self) -> int:
        return int(self.action_low.numel())


class Learner(nn.Module):
    """Base of every learner (see the module docstring)."""

    ALGO: ClassVar[str] = "learner"
    #: where the batches come from: one of :data:`SOURCES`
    SOURCE: ClassVar[str] = "off_policy"
    #: trains on the expert demonstrations: the stage loads them and passes ``experts=``
    EXPERTS: ClassVar[bool] = False
    #: validation rows hold each task's indicators under its name (multi-task learners)
    NESTED_EVALUATIONS: ClassVar[bool] = False
    #: ``(loss name, short name)`` pairs the progress bar shows
    PROGRESS_KEYS: ClassVar[tuple] = ()

    def __init__(self):
        super().__init__()
        self.n_updates = 0

    # -- what every learner defines
    def update(self, batch: TensorDictBase) -> dict:
        raise NotImplementedError

    def checkpoint_modules(self) -> dict:
        """``{name: module or optimiser}``: what :meth:`state_dict` saves."""
        raise NotImplementedError

    # -- defaults
    def policy(self):
        """The env policy being trained (what collects, and what validation runs)."""
        return self.actor

    def policy_modules(self) -> dict:
        return {"actor": self.actor}

    def validation_policies(self, tasks) -> dict:
        return {t: self.policy() for t in tasks}

    def transitions(self, flat: TensorDictBase) -> TensorDictBase:
        """The online learner's rows of flat env steps ``[T]`` (what its replay buffer stores)."""
        return flat

    def step_signals(self, flat: TensorDictBase) -> dict[str, torch.Tensor]:
        """Extra per-step per-AUV values ``{name: [T, N]}`` summed per episode in the log."""
        return {}

    def offline_batch(self, sample: TensorDictBase) -> TensorDictBase:
        """An offline learner's update batch of a dataset sample (default: the sample itself)."""
        return sample

    def metrics(self) -> dict:
        """More entries of the run's ``metrics.json`` (e.g. a dataset's own scores)."""
        return {}

    def budget_counts(self) -> dict:
        """What the learner has used so far beyond its env frames and updates, as budget counts
        (e.g. ``{"expert_labels": n}`` for online expert queries); read at every checkpoint."""
        return {}

    def pretrain(self) -> dict:
        """Updates before the first batch (e.g. behaviour cloning); none by default."""
        return {}

    def provenance(self) -> dict:
        """What else the checkpoint records about this learner (e.g. the reward setting)."""
        return {}

    def diagnostics(self) -> dict:
        """``{name: float}`` added to every validation evaluation's row (names start ``disc_``,
        ``learner_`` or the like, so that they never shadow an indicator)."""
        return {}

    def after_validation(self, row: dict) -> None:
        """Called after every validation evaluation (e.g. to put a model back in training mode)."""

    def check_resume(self, path, extra: Mapping) -> None:
        """Refuse, with one line, a checkpoint (``path``, its provenance ``extra``) this learner
        cannot continue (e.g. one of other network sizes); the trainer has
        checked algorithm and env."""

    # -- checkpoints
    def state_dict(self, *args, **kwargs) -> dict:  # noqa: D102 - nn.Module's, over checkpoint_modules
        """``{name: state}`` of every entry of :meth:`checkpoint_modules`."""
        if args or kwargs:  # a parent module's recursive call: nn.Module's own
            return super().state_dict(*args, **kwargs)
        return {k: m.state_dict() for k, m in self.checkpoint_modules().items()}

    def load_state_dict(self, state: Mapping, strict: bool = True, assign: bool = False):
        """Restore what :meth:`state_dict` saved; refuses a state without an
        entry this learner needs."""
        mods = self.checkpoint_modules()
        missing = sorted(set(mods) - set(state))
        if missing:
            raise ValueError(f"the checkpoint has no state for {missing}")
        for k, m in mods.items():
            m.load_state_dict(state[k])
