"""What a trained policy cost: env frames, expert data, expert labels, updates, wall-clock.

Every training step (a stage run) owns one **part**, keyed by a run id that survives its resumes:

==================  =======================================================================
count               meaning
==================  =======================================================================
``env_frames``      joint env steps this step collected (training and dataset rollouts)
``expert_episodes`` expert demonstration episodes it read
``expert_frames``   expert demonstration transitions it read
``expert_labels``   expert actions queried in states the expert did not reach on its own
                    (DART labels, take-overs, any rollout the expert labels under perturbation)
``dataset_frames``  offline transitions it trained on (stage 2)
``updates``         gradient updates
``wall_s``          wall-clock seconds (summed over resumed segments)
``threads``         torch threads it ran with
==================  =======================================================================

A policy's :class:`Budget` is the union of its own part and the parts of every artefact it was
made from (a dataset carries the parts of the policy that recorded it), so a part reached along
two paths counts once. ``total`` sums the parts (``threads``: the most any part used). A budget
with ``expert_labels > 0`` used online expert queries: the method is not offline.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterable, Mapping
from dataclasses import dataclass, field

__all__ = ["COUNTS", "Budget", "new_part_id", "uses_expert_queries"]

COUNTS = (
    "env_frames",
    "expert_episodes",
    "expert_frames",
    "expert_labels",
    "dataset_frames",
    "updates",
    "wall_s",
    "threads",
)


def new_part_id(step: str) -> str:
    return f"{step}-{uuid.uuid4().hex[:12]}"


@dataclass
class Budget:
    """``parts``: ``{part id: {"step": name, count: value, ...}}``."""

    parts: dict[str, dict] = field(default_factory=dict)

    @classmethod
    def from_record(cls, record: Mapping | None) -> Budget:
        """A budget from its stored form (``{"parts": ..., "total": ...}``); empty for None."""
        if not record:
            return cls()
        parts = record.get("parts")
        if not isinstance(parts, Mapping):
            raise ValueError(f"not a budget record (no 'parts'): {sorted(record)}")
        return cls({str(k): dict(v) for k, v in parts.items()})

    @classmethod
    def merged(cls, records: Iterable[Mapping | None]) -> Budget:
        """The union of several budgets. A part met twice (say, a run's final policy and one of its
        earlier snapshots) counts once, at its latest state (the most updates, frames, seconds)."""
        out = cls()
        for r in records:
            for pid, part in cls.from_record(r).parts.items():
                old = out.parts.get(pid)
                if old is None or _progress(part) >= _progress(old):
                    out.parts[pid] = part
        return out

    def set_part(self, part_id: str, step: str, **counts) -> Budget:
        unknown = sorted(set(counts) - set(COUNTS))
        if unknown:
            raise ValueError(f"unknown budget count(s) {unknown}; expected some of {list(COUNTS)}")
        self.parts[part_id] = {"step": step, **{k: counts.get(k, 0) for k in COUNTS}}
        return self

    @property
    def total(self) -> dict:
        tot: dict = {k: 0 for k in COUNTS}
        for p in self.parts.values():
            for k in COUNTS:
                v = p.get(k, 0) or 0
                tot[k] = max(tot[k], v) if k == "threads" else tot[k] + v
        tot["wall_s"] = round(float(tot["wall_s"]), 1)
        return tot

    def record(self) -> dict:
        """The stored form: the parts and their total."""
        return {"total": self.total, "parts": {k: dict(v) for k, v in sorted(self.parts.items())}}


def _progress(part: Mapping) -> tuple:
    return tuple(float(part.get(k, 0) or 0) for k in ("updates", "env_frames", "wall_s"))


def uses_expert_queries(record: Mapping | None) -> bool:
    """Whether a stored budget queried the expert online (``expert_labels > 0``)."""
    return bool(Budget.from_record(record).total["expert_labels"])
