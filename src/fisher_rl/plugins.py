"""Modules outside the package that add stages and learners: the ``fisher_rl.stages`` entry points.

A plugin's ``pyproject.toml`` names its module,
``[project.entry-points."fisher_rl.stages"] my_algo = "my_pkg.my_algo"``; importing it registers
what it defines (its stage with :func:`~fisher_rl.stages.training.register_learner`, its policy
loader with :func:`~fisher_rl.algos.registry.register_policy_loader`). Both the stage table and
the policy loaders call :func:`load_plugins`, so neither needs the other.
"""

from __future__ import annotations

from importlib.metadata import entry_points

__all__ = ["ENTRY_POINT_GROUP", "load_plugins"]

ENTRY_POINT_GROUP = "fisher_rl.stages"


def load_plugins() -> list[str]:
    """Import every module of the ``fisher_rl.stages`` entry-point group; returns their names."""
    loaded = []
    for ep in entry_points(group=ENTRY_POINT_GROUP):
        try:
            ep.load()
        except Exception as err:  # a broken plugin must not hide the built-in stages
            raise ImportError(
                f"entry point {ep.name!r} ({ep.value}) of group {ENTRY_POINT_GROUP!r} "
                f"failed to import: {err}"
            ) from err
        loaded.append(ep.name)
    return loaded
