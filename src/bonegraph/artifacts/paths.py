"""artifacts/paths.py — ``InputPath``: a user file, folder, list or glob, by content.

Its hash is the content digest of the files it names (their relative names and
bytes), not where they live, so moving a case folder keeps the cache valid. The
digest is computed by ``bonegraph.filehash`` with a (path, size, mtime_ns) memo.
"""

from __future__ import annotations

import glob as globbing
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bonegraph.artifacts.base import Artifact
from bonegraph.errors import InputFileError


def resolve_input_files(spec: str) -> tuple[Path, tuple[Path, ...]]:
    """(root, files) named by ``spec``: a file, a folder (recursive), a glob, or ``a,b,c``.

    ``root`` is the folder that relative names are taken from. Hidden files are skipped.
    """
    parts = [p for p in spec.split(",") if p] if "," in spec else [spec]
    files: list[Path] = []
    roots: list[Path] = []
    for part in parts:
        path = Path(part).expanduser()
        if any(ch in part for ch in "*?["):
            matches = sorted(Path(p) for p in globbing.glob(part, recursive=True))
            matches = [m for m in matches if m.is_file()]
            if not matches:
                raise InputFileError(part, "the pattern matches no file; check the path")
            files.extend(matches)
            roots.append(matches[0].parent)
        elif path.is_dir():
            found = sorted(
                p
                for p in path.rglob("*")
                if p.is_file() and not any(s.startswith(".") for s in p.relative_to(path).parts)
            )
            if not found:
                raise InputFileError(path, "the folder holds no file")
            files.extend(found)
            roots.append(path)
        elif path.is_file():
            files.append(path)
            roots.append(path.parent)
        else:
            raise InputFileError(path, "no such file or folder; check --input")
    root = roots[0] if len(roots) == 1 else Path("/")
    return root.resolve(), tuple(f.resolve() for f in files)


def relative_names(root: Path, files: tuple[Path, ...]) -> list[str]:
    """POSIX name of each file relative to ``root`` (its bare name when it lies elsewhere)."""
    out = []
    for file in files:
        try:
            out.append(file.relative_to(root).as_posix())
        except ValueError:
            out.append(file.name)
    return out


@dataclass(frozen=True, eq=False)
class InputPath(Artifact, kind="input_path"):
    """Files given by the user; ``digest`` is their content hash (see module doc)."""

    spec: str
    root: Path
    files: tuple[Path, ...]
    digest: str

    @property
    def path(self) -> Path:
        """The single file or folder the user named (``root`` for a folder/glob)."""
        return self.files[0] if len(self.files) == 1 and Path(self.spec).is_file() else self.root

    def relative_names(self) -> list[str]:
        return relative_names(self.root, self.files)

    def content_hash(self) -> str:
        return self.digest

    def summary(self) -> str:
        return f"{len(self.files)} input files"

    def to_payload(self) -> tuple[dict, dict[str, np.ndarray]]:
        return {
            "spec": self.spec,
            "root": str(self.root),
            "files": [str(f) for f in self.files],
            "digest": self.digest,
        }, {}

    @classmethod
    def from_payload(cls, meta: dict, arrays: dict[str, np.ndarray]) -> InputPath:
        return cls(meta["spec"], Path(meta["root"]), tuple(Path(f) for f in meta["files"]), meta["digest"])
