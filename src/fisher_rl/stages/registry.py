"""The stage registry: what ``stage=<name>`` runs, and for a learner, the algorithm it trains.

A stage module registers its program with :func:`register_stage`; nothing else lists it. A
learner also names the algorithms whose checkpoints it writes (``algos=``), so
:func:`~fisher_rl.algos.registry.load_policy` knows which module to import to read them back.
Adding an algorithm is then one module (its learner, on the one
:class:`~fisher_rl.train.trainer.Trainer`, and its registered stage function) plus one config
(``conf/stage/<name>.yaml``, the choice that names the settings it reads, and
``conf/<name>/default.yaml``, its settings at the root key ``<name>``; or the schema itself with
``as_config=True``); docs/architecture.md
shows the steps and ``tests/example_learner.py`` is a complete example.

Modules outside the package join through the ``fisher_rl.stages`` entry-point group
(:func:`load_plugins`): ``[project.entry-points."fisher_rl.stages"] my_algo = "my_pkg.my_algo"``.
"""

from __future__ import annotations

from collections.abc import Callable
from importlib.metadata import entry_points

__all__ = ["STAGES", "LEARNERS", "register_stage", "load_plugins", "ENTRY_POINT_GROUP"]

#: stage name -> the function that runs it (``fn(cfg) -> result``)
STAGES: dict[str, Callable] = {}
#: learner stage name -> the algorithms (checkpoint ``algo`` names) it trains
LEARNERS: dict[str, tuple[str, ...]] = {}
ENTRY_POINT_GROUP = "fisher_rl.stages"


def register_stage(name: str, schema: type | None = None, *, algos: tuple[str, ...] = (), as_config: bool = False):
    """Decorator: ``stage=<name>`` runs the decorated ``fn(cfg)``.

    ``schema`` (a dataclass) is stored as ``<name>/schema``, which ``conf/<name>/default.yaml``
    extends, and the stage reads its settings from ``cfg.<name>``; with ``as_config=True`` it is
    also stored as ``<name>/default`` with the choice ``stage/<name>``, so the stage needs no YAML
    file. ``algos`` marks a learner: the checkpoint algorithms it writes, whose
    policy loaders live in (or are imported by) the decorated function's module.
    """
    from ..algos.registry import ALGO_MODULES
    from ..config import register_stage_schema

    def deco(fn: Callable) -> Callable:
        known = STAGES.get(name)
        if known is not None and (known.__module__, known.__qualname__) != (fn.__module__, fn.__qualname__):
            raise ValueError(f"stage {name!r} is registered twice: by {known.__module__} and by {fn.__module__}")
        if schema is not None:
            register_stage_schema(name, schema, as_config=as_config)
        STAGES[name] = fn
        if algos:
            LEARNERS[name] = tuple(algos)
            for algo in algos:
                ALGO_MODULES.setdefault(algo, fn.__module__)
        return fn

    return deco


def load_plugins() -> list[str]:
    """Import every module of the ``fisher_rl.stages`` entry-point group (their
    :func:`register_stage` calls add them); returns their names."""
    loaded = []
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            ep.load()
        except Exception as err:  # a broken plugin must not hide the built-in stages
            raise ImportError(f"entry point {ep.name!r} ({ep.value}) of group {ENTRY_POINT_GROUP!r} "
                              f"failed to import: {err}") from err
        loaded.append(ep.name)
    return loaded
