"""hashing.py — typed, canonical, fail-closed hashing of parameters and arrays.

``canonical(value)`` turns a parameter value into a JSON structure in which every
leaf carries its type, so ``1``, ``1.0``, ``"1"`` and ``True`` hash differently.
Arrays hash dtype, shape and bytes. NaN and values of unknown type raise
``TypeError``/``ValueError`` naming their field path: there is no silent fallback.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections.abc import Mapping, Sequence
from pathlib import PurePath

import numpy as np


def canonical(value: object, path: str = "$") -> object:
    """Typed canonical form of ``value`` (JSON-serialisable); raises on NaN/unknown types."""
    if value is None:
        return ["none"]
    if isinstance(value, bool):
        return ["bool", value]
    if isinstance(value, (int, np.integer)) and not isinstance(value, np.bool_):
        return ["int", str(int(value))]
    if isinstance(value, (float, np.floating)):
        f = float(value)
        if math.isnan(f):
            raise ValueError(f"{path}: NaN is not a valid parameter value")
        if math.isinf(f):
            return ["float", "inf" if f > 0 else "-inf"]
        return ["float", f.hex()]
    if isinstance(value, str):
        return ["str", value]
    if isinstance(value, PurePath):
        return ["path", value.as_posix()]
    if isinstance(value, np.ndarray):
        return ["ndarray", array_digest(value, path)]
    if isinstance(value, Mapping):
        items = []
        for key in sorted(value, key=str):
            if not isinstance(key, str):
                raise TypeError(f"{path}: mapping key {key!r} is not a string")
            items.append([key, canonical(value[key], f"{path}.{key}")])
        return ["map", items]
    if isinstance(value, Sequence) and not isinstance(value, (bytes, bytearray)):
        return ["list", [canonical(v, f"{path}[{i}]") for i, v in enumerate(value)]]
    if isinstance(value, (bytes, bytearray)):
        return ["bytes", hashlib.sha256(value).hexdigest()]
    raise TypeError(f"{path}: cannot hash a value of type {type(value).__name__}")


def array_digest(array: np.ndarray, path: str = "$") -> str:
    """sha256 of an array's dtype, shape and C-order bytes; rejects object arrays."""
    if array.dtype.hasobject:
        raise TypeError(f"{path}: object arrays cannot be hashed")
    h = hashlib.sha256()
    h.update(array.dtype.str.encode())
    h.update(repr(tuple(array.shape)).encode())
    h.update(np.ascontiguousarray(array).data)
    return h.hexdigest()


def canonical_json(value: object) -> str:
    """Compact, key-sorted JSON text of ``canonical(value)``."""
    return json.dumps(canonical(value), sort_keys=True, separators=(",", ":"))


def digest(value: object) -> str:
    """sha256 hex digest of the canonical form of ``value``."""
    return hashlib.sha256(canonical_json(value).encode()).hexdigest()
