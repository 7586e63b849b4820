"""The three data sources of the :class:`~fisher_rl.train.trainer.Trainer`.

* :class:`OffPolicySource` (MADAC, MAIDAC, MASAC): a TorchRL ``Collector`` on ``num_envs``
  batched envs fills a replay buffer; after ``warmup_steps`` uniform-random frames every
  collected frame earns ``utd`` updates on buffer samples.
* :class:`OnPolicySource` (GAIL + PPO): the collector's batch is the update's input.
* :class:`OfflineSource` (CQL, MAIGDT): every iteration is one update on a sample of a dataset.

A source's ``iterate(trainer)`` yields once per iteration, after calling
``trainer.optim_step(batch)`` for each update and ``trainer.record_episodes(rows)`` for the
episodes that ended. ``state_dict()`` is what a checkpoint needs to resume exactly: the envs'
simulation state and random streams, the collector's carrier (the last observation of every env,
episodes in flight included) and the running per-episode sums.
"""

from __future__ import annotations

import math
from collections.abc import Callable

import torch
from torchrl.collectors import Collector

from ..algos.common import make_replay_buffer
from .episodes import EpisodeStats, base_env

__all__ = ["OffPolicySource", "OnPolicySource", "OfflineSource"]


class _Collecting:
    """What the two online sources share: the collector, the episode rows, exact resume."""

    unit = "episodes"

    def __init__(self, env, policy, frames_per_batch: int, normalise: Callable | None = None):
        if frames_per_batch % env.batch_size.numel():
            raise ValueError(f"frames_per_batch ({frames_per_batch}) must be a multiple of num_envs "
                             f"({env.batch_size.numel()})")
        self.env, self.policy, self.frames_per_batch = env, policy, int(frames_per_batch)
        self.stats = EpisodeStats(normalise)
        self.episode_steps = base_env(env).max_steps
        self.collector = None

    def _collector(self, init_random_frames: int = 0) -> Collector:
        return Collector(self.env, self.policy, frames_per_batch=self.frames_per_batch, total_frames=-1,
                         init_random_frames=init_random_frames or None, auto_register_policy_transforms=False)

    def _restore(self, state) -> None:
        if state is None:
            return
        base_env(self.env).load_simulation_state(state["env"])
        carrier = state["carrier"]
        if not hasattr(self.collector, "_carrier"):  # torchrl keeps the collector's last step here
            raise RuntimeError("this torchrl Collector keeps no '_carrier': exact resume needs torchrl 0.14")
        if carrier.batch_size != self.collector._carrier.batch_size:
            raise ValueError(f"the checkpoint's envs are {list(carrier.batch_size)}, this run's "
                             f"{list(self.collector._carrier.batch_size)}: resume with the same num_envs")
        self.collector._carrier = carrier.to(self.collector._carrier.device)
        self.stats.load_state_dict(state["stats"])

    def state_dict(self) -> dict:
        return {"env": base_env(self.env).simulation_state(), "carrier": self.collector._carrier.clone(),
                "stats": self.stats.state_dict()}

    def close(self) -> None:
        if self.collector is not None:
            self.collector.shutdown()


class OffPolicySource(_Collecting):
    """Collector + replay buffer. ``transitions(flat) -> rows`` turns env steps into buffer rows;
    ``step_signals(flat) -> {name: [T, N]}`` (optional) are summed per episode in the logs."""

    def __init__(self, env, policy, transitions: Callable, cfg, *, expert=None, step_signals: Callable | None = None,
                 normalise: Callable | None = None):
        super().__init__(env, policy, cfg.frames_per_batch, normalise)
        self.cfg, self.transitions, self.expert, self.step_signals = cfg, transitions, expert, step_signals
        self.buffer = make_replay_buffer(cfg.buffer_size, cfg.batch_size, env.device)

    def start(self, trainer, state) -> None:
        c, cfg = trainer.counters, self.cfg
        c.setdefault("update_debt", 0.0)
        # warm-up rounds up to whole batches; none again after a resume past it
        warmup = 0 if c["frames"] >= cfg.warmup_steps else \
            int(math.ceil((cfg.warmup_steps - c["frames"]) / self.frames_per_batch)) * self.frames_per_batch
        self.learn_from = c["frames"] + warmup  # the frame count at which updates start
        self.collector = self._collector(warmup)
        self._restore(state)

    def iterate(self, trainer):
        c, cfg = trainer.counters, self.cfg
        for data in self.collector:
            data = trainer.process_batch(data)
            c["frames"] += data.numel()
            flat = data.reshape(-1)
            signals = None
            if self.step_signals is not None:
                with torch.no_grad():
                    signals = {k: v.reshape(*data.shape, -1) for k, v in self.step_signals(flat).items()}
            trainer.record_episodes(self.stats.rows(data, signals))
            self.buffer.extend(self.transitions(flat))
            if c["frames"] >= self.learn_from:
                c["update_debt"] += cfg.utd * data.numel()
                n = int(c["update_debt"])
                c["update_debt"] -= n
                for _ in range(n):
                    trainer.optim_step(self.buffer.sample(), self.expert)
            yield


class OnPolicySource(_Collecting):
    """Collector only: each batch ``[num_envs, T]`` is one ``update`` (the learner's epochs over
    it). After the update, ``step_signals(batch) -> {name: [B, T, N]}`` are summed per episode."""

    def __init__(self, env, policy, frames_per_batch: int, *, keys=None, step_signals: Callable | None = None,
                 normalise: Callable | None = None):
        super().__init__(env, policy, frames_per_batch, normalise)
        self.keys, self.step_signals = keys, step_signals
        self.buffer = None

    def start(self, trainer, state) -> None:
        self.collector = self._collector()
        self._restore(state)

    def iterate(self, trainer):
        c = trainer.counters
        for batch in self.collector:
            batch = trainer.process_batch(batch)
            c["frames"] += batch.numel()
            # a shallow selection: what the update adds (advantages, ...) stays out of the collector
            data = batch.select(*self.keys, strict=False) if self.keys else batch
            trainer.optim_step(data)
            signals = self.step_signals(data) if self.step_signals is not None else None
            trainer.record_episodes(self.stats.rows(batch, signals))
            yield


class OfflineSource:
    """Samples of an offline dataset (a TorchRL replay buffer), one update each; ``make_batch``
    shapes a sample for the learner (e.g. into sequences)."""

    unit = "updates"

    def __init__(self, data, make_batch: Callable | None = None):
        self.data, self.make_batch = data, make_batch
        self.buffer = None  # the dataset is read again from its files, never checkpointed

    def start(self, trainer, state) -> None:
        pass

    def iterate(self, trainer):
        while True:
            batch = self.data.sample()
            trainer.optim_step(self.make_batch(batch) if self.make_batch is not None else batch)
            yield

    def state_dict(self) -> dict:
        return {}

    def close(self) -> None:
        pass
