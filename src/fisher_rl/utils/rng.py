"""Every random stream a run draws from, saved and restored together (what exact resume needs)."""

from __future__ import annotations

import random
from collections.abc import Mapping

import numpy as np
import torch

__all__ = ["rng_state", "set_rng_state"]


def rng_state(env=None) -> dict:
    """The global torch / numpy / random states, plus ``env``'s own streams when given."""
    state = {
        "torch": torch.get_rng_state(),
        "numpy": np.random.get_state(),
        "python": random.getstate(),
    }
    if env is not None and hasattr(env, "rng_states"):
        state.update(env.rng_states())
    elif env is not None and getattr(env, "rng", None) is not None:
        state["env"] = env.rng.get_state()
    return state


def set_rng_state(state: Mapping, env=None) -> None:
    """Restore what :func:`rng_state` saved."""
    torch.set_rng_state(state["torch"])
    np.random.set_state(state["numpy"])
    random.setstate(state["python"])
    if env is not None and hasattr(env, "set_rng_states"):
        env.set_rng_states(state)
    elif env is not None and "env" in state:
        env.rng.set_state(state["env"])
