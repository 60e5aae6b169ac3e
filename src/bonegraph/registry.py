"""registry.py — node declarations (``@node``) and the catalogue of known node types.

A node is a pure function ``fn(*, params, **inputs) -> dict[port, Artifact]`` plus
its declaration: a namespaced type (``mesh.clean``), a version (bump it when results
change), typed input and output ports, a ``Params`` model, an optional *interface*
shared by interchangeable variants, and the libraries whose versions enter the
cache key. Built-in nodes live in the ``bonegraph_nodes`` package (``nodes/``);
third-party packages register modules under the entry-point group ``bonegraph.nodes``,
and ``$BONEGRAPH_NODE_MODULES`` names extra modules to import.
"""

from __future__ import annotations

import difflib
import importlib
import os
import pkgutil
import types
import typing
from collections.abc import Callable
from dataclasses import dataclass, field
from importlib import metadata

from bonegraph import executables, js_libraries
from bonegraph.artifacts.base import Artifact
from bonegraph.params import NoParams, Params

ENTRY_POINT_GROUP = "bonegraph.nodes"
# Extra node modules to import (comma-separated), e.g. a lab's private nodes or test nodes.
EXTRA_MODULES_ENV = "BONEGRAPH_NODE_MODULES"

# Node types provided by optional packages, for the "unknown node type" hint.
KNOWN_EXTERNAL_TYPES: dict[str, str] = {}


@dataclass(frozen=True)
class Port:
    """One input or output: accepted artefact classes; ``optional`` inputs may be unwired."""

    name: str
    types: tuple[type[Artifact], ...]
    optional: bool = False

    @property
    def type_names(self) -> str:
        return " | ".join(t.kind for t in self.types)

    def accepts(self, kinds: tuple[type[Artifact], ...]) -> bool:
        """True if an output producing any of ``kinds`` can feed this port."""
        return any(issubclass(k, t) for k in kinds for t in self.types)


@dataclass(frozen=True)
class NodeSpec:
    """Everything the scheduler needs to know about a node type."""

    type: str
    version: int
    function: Callable[..., dict]
    inputs: dict[str, Port]
    outputs: dict[str, Port]
    params: type[Params]
    interface: str | None = None
    libraries: tuple[str, ...] = ()
    description: str = ""
    module: str = ""
    package: str = "bonegraph"
    tags: tuple[str, ...] = field(default_factory=tuple)

    def library_versions(self) -> dict[str, str]:
        """Installed versions of the declared libraries (``"missing"`` when absent); an
        ``npm:`` name is a JavaScript library (``bonegraph.js_libraries``), a ``bin:`` name a
        program on PATH (``bonegraph.executables``)."""
        out = {}
        for name in self.libraries:
            if name.startswith("npm:"):
                out[name] = js_libraries.library_version(name[4:]) or "missing"
                continue
            if name.startswith("bin:"):
                out[name] = executables.program_version(name[4:]) or "missing"
                continue
            try:
                out[name] = metadata.version(name)
            except metadata.PackageNotFoundError:
                out[name] = "missing"
        return out


_REGISTRY: dict[str, NodeSpec] = {}
_DISCOVERED = False


def _port(name: str, annotation: object) -> Port:
    """Port from ``Mesh``, ``(Mesh, Files)``, ``Mesh | Files`` or ``Mesh | None``."""
    optional = False
    if isinstance(annotation, (types.UnionType,)) or typing.get_origin(annotation) is typing.Union:
        members = typing.get_args(annotation)
    elif isinstance(annotation, tuple):
        members = annotation
    else:
        members = (annotation,)
    kinds = []
    for member in members:
        if member is type(None):
            optional = True
        elif isinstance(member, type) and issubclass(member, Artifact):
            kinds.append(member)
        else:
            raise TypeError(f"port {name!r}: {member!r} is not an Artifact class")
    return Port(name, tuple(kinds), optional)


def node(
    type: str,
    *,
    version: int,
    inputs: dict[str, object],
    outputs: dict[str, object],
    params: type[Params] = NoParams,
    interface: str | None = None,
    libraries: tuple[str, ...] = (),
    tags: tuple[str, ...] = (),
) -> Callable[[Callable[..., dict]], Callable[..., dict]]:
    """Declare ``function`` as node ``type``; the docstring's first line is its summary."""

    def register(function: Callable[..., dict]) -> Callable[..., dict]:
        if type in _REGISTRY and _REGISTRY[type].function is not function:
            raise TypeError(f"node type {type!r} is declared twice")
        module = function.__module__
        spec = NodeSpec(
            type=type,
            version=version,
            function=function,
            inputs={n: _port(n, a) for n, a in inputs.items()},
            outputs={n: _port(n, a) for n, a in outputs.items()},
            params=params,
            interface=interface,
            libraries=tuple(libraries),
            description=(function.__doc__ or "").strip(),
            module=module,
            package=module.split(".")[0],
            tags=tuple(tags),
        )
        _REGISTRY[type] = spec
        function.node_spec = spec  # type: ignore[attr-defined]
        return function

    return register


def discover() -> None:
    """Import every built-in node module and every entry-point node module once."""
    global _DISCOVERED
    if _DISCOVERED:
        return
    _DISCOVERED = True
    import bonegraph_nodes

    for info in pkgutil.iter_modules(bonegraph_nodes.__path__, "bonegraph_nodes."):
        importlib.import_module(info.name)
    for entry in metadata.entry_points(group=ENTRY_POINT_GROUP):
        importlib.import_module(entry.value.split(":")[0])
    for name in filter(None, os.environ.get(EXTRA_MODULES_ENV, "").split(",")):
        importlib.import_module(name.strip())


def catalogue() -> dict[str, NodeSpec]:
    """All registered node types, sorted by name."""
    discover()
    return dict(sorted(_REGISTRY.items()))


def get_node(type_name: str) -> NodeSpec | None:
    discover()
    return _REGISTRY.get(type_name)


def unknown_type_hint(type_name: str) -> str:
    """'did you mean ...' text for an unknown node type."""
    names = list(catalogue())
    close = difflib.get_close_matches(type_name, names, n=3, cutoff=0.5)
    hint = f"; did you mean {', '.join(close)}?" if close else ""
    if type_name in KNOWN_EXTERNAL_TYPES:
        hint += f" (provided by the package {KNOWN_EXTERNAL_TYPES[type_name]!r}: pip install it)"
    return f"unknown node type {type_name!r}{hint} (bonegraph nodes lists them all)"
