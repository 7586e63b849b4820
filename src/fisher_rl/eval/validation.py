"""Evaluations during training, on the validation suite, and the choice of the policy a run keeps.

:class:`Validation` runs a training run's policies on its validation envs (one per task, built
from a ``validation`` suite), scores each evaluation by the mean expert-normalised return over its
episodes (the env return where no normaliser exists; averaged over tasks), and keeps the policy
that the run will publish:

* ``select="best"`` (the default): the policy of the best-scoring evaluation, saved as
  ``best_policy.pt`` whenever the score improves;
* ``select="safe"``: the best-scoring evaluation among those with no validation danger time
  (where none had zero, among those with the least), saved as ``safe_policy.pt``;
* ``select="last"``: the policy at the end of training.

Both ``best_policy.pt`` and ``safe_policy.pt`` are kept whatever ``select`` is, so a report can put
the two rules side by side (``safe_policy.pt`` gets its own ``selection`` record at the end).

Every evaluation runs the same episodes: the envs' random streams are set back to where they
were when the run started before each one, so scores differ only because the policy does.

:meth:`Validation.finish` writes the chosen one as ``policy.pt`` with a ``selection`` record (rule,
score, when it was taken, the suite) in its provenance. The running best lives in the loop's
``counters`` (``best_score``, ``best_frames``, ``best_episodes``, ``best_updates``, and the same
with ``safe_`` plus ``safe_danger``), so a resumed run keeps choosing among all its evaluations.
"""

from __future__ import annotations

import math
import shutil
from collections.abc import Callable, Mapping
from pathlib import Path

from ..choices import Selection
from ..utils.io import atomic_path
from ..utils.torch_files import load_state, save_state
from .evaluate import evaluate_policy

__all__ = [
    "SELECTIONS",
    "Validation",
    "BEST_POLICY",
    "SAFE_POLICY",
    "POLICY_FILE",
    "check_select",
    "danger_of",
]

SELECTIONS = Selection.values()
BEST_POLICY = "best_policy.pt"
SAFE_POLICY = "safe_policy.pt"
POLICY_FILE = "policy.pt"
_AT = ("frames", "episodes", "updates")


def danger_of(results: Mapping[str, Mapping]) -> float | None:
    """The mean over tasks of an evaluation's danger time (s), or None when no task records one."""
    vals = [r.get("danger_time") for r in results.values()]
    vals = [float(v) for v in vals if isinstance(v, (int, float)) and not isinstance(v, bool)]
    return sum(vals) / len(vals) if vals else None


def check_select(select: str) -> None:
    if select not in SELECTIONS:
        raise ValueError(f"select must be one of {list(SELECTIONS)}, got {select!r}")


class Validation:
    """The validation evaluations of one training run (see the module docstring).

    ``envs``: ``{task: env}`` built from the validation suite; ``normalisers``: ``{task: fn}``;
    ``suite``: the suite's record (:meth:`~fisher_rl.eval.suites.Suite.record`).
    """

    def __init__(
        self,
        envs: Mapping,
        normalisers: Mapping[str, Callable | None],
        suite: Mapping,
        select: str = "best",
    ):
        check_select(select)
        self.envs, self.normalisers, self.suite, self.select = (
            dict(envs),
            dict(normalisers),
            dict(suite),
            select,
        )
        # every evaluation runs the same episodes: each env's random streams as they are now
        self._streams = {
            t: e.rng_states() for t, e in self.envs.items() if hasattr(e, "rng_states")
        }

    @classmethod
    def of_env(cls, env, normalise: Callable | None = None, select: str = "best") -> Validation:
        """Validation on a plain env (its ``num_envs`` episodes), for callers without a suite."""
        suite = {
            "name": "custom",
            "purpose": "validation",
            "episodes": int(env.num_envs),
            "seed": None,
        }
        return cls({env.scenario.name: env}, {env.scenario.name: normalise}, suite, select)

    @classmethod
    def none(cls, select: str = "best") -> Validation:
        """No validation envs: :meth:`finish` then keeps the last policy."""
        return cls({}, {}, {}, select)

    def adopt_best(self, previous_dir, out_dir) -> None:
        """A run resumed from another directory brings its best and safe policies so far along."""
        for name in (BEST_POLICY, SAFE_POLICY):
            src, dst = Path(previous_dir) / name, Path(out_dir) / name
            if src.is_file() and src.resolve() != dst.resolve() and not dst.exists():
                dst.parent.mkdir(parents=True, exist_ok=True)
                with atomic_path(dst) as tmp:
                    shutil.copyfile(src, tmp)

    @staticmethod
    def init_counters(counters: dict) -> dict:
        for rule in ("best", "safe"):
            counters.setdefault(f"{rule}_score", -math.inf)
            for k in _AT:
                counters.setdefault(f"{rule}_{k}", -1)
        counters.setdefault("safe_danger", math.inf)
        return counters

    def evaluate(self, policies: Mapping) -> dict[str, dict]:
        """``{task: indicators}`` of one deterministic evaluation per task (``policies[task]``)."""
        out = {}
        for task, env in self.envs.items():
            if task in self._streams:
                env.set_rng_states(self._streams[task])
            pol = policies[task]
            if hasattr(pol, "reset"):
                pol.reset()
            out[task] = evaluate_policy(pol, env, self.normalisers.get(task))
            if hasattr(pol, "reset"):
                pol.reset()
        return out

    @staticmethod
    def score(results: Mapping[str, Mapping]) -> float:
        """Mean over tasks of the normalised return (else the env return)."""
        vals = [r.get("normalised_return", r.get("return")) for r in results.values()]
        vals = [float(v) for v in vals if v is not None and math.isfinite(float(v))]
        return sum(vals) / len(vals) if vals else -math.inf

    def consider(
        self,
        results: Mapping[str, Mapping],
        counters: dict,
        out_dir,
        save_policy: Callable[[Path, dict], None],
    ) -> bool:
        """Update the running best with one evaluation; with ``select="best"`` save the policy when
        it improves (``save_policy(path, selection_record)``). Returns whether it improved."""
        self.init_counters(counters)
        s = self.score(results)
        danger = danger_of(results)
        if (
            danger is not None
            and math.isfinite(s)
            and (
                danger < counters["safe_danger"]
                or (danger == counters["safe_danger"] and s > counters["safe_score"])
            )
        ):
            counters["safe_score"], counters["safe_danger"] = s, danger
            for k in _AT:
                counters[f"safe_{k}"] = int(counters.get(k, -1))
            if out_dir is not None:
                save_policy(Path(out_dir) / SAFE_POLICY, self.record(counters, "safe"))
        if not s > counters["best_score"]:
            return False
        counters["best_score"] = s
        for k in _AT:
            counters[f"best_{k}"] = int(counters.get(k, -1))
        if out_dir is not None:
            save_policy(Path(out_dir) / BEST_POLICY, self.record(counters, "best"))
        return True

    def record(self, counters: Mapping, rule: str | None = None) -> dict:
        rule = rule or self.select
        if rule in ("best", "safe"):
            at = {k: int(counters.get(f"{rule}_{k}", -1)) for k in _AT}
            score = counters.get(f"{rule}_score")
        else:
            at, score = {k: int(counters.get(k, -1)) for k in _AT}, None
        rec = {
            "rule": rule,
            "metric": "normalised_return",
            "score": score,
            "at": at,
            "suite": self.suite,
        }
        if rule == "safe":
            rec["danger_time"] = counters.get("safe_danger")
        return rec

    def finish(
        self,
        counters: Mapping,
        out_dir,
        save_policy: Callable[[Path, dict], None],
        final_extra: Mapping | None = None,
    ) -> dict:
        """Write ``policy.pt``: the best policy (if one was saved) or the last; returns its record.

        ``final_extra`` (e.g. the run's final budget and validation curve) replaces those entries
        of the best policy's provenance: the policy is chosen after the whole run, so the whole
        run is what it cost."""
        out_dir = Path(out_dir)

        def chosen(rule: str, name: str) -> dict | None:
            """The record of ``rule``'s policy file with the run's final provenance, or None."""
            path = out_dir / name
            if not path.is_file() or not math.isfinite(counters.get(f"{rule}_score", -math.inf)):
                return None
            rec = self.record(counters, rule)
            state = load_state(path, what="policy file")
            state["extra"] = {**state["extra"], **dict(final_extra or {}), "selection": rec}
            return {"record": rec, "state": state}

        picks = {
            rule: chosen(rule, name)
            for rule, name in (("best", BEST_POLICY), ("safe", SAFE_POLICY))
        }
        if picks["safe"] is not None:
            # the safe rule's file, complete, whichever rule policy.pt follows
            save_state(out_dir / SAFE_POLICY, picks["safe"]["state"])
        pick = picks.get(self.select)
        if pick is not None:
            save_state(out_dir / POLICY_FILE, pick["state"])
            return pick["record"]
        rec = self.record(counters, "last")
        save_policy(out_dir / POLICY_FILE, rec)
        return rec
