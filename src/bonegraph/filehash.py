"""filehash.py — content digests of user input files, with a (path, size, mtime_ns) memo.

Large DICOM folders are hashed once: the memo maps the sha256 of an absolute path (never
the path itself: clinical folder names often name the patient) to its size, mtime_ns and
sha256. A memo entry is not trusted for a file modified in the last
2 s (its content may still be changing within the clock's resolution).
"""

from __future__ import annotations

import hashlib
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

from bonegraph.artifacts.paths import InputPath, relative_names, resolve_input_files
from bonegraph.errors import InputFileError

FRESH_SECONDS = 2.0
CHUNK = 1 << 20


def file_sha256(path: Path) -> str:
    """sha256 hex of a file's bytes, read in 1 MiB chunks."""
    h = hashlib.sha256()
    with open(path, "rb") as handle:
        while chunk := handle.read(CHUNK):
            h.update(chunk)
    return h.hexdigest()


class FileHashMemo:
    """Memo of file digests (or of any JSON value computed from a file's bytes) stored as JSON at
    ``path`` (written atomically)."""

    def __init__(self, path: Path | None) -> None:
        self.path = path
        self.entries: dict[str, list] = {}
        self.dirty = False
        if path is not None and path.is_file():
            try:
                self.entries = json.loads(path.read_text())
            except (OSError, ValueError):
                self.entries = {}

    def digest(self, file: Path) -> str:
        """sha256 of ``file``, from the memo when size and mtime_ns still match."""
        return self.value(file, file_sha256)

    def value(self, file: Path, compute: Callable[[Path], Any]) -> Any:
        """``compute(file)`` (JSON-serialisable), from the memo when size and mtime_ns still match."""
        try:
            stat = file.stat()
        except OSError as exc:
            raise InputFileError(file, f"cannot read: {exc.strerror}") from None
        key = hashlib.sha256(str(file).encode()).hexdigest()
        entry = self.entries.get(key)
        fresh = time.time() - stat.st_mtime < FRESH_SECONDS
        if entry and not fresh and entry[0] == stat.st_size and entry[1] == stat.st_mtime_ns:
            return entry[2]
        try:
            value = compute(file)
        except OSError as exc:
            raise InputFileError(file, f"cannot read: {exc.strerror}") from None
        if not fresh:
            self.entries[key] = [stat.st_size, stat.st_mtime_ns, value]
            self.dirty = True
        return value

    def save(self) -> None:
        """Write the memo atomically (temp file + rename); silently skip if unwritable."""
        if self.path is None or not self.dirty:
            return
        tmp = self.path.with_name(f"{self.path.name}.{os.getpid()}.tmp")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            tmp.write_text(json.dumps(self.entries))
            os.replace(tmp, self.path)
            self.dirty = False
        except OSError:
            tmp.unlink(missing_ok=True)


def hash_input(spec: str, memo: FileHashMemo) -> InputPath:
    """``InputPath`` for a user spec (file, folder, glob, comma list), digested by content."""
    root, files = resolve_input_files(spec)
    h = hashlib.sha256()
    for name, file in zip(relative_names(root, files), files, strict=True):
        h.update(name.encode() + b"\0" + memo.digest(file).encode() + b"\n")
    return InputPath(spec, root, files, h.hexdigest())
