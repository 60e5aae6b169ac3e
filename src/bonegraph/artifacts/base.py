"""artifacts/base.py — the typed, immutable values that flow on graph edges.

An artefact is described by its *payload*: a JSON-able ``meta`` dict plus named
numpy arrays. From the payload come its content hash and its on-disk codec
(``meta.json`` + ``arrays.npz`` written without pickle), so every artefact kind
only implements ``to_payload`` / ``from_payload``.
"""

from __future__ import annotations

import hashlib
import io
import json
from pathlib import Path
from typing import ClassVar

import numpy as np

from bonegraph.hashing import array_digest, canonical_json

ARTIFACT_KINDS: dict[str, type[Artifact]] = {}

META_FILE = "meta.json"
ARRAYS_FILE = "arrays.npz"


class Artifact:
    """Base class; subclass with ``class Mesh(Artifact, kind="mesh")``."""

    kind: ClassVar[str] = "artifact"

    def __init_subclass__(cls, kind: str | None = None, **kwargs: object) -> None:
        super().__init_subclass__(**kwargs)
        if kind is not None:
            if kind in ARTIFACT_KINDS and ARTIFACT_KINDS[kind] is not cls:
                raise TypeError(f"artefact kind {kind!r} is already registered")
            cls.kind = kind
            ARTIFACT_KINDS[kind] = cls

    # --- to implement ---------------------------------------------------------------
    def to_payload(self) -> tuple[dict, dict[str, np.ndarray]]:
        """Return (meta: JSON-able dict, arrays: name -> ndarray) fully describing self."""
        raise NotImplementedError(f"{type(self).__name__} must implement to_payload")

    @classmethod
    def from_payload(cls, meta: dict, arrays: dict[str, np.ndarray]) -> Artifact:
        """Rebuild the artefact from what ``to_payload`` returned."""
        raise NotImplementedError(f"{cls.__name__} must implement from_payload")

    # --- provided ---------------------------------------------------------------------
    def content_hash(self) -> str:
        """sha256 hex of kind + meta + every array (dtype, shape, bytes); memoised."""
        cached = self.__dict__.get("_content_hash")
        if cached is None:
            meta, arrays = self.to_payload()
            cached = payload_hash(self.kind, meta, arrays)
            object.__setattr__(self, "_content_hash", cached)
        return cached

    def summary(self) -> str:
        """Short human description for progress lines and reports."""
        return self.kind

    def export(self, out_dir: Path, name: str) -> list[Path]:
        """Write the artefact as graph output ``name`` under ``out_dir``; return paths.

        The default writes ``<name>.json`` (meta) and, if any, ``<name>.npz`` (arrays).
        """
        meta, arrays = self.to_payload()
        paths = [out_dir / f"{name}.json"]
        paths[0].write_text(json.dumps(meta, indent=2, sort_keys=True) + "\n")
        if arrays:
            paths.append(out_dir / f"{name}.npz")
            paths[1].write_bytes(_npz_bytes(arrays))
        return paths


def payload_hash(kind: str, meta: dict, arrays: dict[str, np.ndarray]) -> str:
    """Content hash of a payload: the hash every codec read is verified against."""
    h = hashlib.sha256()
    h.update(kind.encode())
    h.update(b"\0")
    h.update(canonical_json(meta).encode())
    for name in sorted(arrays):
        h.update(b"\0" + name.encode() + b"\0")
        h.update(array_digest(np.asarray(arrays[name]), f"{kind}.{name}").encode())
    return h.hexdigest()


def _npz_bytes(arrays: dict[str, np.ndarray]) -> bytes:
    buffer = io.BytesIO()
    np.savez(buffer, **{k: np.ascontiguousarray(v) for k, v in arrays.items()})
    return buffer.getvalue()


def write_artifact(artifact: Artifact, directory: Path) -> None:
    """Encode ``artifact`` into ``directory`` (must exist): meta.json + arrays.npz."""
    meta, arrays = artifact.to_payload()
    record = {"kind": artifact.kind, "hash": artifact.content_hash(), "meta": meta}
    (directory / META_FILE).write_text(json.dumps(record, sort_keys=True))
    (directory / ARRAYS_FILE).write_bytes(_npz_bytes(arrays))


def read_artifact(directory: Path, verify: bool = True) -> Artifact:
    """Decode an artefact written by ``write_artifact``.

    With ``verify`` the payload is re-hashed and a ``ValueError`` raised on mismatch
    (a corrupt entry must never be returned).
    """
    try:
        record = json.loads((directory / META_FILE).read_text())
        kind, meta, recorded = record["kind"], record["meta"], record["hash"]
        with np.load(directory / ARRAYS_FILE, allow_pickle=False) as npz:
            arrays = {k: npz[k] for k in npz.files}
    except Exception as exc:  # zipfile/numpy raise many types on damaged bytes; all mean "corrupt"
        raise ValueError(f"unreadable payload in {directory}: {type(exc).__name__}: {exc}") from None
    cls = ARTIFACT_KINDS.get(kind) if isinstance(kind, str) else None
    if cls is None:
        raise ValueError(f"unknown artefact kind {kind!r} in {directory}")
    try:
        if verify and payload_hash(kind, meta, arrays) != recorded:
            raise ValueError("payload hash mismatch")
        artifact = cls.from_payload(meta, arrays)
    except Exception as exc:
        raise ValueError(f"corrupt payload in {directory}: {type(exc).__name__}: {exc}") from None
    object.__setattr__(artifact, "_content_hash", recorded)
    return artifact
