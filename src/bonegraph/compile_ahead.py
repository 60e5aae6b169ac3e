"""compile_ahead.py — a run's numba kernels, compiled in a spare pool worker before their nodes run.

On a fresh clone the first call of each ``@kernel`` (``geometry.spatial.kernels``) compiles it:
~20 s for the demo, most of it in ``overlap.detect`` and ``overlap.remove.*``, while the nodes
before them (phantom, meshing, cleaning, ICP) keep one of the machine's cores busy and leave the
other idle. So when a run first has work to do and the machine has a spare core (most of one
sat idle over a tenth of a second: ``executors.spare_core``), the pool executor gives an
``AheadCompiler`` the kernels of the nodes still to come: one extra worker process compiles them
one after another, first use first, into numba's on-disk cache, each only while a node that can
call it has not finished. A node that calls a kernel while it compiles there waits for that
compile (the kernel's file lock) and then only loads it: a node waits for its own kernels only;
the extra worker skips a kernel a node is compiling, so both compile side by side. When the run
ends the extra worker is stopped; what it did not compile is left to later runs.

Which kernels a node type uses is read from the source with ``ast``, nothing imported: from its
node function, every name it uses is followed to the function or class it names, in its module
or, through an import, in another in-package module, and on from there; the kernels are the
functions decorated ``@kernel(...)`` met on the way. A graph compiles only the kernels its node
types can call on their normal path; two kinds of kernel are left to compile at their first call
(the console names each, with its seconds, as it compiles), because most runs never call them:

- kernels only a *fallback* reaches: a function passed as the argument of a parameter named
  ``fallback`` (by keyword, or by position where the called function's source is in the
  package), or as the method of a ``Fallback(...)`` (``split_choice``), is not followed, nor a
  function defined in the node for nothing but that argument (``overlap.remove.project`` hands
  its Boolean cut to ``_remove`` as ``Fallback(cut, 0.0)``: the cut's seam repair, 5.8 s of
  compile, runs only for a pair the projection leaves unclean or newly thin);
- kernels declared ``@kernel(..., ahead=False)`` (``geometry.spatial.kernels``): a kernel that
  only a rarely taken branch calls, whoever calls it.

A fallback's kernel that the normal path reaches too is compiled ahead as any other.
"""

from __future__ import annotations

import ast
import collections
import concurrent.futures as cf
import functools
import os
import threading
from collections.abc import Callable
from dataclasses import dataclass

from bonegraph.fingerprint import module_spec

IN_PACKAGE = ("bonegraph", "bonegraph_nodes")
FALLBACK = "fallback"   # the parameter name that marks a function as a fallback (module doc)
FALLBACK_TYPE = "Fallback"  # ... and the call that wraps one (``split_choice.Fallback(method, thin_share)``)
Kernel = tuple[str, str]  # (module, function name)
Function = ast.FunctionDef | ast.AsyncFunctionDef


@dataclass(frozen=True)
class _Module:
    """What the reach walk needs of one module's source."""

    uses: dict[str, tuple[Kernel, ...]]   # top-level function or class -> the names it uses, in source order
    kernels: frozenset[str]               # its ``@kernel(...)`` functions
    imported: dict[str, tuple[str, str]]  # local name -> (module, name); name "" for a module


def _is_kernel(item: ast.AST) -> bool:
    """``item`` is a function decorated ``@kernel(...)`` and not declared ``ahead=False``."""

    def later(keyword: ast.keyword) -> bool:
        return keyword.arg == "ahead" and isinstance(keyword.value, ast.Constant) and keyword.value.value is False

    return isinstance(item, ast.FunctionDef) and any(
        isinstance(d, ast.Call) and isinstance(d.func, ast.Name) and d.func.id == "kernel"
        and not any(map(later, d.keywords))
        for d in item.decorator_list
    )


def _is_module(name: str) -> bool:
    """Whether ``name`` is a module, decided from the files: ``find_spec`` of a name inside a
    module would import that module (numba and all) just to plan."""
    parent, _, leaf = name.rpartition(".")
    spec = module_spec(parent)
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
def _tree(name: str) -> tuple[ast.Module, str] | None:
    """``name``'s parsed source and its package, or None when it has no Python source."""
    spec = module_spec(name)
    if spec is None or spec.origin is None or not spec.origin.endswith(".py"):
        return None
    with open(spec.origin, encoding="utf-8") as handle:
        tree = ast.parse(handle.read())
    return tree, name if spec.submodule_search_locations else name.rpartition(".")[0]


def _definition(module: str, name: str) -> ast.FunctionDef | None:
    """The top-level function ``name`` of in-package module ``module``, or None."""
    parsed = _tree(module)
    functions = [s for s in parsed[0].body if isinstance(s, Function) and s.name == name] if parsed else []
    return functions[0] if functions else None


def _callee(function: ast.expr, defined: dict[str, ast.FunctionDef], imported: dict) -> ast.FunctionDef | None:
    """The in-package function definition a call of ``function`` (a name or ``module.name``) runs."""
    if isinstance(function, ast.Name) and function.id in defined:
        return defined[function.id]
    if isinstance(function, ast.Name) and function.id in imported and imported[function.id][1]:
        return _definition(*imported[function.id])
    if isinstance(function, ast.Attribute) and isinstance(function.value, ast.Name):
        module, member = imported.get(function.value.id, ("", ""))
        return _definition(module, function.attr) if module and not member else None
    return None


def _used_name(item: ast.AST) -> Kernel | None:
    """(``name``, "") for a name, (``name``, ``attribute``) for ``name.attribute``, else None."""
    if isinstance(item, ast.Name):
        return item.id, ""
    if isinstance(item, ast.Attribute) and isinstance(item.value, ast.Name):
        return item.value.id, item.attr
    return None


def _uses(statement: ast.AST, items: list[ast.AST], defined: dict, imported: dict) -> tuple[Kernel, ...]:
    """The names ``statement`` (its nodes: ``items``) uses, each once, in source order (the order
    the calls are written stands in for the order they run), except in what the reach walk does not
    follow: an argument bound to a parameter named ``fallback`` (by keyword, or by position where
    the called function is in-package source) or the method of a ``Fallback(...)``, and a function
    defined in ``statement`` that is used only as such an argument."""
    skipped: set[int] = set()
    for call in (item for item in items if isinstance(item, ast.Call)):
        callee = _callee(call.func, defined, imported)
        positional = [a.arg for a in callee.args.posonlyargs + callee.args.args] if callee is not None else []
        skipped |= {id(value) for value, parameter in zip(call.args, positional, strict=False) if parameter == FALLBACK}
        skipped |= {id(keyword.value) for keyword in call.keywords if keyword.arg == FALLBACK}
        if isinstance(call.func, ast.Name) and call.func.id == FALLBACK_TYPE:
            skipped |= {id(value) for value in call.args[:1]}
            skipped |= {id(keyword.value) for keyword in call.keywords if keyword.arg == "method"}
    if skipped:
        loads = collections.defaultdict(list)
        for item in items:
            if isinstance(item, ast.Name):
                loads[item.id].append(id(item))
        nested = (item for item in items if isinstance(item, Function) and item is not statement)
        skipped |= {id(f) for f in nested if loads[f.name] and all(i in skipped for i in loads[f.name])}
        items, todo = [], [statement]
        while todo:   # the walk again, around the skipped subtrees
            item = todo.pop()
            if id(item) not in skipped:
                items.append(item)
                todo.extend(ast.iter_child_nodes(item))
    located = sorted((getattr(item, "lineno", 0), getattr(item, "col_offset", 0), name)
                     for item in items if (name := _used_name(item)) is not None)
    return tuple(dict.fromkeys(name for *_, name in located))


@functools.cache
def _module(name: str) -> _Module | None:
    """``name``'s definitions with the names each uses (fallback arguments left out), its kernels
    and its in-package imports (anywhere in it), or None when it has no Python source."""
    parsed = _tree(name)
    if parsed is None:
        return None
    tree, package = parsed
    imported: dict[str, tuple[str, str]] = {}
    walked: dict[str, tuple[ast.AST, list[ast.AST]]] = {}
    for statement in tree.body:
        items = list(ast.walk(statement))
        for item in items:
            _record_import(item, package, imported)
        if isinstance(statement, Function | ast.ClassDef):
            walked[statement.name] = (statement, items)
    defined = {statement.name: statement for statement in tree.body if isinstance(statement, Function)}
    uses = {member: _uses(statement, items, defined, imported) for member, (statement, items) in walked.items()}
    kernels = frozenset(item.name for item in tree.body if _is_kernel(item))
    return _Module(uses, kernels, imported)


@functools.cache
def node_kernels(module: str, function: str) -> tuple[Kernel, ...]:
    """The kernels the node function ``module.function`` can reach, in the order a depth-first walk
    meets them: the names its body uses in source order, each followed through the module's own
    definitions and in-package imports (a module used as ``module.name`` reaches that name) before
    the next; a fallback's and ``ahead=False`` kernels left out (module doc). The order the calls
    are written stands in for first use (``AheadQueue``): the detect node's search kernels come
    before the overlap regions' kernels it calls last."""
    found: list[Kernel] = []
    seen: set[Kernel] = set()
    stack = [(module, function)]
    while stack:
        current = stack.pop()
        if current in seen:
            continue
        seen.add(current)
        name, member = current
        source = _module(name)
        if source is None or member not in source.uses:
            continue
        if member in source.kernels:
            found.append(current)
        reached = []
        for used, attribute in source.uses[member]:
            if used in source.uses:
                reached.append((name, used))
            elif used in source.imported:
                target, imported_member = source.imported[used]
                if imported_member or attribute:
                    reached.append((target, imported_member or attribute))
        stack.extend(reversed([r for r in reached if r not in seen]))
    return tuple(found)


def kernel_label(kernel: Kernel) -> str:
    """``tri_tri._test_pairs`` for ``("bonegraph.geometry.spatial.tri_tri", "_test_pairs")``."""
    return f"{kernel[0].rpartition('.')[2]}.{kernel[1]}"


def compile_kernel(kernel: Kernel) -> float | None:
    """Worker task: compile ``kernel`` (or load it from numba's cache); the seconds, or None when
    another process (a node) is compiling it now."""
    from bonegraph.geometry.spatial.kernels import compile_ahead

    return compile_ahead(*kernel, wait=False)


class AheadQueue:
    """Which kernel to compile ahead next: first use first, each once, and only kernels that a
    node not finished yet can call."""

    def __init__(self, needs: dict[str, tuple[Kernel, ...]]) -> None:
        self.needs = dict(needs)   # node id -> kernels, in run order; a node leaves when it is done
        self.taken: set[Kernel] = set()
        self._lock = threading.Lock()   # the scheduler finishes nodes while the feeder takes kernels

    def node_finished(self, node_id: str) -> None:
        with self._lock:
            self.needs.pop(node_id, None)

    def next(self) -> Kernel | None:
        with self._lock:
            for kernels in self.needs.values():
                for kernel in kernels:
                    if kernel not in self.taken:
                        self.taken.add(kernel)
                        return kernel
        return None


class AheadCompiler:
    """One extra worker process that compiles the ``AheadQueue``'s kernels (see the module doc).

    ``pool`` makes the single-worker process pool (the executor's worker context and
    initializer); a feeder thread here hands it one kernel at a time."""

    def __init__(self, pool: Callable[[], cf.ProcessPoolExecutor], needs: dict[str, tuple[Kernel, ...]]) -> None:
        self.queue = AheadQueue(needs)
        self.seconds: dict[str, float] = {}   # kernel label -> s, compiled (or loaded) ahead
        self._stopping = False
        self._pool = pool()
        self._feeder = threading.Thread(target=self._feed, daemon=True)
        self._feeder.start()

    def _feed(self) -> None:
        while not self._stopping and (kernel := self.queue.next()) is not None:
            try:
                seconds = self._pool.submit(compile_kernel, kernel).result()
            except Exception:  # stopped, or a kernel that does not compile: its node will say so
                continue
            if seconds is not None:
                self.seconds[kernel_label(kernel)] = round(seconds, 3)

    def stop(self, kill: Callable[[cf.ProcessPoolExecutor], None]) -> None:
        """Stop now: ``kill`` the worker (its compile is abandoned; numba writes its cache files
        whole or not at all), wait for the feeder."""
        self._stopping = True
        kill(self._pool)
        self._pool.shutdown(wait=True, cancel_futures=True)
        self._feeder.join()
