"""A learner's thread count is its own: set for its work, given back to its caller after."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import TypeVar

import torch

F = TypeVar("F", bound=Callable)


def restores_torch_threads(fn: F) -> F:
    """Decorator for a function that sets torch's intra-op thread count for its own work (a
    learner's ``num_threads``): the caller's count is back once it returns or raises. Without it
    the last learner's count would stay in force for whatever runs next in the process (a
    pipeline's dataset and evaluation steps, a notebook's next cell, the next test), so a step
    would run at a count that depends on which steps ran before it."""

    @functools.wraps(fn)
    def wrapper(*args, **kwargs):
        before = torch.get_num_threads()
        try:
            return fn(*args, **kwargs)
        finally:
            if torch.get_num_threads() != before:
                torch.set_num_threads(before)

    return wrapper  # type: ignore[return-value]
