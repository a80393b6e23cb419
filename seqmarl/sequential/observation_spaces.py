"""What the encoder needs to know about the agents' observation spaces.

Which spaces have a fixed-size flat encoding, which are images (kept as images in dict mode),
which follow PettingZoo's action-mask convention, and their flat bounds.
"""

from __future__ import annotations

import numpy as np
from gymnasium import spaces

#: Observation spaces with a fixed-size flat encoding (also inside Dict/Tuple).
FLATTENABLE_OBSERVATIONS = (spaces.Box, spaces.Discrete, spaces.MultiDiscrete, spaces.MultiBinary)


#: own observations larger than this (numbers) are large enough to deserve dict mode
LARGE_OBSERVATION = 10_000


def is_image(space: spaces.Space) -> bool:
    """An image, as SB3 sees one: a 3-D ``uint8`` Box (channels first or last)."""
    return isinstance(space, spaces.Box) and len(space.shape) == 3 and space.dtype == np.uint8


def is_masked_observation_space(space: spaces.Space) -> bool:
    """PettingZoo's convention for action masks: ``Dict(observation=..., action_mask=...)``."""
    return isinstance(space, spaces.Dict) and set(space.spaces) == {"observation", "action_mask"}


def check_flattenable(space: spaces.Space, what: str) -> None:
    if isinstance(space, (spaces.Dict, spaces.Tuple)):
        for sub in space.spaces.values() if isinstance(space, spaces.Dict) else space.spaces:
            check_flattenable(sub, what)
    elif not isinstance(space, FLATTENABLE_OBSERVATIONS):
        raise TypeError(
            f"{what} is a {type(space).__name__} space, which has no fixed-size encoding. "
            "Wrap the PettingZoo env so that it returns Box, Discrete, MultiDiscrete, MultiBinary "
            "(or Dict/Tuple of those) observations, e.g. pad variable-size observations."
        )


def flat_bounds(space: spaces.Space) -> tuple[np.ndarray, np.ndarray]:
    flat = spaces.flatten_space(space)
    assert isinstance(flat, spaces.Box)
    return flat.low.astype(np.float64).ravel(), flat.high.astype(np.float64).ravel()
