"""One training loop for every learner: data source in, gradient updates, validation, checkpoints.

A learner (:class:`~fisher_rl.algos.learner.Learner`: MADAC, MAIDAC, MASAC, GAIL + PPO, BC, CQL,
MAIGDT, the point-reaching SAC) supplies its networks, losses and optimisers and one
``update(batch) -> losses``. A data source (:mod:`fisher_rl.train.sources`) supplies the batches:
a collector and replay buffer (off-policy), a collector alone (on-policy) or a dataset sampler
(offline). The run's settings are one :class:`~fisher_rl.train.config.ExperimentConfig`. The
:class:`Trainer` owns everything else:

* the loop and its budget (episodes or frames online, updates offline);
* validation evaluations every ``eval_interval`` (episodes online, updates offline) and at the
  end, and the best/last choice of ``policy.pt`` (:class:`~fisher_rl.eval.validation.Validation`);
* checkpoints with exact resume: networks, optimisers, the replay buffer, the counters, the
  history, every random stream and the source's state (the envs' episodes in flight included),
  so that a run killed and resumed ends bit-identical to one that was not;
* the NaN guard (a non-finite loss stops the run before any optimiser steps on it; the last
  checkpoint is kept);
* logging through a TorchRL logger (CSV or TensorBoard; a resumed run's log cut back to its
  checkpoint, so no step is logged twice), the progress bar and ``metrics.json``;
* the budget: env frames, expert data and labels, updates, wall-clock, threads
  (:mod:`fisher_rl.budget`).

Hook points, after TorchRL's ``Trainer``: ``post_optim(trainer)`` after every gradient update,
``post_steps(trainer)`` after every iteration, ``post_steps_log(trainer) -> {name: value}`` logged
after every iteration.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable, Mapping
from dataclasses import asdict, is_dataclass
from pathlib import Path
from typing import Any

import torch

from ..algos.registry import (
    check_provenance,
    checkpoint_provenance,
    read_checkpoint,
    save_policy_file,
)
from ..budget import Budget, new_part_id
from ..eval.validation import Validation
from ..utils.io import atomic_write_text, json_safe
from ..utils.rng import rng_state, set_rng_state
from ..utils.threads import restores_torch_threads
from ..utils.torch_files import save_state
from .config import ExperimentConfig
from .loggers import rewind_logger
from .replay import buffer_state, load_buffer_state

__all__ = [
    "Trainer",
    "HOOKS",
    "validation_curve",
    "evaluations_since_best",
    "CHECKPOINT",
    "DIAGNOSTIC_PREFIXES",
]

HOOKS = ("post_optim", "post_steps", "post_steps_log")
#: the learner diagnostics (``Learner.diagnostics``) a validation curve keeps beside the scores
DIAGNOSTIC_PREFIXES = ("disc_",)
CHECKPOINT = "checkpoint.pt"


def validation_curve(history: dict) -> list[dict]:
    """The validation evaluations of a run, reduced to what a registry keeps: when, the score, the
    danger time and the learner's diagnostics (``disc_*``). A row with each task's indicators under
    its name (CQL, MAIGDT) gives the mean over its tasks of ``normalised_return``, ``return`` and
    ``danger_time``."""
    keep = (
        "frames",
        "episodes",
        "updates",
        "normalised_return",
        "return",
        "danger_time",
        "score",
        "best",
    )
    out = []
    for r in history.get("evaluations") or []:
        row = {k: r[k] for k in keep if k in r}
        row.update({k: v for k, v in r.items() if k.startswith(DIAGNOSTIC_PREFIXES)})
        tasks = [v for v in r.values() if isinstance(v, dict)]
        for k in ("normalised_return", "return", "danger_time"):
            vals = [
                float(t[k])
                for t in tasks
                if isinstance(t.get(k), (int, float)) and not isinstance(t[k], bool)
            ]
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
        learner: the algorithm (:class:`~fisher_rl.algos.learner.Learner`); its ``cfg`` (the
            algorithm's config) is recorded in the checkpoints beside the experiment's.
        source: its data source (:func:`~fisher_rl.train.sources.make_source`).
        experiment: the run's :class:`~fisher_rl.train.config.ExperimentConfig` (budget, validation,
            selection, patience, checkpoints, logging, threads).
        env: the env whose scenario, N and observation size the checkpoints record (and check).
        validation: the validation envs (None: no evaluations; the last policy is kept).
        out_dir: where ``checkpoint.pt``, ``best_policy.pt``, ``safe_policy.pt``, ``policy.pt`` and
            ``metrics.json`` go.
        seed: the run's seed (recorded; the caller seeds torch before building the learner).
        logger: a TorchRL logger or None.
        resume: a checkpoint to continue from.
        extra: more provenance (e.g. the reward setting, the datasets).
        budget_counts: what the run read besides its own frames (expert episodes and frames,
            offline frames).
        upstream_budgets: the budgets of the artefacts it was made from.
        snapshot_every_checkpoint: also write ``snapshots/<unit><k>.pt`` (policy only) at each
            checkpoint.
        postfix_keys: ``(loss name, short name)`` pairs the progress bar shows.
        metrics_extra: more entries of ``metrics.json``, computed at the end.
    """

    def __init__(
        self,
        learner,
        source,
        experiment: ExperimentConfig,
        env,
        *,
        validation: Validation | None = None,
        out_dir=None,
        seed: int = 0,
        logger=None,
        resume=None,
        extra: Mapping | None = None,
        budget_counts: Mapping | None = None,
        upstream_budgets=(),
        snapshot_every_checkpoint: bool = False,
        postfix_keys=(),
        metrics_extra: Callable[[], dict] | None = None,
    ):
        self.learner, self.source, self.experiment, self.env = learner, source, experiment, env
        self.validation, self.logger, self.seed = validation, logger, int(seed)
        self.out_dir = Path(out_dir) if out_dir is not None else None
        self.resume = None if resume is None else Path(resume)
        self.budget_counts, self.upstream = dict(budget_counts or {}), list(upstream_budgets)
        self.snapshots, self.postfix_keys, self.metrics_extra = (
            snapshot_every_checkpoint,
            postfix_keys,
            metrics_extra,
        )
        self.unit = source.unit  # "episodes" (online) or "updates" (offline)
        self.counters: dict[str, Any] = {
            "frames": 0,
            "episodes": 0,
            "updates": 0,
            "iterations": 0,
            "wall_s": 0.0,
            "next_eval": experiment.eval_interval,
            "next_checkpoint": experiment.checkpoint_interval,
        }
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

    # ------------------------------------------------------------------ one iteration
    def optim_step(self, batch) -> dict:
        """One ``learner.update`` (timed, counted, NaN-guarded), then the ``post_optim`` hooks."""
        t0 = time.perf_counter()
        out = self.learner.update(batch)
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

    def step(self, it) -> None:
        """One :class:`~fisher_rl.train.sources.Iteration` of the source: its frames counted, its
        updates run, its finished episodes recorded."""
        self.counters["frames"] += it.frames
        for batch in it.batches:
            self.optim_step(batch)
        self.record_episodes(it.episodes())

    # ------------------------------------------------------------------ state
    def _budget(self) -> dict:
        self.counters["wall_s"] = self._wall_before + time.perf_counter() - self._t_start
        b = Budget.merged(self.upstream)
        b.set_part(
            self.part_id,
            self.learner.ALGO,
            env_frames=int(self.counters["frames"]),
            updates=int(self.counters["updates"]),
            wall_s=round(self.counters["wall_s"], 1),
            threads=torch.get_num_threads(),
            **{**self.budget_counts, **self.learner.budget_counts()},
        )
        return b.record()

    def _provenance(self) -> dict:
        cfg = self.learner.cfg
        algo = asdict(cfg) if is_dataclass(cfg) else dict(cfg)
        prov = checkpoint_provenance(
            self.learner.ALGO,
            algo,
            self.env,
            self.seed,
            experiment=asdict(self.experiment),
            **self.learner.provenance(),
            **self.extra,
            part_id=self.part_id,
        )
        if self.scenario_free:  # a multi-task policy: loadable in each task's scenario
            prov.pop("scenario")
        return prov

    def save_policy(self, path, selection: Mapping | None = None, **more) -> None:
        save_policy_file(
            path,
            self.learner.policy_modules(),
            {
                **self.provenance,
                "selection": selection,
                "budget": self._budget(),
                "validation_curve": validation_curve(self.history),
                **more,
            },
        )

    def checkpoint(self) -> None:
        if self.out_dir is None:
            return
        buffer = getattr(self.source, "buffer", None)
        state = {
            "modules": self.learner.state_dict(),
            "buffer": None if buffer is None else buffer_state(buffer),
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
        self.learner.check_resume(self.resume, saved)
        if "source" not in state:
            raise ValueError(
                f"{self.resume}: a checkpoint of the training loops before the one trainer (no "
                "source state: it cannot resume exactly); train again from scratch"
            )
        try:
            self.learner.load_state_dict(state["modules"])
        except ValueError as err:
            raise ValueError(f"{self.resume}: {err}") from None
        buffer = getattr(self.source, "buffer", None)
        if buffer is not None and state.get("buffer") is not None:
            load_buffer_state(buffer, state["buffer"])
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
        """Early stopping: ``patience`` validations in a row without a gain of more than
        ``min_delta``. Read from the history, so a resumed run stops where the
        uninterrupted one would."""
        ex = self.experiment
        if self.counters[self.unit] < ex.patience_after:
            # the early, flat part of a curve is not a plateau (Keras' start_from_epoch)
            return False
        if self.unit == "episodes" and self.counters["frames"] < ex.patience_after_frames:
            return False
        return (
            ex.patience > 0
            and self.validation is not None
            and evaluations_since_best(self.history, float(ex.min_delta)) >= ex.patience
        )

    def _finished(self) -> bool:
        c, ex = self.counters, self.experiment
        if self.stalled():
            return True
        if self.unit == "updates":
            return c["updates"] >= ex.updates
        cap = ex.total_frames if ex.total_frames is not None else math.inf
        return c["episodes"] >= ex.episodes or c["frames"] >= cap

    def _due(self, key: str, interval: int) -> bool:
        c = self.counters
        if not interval or c[self.unit] < c[key]:
            return False
        while c[key] <= c[self.unit]:
            c[key] += interval
        return True

    def validate(self) -> dict | None:
        """One validation evaluation of the learner's policies: the running best (and safe) policy
        updated, the row (counters, ``score``, ``best``, the indicators, flat for one task and
        under each task's name otherwise, and the learner's diagnostics) appended to the history
        and logged (``eval/...``)."""
        if self.validation is None:
            return None
        v, c = self.validation, self.counters
        results = v.evaluate(self.learner.validation_policies(list(v.envs)))
        improved = v.consider(results, c, self.out_dir, self.save_policy)
        nested = self.learner.NESTED_EVALUATIONS or len(results) != 1
        row: dict = {k: c[k] for k in ("frames", "episodes", "updates")}
        row.update(results if nested else next(iter(results.values())))
        row["score"] = v.score(results)
        row["best"] = bool(improved)
        row.update(self.learner.diagnostics())
        self.history["evaluations"].append(row)
        if self.logger is not None:
            flat = {
                k: val
                for k, val in row.items()
                if isinstance(val, (int, float)) and not isinstance(val, bool)
            }
            if nested:
                flat.update(
                    {f"{task}/{k}": val for task, ev in results.items() for k, val in ev.items()}
                )
            step = c.get("frames") or c.get("updates", 0)
            for k, val in flat.items():
                self.logger.log_scalar(f"eval/{k}", float(val), step=step)
        self.learner.after_validation(row)
        return row

    def _evaluated_now(self) -> bool:
        evs = self.history["evaluations"]
        return (
            bool(evs)
            and evs[-1].get("updates") == self.counters["updates"]
            and evs[-1].get("frames", 0) == self.counters.get("frames", 0)
        )

    def _log_step(self) -> int:
        """The step the logger files a row under: env frames online, updates offline."""
        return self.counters["frames"] if self.unit == "episodes" else self.counters["updates"]

    def _log_train(self) -> None:
        c = self.counters
        if self.unit == "updates":
            interval = self.experiment.log_interval or 1
            if c["updates"] % interval and not self._finished():
                return
        # the losses' host round-trip, when logged
        row = {k: _as_float(v) for k, v in self.last.items()}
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
        if not self.experiment.progress:
            return
        from tqdm.auto import tqdm

        ex = self.experiment
        if self.unit == "updates":
            self.bar = tqdm(
                total=ex.updates,
                initial=self.counters["updates"],
                unit="update",
                dynamic_ncols=True,
            )
        else:
            # the most frames the budget can take: the envs step together, so the episodes end at
            # most num_envs at a time, each full one after episode_steps steps, and frames come in
            # whole batches, on which the budget is checked
            env = getattr(self.source, "env", None)
            n_envs = env.batch_size.numel() if env is not None else 1
            batch = max(1, int(getattr(self.source, "frames_per_batch", 1)))
            frames = math.ceil(ex.episodes / n_envs) * n_envs * self.source.episode_steps
            if ex.total_frames is not None:
                frames = min(frames, ex.total_frames)
            total = math.ceil(frames / batch) * batch
            self.bar = tqdm(
                total=total, initial=self.counters["frames"], unit="frame", dynamic_ncols=True
            )

    @restores_torch_threads
    def run(self) -> dict:
        """Train until the budget is spent; returns the metrics (also
        written to ``metrics.json``)."""
        ex = self.experiment
        torch.set_num_threads(ex.num_threads)
        self._t_start = time.perf_counter()
        state = self._restore()
        self._wall_before = float(self.counters["wall_s"])
        self.provenance = self._provenance()
        start_updates, start_frames = self.counters["updates"], self.counters["frames"]
        self.source.start(self.counters["frames"], None if state is None else state.get("source"))
        if state is not None:
            set_rng_state(state["rng"])  # last: building the source drew random numbers
        else:  # a resumed run did it already (its history holds the result)
            pre = {k: _as_float(v) for k, v in self.learner.pretrain().items()}
            if pre:
                self.history["pretrain"] = pre
                for k, v in pre.items():
                    if self.logger is not None:
                        self.logger.log_scalar(f"train/{k}", v, step=0)
        self._open_bar()
        try:
            for it in self.source.iterate():
                self.step(it)
                self.counters["iterations"] += 1
                for op in self.hooks["post_steps"]:
                    op(self)
                if self.last:
                    self._log_train()
                if self._due("next_eval", ex.eval_interval):
                    self.validate()
                if self._due("next_checkpoint", ex.checkpoint_interval):
                    self.checkpoint()
                if self.bar is not None:
                    self.bar.n = (
                        self.counters["frames"]
                        if self.unit == "episodes"
                        else self.counters["updates"]
                    )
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
            selection = (self.validation or Validation.none(ex.select)).finish(
                self.counters,
                self.out_dir,
                self.save_policy,
                {"budget": self._budget(), "validation_curve": validation_curve(self.history)},
            )
        wall = time.perf_counter() - self._t_start
        n_upd = self.counters["updates"] - start_updates
        metrics = {
            "algo": self.learner.ALGO,
            **{k: self.counters[k] for k in ("frames", "episodes", "updates", "iterations")},
            "wall_s": wall,
            "update_s": self.update_time,
            "updates_per_s": n_upd / self.update_time if self.update_time > 0 else None,
            # samples an update reads (replay rows, dataset rows or
            # sequences) per second of updating
            "samples_per_s": n_upd * ex.batch_size / self.update_time
            if self.update_time > 0
            else None,
            "frames_per_s": (self.counters["frames"] - start_frames) / wall if wall > 0 else None,
            "last": {k: _as_float(v) for k, v in self.last.items()},
            "history": self.history,
            "resumed_from": None if self.resume is None else str(self.resume),
            "stopped_by": "patience" if self.stalled() else "budget",
            "budget": self._budget(),
            "selection": selection,
            "final": self.history["evaluations"][-1] if self.history["evaluations"] else {},
            **(self.metrics_extra() if self.metrics_extra is not None else {}),
        }
        if self.out_dir is not None:
            atomic_write_text(
                self.out_dir / "metrics.json", json.dumps(json_safe(metrics), indent=2)
            )
        return metrics
