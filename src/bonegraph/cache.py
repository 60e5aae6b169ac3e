"""cache.py — the content-addressed store of node results.

Layout under the cache root::

    objects/ab/<artefact hash>/{meta.json, arrays.npz}   payloads, named by content
    keys/cd/<node key>.json                               node key -> output hashes
    locks/<node key>.lock                                 per-key flock (holder pid inside)
    locks/sweep.lock                                      commits share it, gc holds it alone
    tmp/                                                  staging for atomic commits
    memo/files.json                                       input-file digest memo
    memo/sources.json                                     module-source digest memo (fingerprint.py)
    history/<graph id>.json                               last key components, for explain

Commits write into ``tmp/`` on the same filesystem, fsync, then ``os.rename`` into
place, objects first and the key record last: an interrupted commit leaves only
``tmp/`` debris that nothing trusts. Locks are ``fcntl.flock`` on a file, which the
kernel releases when the holder dies (even by ``kill -9``): no manual unlock.
A commit's objects are unreferenced until its key record lands, so ``gc`` sweeps
objects only while no commit is in flight (``locks/sweep.lock``: shared by commits,
exclusive for the sweep).
Payloads are verified on read; a corrupt entry is evicted and reported.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import shutil
import time
import uuid
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from bonegraph.artifacts.base import ARRAYS_FILE, META_FILE, Artifact, read_artifact, write_artifact
from bonegraph.errors import CacheError

CACHE_ENV = "BONEGRAPH_CACHE"
CACHE_DIR_NAME = ".bonegraph-cache"


class CorruptEntry(Exception):
    """A cached payload failed verification; it has been evicted."""


def default_cache_root(graph_path: Path | None) -> Path:
    """``$BONEGRAPH_CACHE``, else ``.bonegraph-cache/`` beside the graph file (or cwd)."""
    if os.environ.get(CACHE_ENV):
        return Path(os.environ[CACHE_ENV]).expanduser()
    base = graph_path.resolve().parent if graph_path is not None else Path.cwd()
    return base / CACHE_DIR_NAME


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _fsync_tree(path: Path) -> None:
    for file in path.iterdir():
        with open(file, "rb") as handle:
            os.fsync(handle.fileno())
    _fsync_dir(path)


def process_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


@dataclass(frozen=True)
class KeyRecord:
    key: str
    node_type: str
    outputs: dict[str, str]
    created: float
    seconds: float


class Cache:
    """Content-addressed store rooted at ``root`` (created on first write)."""

    def __init__(self, root: Path) -> None:
        self.root = Path(root)

    # --- paths ------------------------------------------------------------------------
    def object_dir(self, artifact_hash: str) -> Path:
        return self.root / "objects" / artifact_hash[:2] / artifact_hash

    def key_file(self, key: str) -> Path:
        return self.root / "keys" / key[:2] / f"{key}.json"

    @property
    def memo_file(self) -> Path:
        return self.root / "memo" / "files.json"

    @property
    def source_memo_file(self) -> Path:
        return self.root / "memo" / "sources.json"

    def history_file(self, graph_id: str) -> Path:
        return self.root / "history" / f"{graph_id}.json"

    def _tmp(self) -> Path:
        path = self.root / "tmp" / f"{os.getpid()}-{uuid.uuid4().hex}"
        path.mkdir(parents=True)
        return path

    # --- errors -----------------------------------------------------------------------
    def _io_error(self, exc: OSError, doing: str) -> CacheError:
        if exc.errno == errno.ENOSPC:
            hint = "the disk is full; free space or point $BONEGRAPH_CACHE elsewhere"
        elif exc.errno in (errno.EACCES, errno.EROFS, errno.EPERM):
            hint = "the cache is not writable; fix permissions or set $BONEGRAPH_CACHE"
        else:
            hint = exc.strerror or str(exc)
        return CacheError(f"cache {self.root}: cannot {doing}: {hint}")

    def ensure_writable(self) -> None:
        """Create the cache folders or raise a one-line ``CacheError``."""
        try:
            for sub in ("objects", "keys", "locks", "tmp", "memo", "history"):
                (self.root / sub).mkdir(parents=True, exist_ok=True)
            probe = self.root / "tmp" / f"{os.getpid()}-probe-{uuid.uuid4().hex}"
            probe.write_bytes(b"")
            probe.unlink()
        except OSError as exc:
            raise self._io_error(exc, "create the store") from None

    # --- objects ----------------------------------------------------------------------
    def has_object(self, artifact_hash: str) -> bool:
        folder = self.object_dir(artifact_hash)
        return (folder / META_FILE).is_file() and (folder / ARRAYS_FILE).is_file()

    def put(self, artifact: Artifact) -> str:
        """Store ``artifact`` (no-op if its hash is present); return its hash."""
        artifact_hash = artifact.content_hash()
        final = self.object_dir(artifact_hash)
        if self.has_object(artifact_hash):
            return artifact_hash
        staging = None
        try:
            staging = self._tmp()
            write_artifact(artifact, staging)
            _fsync_tree(staging)
            final.parent.mkdir(parents=True, exist_ok=True)
            try:
                os.rename(staging, final)
                staging = None
                _fsync_dir(final.parent)
            except OSError as exc:
                if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST):
                    raise
        except OSError as exc:
            raise self._io_error(exc, f"store {artifact.kind}") from None
        finally:
            if staging is not None:
                shutil.rmtree(staging, ignore_errors=True)
        return artifact_hash

    def get(self, artifact_hash: str) -> Artifact:
        """Read and verify an artefact; on corruption evict it and raise ``CorruptEntry``."""
        from bonegraph.registry import discover  # node modules import the artefact kinds they use

        discover()
        folder = self.object_dir(artifact_hash)
        try:
            artifact = read_artifact(folder, verify=True)
        except ValueError as exc:
            self.evict_object(artifact_hash)
            raise CorruptEntry(str(exc)) from None
        if artifact.content_hash() != artifact_hash:
            self.evict_object(artifact_hash)
            raise CorruptEntry(f"object {artifact_hash[:12]} holds another payload")
        return artifact

    def evict_object(self, artifact_hash: str) -> None:
        """Move an object aside and delete it (rename first so readers never see half)."""
        folder = self.object_dir(artifact_hash)
        if not folder.exists():
            return
        trash = self.root / "tmp" / f"evicted-{uuid.uuid4().hex}"  # no pid: gc may remove it
        with contextlib.suppress(OSError):
            trash.parent.mkdir(parents=True, exist_ok=True)
            os.rename(folder, trash)
            shutil.rmtree(trash, ignore_errors=True)

    # --- keys -------------------------------------------------------------------------
    def lookup(self, key: str) -> KeyRecord | None:
        """The record of a computed key whose output objects all exist, else None."""
        try:
            data = json.loads(self.key_file(key).read_text())
            record = KeyRecord(
                key, data["node_type"], dict(data["outputs"]), data["created"], data["seconds"]
            )
        except (OSError, ValueError, KeyError, TypeError):
            return None
        if not all(self.has_object(h) for h in record.outputs.values()):
            return None
        return record

    def commit(
        self, key: str, node_type: str, outputs: dict[str, Artifact], seconds: float
    ) -> dict[str, str]:
        """Store every output, then the key record (atomically); return port -> hash."""
        with self._sweep_lock(fcntl.LOCK_SH):
            return self._commit(key, node_type, outputs, seconds)

    def _commit(
        self, key: str, node_type: str, outputs: dict[str, Artifact], seconds: float
    ) -> dict[str, str]:
        hashes = {port: self.put(artifact) for port, artifact in outputs.items()}
        record = {"node_type": node_type, "outputs": hashes, "created": time.time(), "seconds": seconds}
        final = self.key_file(key)
        tmp = None
        try:
            final.parent.mkdir(parents=True, exist_ok=True)
            tmp = self.root / "tmp" / f"{os.getpid()}-{uuid.uuid4().hex}.json"
            with open(tmp, "w") as handle:
                json.dump(record, handle)
                handle.flush()
                os.fsync(handle.fileno())
            os.replace(tmp, final)
            tmp = None
            _fsync_dir(final.parent)
        except OSError as exc:
            raise self._io_error(exc, f"record {node_type}") from None
        finally:
            if tmp is not None:
                tmp.unlink(missing_ok=True)
        return hashes

    def forget(self, key: str) -> None:
        self.key_file(key).unlink(missing_ok=True)

    @contextlib.contextmanager
    def lock(self, key: str) -> Iterator[None]:
        """Hold the per-key lock; blocks while another live process computes ``key``."""
        with self._flock(f"{key}.lock", fcntl.LOCK_EX) as fd:
            os.ftruncate(fd, 0)
            os.write(fd, f"{os.getpid()}\n".encode())
            yield

    def _sweep_lock(self, mode: int) -> contextlib.AbstractContextManager[int]:
        """Shared (``LOCK_SH``) while committing, exclusive (``LOCK_EX``) while gc sweeps."""
        return self._flock("sweep.lock", mode)

    @contextlib.contextmanager
    def _flock(self, name: str, mode: int) -> Iterator[int]:
        path = self.root / "locks" / name
        try:
            path.parent.mkdir(parents=True, exist_ok=True)
            fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        except OSError as exc:
            raise self._io_error(exc, "create a lock") from None
        try:
            fcntl.flock(fd, mode)
            yield fd
        finally:
            with contextlib.suppress(OSError):
                fcntl.flock(fd, fcntl.LOCK_UN)
            os.close(fd)

    # --- maintenance ------------------------------------------------------------------
    def records(self) -> list[KeyRecord]:
        out = []
        for file in sorted((self.root / "keys").glob("*/*.json")):
            record = self.lookup(file.stem)
            if record is not None:
                out.append(record)
        return out

    def object_hashes(self) -> list[str]:
        return sorted(p.name for p in (self.root / "objects").glob("*/*") if p.is_dir())

    def verify(self) -> list[str]:
        """Re-hash every object; evict corrupt ones and key records pointing at them.

        Returns one line per problem found (empty = clean).
        """
        problems = []
        for artifact_hash in self.object_hashes():
            try:
                self.get(artifact_hash)
            except CorruptEntry as exc:
                problems.append(f"corrupt object {artifact_hash[:12]} evicted ({exc})")
        broken = [file for file in sorted((self.root / "keys").glob("*/*.json")) if self.lookup(file.stem) is None]
        if broken:  # a clean store is verified without writing (it may be read-only)
            with self._sweep_lock(fcntl.LOCK_EX):  # a commit may be rewriting a broken record meanwhile
                for file in broken:
                    if self.lookup(file.stem) is None:
                        file.unlink(missing_ok=True)
                        problems.append(f"key {file.stem[:12]} pointed at missing or corrupt data: removed")
        return problems

    def gc(self) -> dict[str, int]:
        """Remove staging debris of dead processes and objects no key record references."""
        removed = {"tmp": 0, "objects": 0}
        for path in (self.root / "tmp").glob("*"):
            owner = path.name.split("-", 1)[0]
            if owner.isdigit() and process_alive(int(owner)):
                continue
            shutil.rmtree(path, ignore_errors=True) if path.is_dir() else path.unlink(missing_ok=True)
            removed["tmp"] += 1
        with self._sweep_lock(fcntl.LOCK_EX):
            referenced = {h for record in self.records() for h in record.outputs.values()}
            for artifact_hash in self.object_hashes():
                if artifact_hash not in referenced:
                    self.evict_object(artifact_hash)
                    removed["objects"] += 1
        return removed

    def clear(self) -> None:
        """Delete the whole store."""
        if self.root.exists():
            shutil.rmtree(self.root)
