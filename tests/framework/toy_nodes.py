"""Small arithmetic nodes for framework tests (loaded through $BONEGRAPH_NODE_MODULES).

They are real nodes (real ports, params, artefacts) with trivially checkable results, so
the scheduler's caching and failure behaviour can be tested without heavy geometry.
"""

from __future__ import annotations

import os
import time

from bonegraph.artifacts import InputPath, Record
from bonegraph.errors import InputDataError, InputFileError
from bonegraph.params import Params, param
from bonegraph.registry import node


class ConstParams(Params):
    value: float = param(1.0, "value to emit")


@node("test.const", version=1, inputs={}, outputs={"out": Record}, params=ConstParams)
def const(*, params: ConstParams) -> dict:
    """Emit a number."""
    return {"out": Record({"value": params.value})}


class AddParams(Params):
    amount: float = param(0.0, "added to the input", unit="mm")
    sleep_s: float = param(0.0, "seconds to wait (to widen race windows)", ge=0)
    fail: bool = param(False, "raise a user error instead of computing")
    crash: bool = param(False, "kill the worker process (simulates a native crash)")
    log: str = param("", "file to which one line per real computation is appended")


@node(
    "test.add", version=1, inputs={"a": Record, "b": Record | None}, outputs={"out": Record}, params=AddParams
)
def add(*, a: Record, b: Record | None, params: AddParams) -> dict:
    """a.value + b.value + amount."""
    if params.log:
        with open(params.log, "a") as handle:
            handle.write(f"{os.getpid()} add {params.amount}\n")
    time.sleep(params.sleep_s)
    if params.fail:
        raise InputDataError("asked to fail")
    if params.crash:
        os._exit(137)
    total = a.data["value"] + (b.data["value"] if b is not None else 0.0) + params.amount
    return {"out": Record({"value": total})}


class RoundParams(Params):
    digits: int = param(0, "decimals kept", ge=0, le=10)


@node("test.round", version=1, inputs={"a": Record}, outputs={"out": Record}, params=RoundParams)
def round_value(*, a: Record, params: RoundParams) -> dict:
    """Round a.value (lets tests show early cut-off: different input, same output)."""
    return {"out": Record({"value": round(a.data["value"], params.digits)})}


class ReadParams(Params):
    fail: bool = param(False, "raise an input-file error naming the first file")


@node("test.read_text", version=1, inputs={"path": InputPath}, outputs={"out": Record}, params=ReadParams)
def read_text(*, path: InputPath, params: ReadParams) -> dict:
    """Count bytes of every input file."""
    if params.fail:
        raise InputFileError(path.files[0], "asked to fail")
    return {"out": Record({"value": float(sum(f.stat().st_size for f in path.files))})}


class EdgeParams(Params):
    size: float = param(1.0, "leg length of the right triangle", unit="mm")


@node("test.longest_edge", version=1, inputs={}, outputs={"out": Record}, params=EdgeParams)
def longest_edge(*, params: EdgeParams) -> dict:
    """Longest edge of a right triangle with legs ``size`` (a real numba kernel: compiles once)."""
    import numpy as np

    from bonegraph.geometry.removal.overlap_check import longest_edge as kernel

    vertices = np.array([[0.0, 0.0, 0.0], [params.size, 0.0, 0.0], [0.0, params.size, 0.0]])
    return {"out": Record({"value": float(kernel(vertices, np.array([[0, 1, 2]])))})}
