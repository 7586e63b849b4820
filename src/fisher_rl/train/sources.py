"""Where a learner's batches come from: the three data sources of the
:class:`~fisher_rl.train.trainer.Trainer`.

* :class:`OffPolicySource` (MADAC, MAIDAC, MASAC, the point-reaching SAC): a TorchRL ``Collector``
  on ``num_envs`` batched envs fills a replay buffer; after ``warmup_steps`` uniform-random frames
  every collected frame earns ``utd`` updates on buffer samples.
* :class:`OnPolicySource` (GAIL + PPO): the collector's batch is the update's input.
* :class:`OfflineSource` (CQL, MAIGDT; BC on the demonstrations): every iteration is one update
  on a sample of a dataset (an offline dataset, or the expert demonstrations).

:func:`make_source` builds the one a learner's ``SOURCE`` names. Data flows one way: a source's
``iterate()`` yields one :class:`Iteration` per collected batch (or dataset sample), holding the
frames it collected, its update batches (drawn lazily, as the trainer consumes them) and the rows
of the episodes that ended; the trainer runs the updates and keeps the books. ``state_dict()`` is
what a checkpoint needs to resume exactly: the envs' simulation state and random streams, the
collector's last step of every env (episodes in flight included), a stateful collecting policy's
memory of those episodes (``state_in_flight()``), the running per-episode sums and the update debt.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field

import torch
from tensordict import TensorDictBase

from .collection import carrier_state, make_collector, restore_carrier
from .episodes import EpisodeStats, base_env
from .replay import make_replay_buffer

__all__ = ["Iteration", "OffPolicySource", "OnPolicySource", "OfflineSource", "make_source"]


@dataclass
class Iteration:
    """One iteration of a source: ``frames`` collected, the ``batches`` to update on, then
    ``episodes()``: the rows of the episodes that ended (computed when asked, after the updates)."""

    frames: int = 0
    batches: Iterable[TensorDictBase] = ()
    episodes: Callable[[], list[dict]] = field(default=list)


class _Collecting:
    """What the two online sources share: the collector, the episode rows, exact resume."""

    unit = "episodes"

    def __init__(self, env, policy, frames_per_batch: int, normalise: Callable | None = None):
        if frames_per_batch % env.batch_size.numel():
            raise ValueError(
                f"frames_per_batch ({frames_per_batch}) must be a multiple of num_envs "
                f"({env.batch_size.numel()})"
            )
        self.env, self.policy, self.frames_per_batch = env, policy, int(frames_per_batch)
        self.stats = EpisodeStats(normalise)
        self.episode_steps = base_env(env).max_steps
        self.collector = None

    def _restore(self, state) -> None:
        if state is None:
            return
        base_env(self.env).load_simulation_state(state["env"])
        restore_carrier(self.collector, state["carrier"])
        self.stats.load_state_dict(state["stats"])
        if state.get("policy") is not None:
            # a collecting policy's own memory of the episodes in flight
            self.policy.load_state_in_flight(state["policy"])

    def state_dict(self) -> dict:
        own = self.policy.state_in_flight() if hasattr(self.policy, "state_in_flight") else None
        return {
            "env": base_env(self.env).simulation_state(),
            "carrier": carrier_state(self.collector),
            "stats": self.stats.state_dict(),
            "policy": own,
        }

    def close(self) -> None:
        if self.collector is not None:
            self.collector.shutdown()


class OffPolicySource(_Collecting):
    """Collector + replay buffer. ``transitions(flat) -> rows`` turns env steps into buffer rows;
    ``step_signals(flat) -> {name: [T, N]}`` (optional) are summed per episode in the logs."""

    def __init__(
        self,
        env,
        policy,
        transitions: Callable,
        experiment,
        *,
        step_signals: Callable | None = None,
        normalise: Callable | None = None,
    ):
        super().__init__(env, policy, experiment.frames_per_batch, normalise)
        self.experiment, self.transitions, self.step_signals = experiment, transitions, step_signals
        self.buffer = make_replay_buffer(experiment.buffer_size, experiment.batch_size, env.device)
        self.update_debt = 0.0

    def start(self, frames: int, state) -> None:
        """Build the collector for a run at ``frames`` env frames (0, or a resumed run's count)."""
        warmup = self.experiment.warmup_steps
        # warm-up rounds up to whole batches; none again after a resume past it
        random_frames = (
            0
            if frames >= warmup
            else int(math.ceil((warmup - frames) / self.frames_per_batch)) * self.frames_per_batch
        )
        self.learn_from = frames + random_frames  # the frame count at which updates start
        self.frames = frames
        self.collector = make_collector(self.env, self.policy, self.frames_per_batch, random_frames)
        self._restore(state)
        if state is not None:
            self.update_debt = float(state.get("update_debt", 0.0))

    def state_dict(self) -> dict:
        return {**super().state_dict(), "update_debt": self.update_debt}

    def _updates(self, n: int) -> Iterator[TensorDictBase]:
        for _ in range(n):
            yield self.buffer.sample()

    def iterate(self) -> Iterator[Iteration]:
        for data in self.collector:
            self.frames += data.numel()
            flat = data.reshape(-1)
            signals = None
            if self.step_signals is not None:
                # of the learner as it was when these steps were taken
                with torch.no_grad():
                    signals = {
                        k: v.reshape(*data.shape, -1) for k, v in self.step_signals(flat).items()
                    }
            rows = self.stats.rows(data, signals)
            self.buffer.extend(self.transitions(flat))
            n = 0
            if self.frames >= self.learn_from:
                self.update_debt += self.experiment.utd * data.numel()
                n = int(self.update_debt)
                self.update_debt -= n
            yield Iteration(
                frames=data.numel(), batches=self._updates(n), episodes=lambda r=rows: r
            )


class OnPolicySource(_Collecting):
    """Collector only: each batch ``[num_envs, T]`` is one update (the learner's epochs over it).
    After the update, ``step_signals(batch) -> {name: [B, T, N]}`` are summed per episode."""

    def __init__(
        self,
        env,
        policy,
        frames_per_batch: int,
        *,
        keys=None,
        step_signals: Callable | None = None,
        normalise: Callable | None = None,
    ):
        super().__init__(env, policy, frames_per_batch, normalise)
        self.keys, self.step_signals = keys, step_signals
        self.buffer = None

    def start(self, frames: int, state) -> None:
        self.collector = make_collector(self.env, self.policy, self.frames_per_batch)
        self._restore(state)

    def iterate(self) -> Iterator[Iteration]:
        for batch in self.collector:
            # a shallow selection: what the update adds (advantages, ...) stays out of the collector
            data = batch.select(*self.keys, strict=False) if self.keys else batch

            def episodes(batch=batch, data=data) -> list[dict]:
                signals = self.step_signals(data) if self.step_signals is not None else None
                return self.stats.rows(batch, signals)

            yield Iteration(frames=batch.numel(), batches=(data,), episodes=episodes)


class OfflineSource:
    """Samples of a dataset (a TorchRL replay buffer), one update each; ``make_batch`` shapes a
    sample for the learner (e.g. into sequences)."""

    unit = "updates"

    def __init__(self, data, make_batch: Callable | None = None):
        self.data, self.make_batch = data, make_batch
        self.buffer = None  # the dataset is read again from its files, never checkpointed

    def start(self, frames: int, state) -> None:
        pass

    def iterate(self) -> Iterator[Iteration]:
        while True:
            batch = self.data.sample()
            yield Iteration(
                batches=(self.make_batch(batch) if self.make_batch is not None else batch,)
            )

    def state_dict(self) -> dict:
        return {}

    def close(self) -> None:
        pass


def make_source(learner, env, experiment, *, data=None, normalise: Callable | None = None):
    """The source that ``learner.SOURCE`` names: online on ``env`` (a training env with episode
    statistics), or offline on ``data`` (a replay buffer of a dataset, or of the demonstrations),
    each sample shaped by ``learner.offline_batch``."""
    if learner.SOURCE == "off_policy":
        return OffPolicySource(
            env,
            learner.policy(),
            learner.transitions,
            experiment,
            step_signals=learner.step_signals,
            normalise=normalise,
        )
    if learner.SOURCE == "on_policy":
        return OnPolicySource(
            env,
            learner.policy(),
            experiment.frames_per_batch,
            keys=getattr(learner, "ROLLOUT_KEYS", None),
            step_signals=learner.step_signals,
            normalise=normalise,
        )
    if learner.SOURCE in ("offline", "demonstrations"):
        if data is None:
            raise ValueError(
                f"{learner.ALGO} trains on a dataset ({learner.SOURCE}): none was given"
            )
        return OfflineSource(data, learner.offline_batch)
    raise ValueError(f"{learner.ALGO}: unknown source {learner.SOURCE!r}")
