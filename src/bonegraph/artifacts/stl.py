"""artifacts/stl.py — binary STL bytes from (V, F), vectorised (no loop over faces)."""

from __future__ import annotations

import numpy as np

STL_RECORD = np.dtype(
    [("normal", "<f4", 3), ("v", "<f4", (3, 3)), ("attr", "<u2")]
)


def write_binary_stl(vertices: np.ndarray, faces: np.ndarray, header: bytes = b"bonegraph") -> bytes:
    """Binary STL of ``vertices`` (n, 3) float mm and ``faces`` (m, 3) int; unit normals."""
    triangles = np.asarray(vertices, dtype=np.float64)[np.asarray(faces)]
    normals = np.cross(triangles[:, 1] - triangles[:, 0], triangles[:, 2] - triangles[:, 0])
    lengths = np.linalg.norm(normals, axis=1, keepdims=True)
    normals = np.divide(normals, lengths, out=np.zeros_like(normals), where=lengths > 0)
    records = np.zeros(len(triangles), dtype=STL_RECORD)
    records["normal"] = normals
    records["v"] = triangles
    head = header[:80].ljust(80, b" ")
    return head + np.uint32(len(records)).tobytes() + records.tobytes()


def binary_stl_corners(data: bytes) -> np.ndarray:
    """(3m, 3) float32 mm triangle corners of binary STL ``data`` (what ``write_binary_stl`` wrote)."""
    count = int(np.frombuffer(data[80:84], dtype="<u4")[0])
    return np.frombuffer(data, dtype=STL_RECORD, count=count, offset=84)["v"].reshape(-1, 3)
