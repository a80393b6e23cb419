"""Checking a matrix game's arguments (payoffs, probabilities, indices, discounts), with errors that say the fix."""

from __future__ import annotations

import numbers
from typing import Any

import numpy as np
import numpy.typing as npt

FloatArray = npt.NDArray[np.float64]


def as_payoffs(payoffs: npt.ArrayLike) -> FloatArray:
    # A list/tuple holding numpy arrays means "one tensor per task". Anything else is a single
    # tensor: a nested list like [[1, 0], [0, 1]] could also read as two 1-player games, but the
    # one 2-player game is what people mean when they type it.
    if isinstance(payoffs, list | tuple) and not payoffs:
        raise ValueError("payoffs is empty; pass one payoff tensor, or a list of one tensor per task.")
    multi = isinstance(payoffs, list | tuple) and any(isinstance(p, np.ndarray) for p in payoffs)
    tensors: list[Any] = list(payoffs) if isinstance(payoffs, list | tuple) and multi else [payoffs]
    arrays = []
    for m, tensor in enumerate(tensors):
        what = f"payoffs[{m}]" if multi else "payoffs"
        try:
            array = np.asarray(tensor, dtype=np.float64)
        except (TypeError, ValueError) as exc:
            raise TypeError(
                f"{what} is not a rectangular numeric array ({exc}); pass numbers with one axis per agent."
            ) from exc
        if array.ndim < 1:
            raise ValueError(f"{what} is a scalar; a payoff tensor needs one axis per agent (at least one).")
        if 0 in array.shape:
            raise ValueError(f"{what} has shape {array.shape}; every agent needs at least one action.")
        if not np.all(np.isfinite(array)):
            bad = tuple(int(i) for i in np.argwhere(~np.isfinite(array))[0])
            raise ValueError(f"{what} has a non-finite entry at joint action {bad}; use finite numbers.")
        arrays.append(array)
    shapes = {array.shape for array in arrays}
    if len(shapes) > 1:
        raise ValueError(f"All tasks need payoff tensors of one shape, got shapes {sorted(shapes)}.")
    return np.stack(arrays)


def as_distribution(values: npt.ArrayLike, shape: tuple[int, ...], what: str, atol: float) -> FloatArray:
    """Check that ``values`` are probabilities of ``shape`` summing to 1 over the last axis."""
    try:
        array = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise TypeError(f"{what} must be a numeric array of shape {shape} ({exc}).") from exc
    if array.shape != shape:
        raise ValueError(f"{what} must have shape {shape}, got {array.shape}.")
    if not np.all(np.isfinite(array)) or np.any(array < 0):
        raise ValueError(f"{what} must contain finite, non-negative probabilities.")
    sums = array.sum(axis=-1)
    if not np.allclose(sums, 1.0, rtol=0.0, atol=atol):
        raise ValueError(f"{what} must sum to 1 over its last axis (sums: {np.round(sums, 6)}); normalise it.")
    # Renormalise away the rounding the tolerance allowed, so sampling and values are exact.
    return array / sums[..., None]


def as_index(value: object, upper: int, what: str) -> int:
    """Check that ``value`` is an integer in ``[0, upper)``; accept numpy ints and size-1 arrays."""
    raw = value
    if isinstance(raw, np.ndarray) and raw.size == 1:
        raw = raw.reshape(()).item()
    if isinstance(raw, bool | np.bool_) or not isinstance(raw, numbers.Integral):
        raise TypeError(f"{what} must be an integer in [0, {upper}), got {value!r} ({type(value).__name__}).")
    index = int(raw)
    if not 0 <= index < upper:
        raise ValueError(f"{what} is {index}, out of range; use an integer in [0, {upper}).")
    return index


def as_gamma(gamma: float) -> float:
    # Checked before any policy is queried, so a bad gamma fails fast and cheaply.
    if isinstance(gamma, bool) or not isinstance(gamma, numbers.Real) or not 0.0 <= gamma <= 1.0:
        raise ValueError(f"gamma must be a number in [0, 1], got {gamma!r}.")
    return float(gamma)
