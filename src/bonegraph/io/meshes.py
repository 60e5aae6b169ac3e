"""io/meshes.py — read STL (binary/ASCII), PLY, OBJ, OFF into (V, F); write PLY.

Readers are vectorised: binary STL is one ``np.fromfile`` with a structured dtype, then
corners are welded into shared vertices by *exact* float32 coordinates (one lexsort);
text formats are tokenised by ``bytes.split`` / regular expressions and converted by numpy.
Polygons are fan-triangulated. Every problem (missing, empty, truncated, too large, NaN,
garbage, 0 faces, indices past the vertices) raises a one-line ``InputFileError``.

``read_stl(path) -> (V, F)``; ``read_mesh(path) -> MeshArrays``; ``ply_bytes(...)``.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import NamedTuple

import numpy as np

from bonegraph.artifacts.stl import STL_RECORD
from bonegraph.errors import InputFileError

MAX_FILE_BYTES = 1 << 30
SUFFIXES = (".stl", ".ply", ".obj", ".off")


class MeshArrays(NamedTuple):
    """What a reader found: ``vertices`` (n, 3) float64, ``faces`` (m, 3) int32, extras."""

    vertices: np.ndarray
    faces: np.ndarray
    vertex_scalars: dict[str, np.ndarray]
    vertex_colors: np.ndarray | None


def _read_bytes(path: Path, max_bytes: int) -> bytes:
    size = _checked_size(path, max_bytes)
    if size == 0:
        raise InputFileError(path, "the file is empty; export the mesh again")
    return path.read_bytes()


def _checked_size(path: Path, max_bytes: int) -> int:
    if not path.is_file():
        raise InputFileError(path, "no such mesh file; check the path")
    size = path.stat().st_size
    if size > max_bytes:
        raise InputFileError(
            path,
            f"{size / 2**20:.0f} MB is over the {max_bytes / 2**20:.0f} MB limit; decimate the mesh first",
        )
    return size


def weld_corners(corners: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Shared vertices of triangle-soup ``corners`` (3m, 3) float32 by exact coordinates.

    Returns ``(vertices (n, 3) float64 sorted by coordinate bits, faces (m, 3) int32)``;
    ``-0.0`` and ``0.0`` weld together.
    """
    corners = np.ascontiguousarray(corners, dtype=np.float32) + np.float32(0.0)
    bits = corners.view(np.uint32).astype(np.uint64)
    high = (bits[:, 0] << np.uint64(32)) | bits[:, 1]
    order = np.lexsort((bits[:, 2], high))
    high_sorted, low_sorted = high[order], bits[order, 2]
    new = np.empty(len(order), dtype=bool)
    new[:1] = True
    new[1:] = (high_sorted[1:] != high_sorted[:-1]) | (low_sorted[1:] != low_sorted[:-1])
    index = np.empty(len(order), dtype=np.int32)
    index[order] = np.cumsum(new, dtype=np.int64) - 1
    vertices = corners[order[new]].astype(np.float64)
    return vertices, index.reshape(-1, 3)


def _finite_or_fail(path: Path, values: np.ndarray) -> None:
    if not np.isfinite(values).all():
        raise InputFileError(path, "coordinates contain NaN or infinity; fix the exporting program")


def read_stl(path: str | Path, max_bytes: int = MAX_FILE_BYTES) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (n, 3) float64 mm, faces (m, 3) int32)`` of a binary or ASCII STL, welded."""
    path = Path(path)
    size = _checked_size(path, max_bytes)
    if size == 0:
        raise InputFileError(path, "the file is empty; export the mesh again")
    with path.open("rb") as handle:
        head = handle.read(84)
    count = int(np.frombuffer(head[80:84], dtype="<u4")[0]) if len(head) == 84 else None
    expected = 84 + 50 * count if count is not None else None
    if count and size == expected:
        corners = _binary_stl_corners(path, count)
    elif head.lstrip()[:5].lower() == b"solid" and b"facet" in (text := path.read_bytes()):
        corners = _ascii_stl_corners(path, text)
    elif count and size > expected:
        corners = _binary_stl_corners(path, count)  # trailing bytes after the records are ignored
    elif count == 0 or head.lstrip()[:5].lower() == b"solid":
        raise InputFileError(path, "the STL holds 0 triangles; export the mesh again")
    elif count is not None:
        raise InputFileError(
            path, f"truncated binary STL: header says {count} triangles, {(size - 84) // 50} present"
        )
    else:
        raise InputFileError(path, "not an STL file (shorter than a binary header, no 'solid' text)")
    _finite_or_fail(path, corners)
    return weld_corners(corners)


def _binary_stl_corners(path: Path, count: int) -> np.ndarray:
    records = np.fromfile(path, dtype=STL_RECORD, count=count, offset=84)
    return records["v"].reshape(-1, 3)


_ASCII_VERTEX = re.compile(rb"vertex[ \t]+([^\r\n]*)")


def _ascii_stl_corners(path: Path, text: bytes) -> np.ndarray:
    lines = _ASCII_VERTEX.findall(text)
    if not lines:
        raise InputFileError(path, "the ASCII STL holds 0 triangles; export the mesh again")
    values = _floats(path, b" ".join(lines), "ASCII STL vertex")
    if len(values) != 3 * len(lines) or len(lines) % 3:
        raise InputFileError(path, "ASCII STL vertex lines must hold 3 numbers and come 3 per facet")
    return values.reshape(-1, 3)


def _floats(path: Path, text: bytes, what: str) -> np.ndarray:
    try:
        return np.array(text.split(), dtype=np.float64)
    except ValueError:
        bad = next((t for t in text.split() if not _is_number(t)), b"?")
        raise InputFileError(
            path, f"{what} holds non-numeric text {bad[:20]!r}; the file is corrupt"
        ) from None


def _is_number(token: bytes) -> bool:
    try:
        float(token)
    except ValueError:
        return False
    return True


def fan_triangulate(starts: np.ndarray, counts: np.ndarray, indices: np.ndarray) -> np.ndarray:
    """(t, 3) int64 fan triangles of polygons ``indices[starts[i] : starts[i] + counts[i]]``."""
    counts = np.asarray(counts, dtype=np.int64)
    fans = np.maximum(counts - 2, 0)
    owner = np.repeat(np.arange(len(counts)), fans)
    step = np.arange(len(owner)) - np.repeat(np.cumsum(fans) - fans, fans)
    base = np.asarray(starts, dtype=np.int64)[owner]
    return np.stack([indices[base], indices[base + step + 1], indices[base + step + 2]], axis=1)


def _polygon_lines(path: Path, lines: list[bytes], what: str) -> np.ndarray:
    """Triangles of text polygon rows ``k i0 i1 ... i(k-1) [extra]`` (OFF, ASCII PLY)."""
    if not lines:
        return np.zeros((0, 3), dtype=np.int64)
    tokens = b" ; ".join(lines).split()
    words = np.array(tokens)
    marker = words == b";"
    line_of = np.cumsum(marker)
    numbers = words[~marker]
    line_of = line_of[~marker]
    try:
        values = numbers.astype(np.int64)
    except ValueError:
        raise InputFileError(path, f"{what} rows hold non-integer text; the file is corrupt") from None
    starts = np.flatnonzero(np.r_[True, line_of[1:] != line_of[:-1]])
    counts = values[starts]
    lengths = np.diff(np.r_[starts, len(values)]) - 1
    if np.any(counts < 3) or np.any(counts > lengths):
        raise InputFileError(path, f"{what} rows need a vertex count >= 3 followed by that many indices")
    return fan_triangulate(starts + 1, counts, values)


def _checked_faces(path: Path, faces: np.ndarray, n_vertices: int) -> np.ndarray:
    if len(faces) == 0:
        raise InputFileError(path, "the mesh holds 0 faces; export it again")
    if faces.min() < 0 or faces.max() >= n_vertices:
        raise InputFileError(
            path,
            f"faces index vertices {faces.min()}..{faces.max()} but only {n_vertices} exist; file is corrupt",
        )
    return faces.astype(np.int32)


def read_off(path: str | Path, max_bytes: int = MAX_FILE_BYTES) -> MeshArrays:
    """Vertices and fan-triangulated faces of an ASCII OFF file."""
    path = Path(path)
    text = re.sub(rb"#[^\n]*", b"", _read_bytes(path, max_bytes))
    lines = [line for line in text.splitlines() if line.strip()]
    if not lines or not lines[0].strip().upper().endswith(b"OFF"):
        raise InputFileError(path, "not an OFF file (first line must be 'OFF')")
    first = lines[0].split()[1:] if len(lines[0].split()) > 1 else []
    counts_line, body = (
        (first, lines[1:]) if first else (lines[1].split() if len(lines) > 1 else [], lines[2:])
    )
    try:
        n_vertices, n_faces = int(counts_line[0]), int(counts_line[1])
    except (IndexError, ValueError):
        raise InputFileError(path, "OFF header must give vertex and face counts") from None
    if len(body) < n_vertices + n_faces:
        raise InputFileError(path, f"truncated OFF: expects {n_vertices} vertices and {n_faces} faces")
    vertex_rows = body[:n_vertices]
    values = _floats(path, b" ".join(row for row in vertex_rows), "OFF vertex")
    if len(values) != 3 * n_vertices:
        raise InputFileError(path, "OFF vertex rows must hold exactly 3 coordinates")
    vertices = values.reshape(-1, 3)
    _finite_or_fail(path, vertices)
    faces = _polygon_lines(path, body[n_vertices : n_vertices + n_faces], "OFF face")
    return MeshArrays(vertices, _checked_faces(path, faces, n_vertices), {}, None)


_OBJ_VERTEX = re.compile(rb"(?m)^v[ \t]+([^\r\n]*)")
_OBJ_FACE = re.compile(rb"(?m)^f[ \t]+([^\r\n]*)")
_OBJ_SLASH = re.compile(rb"/[^\s]*")


def read_obj(path: str | Path, max_bytes: int = MAX_FILE_BYTES) -> MeshArrays:
    """Vertices and fan-triangulated faces of a Wavefront OBJ (``v`` / ``f`` records)."""
    path = Path(path)
    text = _read_bytes(path, max_bytes)
    vertex_rows = _OBJ_VERTEX.findall(text)
    if not vertex_rows:
        raise InputFileError(path, "no 'v' vertex records; not an OBJ mesh")
    width = len(vertex_rows[0].split())
    values = _floats(path, b" ".join(vertex_rows), "OBJ vertex")
    if width not in (3, 4, 6, 7) or len(values) != width * len(vertex_rows):
        raise InputFileError(path, "OBJ 'v' records must all hold 3 coordinates (optionally w or r g b)")
    table = values.reshape(len(vertex_rows), width)
    vertices = table[:, :3]
    _finite_or_fail(path, vertices)
    colors = None
    if width in (6, 7):
        rgb = table[:, -3:]
        colors = np.clip(np.rint(rgb * 255 if rgb.max() <= 1.0 else rgb), 0, 255).astype(np.uint8)
    face_rows = _OBJ_FACE.findall(text)
    words = np.array(_OBJ_SLASH.sub(b"", b" f ".join(face_rows)).split()) if face_rows else np.zeros(0, "S1")
    marker = words == b"f"
    try:
        indices = words[~marker].astype(np.int64)
    except ValueError:
        raise InputFileError(path, "OBJ 'f' records hold non-integer indices; the file is corrupt") from None
    line_of = np.cumsum(marker)[~marker]
    starts = np.flatnonzero(np.r_[True, line_of[1:] != line_of[:-1]]) if len(indices) else np.zeros(0, int)
    counts = np.diff(np.r_[starts, len(indices)])
    if np.any(counts < 3):
        raise InputFileError(path, "an OBJ face has fewer than 3 vertices; the file is corrupt")
    indices = np.where(indices < 0, indices + len(vertices), indices - 1)
    faces = fan_triangulate(starts, counts, indices)
    return MeshArrays(vertices, _checked_faces(path, faces, len(vertices)), {}, colors)


_PLY_TYPES = {
    "char": "i1",
    "int8": "i1",
    "uchar": "u1",
    "uint8": "u1",
    "short": "i2",
    "int16": "i2",
    "ushort": "u2",
    "uint16": "u2",
    "int": "i4",
    "int32": "i4",
    "uint": "u4",
    "uint32": "u4",
    "float": "f4",
    "float32": "f4",
    "double": "f8",
    "float64": "f8",
}


class _PlyElement(NamedTuple):
    name: str
    count: int
    properties: list[tuple[str, str, str | None]]  # (name, value type, list count type or None)


def _ply_header(path: Path, data: bytes) -> tuple[str, list[_PlyElement], int]:
    end = data.find(b"end_header")
    if not data.startswith(b"ply") or end < 0:
        raise InputFileError(path, "not a PLY file (no 'ply' magic or no 'end_header')")
    body_start = data.index(b"\n", end) + 1 if b"\n" in data[end:] else len(data)
    fmt, elements = "", []
    for line in data[:end].decode("ascii", "replace").splitlines()[1:]:
        words = line.split()
        if not words or words[0] in ("comment", "obj_info"):
            continue
        try:
            if words[0] == "format":
                fmt = words[1]
            elif words[0] == "element":
                elements.append(_PlyElement(words[1], int(words[2]), []))
            elif words[0] == "property" and words[1] == "list":
                elements[-1].properties.append((words[4], _PLY_TYPES[words[3]], _PLY_TYPES[words[2]]))
            elif words[0] == "property":
                elements[-1].properties.append((words[2], _PLY_TYPES[words[1]], None))
        except (IndexError, KeyError, ValueError):
            raise InputFileError(path, f"bad PLY header line {line.strip()!r}") from None
    if fmt not in ("ascii", "binary_little_endian", "binary_big_endian"):
        raise InputFileError(path, f"unknown PLY format {fmt!r}")
    return fmt, elements, body_start


def read_ply(path: str | Path, max_bytes: int = MAX_FILE_BYTES) -> MeshArrays:
    """Vertices, triangles, per-vertex scalars and RGB colours of an ASCII or binary PLY.

    Binary face lists must all have the same length (triangles, or all quads); ASCII
    polygons of any length are fan-triangulated. Scalar vertex properties other than
    x, y, z, normals and colours become ``vertex_scalars``.
    """
    path = Path(path)
    data = _read_bytes(path, max_bytes)
    fmt, elements, offset = _ply_header(path, data)
    names = [e.name for e in elements]
    if "vertex" not in names or "face" not in names:
        raise InputFileError(path, "a PLY mesh needs 'vertex' and 'face' elements")
    if fmt == "ascii":
        tables = _ply_ascii(path, data[offset:], elements)
    else:
        tables = _ply_binary(path, data, offset, elements, "<" if fmt == "binary_little_endian" else ">")
    vertex_table, faces = tables["vertex"], tables["face"]
    try:
        vertices = np.stack([vertex_table[k] for k in "xyz"], axis=1).astype(np.float64)
    except (KeyError, ValueError):
        raise InputFileError(path, "PLY vertices need x, y and z properties") from None
    _finite_or_fail(path, vertices)
    skip = {"x", "y", "z", "nx", "ny", "nz", "red", "green", "blue", "alpha"}
    scalars = {k: np.asarray(v, dtype=np.float64) for k, v in vertex_table.items() if k not in skip}
    colors = None
    if all(k in vertex_table for k in ("red", "green", "blue")):
        colors = np.stack([vertex_table[k] for k in ("red", "green", "blue")], axis=1).astype(np.uint8)
    return MeshArrays(vertices, _checked_faces(path, faces, len(vertices)), scalars, colors)


def _ply_ascii(path: Path, body: bytes, elements: list[_PlyElement]) -> dict:
    lines = [line for line in body.splitlines() if line.strip()]
    out: dict = {}
    row = 0
    for element in elements:
        rows = lines[row : row + element.count]
        if len(rows) < element.count:
            raise InputFileError(path, f"truncated PLY: {element.name} expects {element.count} rows")
        row += element.count
        if element.name == "vertex":
            scalar_props = [p for p in element.properties if p[2] is None]
            values = _floats(path, b" ".join(rows), "PLY vertex")
            if len(values) != len(scalar_props) * element.count:
                raise InputFileError(path, "PLY vertex rows do not match the header's properties")
            table = values.reshape(element.count, len(scalar_props))
            out["vertex"] = {p[0]: table[:, i] for i, p in enumerate(scalar_props)}
        elif element.name == "face":
            out["face"] = _polygon_lines(path, rows, "PLY face")
    return out


def _ply_binary(path: Path, data: bytes, offset: int, elements: list[_PlyElement], endian: str) -> dict:
    out: dict = {}
    for element in elements:
        fields = []
        for name, value_type, count_type in element.properties:
            if count_type is None:
                fields.append((name, endian + value_type))
            else:
                if offset >= len(data):
                    raise InputFileError(path, f"truncated PLY: no data for {element.name}")
                width = (
                    int(np.frombuffer(data, endian + count_type, count=1, offset=offset)[0])
                    if element.count
                    else 3
                )
                fields.append((name + "#count", endian + count_type))
                fields.append((name, endian + value_type, (width,)))
        dtype = np.dtype(fields)
        if offset + dtype.itemsize * element.count > len(data):
            raise InputFileError(path, f"truncated PLY: {element.name} needs {element.count} records")
        table = np.frombuffer(data, dtype=dtype, count=element.count, offset=offset)
        offset += dtype.itemsize * element.count
        if element.name == "vertex":
            out["vertex"] = {
                name: table[name] for name, _, count_type in element.properties if count_type is None
            }
        elif element.name == "face":
            lists = [p[0] for p in element.properties if p[2] is not None]
            key = (
                "vertex_indices"
                if "vertex_indices" in lists
                else ("vertex_index" if "vertex_index" in lists else None)
            )
            if key is None:
                raise InputFileError(path, "PLY faces need a 'vertex_indices' list")
            polygons = table[key].astype(np.int64)
            if np.any(table[key + "#count"] != polygons.shape[1]) or polygons.shape[1] < 3:
                raise InputFileError(
                    path, "binary PLY with mixed polygon sizes; triangulate it before loading"
                )
            k = polygons.shape[1]
            starts = np.arange(len(polygons)) * k
            out["face"] = fan_triangulate(starts, np.full(len(polygons), k), polygons.reshape(-1))
        else:
            continue
    return out


def read_mesh(path: str | Path, max_bytes: int = MAX_FILE_BYTES) -> MeshArrays:
    """Read any supported mesh file (by suffix: .stl, .ply, .obj, .off)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".stl":
        vertices, faces = read_stl(path, max_bytes)
        return MeshArrays(vertices, faces, {}, None)
    readers = {".ply": read_ply, ".obj": read_obj, ".off": read_off}
    if suffix not in readers:
        raise InputFileError(path, f"unsupported mesh format {suffix!r}; use one of {', '.join(SUFFIXES)}")
    return readers[suffix](path, max_bytes)


def ply_bytes(
    vertices: np.ndarray,
    faces: np.ndarray,
    vertex_scalars: dict[str, np.ndarray] | None = None,
    vertex_colors: np.ndarray | None = None,
) -> bytes:
    """Binary little-endian PLY: double x/y/z, uchar RGB, one double per scalar, int faces."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int32)
    scalars = dict(vertex_scalars or {})
    fields = [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    if vertex_colors is not None:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    fields += [(name, "<f8") for name in scalars]
    table = np.empty(len(vertices), dtype=fields)
    for i, axis in enumerate("xyz"):
        table[axis] = vertices[:, i]
    if vertex_colors is not None:
        for i, channel in enumerate(("red", "green", "blue")):
            table[channel] = np.asarray(vertex_colors)[:, i]
    for name, values in scalars.items():
        table[name] = values
    face_table = np.empty(len(faces), dtype=[("n", "u1"), ("v", "<i4", (3,))])
    face_table["n"] = 3
    face_table["v"] = faces
    kinds = {"<f8": "double", "u1": "uchar"}
    header = [
        "ply",
        "format binary_little_endian 1.0",
        "comment bonegraph",
        f"element vertex {len(vertices)}",
    ]
    header += [f"property {kinds[t]} {name}" for name, t in fields]
    header += [f"element face {len(faces)}", "property list uchar int vertex_indices", "end_header"]
    return ("\n".join(header) + "\n").encode("ascii") + table.tobytes() + face_table.tobytes()
