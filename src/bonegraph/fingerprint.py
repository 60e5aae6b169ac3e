"""fingerprint.py — the implementation identity of a node, for its cache key.

A node's fingerprint hashes its module's source with comments and docstrings
removed (``ast`` round trip), plus, transitively, every in-package module it
imports (``bonegraph.*`` algorithms and artefacts, ``bonegraph_nodes.*``). The
framework modules that cannot change a node's result (registry, params, errors,
the scheduler...) are left out, so editing the scheduler keeps the cache warm.
A module that reads files of its own folder at run time (the report viewer's script) lists
them in a module-level ``ASSET_FILES = ("name", ...)``; their bytes enter its hash.
Parsing ~100 modules cost a cached rerun ~0.7 s (1.5 s at load 6): each source's digest and
imports are kept in the cache's memo by (path, size, mtime_ns), like the input files' digests.
"""

from __future__ import annotations

import ast
import functools
import hashlib
import importlib.util
import threading
from pathlib import Path

from bonegraph.filehash import FileHashMemo

IN_PACKAGE = ("bonegraph", "bonegraph_nodes")
FRAMEWORK_MODULES = frozenset(
    {
        "bonegraph",
        "bonegraph.registry",
        "bonegraph.params",
        "bonegraph.errors",
        "bonegraph.cache",
        "bonegraph.scheduler",
        "bonegraph.executors",
        "bonegraph.graph",
        "bonegraph.cli",
        "bonegraph.fingerprint",
        "bonegraph.filehash",
        "bonegraph.progress",
        "bonegraph.manifest",
        "bonegraph_nodes",
    }
)


def _strip_docstrings(tree: ast.AST) -> ast.AST:
    for item in ast.walk(tree):
        if isinstance(item, (ast.Module, ast.ClassDef, ast.FunctionDef, ast.AsyncFunctionDef)):
            body = item.body
            if body and isinstance(body[0], ast.Expr) and isinstance(body[0].value, ast.Constant):
                if isinstance(body[0].value.value, str):
                    item.body = body[1:] or [ast.Pass()]
    return tree


@functools.cache
def _module_info(name: str) -> tuple[str, tuple[str, ...]]:
    """(sha256 of normalised source and assets, in-package modules it imports) for module ``name``."""
    spec = importlib.util.find_spec(name)
    if spec is None or spec.origin is None or not spec.origin.endswith(".py"):
        return "", ()
    source = Path(spec.origin)
    package = name if spec.submodule_search_locations else name.rpartition(".")[0]
    digest, imported, assets = _SOURCES.value(source, functools.partial(_source_info, package))
    own = tuple(sorted(m for m in imported if m.split(".")[0] in IN_PACKAGE and _is_module(m)))
    if not assets:
        return digest, own
    combined = hashlib.sha256(digest.encode())
    for asset in assets:
        combined.update(asset.encode() + b"\0" + (source.parent / asset).read_bytes())
    return combined.hexdigest(), own


def _source_info(package: str, source: Path) -> list:
    """[sha256 of the module's source without comments and docstrings, the names it imports
    (absolute), its ``ASSET_FILES``] for the module file ``source`` in ``package``."""
    tree = ast.parse(source.read_text(encoding="utf-8"))
    imported = set()
    for item in ast.walk(tree):
        if isinstance(item, ast.Import):
            imported.update(alias.name for alias in item.names)
        elif isinstance(item, ast.ImportFrom):
            base = item.module or ""
            if item.level:
                parent = package.rsplit(".", item.level - 1)[0] if item.level > 1 else package
                base = f"{parent}.{base}" if base else parent
            imported.add(base)
            imported.update(f"{base}.{alias.name}" for alias in item.names)
    assets = _asset_files(tree)
    digest = hashlib.sha256(ast.unparse(_strip_docstrings(tree)).encode()).hexdigest()
    return [digest, sorted(imported), list(assets)]


def _asset_files(tree: ast.Module) -> tuple[str, ...]:
    """The names in a module-level ``ASSET_FILES = ("a", ...)`` (string literals), else ()."""
    for item in tree.body:
        if (
            isinstance(item, ast.Assign)
            and any(isinstance(t, ast.Name) and t.id == "ASSET_FILES" for t in item.targets)
            and isinstance(item.value, ast.Tuple)
        ):
            return tuple(e.value for e in item.value.elts if isinstance(e, ast.Constant) and isinstance(e.value, str))
    return ()


@functools.cache
def _is_module(name: str) -> bool:
    """Whether ``name`` is a module. ``find_spec`` imports the parent, so a name inside a module
    (``from bonegraph.geometry.overlap.overlap_regions import detect_pair_overlap``) is answered from the
    parent's spec instead: importing the algorithm (numba, scipy...) to plan a run, even a fully
    cached one, cost seconds."""
    parent = name.rpartition(".")[0]
    if parent and not _is_package(parent):
        return False
    return module_spec(name) is not None


def _is_package(name: str) -> bool:
    spec = module_spec(name)
    return spec is not None and spec.submodule_search_locations is not None


@functools.cache
def module_spec(name: str):
    """``importlib.util.find_spec(name)``, cached; None where ``name`` is no module."""
    try:
        return importlib.util.find_spec(name)
    except (ImportError, ValueError):
        return None


_PARSE_LOCK = threading.Lock()  # ast.parse is not thread-safe on CPython 3.11 (batch runs use threads)
_SOURCES = FileHashMemo(None)  # parsed module sources by (path, size, mtime_ns); ``remember_sources`` keeps it


def remember_sources(path: Path | None) -> None:
    """Keep the parsed module sources across runs in the memo file ``path`` (the cache's), so a
    cached rerun parses no source that did not change; call before the first fingerprint."""
    global _SOURCES
    with _PARSE_LOCK:
        if path != _SOURCES.path:
            _SOURCES = FileHashMemo(path)
            _module_info.cache_clear()
            _fingerprint.cache_clear()


def save_sources() -> None:
    """Write the source memo back (atomically; skipped when unchanged or unwritable)."""
    with _PARSE_LOCK:
        _SOURCES.save()


def module_fingerprint(name: str) -> str:
    """Hash of module ``name`` and of every non-framework in-package module it reaches."""
    with _PARSE_LOCK:
        return _fingerprint(name)


@functools.cache
def _fingerprint(name: str) -> str:
    seen: set[str] = set()
    stack = [name]
    parts = []
    while stack:
        current = stack.pop()
        if current in seen:
            continue
        seen.add(current)
        digest, imports = _module_info(current)
        parts.append(f"{current}:{digest}")
        stack.extend(m for m in imports if m not in FRAMEWORK_MODULES)
    return hashlib.sha256("\n".join(sorted(parts)).encode()).hexdigest()
