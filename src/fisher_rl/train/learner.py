"""What an algorithm gives the :class:`~fisher_rl.train.trainer.Trainer`.

A learner is an ``nn.Module`` holding its networks, losses and optimisers. It defines:

* ``ALGO``: its name in checkpoints and the registry of policy loaders;
* ``update(batch) -> {name: loss}``: one update (one gradient step, or one PPO iteration of
  several), counting its gradient steps in ``n_updates``;
* ``checkpoint_modules()``: what a checkpoint stores (networks, optimisers, schedulers);
* ``policy_modules()``: what a policy file stores (the weights the policy runs);
* ``validation_policies(tasks)``: the policy of each validation task (default: ``self.actor``);

and optionally ``pretrain()`` (e.g. behaviour cloning before the first batch),
``provenance()`` (more for the checkpoint's record), ``diagnostics()`` (what the learner
measures of itself at every validation evaluation, e.g. its discriminator's logits: joins the
evaluation's row) and ``after_validation(row)``.
"""

from __future__ import annotations

from torch import nn

__all__ = ["Learner"]


class Learner(nn.Module):
    """Base of every learner (see the module docstring)."""

    ALGO = "learner"
    #: validation rows hold each task's indicators under its name (multi-task learners)
    NESTED_EVALUATIONS = False

    def __init__(self):
        super().__init__()
        self.n_updates = 0

    def update(self, batch, *args) -> dict:
        raise NotImplementedError

    def checkpoint_modules(self) -> dict:
        raise NotImplementedError

    def policy_modules(self) -> dict:
        return {"actor": self.actor}

    def validation_policies(self, tasks) -> dict:
        return {t: self.actor for t in tasks}

    def pretrain(self) -> dict:
        return {}

    def provenance(self) -> dict:
        return {}

    def diagnostics(self) -> dict:
        """``{name: float}`` added to every validation evaluation's row (names start ``disc_``,
        ``learner_`` or the like, so that they never shadow an indicator)."""
        return {}

    def after_validation(self, row: dict) -> None:
        """Called after every validation evaluation (e.g. to put a model back in training mode)."""
