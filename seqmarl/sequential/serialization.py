"""Naming things so that they can be written to YAML/JSON and read back: import paths and spaces.

A saved policy must not depend on pickled Python objects it cannot name: a callable option is
stored as its import path (``package.module:function``), a gymnasium space as a small dict.
"""

from __future__ import annotations

import importlib
import math
from typing import Any

import numpy as np
from gymnasium import spaces


def import_object(path: str) -> Any:
    """Import ``package.module:attr`` (or ``package.module.attr``) without evaluating anything.

    ``attr`` may be dotted (``package.module:Class.method``, ``package:module.attr``): the longest
    importable module prefix is imported, the rest is looked up as attributes.

    :param path: the import path.
    :raises TypeError: if ``path`` is not a non-empty string.
    :raises ValueError: if nothing can be imported under that path, naming what is missing.
    """
    if not isinstance(path, str) or not path:
        raise TypeError(f"Expected a dotted import path, got {path!r}.")
    module_name, sep, attr = path.partition(":")
    if not sep:
        module_name, _, attr = path.rpartition(".")
    if not module_name or not attr:
        raise ValueError(f"{path!r} is not an import path like 'torch.nn.ReLU' or 'package.module:function'.")
    parts = attr.split(".")
    obj: Any = None
    while obj is None:
        try:
            obj = importlib.import_module(module_name)
        except ModuleNotFoundError as exc:
            # `package.attr:name` where `attr` is no module (gymnasium_robotics.mamujoco_v1): look it up
            # as an attribute of the package instead
            parent, _, last = module_name.rpartition(".")
            if exc.name != module_name or not parent:
                raise ValueError(f"Cannot import module {module_name!r} of {path!r}: {exc}") from exc
            module_name, parts = parent, [last, *parts]
        except ImportError as exc:
            raise ValueError(f"Cannot import module {module_name!r} of {path!r}: {exc}") from exc
    for k, part in enumerate(parts):
        if hasattr(obj, part):
            obj = getattr(obj, part)
            continue
        # `package:module.attr`: the part may be a submodule that the package does not import itself.
        submodule = f"{obj.__name__}.{part}" if hasattr(obj, "__path__") else None
        try:
            obj = importlib.import_module(submodule) if submodule else None
        except ImportError:
            obj = None
        if obj is None:
            raise ValueError(
                f"Module {module_name!r} has no attribute {'.'.join(parts[: k + 1])!r} (from {path!r}); write "
                "the path as package.module:attribute, e.g. gymnasium_robotics:mamujoco_v1.parallel_env."
            )
    return obj


def import_path(obj: Any, what: str = "object") -> str:
    """The import path ``module:qualname`` under which ``obj`` can be imported back, identical.

    :param obj: a module-level function or class (or a class attribute of one).
    :param what: what ``obj`` is, for the error message (e.g. ``"the order callable"``).
    :raises ValueError: for lambdas, local functions, bound methods of instances, and anything
        whose path does not import back to the same object.
    """
    module = getattr(obj, "__module__", None)
    qualname = getattr(obj, "__qualname__", None)
    if not isinstance(module, str) or not isinstance(qualname, str) or "<" in qualname:
        raise ValueError(
            f"{what} ({obj!r}) cannot be saved: only functions and classes defined at the top level of "
            "a module can be named by import path. Define it with `def` in a module (not a lambda or a "
            "function inside a function) so that it can be imported back."
        )
    path = f"{module}:{qualname}"
    try:
        found = import_object(path)
    except ValueError:
        found = None
    if found is not obj:
        raise ValueError(
            f"{what} ({obj!r}) cannot be saved: {path!r} does not import back to it. Define it at the top "
            "level of an importable module."
        )
    return path


# ---------------------------------------------------------------------- spaces
def _array(values: np.ndarray) -> Any:
    """A JSON-safe list of an array's values (infinities as strings)."""
    flat = [v if math.isfinite(v) else ("inf" if v > 0 else "-inf") for v in np.asarray(values, np.float64).ravel()]
    return flat


def _from_array(values: Any, shape: tuple[int, ...], dtype: Any) -> np.ndarray:
    return np.asarray([float(v) for v in values], dtype=np.float64).reshape(shape).astype(dtype)


def space_to_dict(space: spaces.Space) -> dict[str, Any]:
    """A JSON-serializable description of a gymnasium space (Box, Discrete, MultiDiscrete,
    MultiBinary and Dict/Tuple of those); :func:`space_from_dict` rebuilds an equal space.

    :raises TypeError: for other spaces.
    """
    if isinstance(space, spaces.Box):
        return {
            "type": "Box",
            "shape": list(space.shape),
            "dtype": str(space.dtype),
            "low": _array(space.low),
            "high": _array(space.high),
        }
    if isinstance(space, spaces.Discrete):
        return {"type": "Discrete", "n": int(space.n), "start": int(space.start)}
    if isinstance(space, spaces.MultiDiscrete):
        return {
            "type": "MultiDiscrete",
            "nvec": np.asarray(space.nvec).tolist(),
            "start": np.asarray(space.start).tolist(),
            "dtype": str(space.dtype),
        }
    if isinstance(space, spaces.MultiBinary):
        return {"type": "MultiBinary", "n": np.asarray(space.n).tolist()}
    if isinstance(space, spaces.Dict):
        return {"type": "Dict", "spaces": {key: space_to_dict(sub) for key, sub in space.spaces.items()}}
    if isinstance(space, spaces.Tuple):
        return {"type": "Tuple", "spaces": [space_to_dict(sub) for sub in space.spaces]}
    raise TypeError(
        f"Cannot describe a {type(space).__name__} space; seqmarl saves Box, Discrete, MultiDiscrete, "
        "MultiBinary, Dict and Tuple spaces."
    )


def space_from_dict(data: dict[str, Any]) -> spaces.Space:
    """The space described by :func:`space_to_dict`.

    :raises ValueError: for an unknown description.
    """
    kind = data.get("type") if isinstance(data, dict) else None
    if kind == "Box":
        shape = tuple(int(n) for n in data["shape"])
        dtype = np.dtype(data["dtype"])
        return spaces.Box(_from_array(data["low"], shape, dtype), _from_array(data["high"], shape, dtype), shape, dtype)
    if kind == "Discrete":
        return spaces.Discrete(int(data["n"]), start=int(data.get("start", 0)))
    if kind == "MultiDiscrete":
        return spaces.MultiDiscrete(
            np.asarray(data["nvec"]), dtype=np.dtype(data.get("dtype", "int64")), start=np.asarray(data["start"])
        )
    if kind == "MultiBinary":
        return spaces.MultiBinary(data["n"])
    if kind == "Dict":
        return spaces.Dict({key: space_from_dict(sub) for key, sub in data["spaces"].items()})
    if kind == "Tuple":
        return spaces.Tuple([space_from_dict(sub) for sub in data["spaces"]])
    raise ValueError(f"Not a space description written by seqmarl: {data!r}.")
