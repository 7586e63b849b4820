"""One training loop for every learner: data source in, gradient updates, validation, checkpoints.

A learner (MADAC, MAIDAC, MASAC, GAIL + PPO, CQL, MAIGDT, the point-reaching SAC) supplies its
networks, losses and optimisers and one ``update(batch) -> losses``. A data source
(:mod:`fisher_rl.train.sources`) supplies the batches: a collector and replay buffer (off-policy),
a collector alone (on-policy) or an offline sampler. The :class:`Trainer` owns everything else:

* the loop and its budget (episodes or frames online, updates offline);
* validation evaluations every ``eval_interval`` (episodes online, updates offline) and at the
  end, and the best/last choice of ``policy.pt`` (:class:`~fisher_rl.eval.validation.Validation`);
* checkpoints with exact resume: networks, optimisers, the replay buffer, the counters, the
  history, every random stream and the source's state (the envs' episodes in flight included),
  so that a run killed and resumed ends bit-identical to one that was not;
* the NaN guard (a non-finite loss stops the run before any optimiser steps on it; the last
  checkpoint is kept);
* logging through a TorchRL logger (CSV or TensorBoard; a resumed run's log cut back to its checkpoint, so
  no step is logged twice), the progress bar and ``metrics.json``;
* the budget: env frames, expert data and labels, updates, wall-clock, threads
  (:mod:`fisher_rl.budget`).

Hook points, after TorchRL's ``Trainer``: ``batch_process(batch) -> batch`` on every collected
batch, ``post_optim(trainer)`` after every gradient update, ``post_steps(trainer)`` after every
iteration, ``post_steps_log(trainer) -> {name: value}`` logged after every iteration.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, dataclass, is_dataclass
from pathlib import Path
from typing import Any

import torch

from ..algos.common import (
    _buffer_state,
    _load_buffer_state,
    rewind_logger,
    rng_state,
    set_rng_state,
    validate_and_log,
)
from ..algos.registry import (
    check_provenance,
    checkpoint_provenance,
    read_checkpoint,
    save_policy_file,
)
from ..budget import Budget, new_part_id
from ..choices import Selection
from ..eval.validation import Validation
from ..utils.io import atomic_write_text, json_safe
from ..utils.threads import restores_torch_threads
from ..utils.torch_files import save_state

__all__ = ["Trainer", "LoopConfig", "HOOKS", "validation_curve", "evaluations_since_best", "CHECKPOINT"]

HOOKS = ("batch_process", "post_optim", "post_steps", "post_steps_log")
#: the learner diagnostics (``Learner.diagnostics``) a validation curve keeps beside the scores
DIAGNOSTIC_PREFIXES = ("disc_",)
CHECKPOINT = "checkpoint.pt"


@dataclass
class LoopConfig:
    """The keys the :class:`Trainer` reads from a learner's config, with their defaults: a new
    learner's config can extend this one (the built-in ones spell them out with their own defaults)."""

    episodes: int = 10**9  # online budget, in episodes ...
    total_frames: int | None = None  # ... or in env frames (whichever ends first)
    updates: int = 0  # offline budget, in gradient updates
    eval_interval: int = 0  # validation every this many episodes (online) or updates (offline); 0: at the end only
    patience: int = 0  # stop after this many validations in a row without a new best (0: run the whole budget)
    min_delta: float = 0.0  # a new best for patience must beat the old one by more than this
    patience_after: int = 0  # patience counts from this many episodes (online) / updates (offline) on
    # online: and from this many env frames on (episodes are short while a policy loses the target early,
    # so an episode count alone can start patience within the first few full-length episodes' frames)
    patience_after_frames: int = 0
    select: Selection = Selection.best  # policy.pt: the best validation policy, or the last one
    checkpoint_interval: int = 0  # checkpoint.pt every this many episodes / updates; 0: at the end only
    log_interval: int = 1
    progress: bool = False
    num_threads: int = 1

    def __post_init__(self) -> None:
        self.select = Selection.coerce(self.select, "select")


def validation_curve(history: dict) -> list[dict]:
    """The validation evaluations of a run, reduced to what a registry keeps: when, the score, the
    danger time and the learner's diagnostics (``disc_*``). A row with each task's indicators under
    its name (CQL, MAIGDT) gives the mean over its tasks of ``normalised_return``, ``return`` and
    ``danger_time``."""
    keep = ("frames", "episodes", "updates", "normalised_return", "return", "danger_time", "score", "best")
    out = []
    for r in history.get("evaluations") or []:
        row = {k: r[k] for k in keep if k in r}
        row.update({k: v for k, v in r.items() if k.startswith(DIAGNOSTIC_PREFIXES)})
        tasks = [v for v in r.values() if isinstance(v, dict)]
        for k in ("normalised_return", "return", "danger_time"):
            vals = [float(t[k]) for t in tasks if isinstance(t.get(k), (int, float)) and not isinstance(t[k], bool)]
            if k not in row and vals:
                row[k] = sum(vals) / len(vals)
        out.append(row)
    return out


def evaluations_since_best(history: dict, min_delta: float = 0.0) -> int:
    """How many validation evaluations have come since the last one that beat the best score before
    it by more than ``min_delta`` (all of them when none did): the early-stopping count of
    ``patience``. As in Keras' ``EarlyStopping``, the reference best moves only on such a gain, so a
    slow creep of tiny gains does not keep a run alive."""
    ref, last = -math.inf, -1
    evs = history.get("evaluations") or []
    for i, row in enumerate(evs):
        score = float(row.get("score", -math.inf))
        if score > ref + min_delta:
            ref, last = score, i
    return len(evs) - 1 - last


def _as_float(v) -> float:
    return float(v.detach()) if torch.is_tensor(v) else float(v)


class Trainer:
    """The loop (see the module docstring).

    Args:
        learner: the algorithm (:class:`~fisher_rl.train.learner.Learner`).
        source: its data source.
        cfg: the algorithm's config: the loop reads ``episodes``, ``total_frames`` or ``updates``,
            ``eval_interval``, ``select``, ``checkpoint_interval``, ``log_interval``,
            ``progress`` and ``num_threads`` from it.
        env: the env whose scenario, N and observation size the checkpoints record (and check).
        validation: the validation envs (None: no evaluations; the last policy is kept).
        out_dir: where ``checkpoint.pt``, ``best_policy.pt``, ``policy.pt`` and ``metrics.json`` go.
        seed: the run's seed (recorded; the caller seeds torch before building the learner).
        logger: a TorchRL logger or None.
        resume: a checkpoint to continue from.
        extra: more provenance (e.g. the reward setting, the datasets).
        budget_counts: what the run read besides its own frames (expert episodes and frames, offline frames).
        upstream_budgets: the budgets of the artefacts it was made from.
        snapshot_every_checkpoint: also write ``snapshots/<unit><k>.pt`` (policy only) at each checkpoint.
    """

    def __init__(self, learner, source, cfg, env, *, validation: Validation | None = None, out_dir=None,
                 seed: int = 0, logger=None, resume=None, extra: Mapping | None = None,
                 budget_counts: Mapping | None = None, upstream_budgets=(), snapshot_every_checkpoint: bool = False,
                 postfix_keys=(), metrics_extra: Callable[[], dict] | None = None):
        self.learner, self.source, self.cfg, self.env = learner, source, cfg, env
        self.validation, self.logger, self.seed = validation, logger, int(seed)
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.resume = None if resume is None else Path(resume)
        self.budget_counts, self.upstream = dict(budget_counts or {}), list(upstream_budgets)
        self.snapshots, self.postfix_keys, self.metrics_extra = snapshot_every_checkpoint, postfix_keys, metrics_extra
        self.unit = source.unit  # "episodes" (online) or "updates" (offline)
        self.counters: dict[str, Any] = {"frames": 0, "episodes": 0, "updates": 0, "iterations": 0, "wall_s": 0.0,
                                         "next_eval": cfg.eval_interval, "next_checkpoint": cfg.checkpoint_interval}
        Validation.init_counters(self.counters)
        self.history: dict[str, list] = {"episodes": [], "train": [], "evaluations": []}
        self.last: dict[str, Any] = {}
        self.hooks: dict[str, list] = {k: [] for k in HOOKS}
        self.part_id = new_part_id(learner.ALGO)
        self.extra = dict(extra or {})
        self.update_time = 0.0
        self.bar = None
        self.scenario_free = False

    # ------------------------------------------------------------------ hooks
    def register_op(self, dest: str, op: Callable) -> None:
        """Add ``op`` at hook point ``dest`` (one of :data:`HOOKS`)."""
        if dest not in HOOKS:
            raise ValueError(f"unknown hook point {dest!r}; expected one of {HOOKS}")
        self.hooks[dest].append(op)

    register_hook = register_op

    def process_batch(self, batch):
        for op in self.hooks["batch_process"]:
            out = op(batch)
            batch = out if out is not None else batch
        return batch

    # ------------------------------------------------------------------ what sources call
    def optim_step(self, batch, *args) -> dict:
        """One ``learner.update`` (timed, counted, NaN-guarded), then the ``post_optim`` hooks."""
        t0 = time.perf_counter()
        out = self.learner.update(batch, *args)
        self.update_time += time.perf_counter() - t0
        self.counters["updates"] = int(self.learner.n_updates)
        self.last.update(out)
        for op in self.hooks["post_optim"]:
            op(self)
        return out

    def record_episodes(self, rows: list[dict]) -> None:
        """Number and log the episodes that finished in the last batch."""
        for row in rows:
            self.counters["episodes"] += 1
            row["episode"] = self.counters["episodes"]
            self.history["episodes"].append(row)
            if self.logger is not None:
                for k, v in row.items():
                    self.logger.log_scalar(f"train/{k}", v, step=self.counters["frames"])

    # ------------------------------------------------------------------ state
    def _budget(self) -> dict:
        self.counters["wall_s"] = self._wall_before + time.perf_counter() - self._t_start
        b = Budget.merged(self.upstream)
        b.set_part(self.part_id, self.learner.ALGO, env_frames=int(self.counters["frames"]),
                   updates=int(self.counters["updates"]), wall_s=round(self.counters["wall_s"], 1),
                   threads=torch.get_num_threads(), **self.budget_counts)
        return b.record()

    def _provenance(self) -> dict:
        cfg = asdict(self.cfg) if is_dataclass(self.cfg) else dict(self.cfg)
        prov = checkpoint_provenance(self.learner.ALGO, cfg, self.env, self.seed, **self.learner.provenance(),
                                     **self.extra, part_id=self.part_id)
        if self.scenario_free:  # a multi-task policy: loadable in each task's scenario
            prov.pop("scenario")
        return prov

    def save_policy(self, path, selection: Mapping | None = None, **more) -> None:
        save_policy_file(path, self.learner.policy_modules(),
                         {**self.provenance, "selection": selection, "budget": self._budget(),
                          "validation_curve": validation_curve(self.history), **more})

    def checkpoint(self) -> None:
        if self.out_dir is None:
            return
        buffer = getattr(self.source, "buffer", None)
        state = {
            "modules": {k: m.state_dict() for k, m in self.learner.checkpoint_modules().items()},
            "buffer": None if buffer is None else _buffer_state(buffer),
            "counters": dict(self.counters),
            "rng": rng_state(),
            "source": self.source.state_dict(),
            "extra": {**self.provenance, "history": self.history, "budget": self._budget()},
        }
        save_state(self.out_dir / CHECKPOINT, state)
        if self.snapshots:
            name = f"{self.unit[:-1]}{self.counters[self.unit]:05d}.pt"
            self.save_policy(self.out_dir / "snapshots" / name, None, counters=dict(self.counters))

    def _restore(self) -> dict | None:
        if self.resume is None:
            return None
        state = read_checkpoint(self.resume)
        saved = state["extra"]
        check_provenance(self.resume, saved, algo=self.learner.ALGO, env=self.env)
        if "source" not in state:
            raise ValueError(f"{self.resume}: a checkpoint of the training loops before the one trainer (no source "
                             "state: it cannot resume exactly); train again from scratch")
        mods = self.learner.checkpoint_modules()
        missing = set(mods) - set(state["modules"])
        if missing:
            raise ValueError(f"{self.resume}: checkpoint has no state for {sorted(missing)}")
        for k, m in mods.items():
            m.load_state_dict(state["modules"][k])
        buffer = getattr(self.source, "buffer", None)
        if buffer is not None and state.get("buffer") is not None:
            _load_buffer_state(buffer, state["buffer"])
        self.counters.update(state["counters"])
        self.history = {**self.history, **saved.get("history", {})}
        self.part_id = saved.get("part_id", self.part_id)
        self.learner.n_updates = int(self.counters["updates"])
        rewind_logger(self.logger, self._log_step())
        if self.validation is not None and self.out_dir is not None:
            self.validation.adopt_best(self.resume.parent, self.out_dir)
        return state

    # ------------------------------------------------------------------ the loop
    def stalled(self) -> bool:
        """Early stopping: ``patience`` validations in a row without a gain of more than ``min_delta``. Read from the
        history, so a resumed run stops where the uninterrupted one would."""
        patience = int(getattr(self.cfg, "patience", 0) or 0)
        if self.counters[self.unit] < int(getattr(self.cfg, "patience_after", 0) or 0):
            return False  # the early, flat part of a curve is not a plateau (Keras' start_from_epoch)
        if self.unit == "episodes" and self.counters["frames"] < int(getattr(self.cfg, "patience_after_frames", 0) or 0):
            return False
        return patience > 0 and self.validation is not None \
            and evaluations_since_best(self.history, float(getattr(self.cfg, "min_delta", 0.0))) >= patience

    def _finished(self) -> bool:
        c, cfg = self.counters, self.cfg
        if self.stalled():
            return True
        if self.unit == "updates":
            return c["updates"] >= cfg.updates
        cap = cfg.total_frames if getattr(cfg, "total_frames", None) is not None else math.inf
        return c["episodes"] >= cfg.episodes or c["frames"] >= cap

    def _due(self, key: str, interval: int) -> bool:
        c = self.counters
        if not interval or c[self.unit] < c[key]:
            return False
        while c[key] <= c[self.unit]:
            c[key] += interval
        return True

    def validate(self) -> dict | None:
        if self.validation is None:
            return None
        policies = self.learner.validation_policies(list(self.validation.envs))
        row = validate_and_log(self.validation, policies, self.counters, self.history, out_dir=self.out_dir,
                               save_policy=self.save_policy, nested=self.learner.NESTED_EVALUATIONS,
                               logger=self.logger, diagnostics=self.learner.diagnostics())
        self.learner.after_validation(row)
        return row

    def _evaluated_now(self) -> bool:
        evs = self.history["evaluations"]
        return bool(evs) and evs[-1].get("updates") == self.counters["updates"] \
            and evs[-1].get("frames", 0) == self.counters.get("frames", 0)

    def _log_step(self) -> int:
        """The step the logger files a row under: env frames online, updates offline."""
        return self.counters["frames"] if self.unit == "episodes" else self.counters["updates"]

    def _log_train(self) -> None:
        c = self.counters
        if self.unit == "updates":
            interval = getattr(self.cfg, "log_interval", 1) or 1
            if c["updates"] % interval and not self._finished():
                return
        row = {k: _as_float(v) for k, v in self.last.items()}  # the losses' host round-trip, when logged
        if self.unit == "updates":
            self.history["train"].append({"updates": c["updates"], **row})
        step = self._log_step()
        if self.logger is not None:
            for k, v in row.items():
                self.logger.log_scalar(f"train/{k}", v, step=step)
        for op in self.hooks["post_steps_log"]:
            for k, v in (op(self) or {}).items():
                if self.logger is not None:
                    self.logger.log_scalar(k, float(v), step=step)

    def _progress(self) -> dict:
        post = {"ep": self.counters["episodes"]} if self.unit == "episodes" else {}
        rows = self.history["episodes"][-20:]
        for key, short in (("normalised_return", "norm_ret"), ("env_return", "ret")):
            vals = [r[key] for r in rows if key in r]
            if vals:
                post[short] = f"{sum(vals) / len(vals):.2f}"
        evs = self.history["evaluations"]
        if evs:
            post["val"] = f"{evs[-1]['score']:.2f}"
        for key, short in self.postfix_keys:
            if key in self.last:
                post[short] = f"{_as_float(self.last[key]):.3g}"
        return post

    def _open_bar(self) -> None:
        if not getattr(self.cfg, "progress", False):
            return
        from tqdm.auto import tqdm

        if self.unit == "updates":
            self.bar = tqdm(total=self.cfg.updates, initial=self.counters["updates"], unit="update", dynamic_ncols=True)
        else:
            # the most frames the budget can take: the envs step together, so the episodes end at
            # most num_envs at a time, each full one after episode_steps steps, and frames come in
            # whole batches, on which the budget is checked
            env = getattr(self.source, "env", None)
            n_envs = env.batch_size.numel() if env is not None else 1
            batch = max(1, int(getattr(self.source, "frames_per_batch", 1)))
            frames = math.ceil(self.cfg.episodes / n_envs) * n_envs * self.source.episode_steps
            if self.cfg.total_frames is not None:
                frames = min(frames, self.cfg.total_frames)
            total = math.ceil(frames / batch) * batch
            self.bar = tqdm(total=total, initial=self.counters["frames"], unit="frame", dynamic_ncols=True)

    @restores_torch_threads
    def run(self) -> dict:
        """Train until the budget is spent; returns the metrics (also written to ``metrics.json``)."""
        torch.set_num_threads(getattr(self.cfg, "num_threads", torch.get_num_threads()))
        self._t_start = time.perf_counter()
        state = self._restore()
        self._wall_before = float(self.counters["wall_s"])
        self.provenance = self._provenance()
        start_updates, start_frames = self.counters["updates"], self.counters["frames"]
        self.source.start(self, None if state is None else state.get("source"))
        if state is not None:
            set_rng_state(state["rng"])  # last: building the source drew random numbers
        else:
            self.last.update(self.learner.pretrain())  # a resumed run did it already
        self._open_bar()
        try:
            for _ in self.source.iterate(self):
                self.counters["iterations"] += 1
                for op in self.hooks["post_steps"]:
                    op(self)
                if self.last:
                    self._log_train()
                if self._due("next_eval", self.cfg.eval_interval):
                    self.validate()
                if self._due("next_checkpoint", self.cfg.checkpoint_interval):
                    self.checkpoint()
                if self.bar is not None:
                    self.bar.n = self.counters["frames"] if self.unit == "episodes" else self.counters["updates"]
                    self.bar.set_postfix(self._progress(), refresh=False)
                    self.bar.refresh()
                if self._finished():
                    break
            if self.bar is not None:
                self.bar.close()
                self.bar = None
            if self.validation is not None and not self._evaluated_now():
                self.validate()  # the final policy is a candidate too
            self.checkpoint()
        finally:
            if self.bar is not None:
                self.bar.close()
            self.source.close()
        selection = None
        if self.out_dir is not None:
            selection = (self.validation or Validation.none(self.cfg.select)).finish(
                self.counters, self.out_dir, self.save_policy,
                {"budget": self._budget(), "validation_curve": validation_curve(self.history)})
        wall = time.perf_counter() - self._t_start
        n_upd = self.counters["updates"] - start_updates
        metrics = {
            "algo": self.learner.ALGO, **{k: self.counters[k] for k in ("frames", "episodes", "updates", "iterations")},
            "wall_s": wall, "update_s": self.update_time,
            "updates_per_s": n_upd / self.update_time if self.update_time > 0 else None,
            "frames_per_s": (self.counters["frames"] - start_frames) / wall if wall > 0 else None,
            "last": {k: _as_float(v) for k, v in self.last.items()}, "history": self.history,
            "resumed_from": None if self.resume is None else str(self.resume),
            "stopped_by": "patience" if self.stalled() else "budget",
            "budget": self._budget(), "selection": selection,
            **(self.metrics_extra() if self.metrics_extra is not None else {}),
        }
        if self.out_dir is not None:
            atomic_write_text(self.out_dir / "metrics.json", json.dumps(json_safe(metrics), indent=2))
        return metrics
