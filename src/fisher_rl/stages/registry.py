"""The stage registry: what ``stage=<name>`` runs, and for a learner, the algorithm it trains.

A stage module registers its program with :func:`register_stage`; nothing else lists it. A
learner also names the algorithms whose checkpoints it writes (``algos=``).
A learner's stage is registered by :func:`~fisher_rl.stages.training.register_learner`, on the one
training stage; adding an algorithm is then one module (its learner and config, and that call)
plus one config (``conf/stage/<name>.yaml`` and ``conf/<name>/default.yaml``, or the schema itself
with ``as_config=True``); docs/architecture.md shows the steps and ``tests/example_learner.py`` is
a complete example.

Modules outside the package join through the ``fisher_rl.stages`` entry-point group
(:func:`~fisher_rl.plugins.load_plugins`).
"""

from __future__ import annotations

from collections.abc import Callable

from ..config import register_stage_schema
from ..plugins import ENTRY_POINT_GROUP, load_plugins

__all__ = ["STAGES", "LEARNERS", "register_stage", "load_plugins", "ENTRY_POINT_GROUP"]

#: stage name -> the function that runs it (``fn(cfg) -> result``)
STAGES: dict[str, Callable] = {}
#: learner stage name -> the algorithms (checkpoint ``algo`` names) it trains
LEARNERS: dict[str, tuple[str, ...]] = {}


def register_stage(
    name: str, schema: type | None = None, *, algos: tuple[str, ...] = (), as_config: bool = False
):
    """Decorator: ``stage=<name>`` runs the decorated ``fn(cfg)``.

    ``schema`` (a dataclass) is stored as ``<name>/schema``, which ``conf/<name>/default.yaml``
    extends, and the stage reads its settings from ``cfg.<name>``; with ``as_config=True`` it is
    also stored as ``<name>/default`` with the choice ``stage/<name>``, so the stage needs no YAML
    file. ``algos`` marks a learner: the checkpoint algorithms it writes.
    """

    def deco(fn: Callable) -> Callable:
        known = STAGES.get(name)
        if known is not None and (known.__module__, known.__qualname__) != (
            fn.__module__,
            fn.__qualname__,
        ):
            raise ValueError(
                f"stage {name!r} is registered twice: by {known.__module__} and by {fn.__module__}"
            )
        if schema is not None:
            register_stage_schema(name, schema, as_config=as_config)
        STAGES[name] = fn
        if algos:
            LEARNERS[name] = tuple(algos)
        return fn

    return deco
