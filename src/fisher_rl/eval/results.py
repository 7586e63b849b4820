"""The committed results registry: one small JSON per (experiment, method, training seed, suite).

Layout, under ``results/<experiment>/``::

    <run>/policy.pt                 the policy-only file the entries were measured on (no
                                    optimiser, buffer or RNG state; absent for the experts and the
                                    pursuit policy)
    <run>/evaluation_<suite>.json   what ``stage=evaluate`` measured on that suite

``<run>`` is ``<method>_seed<k>`` (``experts``, ``pursuit`` for the references). An entry has the
shape of a run directory's ``evaluation.json`` (``rows``: one per episode with the indicator
columns; ``summary``), plus ``suite``, ``budget``, ``config_hash``, ``train_commit``,
``git_commit`` (of the evaluating code), ``trained_utc``, ``evaluated_utc``, ``policy_sha256``,
the first episode's trajectory (every :data:`TRAJECTORY_STRIDE`-th step) and the run's
validation curve, so ``stage=report`` rebuilds tables and figures from the registry alone.

An entry names no machine's folders: its ``policy`` and ``checkpoint`` (the file the run wrote,
wherever it was trained) become ``<run>/policy.pt``, the copy it measured, relative to the
registry (:func:`portable_entry`; :func:`make_portable` rewrites the entries of an existing
registry, ``experiments/portable_registry.py`` from the command line).

:func:`check_entry` refuses an entry whose policy file beside it is not the one it measured (its
SHA-256, config hash or training commit differ).
"""

from __future__ import annotations

import hashlib
import json
import shutil
from pathlib import Path

from ..utils.io import atomic_path, atomic_write_text
from ..utils.torch_files import load_state

__all__ = [
    "ENTRY_PREFIX",
    "TRAJECTORY_STRIDE",
    "MAX_REGISTRY_BYTES",
    "MAX_FILE_BYTES",
    "entry_name",
    "run_name",
    "file_sha256",
    "publish",
    "portable_entry",
    "make_portable",
    "check_entry",
    "registry_size",
]

ENTRY_PREFIX = "evaluation"
TRAJECTORY_STRIDE = 5
#: a registry (all of ``results/``) and any one file in it stay below these
MAX_REGISTRY_BYTES = 80 * 1024 * 1024
MAX_FILE_BYTES = 5 * 1024 * 1024


def entry_name(suite: str) -> str:
    return f"{ENTRY_PREFIX}_{suite}.json"


def run_name(method: str, seed) -> str:
    return method if seed is None else f"{method}_seed{seed}"


def file_sha256(path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def publish(
    registry,
    report: dict,
    policy_path: Path | None,
    *,
    run: str | None = None,
    replace_policy: bool = False,
) -> Path:
    """Write ``report`` (an evaluation) as ``<registry>/<run>/evaluation_<suite>.json``, with the
    evaluated policy file copied beside it as ``policy.pt``; returns the entry's path.

    A ``policy.pt`` already there that is another file is kept and refused, unless
    ``replace_policy`` (its run was made again): then the run's other entries, measured on the
    old policy, are removed with it. An entry that holds the same measurement already (the
    experts evaluated again by another seed's pipeline) is left as it is."""
    registry = Path(registry)
    run = run or run_name(report["method"], report.get("seed") if policy_path is not None else None)
    d = registry / run
    d.mkdir(parents=True, exist_ok=True)
    if policy_path is not None:
        dst = d / "policy.pt"
        sha = report["policy_sha256"]
        if (
            dst.exists()
            and dst.resolve() != Path(policy_path).resolve()
            and file_sha256(dst) != sha
        ):
            if not replace_policy:
                raise FileExistsError(
                    f"{dst} holds another policy (sha256 {file_sha256(dst)[:12]}, this one "
                    f"{sha[:12]}); pass evaluate.replace_policy=true if its run was made again"
                )
            for old in d.glob(f"{ENTRY_PREFIX}_*.json"):
                old.unlink()
        if not dst.exists() or file_sha256(dst) != sha:
            with atomic_path(dst) as tmp:
                shutil.copyfile(policy_path, tmp)
        if dst.stat().st_size > MAX_FILE_BYTES:
            raise ValueError(
                f"{dst}: {dst.stat().st_size / 1e6:.1f} MB, over the registry's "
                f"{MAX_FILE_BYTES / 1e6:.0f} MB per file (policy files hold the "
                "policy's weights only)"
            )
    entry = d / entry_name(report["suite"]["name"])
    if entry.is_file() and _same_measurement(json.loads(entry.read_text()), report):
        return entry  # measured again with the same result: the entry keeps its first timestamps
    report = portable_entry(report, run, has_policy=policy_path is not None)
    atomic_write_text(
        entry, json.dumps({**report, "experiment": registry.name, "run": run}, indent=1)
    )
    return entry


#: the registry's name of the policy file an entry measured, relative to the registry
def _policy_in_registry(run: str) -> str:
    return f"{run}/policy.pt"


def portable_entry(entry: dict, run: str, *, has_policy: bool) -> dict:
    """``entry`` with its ``policy`` and ``checkpoint`` as the registry names them: the run's
    ``policy.pt`` beside the entry, relative to the registry (``<run>/policy.pt``), when it
    measured a policy file; references (``experts``, ``pursuit``) keep their names."""
    if not has_policy:
        return entry
    out = dict(entry)
    out["policy"] = _policy_in_registry(run)
    if entry.get("checkpoint") is not None:
        out["checkpoint"] = _policy_in_registry(run)
    return out


def make_portable(registry) -> list[Path]:
    """Rewrite the entries of ``registry`` (``<registry>/<run>/evaluation_*.json``) whose
    ``policy`` or ``checkpoint`` name a path outside it; returns the files rewritten (atomically,
    in the registry's own layout, every other field and its order kept)."""
    changed = []
    for path in sorted(Path(registry).glob(f"*/{ENTRY_PREFIX}_*.json")):
        entry = json.loads(path.read_text())
        run = entry.get("run") or path.parent.name
        new = portable_entry(entry, run, has_policy=(path.parent / "policy.pt").is_file())
        if new != entry:
            atomic_write_text(path, json.dumps(new, indent=1))
            changed.append(path)
    return changed


#: what makes two entries the same measurement (timestamps and the evaluating commit aside)
MEASUREMENT_KEYS = (
    "suite",
    "rows",
    "policy_sha256",
    "config_hash",
    "train_commit",
    "budget",
    "selection",
)


def _same_measurement(old: dict, new: dict) -> bool:
    return all(
        json.dumps(old.get(k), sort_keys=True) == json.dumps(new.get(k), sort_keys=True)
        for k in MEASUREMENT_KEYS
    )


def check_entry(entry_path, entry: dict) -> None:
    """Refuse an entry whose ``policy.pt`` beside it is not the file it measured."""
    policy = Path(entry_path).parent / "policy.pt"
    if not policy.is_file() or entry.get("policy_sha256") is None:
        return
    sha = file_sha256(policy)
    if sha != entry["policy_sha256"]:
        raise ValueError(
            f"{entry_path}: measured a policy with sha256 {entry['policy_sha256'][:12]}, but "
            f"{policy} is {sha[:12]}: re-evaluate it (stage=evaluate evaluate.policy={policy})"
        )
    prov = load_state(policy, what="policy file", mmap=True)["extra"]
    for key, pkey in (("config_hash", "config_hash"), ("train_commit", "git_commit")):
        if entry.get(key) != prov.get(pkey):
            raise ValueError(
                f"{entry_path}: {key} is {entry.get(key)!r} but its policy file {policy} records "
                f"{prov.get(pkey)!r}"
            )


def registry_size(root) -> tuple[int, list[tuple[Path, int]]]:
    """Total bytes under ``root`` and the files over :data:`MAX_FILE_BYTES`."""
    total, big = 0, []
    for f in Path(root).rglob("*"):
        if f.is_file():
            n = f.stat().st_size
            total += n
            if n > MAX_FILE_BYTES:
                big.append((f, n))
    return total, big
