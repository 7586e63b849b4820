"""Which algorithm wrote a checkpoint, and how to turn it back into an env policy.

Every training stage runs the one :class:`~fisher_rl.train.trainer.Trainer`:
:meth:`Trainer.checkpoint() <fisher_rl.train.trainer.Trainer.checkpoint>` writes ``checkpoint.pt``
with :func:`~fisher_rl.utils.torch_files.save_state`, and
:meth:`Trainer.save_policy() <fisher_rl.train.trainer.Trainer.save_policy>` writes the policy files
(``policy.pt``, ``best_policy.pt``, ``safe_policy.pt``, snapshots) with :func:`save_policy_file`.
The ``extra`` of both holds the trainer's :func:`checkpoint_provenance`: the algorithm's name, its
config, the seed, the scenario, the number of AUVs and the observation size.  ``stage=evaluate``,
``stage=dataset`` and ``resume=true`` read that back through :func:`load_policy` /
:func:`check_provenance`, so a checkpoint from another algorithm, scenario or observation layout
is refused with one line naming the file and the mismatch instead of failing deep inside
``load_state_dict``.

An algorithm module registers itself with :func:`register_policy_loader`::

    @register_policy_loader("madac", "maidac")
    def policy_from_checkpoint(state: dict, env) -> TensorDictModuleBase: ...

``state`` is the dict :func:`read_checkpoint` returns for the file (``state["modules"]``,
``state["extra"]``); the loader returns a policy that reads the env's tensordict and writes
``("agents", "action")`` (deterministic under ``ExplorationType.DETERMINISTIC``).
"""

from __future__ import annotations

import hashlib
import importlib
import json
import pkgutil
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any

from ..plugins import load_plugins
from ..utils.io import json_safe
from ..utils.provenance import code_commit, utc_now
from ..utils.torch_files import load_state, save_state

__all__ = [
    "register_policy_loader",
    "checkpoint_provenance",
    "env_identity",
    "read_checkpoint",
    "check_provenance",
    "load_policy",
    "save_policy_file",
    "load_actor_weights",
    "config_hash",
    "POLICY_LOADERS",
    "POLICY_KIND",
    "import_learners",
]

#: the ``kind`` of a policy-only file (:func:`save_policy_file`)
POLICY_KIND = "fisher_rl.policy"

#: algo name -> loader; filled by the algorithm modules when they are imported.
POLICY_LOADERS: dict[str, Callable[[dict, Any], Any]] = {}


def register_policy_loader(*names: str):
    """Decorator: ``fn(state, env) -> policy`` is how checkpoints of ``names`` are loaded."""

    def deco(fn):
        for name in names:
            POLICY_LOADERS[name] = fn
        return fn

    return deco


#: the provenance fields a training recipe is identified by (:func:`config_hash`)
HASHED_FIELDS = (
    "algo",
    "config",
    "experiment",
    "seed",
    "scenario",
    "n_agents",
    "obs_dim",
    "reward",
    "tasks",
)


def config_hash(extra: Mapping) -> str:
    """12 hex digits identifying the recipe a checkpoint was trained with: the SHA-256 of its
    :data:`HASHED_FIELDS` (machine paths, dates and run ids left out)."""
    blob = json.dumps(
        json_safe({k: extra.get(k) for k in HASHED_FIELDS}), sort_keys=True, default=str
    )
    return hashlib.sha256(blob.encode()).hexdigest()[:12]


def env_identity(env) -> dict:
    """What a checkpoint records of the env it was trained for: its task (a ``TrackingEnv``'s
    scenario name, or the env's ``task_name``), the number of AUVs and the observation size."""
    scenario = getattr(env, "scenario", None)
    name = scenario.name if scenario is not None else env.task_name
    return {"scenario": name, "n_agents": int(env.n_agents), "obs_dim": int(env.obs_dim)}


def checkpoint_provenance(algo: str, config: Mapping | None, env, seed: int, **more) -> dict:
    """The ``extra`` every checkpoint carries (what :func:`check_provenance` compares), with the
    recipe's :func:`config_hash`, the code's git commit and the creation time."""
    extra = {
        "algo": algo,
        "config": dict(config or {}),
        "seed": int(seed),
        **env_identity(env),
        **more,
    }
    extra.update(config_hash=config_hash(extra), git_commit=code_commit(), created_utc=utc_now())
    return extra


def save_policy_file(path, modules: Mapping[str, Any], extra: Mapping) -> Path:
    """A policy-only file: the weights the policy runs (``modules``, e.g. ``{"actor": actor}``) and
    the provenance ``extra``, no optimiser, buffer or RNG state. :func:`load_policy` reads it like
    a checkpoint; this is what a results registry keeps."""
    state = {
        "kind": POLICY_KIND,
        "modules": {k: m.state_dict() for k, m in modules.items()},
        "extra": dict(extra),
        "counters": {},
        "buffer": None,
        "rng": None,
    }
    return save_state(path, state)


def read_checkpoint(path, mmap: bool = False) -> dict:
    """A checkpoint or policy file, read with ``weights_only=True``
    (:func:`~fisher_rl.utils.torch_files.load_state`), with a one-line error for a missing,
    unreadable or unsafe file; ``mmap=True`` maps the tensors instead of reading them."""
    path = Path(path)
    state = load_state(path, what="checkpoint", mmap=mmap)
    if not isinstance(state, dict) or "modules" not in state or "extra" not in state:
        raise ValueError(f"{path}: not a fisher_rl checkpoint (no 'modules'/'extra' entries)")
    return state


def check_provenance(
    path, extra: Mapping, *, algo: str | tuple[str, ...] | None = None, env=None
) -> None:
    """Refuse a checkpoint written by another algorithm, or for another scenario, number of
    AUVs or observation size than ``env``'s."""
    if algo is not None:
        allowed = (algo,) if isinstance(algo, str) else tuple(algo)
        if extra.get("algo") not in allowed:
            raise ValueError(
                f"{path}: checkpoint of algorithm {extra.get('algo')!r}, expected "
                f"{' or '.join(allowed)}"
            )
    if env is not None:
        for key, value in env_identity(env).items():
            if key in extra and extra[key] != value:
                raise ValueError(
                    f"{path}: checkpoint {key} is {extra[key]!r} but the env's is {value!r}"
                )


def load_actor_weights(agent, modules: Mapping) -> None:
    """Load a SAC-style agent's actor from a checkpoint (its whole ``loss``) or a
    policy file (``actor``)."""
    if "actor" in modules:
        agent.actor.load_state_dict(modules["actor"])
    else:
        agent.loss.load_state_dict(modules["loss"])


def import_learners() -> None:
    """Import every learner module of :mod:`fisher_rl.algos` and the plugins, whose imports register
    their policy loaders."""
    for info in pkgutil.iter_modules([str(Path(__file__).parent)]):
        importlib.import_module(f"{__package__}.{info.name}")
    load_plugins()


def load_policy(path, env):
    """The env policy stored in checkpoint ``path``, for ``env`` (checked against it)."""
    state = read_checkpoint(path)
    extra = state["extra"]
    algo = extra.get("algo")
    if algo not in POLICY_LOADERS:
        import_learners()
    if algo not in POLICY_LOADERS:
        raise ValueError(
            f"{path}: checkpoint names no known algorithm (algo={algo!r}; known: "
            f"{sorted(POLICY_LOADERS)})"
        )
    check_provenance(path, extra, env=env)
    return POLICY_LOADERS[algo](state, env)
