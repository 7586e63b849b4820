"""One-line argument checks shared by the environments."""

from __future__ import annotations

__all__ = ["check_int"]


def check_int(name: str, value, minimum: int) -> int:
    """``value`` if it is an integer (not a bool) ``>= minimum``; else a ValueError naming it."""
    if isinstance(value, bool) or not isinstance(value, int) or value < minimum:
        raise ValueError(f"{name} must be an integer >= {minimum}, got {value!r}")
    return value
