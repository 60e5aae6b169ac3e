"""artifacts/data.py — ``Table`` (metric rows), ``Record`` (nested JSON) and ``Files``.

``Files`` holds exported file contents in memory under safe relative POSIX paths;
the scheduler writes them under the run's output folder, never elsewhere.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath

import numpy as np

from bonegraph.artifacts.base import Artifact


def _plain(value: object, where: str) -> object:
    """JSON-able copy of ``value``: numpy scalars to Python, NaN/inf to None."""
    if isinstance(value, (np.bool_, bool)):
        return bool(value)
    if isinstance(value, (np.integer, int)):
        return int(value)
    if isinstance(value, (np.floating, float)):
        value = float(value)
        return value if math.isfinite(value) else None
    if value is None or isinstance(value, str):
        return value
    if isinstance(value, Mapping):
        return {str(k): _plain(v, f"{where}.{k}") for k, v in value.items()}
    if isinstance(value, (list, tuple, np.ndarray)):
        return [_plain(v, f"{where}[{i}]") for i, v in enumerate(list(value))]
    raise TypeError(f"{where}: {type(value).__name__} is not JSON data")


@dataclass(frozen=True, eq=False)
class Table(Artifact, kind="table"):
    """Rows of named scalar values, e.g. one row per fragment or fragment pair."""

    rows: tuple[dict, ...]
    title: str = ""

    def __post_init__(self) -> None:
        rows = tuple(_plain(dict(r), f"{self.title or 'table'}[{i}]") for i, r in enumerate(self.rows))
        object.__setattr__(self, "rows", rows)

    @property
    def columns(self) -> list[str]:
        """Column names in first-seen order."""
        seen: dict[str, None] = {}
        for row in self.rows:
            seen.update(dict.fromkeys(row))
        return list(seen)

    def summary(self) -> str:
        return f"table {self.title!r} {len(self.rows)} rows"

    def to_payload(self) -> tuple[dict, dict[str, np.ndarray]]:
        return {"title": self.title, "rows": list(self.rows)}, {}

    @classmethod
    def from_payload(cls, meta: dict, arrays: dict[str, np.ndarray]) -> Table:
        return cls(tuple(meta["rows"]), meta["title"])

    def export(self, out_dir: Path, name: str) -> list[Path]:
        path = out_dir / f"{name}.json"
        path.write_text(json.dumps({"title": self.title, "rows": list(self.rows)}, indent=2) + "\n")
        return [path]


@dataclass(frozen=True, eq=False)
class Record(Artifact, kind="record"):
    """A nested JSON document (metrics, ground truth, settings)."""

    data: dict = field(default_factory=dict)

    def __post_init__(self) -> None:
        object.__setattr__(self, "data", _plain(dict(self.data), "record"))

    def to_payload(self) -> tuple[dict, dict[str, np.ndarray]]:
        return {"data": self.data}, {}

    @classmethod
    def from_payload(cls, meta: dict, arrays: dict[str, np.ndarray]) -> Record:
        return cls(meta["data"])

    def export(self, out_dir: Path, name: str) -> list[Path]:
        path = out_dir / f"{name}.json"
        path.write_text(json.dumps(self.data, indent=2, sort_keys=True) + "\n")
        return [path]


def safe_relative_path(name: str) -> str:
    """Validate an output file name: relative, POSIX, no ``..``, no empty parts."""
    path = PurePosixPath(name)
    if not name or path.is_absolute() or "\\" in name or ":" in name:
        raise ValueError(f"output path {name!r} must be relative (no drive, no leading /)")
    if any(part in ("", ".", "..") for part in name.split("/")):
        raise ValueError(f"output path {name!r} must not contain '..', '.' or empty parts")
    return path.as_posix()


@dataclass(frozen=True, eq=False)
class Files(Artifact, kind="files"):
    """Exported files: relative path -> bytes, written under the run's output folder."""

    files: Mapping[str, bytes]

    def __post_init__(self) -> None:
        checked = {safe_relative_path(k): bytes(v) for k, v in dict(self.files).items()}
        object.__setattr__(self, "files", dict(sorted(checked.items())))

    def summary(self) -> str:
        return f"{len(self.files)} files"

    def to_payload(self) -> tuple[dict, dict[str, np.ndarray]]:
        names = list(self.files)
        arrays = {f"f{i}": np.frombuffer(self.files[n], dtype=np.uint8) for i, n in enumerate(names)}
        return {"names": names}, arrays

    @classmethod
    def from_payload(cls, meta: dict, arrays: dict[str, np.ndarray]) -> Files:
        return cls({n: arrays[f"f{i}"].tobytes() for i, n in enumerate(meta["names"])})

    def export(self, out_dir: Path, name: str) -> list[Path]:
        """Write every file at its own relative path under ``out_dir`` (``name`` unused)."""
        paths = []
        for relative, content in self.files.items():
            path = out_dir / relative
            path.parent.mkdir(parents=True, exist_ok=True)
            path.write_bytes(content)
            paths.append(path)
        return paths
