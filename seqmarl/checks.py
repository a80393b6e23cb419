"""Argument checks of the public constructors and factories: the value and the fix in the message."""

from __future__ import annotations

import numbers
from typing import Any


def count(name: str, value: Any, minimum: int = 1) -> int:
    """``value`` as an ``int`` of at least ``minimum``; refuse strings, floats, bools and smaller values.

    :raises TypeError: for a value that is not an integer (``"2"``, ``1.5``, ``True``).
    :raises ValueError: for an integer below ``minimum``.
    """
    if isinstance(value, bool) or not isinstance(value, numbers.Integral):
        raise TypeError(
            f"{name} must be an integer, got {value!r} ({type(value).__name__}): pass e.g. {name}={minimum}."
        )
    if value < minimum:
        raise ValueError(f"{name} must be at least {minimum}, got {value}.")
    return int(value)


def seed(name: str, value: Any) -> int | None:
    """A seed: ``None`` or a non-negative integer.

    :raises TypeError: for anything else (``"0"``, ``1.5``).
    """
    if value is None:
        return None
    return count(name, value, minimum=0)
