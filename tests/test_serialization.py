"""Import paths and space descriptions: what a saved policy stores instead of pickled objects."""

import json

import numpy as np
import pytest
from gymnasium import spaces

from seqmarl.sequential.serialization import import_object, import_path, space_from_dict, space_to_dict
from tests.helpers import reverse_order

SPACES = [
    spaces.Box(-1.0, 1.0, (3,), np.float32),
    spaces.Box(np.array([-np.inf, 0.0]), np.array([np.inf, 5.0]), dtype=np.float64),
    spaces.Box(0, 255, (2, 4, 3), np.uint8),
    spaces.Discrete(5, start=2),
    spaces.MultiDiscrete([2, 3], start=[1, 0]),
    spaces.MultiBinary(4),
    spaces.Dict({"observation": spaces.Box(0, 1, (2,)), "action_mask": spaces.MultiBinary(3)}),
    spaces.Tuple([spaces.Discrete(2), spaces.Box(-2, 2, (1,), np.float32)]),
]


@pytest.mark.parametrize("space", SPACES, ids=lambda s: type(s).__name__)
def test_spaces_round_trip_through_json(space):
    restored = space_from_dict(json.loads(json.dumps(space_to_dict(space))))
    assert restored == space
    assert restored.dtype == space.dtype


def test_unknown_spaces_are_refused():
    with pytest.raises(TypeError, match="Cannot describe a Graph space"):
        space_to_dict(spaces.Graph(spaces.Box(0, 1, (2,)), None))
    with pytest.raises(ValueError, match="Not a space description"):
        space_from_dict({"type": "Sphere"})


def test_import_paths_name_module_level_objects_only():
    assert import_path(reverse_order) == "tests.helpers:reverse_order"
    assert import_object("tests.helpers:reverse_order") is reverse_order
    assert import_object("tests.helpers.reverse_order") is reverse_order
    assert import_object("numpy:random.default_rng") is np.random.default_rng  # attribute path after ':'
    with pytest.raises(ValueError, match="lambda"):
        import_path(lambda: None, "the callable")
    with pytest.raises(ValueError, match="has no attribute 'nope'"):
        import_object("tests.helpers:nope")
    with pytest.raises(ValueError, match="Cannot import module"):
        import_object("no_such_package.module:fn")
