"""compile_ahead.py — a run's numba kernels, compiled in a spare pool worker before their nodes run.

On a fresh clone the first call of each ``@kernel`` (``geometry.spatial.kernels``) compiles it:
~20 s for the demo, most of it in ``overlap.detect`` and ``overlap.remove.*``, while the nodes
before them (phantom, meshing, cleaning, ICP) keep one of the machine's cores busy and leave the
other idle. So when a run first has work to do, the pool executor hands the kernels of the nodes
still to come, first use first, to one extra worker process that compiles them one after another
(into numba's on-disk cache). A node that calls a kernel while it compiles there waits for that
compile (the kernel's file lock) and then only loads it: a node waits for its own kernels only,
and compiles itself a kernel that nobody started yet. When the run ends, the extra worker is
stopped, whatever it has not compiled yet is left for a later run's nodes.

Which kernels a node type uses is read from the source with ``ast``, nothing imported: from its
node function, every name it uses is followed to the function or class it names, in its module
or, through an import, in another in-package module, and on from there; the kernels are the
functions decorated ``@kernel(...)`` met on the way. A graph compiles only the kernels its node
types can call (a node calls some of them only for some params or inputs).
"""

from __future__ import annotations

import ast
import collections
import functools
import importlib.util
import os
from dataclasses import dataclass

IN_PACKAGE = ("bonegraph", "bonegraph_nodes")
Kernel = tuple[str, str]  # (module, function name)


@dataclass(frozen=True)
class _Module:
    """What the reach walk needs of one module's source."""

    uses: dict[str, frozenset[Kernel]]    # top-level function or class -> the names it uses
    kernels: frozenset[str]               # its ``@kernel(...)`` functions
    imported: dict[str, tuple[str, str]]  # local name -> (module, name); name "" for a module


def _is_kernel(item: ast.AST) -> bool:
    return isinstance(item, ast.FunctionDef) and any(
        isinstance(d, ast.Call) and isinstance(d.func, ast.Name) and d.func.id == "kernel" for d in item.decorator_list
    )


@functools.cache
def _spec(name: str):
    try:
        return importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None


def _is_module(name: str) -> bool:
    """Whether ``name`` is a module, decided from the files: ``find_spec`` of a name inside a
    module would import that module (numba and all) just to plan."""
    parent, _, leaf = name.rpartition(".")
    spec = _spec(parent)
    folders = (spec.submodule_search_locations or []) if spec is not None else []
    return any(os.path.isfile(os.path.join(f, f"{leaf}.py")) or os.path.isdir(os.path.join(f, leaf)) for f in folders)


def _record_import(item: ast.AST, package: str, imported: dict[str, tuple[str, str]]) -> None:
    if isinstance(item, ast.Import):
        for alias in item.names:
            if alias.name.split(".")[0] in IN_PACKAGE:
                imported[alias.asname or alias.name] = (alias.name, "")
    elif isinstance(item, ast.ImportFrom):
        base = item.module or ""
        if item.level:
            parent = package.rsplit(".", item.level - 1)[0] if item.level > 1 else package
            base = f"{parent}.{base}" if base else parent
        if base.split(".")[0] in IN_PACKAGE:
            for alias in item.names:
                full = f"{base}.{alias.name}"
                imported[alias.asname or alias.name] = (full, "") if _is_module(full) else (base, alias.name)


@functools.cache
def _module(name: str) -> _Module | None:
    """``name``'s definitions with the names each uses, its kernels and its in-package imports
    (anywhere in it), or None when it has no Python source."""
    spec = _spec(name)
    if spec is None or spec.origin is None or not spec.origin.endswith(".py"):
        return None
    with open(spec.origin, encoding="utf-8") as handle:
        tree = ast.parse(handle.read())
    package = name if spec.submodule_search_locations else name.rpartition(".")[0]
    uses: dict[str, frozenset[Kernel]] = {}
    imported: dict[str, tuple[str, str]] = {}
    for statement in tree.body:
        names: set[Kernel] = set()
        for item in ast.walk(statement):
            if isinstance(item, ast.Name):
                names.add((item.id, ""))
            elif isinstance(item, ast.Attribute) and isinstance(item.value, ast.Name):
                names.add((item.value.id, item.attr))
            else:
                _record_import(item, package, imported)
        if isinstance(statement, ast.FunctionDef | ast.AsyncFunctionDef | ast.ClassDef):
            uses[statement.name] = frozenset(names)
    kernels = frozenset(item.name for item in tree.body if _is_kernel(item))
    return _Module(uses, kernels, imported)


@functools.cache
def node_kernels(module: str, function: str) -> tuple[Kernel, ...]:
    """The kernels the node function ``module.function`` can reach, nearest first (fewest steps
    from the function, then by name): the names its body uses, followed breadth first through
    the module's own definitions and in-package imports (a module used as ``module.name``
    reaches that name). Nearest first puts a step's main kernels before those of its fallbacks."""
    found: list[tuple[int, Kernel]] = []
    depth: dict[Kernel, int] = {(module, function): 0}
    queue = collections.deque([(module, function)])
    while queue:
        current = queue.popleft()
        name, member = current
        source = _module(name)
        if source is None or member not in source.uses:
            continue
        if member in source.kernels:
            found.append((depth[current], current))
        for used, attribute in sorted(source.uses[member]):
            reached = None
            if used in source.uses:
                reached = (name, used)
            elif used in source.imported:
                target, imported_member = source.imported[used]
                reached = (target, imported_member or attribute) if imported_member or attribute else None
            if reached is not None and reached not in depth:
                depth[reached] = depth[current] + 1
                queue.append(reached)
    return tuple(kernel for _, kernel in sorted(found))


def kernels_in_order(functions: list[tuple[str, str]]) -> list[Kernel]:
    """The kernels of the node functions ``(module, name)`` (in run order), first use first, each once."""
    return list(dict.fromkeys(k for function in functions for k in node_kernels(*function)))


def kernel_label(kernel: Kernel) -> str:
    """``tri_tri._test_pairs`` for ``("bonegraph.geometry.spatial.tri_tri", "_test_pairs")``."""
    return f"{kernel[0].rpartition('.')[2]}.{kernel[1]}"


def compile_kernel(kernel: Kernel) -> float:
    """Worker task: compile ``kernel`` (or load it from numba's cache); returns the seconds."""
    from bonegraph.geometry.spatial.kernels import compile_ahead

    return compile_ahead(*kernel)
