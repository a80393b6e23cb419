"""``ObservationLayout``: where the parts of a sequential observation are.

What a network needs to read a sequential observation, as a small value object that
round-trips through JSON: models that read the layout (the attention extractor) store this
instead of a pickled encoder. :class:`~seqmarl.SequentialEncoder` builds it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from seqmarl.sequential.options import ObservationMode


class ObservationLayout:
    """Where the parts of a sequential observation are: what a network needs to read one.

    A small value object (JSON-serializable with :meth:`to_dict`), so that models that read the
    layout (the attention extractor) store it instead of a pickled encoder.

    :param n_agents: number of possible agents.
    :param own_obs_dim: size of the (padded) own observation.
    :param slot_dim: size of an agent's slot (``acted`` flag + action code).
    :param parts: ``{name: (start, stop)}`` of the flat observation, in order.
    :param observation_mode: ``"flat"`` or ``"dict"`` (the observation is a dict of the parts).
    :param image_shape: ``(channels, height, width)`` when the ``"observation"`` part is an image
        (``uint8``, dict mode), else ``None``.
    """

    def __init__(
        self,
        n_agents: int,
        own_obs_dim: int,
        slot_dim: int,
        parts: Mapping[str, Sequence[int]],
        observation_mode: ObservationMode = "flat",
        image_shape: Sequence[int] | None = None,
    ) -> None:
        self.n_agents, self.own_obs_dim, self.slot_dim = int(n_agents), int(own_obs_dim), int(slot_dim)
        self.image_shape: tuple[int, ...] | None = None if image_shape is None else tuple(int(n) for n in image_shape)
        self.parts: dict[str, tuple[int, int]] = {name: (int(a), int(b)) for name, (a, b) in parts.items()}
        self.observation_mode: ObservationMode = observation_mode
        #: ``{name: slice}`` of the flat observation
        self.slices = {name: slice(a, b) for name, (a, b) in self.parts.items()}
        self.obs_dim = max(b for _, b in self.parts.values())

    @property
    def state_dim(self) -> int:
        """Size of the flattened global state (0 without ``include_state``)."""
        start, stop = self.parts.get("state", (0, 0))
        return stop - start

    @property
    def agent_id(self) -> bool:
        """Whether observations hold the acting agent's one-hot id (``agent_id=True``)."""
        return "agent_id" in self.parts

    @property
    def share_actions(self) -> bool:
        """Whether observations hold the previous-action slots."""
        return "slots" in self.parts

    def split(self, observation: Any) -> dict[str, Any]:
        """Named views of observations (numpy arrays or torch tensors; flat or dict mode).

        ``"slots"`` is reshaped to ``(*batch, n_agents, slot_dim)``; column 0 of a slot is the
        ``acted`` flag, the rest the action code.
        """
        if isinstance(observation, Mapping):
            parts = dict(observation)
        else:
            parts = {name: observation[..., sl] for name, sl in self.slices.items()}
        if "slots" in parts:
            slots = parts["slots"]
            parts["slots"] = slots.reshape(*slots.shape[:-1], self.n_agents, self.slot_dim)
        return parts

    def to_dict(self) -> dict[str, Any]:
        return {
            "n_agents": self.n_agents,
            "own_obs_dim": self.own_obs_dim,
            "slot_dim": self.slot_dim,
            "parts": {name: list(bounds) for name, bounds in self.parts.items()},
            "observation_mode": self.observation_mode,
            "image_shape": None if self.image_shape is None else list(self.image_shape),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> ObservationLayout:
        return cls(
            data["n_agents"],
            data["own_obs_dim"],
            data["slot_dim"],
            data["parts"],
            data["observation_mode"],
            data.get("image_shape"),
        )

    def __eq__(self, other: object) -> bool:
        return isinstance(other, ObservationLayout) and self.to_dict() == other.to_dict()

    def __hash__(self) -> int:
        return hash(repr(self.to_dict()))

    def __repr__(self) -> str:
        return f"ObservationLayout({self.to_dict()})"
