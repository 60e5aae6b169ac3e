"""geometry/broadphase.py — candidate face pairs between two meshes (boxes + uniform cell grid).

1. The intersection bounding box (IBB) of the two meshes' boxes (grown by ``margin_mm``):
   only faces whose boxes touch it can meet the other mesh.
2. A uniform grid over the IBB with cells about ``cell_factor`` x the mean edge length; mesh A's
   faces are bucketed by the cells their boxes cover (counting sort).
3. Every face of B visits the cells its box covers and pairs with the A faces there whose boxes
   overlap its own. A pair is emitted only in the cell holding the low corner of the two boxes'
   overlap, so each pair appears exactly once without a dedup pass.

All loops are numba kernels (``cache=True``; the pair pass runs in parallel over B's faces).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

MAX_CELLS = 1 << 23  # grid size cap (~8M cells, 32 MB of int32 offsets)


@dataclass(frozen=True)
class Broadphase:
    """Candidate pairs ``pairs`` (k, 2) int32 (face of A, face of B), plus how they were found.

    ``faces_in_box_a`` / ``_b``: faces whose box touches the IBB; ``cell_size_mm``; ``grid``
    (3,) cell counts.
    """

    pairs: np.ndarray
    faces_in_box_a: int
    faces_in_box_b: int
    cell_size_mm: float
    grid: tuple[int, int, int]


@nb.njit(cache=True, parallel=True)
def face_boxes(vertices, faces, margin):
    """(m, 6) float64 per-face boxes [min xyz, max xyz] grown by ``margin`` mm."""
    boxes = np.empty((len(faces), 6))
    for f in nb.prange(len(faces)):
        for d in range(3):
            a = vertices[faces[f, 0], d]
            b = vertices[faces[f, 1], d]
            c = vertices[faces[f, 2], d]
            boxes[f, d] = min(a, b, c) - margin
            boxes[f, d + 3] = max(a, b, c) + margin
    return boxes


@nb.njit(cache=True)
def _faces_touching(boxes, lo, hi):
    """Indices (int32) of the boxes that overlap the box [lo, hi]."""
    keep = np.empty(len(boxes), dtype=np.int32)
    n = 0
    for f in range(len(boxes)):
        if (
            boxes[f, 0] <= hi[0]
            and boxes[f, 3] >= lo[0]
            and boxes[f, 1] <= hi[1]
            and boxes[f, 4] >= lo[1]
            and boxes[f, 2] <= hi[2]
            and boxes[f, 5] >= lo[2]
        ):
            keep[n] = f
            n += 1
    return keep[:n]


@nb.njit(cache=True, inline="always")
def _cell(value, origin, inverse, count):
    c = int((value - origin) * inverse)
    return min(max(c, 0), count - 1)


@nb.njit(cache=True)
def _bucket(boxes, ids, origin, inverse, dims):
    """Counting sort of faces ``ids`` into the cells their boxes cover: (start, members)."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    start = np.zeros(nx * ny * nz + 1, dtype=np.int64)
    for f in ids:
        x0, x1 = _cell(boxes[f, 0], origin[0], inverse, nx), _cell(boxes[f, 3], origin[0], inverse, nx)
        y0, y1 = _cell(boxes[f, 1], origin[1], inverse, ny), _cell(boxes[f, 4], origin[1], inverse, ny)
        z0, z1 = _cell(boxes[f, 2], origin[2], inverse, nz), _cell(boxes[f, 5], origin[2], inverse, nz)
        for x in range(x0, x1 + 1):
            for y in range(y0, y1 + 1):
                for z in range(z0, z1 + 1):
                    start[(x * ny + y) * nz + z + 1] += 1
    for c in range(1, len(start)):
        start[c] += start[c - 1]
    fill = start[:-1].copy()
    members = np.empty(start[-1], dtype=np.int32)
    for f in ids:
        x0, x1 = _cell(boxes[f, 0], origin[0], inverse, nx), _cell(boxes[f, 3], origin[0], inverse, nx)
        y0, y1 = _cell(boxes[f, 1], origin[1], inverse, ny), _cell(boxes[f, 4], origin[1], inverse, ny)
        z0, z1 = _cell(boxes[f, 2], origin[2], inverse, nz), _cell(boxes[f, 5], origin[2], inverse, nz)
        for x in range(x0, x1 + 1):
            for y in range(y0, y1 + 1):
                for z in range(z0, z1 + 1):
                    c = (x * ny + y) * nz + z
                    members[fill[c]] = f
                    fill[c] += 1
    return start, members


@nb.njit(cache=True)
def _visit(boxes_a, boxes_b, fb, start, members, origin, inverse, dims, out, offset):
    """Pairs of B face ``fb`` with the A faces sharing its cells (count only if ``out`` empty)."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    x0, x1 = _cell(boxes_b[fb, 0], origin[0], inverse, nx), _cell(boxes_b[fb, 3], origin[0], inverse, nx)
    y0, y1 = _cell(boxes_b[fb, 1], origin[1], inverse, ny), _cell(boxes_b[fb, 4], origin[1], inverse, ny)
    z0, z1 = _cell(boxes_b[fb, 2], origin[2], inverse, nz), _cell(boxes_b[fb, 5], origin[2], inverse, nz)
    n = 0
    for x in range(x0, x1 + 1):
        for y in range(y0, y1 + 1):
            for z in range(z0, z1 + 1):
                c = (x * ny + y) * nz + z
                for k in range(start[c], start[c + 1]):
                    fa = members[k]
                    if (
                        boxes_a[fa, 0] > boxes_b[fb, 3]
                        or boxes_a[fa, 3] < boxes_b[fb, 0]
                        or boxes_a[fa, 1] > boxes_b[fb, 4]
                        or boxes_a[fa, 4] < boxes_b[fb, 1]
                        or boxes_a[fa, 2] > boxes_b[fb, 5]
                        or boxes_a[fa, 5] < boxes_b[fb, 2]
                    ):
                        continue
                    # report the pair once: in the cell of the overlap box's low corner
                    if (
                        _cell(max(boxes_a[fa, 0], boxes_b[fb, 0]), origin[0], inverse, nx) != x
                        or _cell(max(boxes_a[fa, 1], boxes_b[fb, 1]), origin[1], inverse, ny) != y
                        or _cell(max(boxes_a[fa, 2], boxes_b[fb, 2]), origin[2], inverse, nz) != z
                    ):
                        continue
                    if len(out):
                        out[offset + n, 0] = fa
                        out[offset + n, 1] = fb
                    n += 1
    return n


@nb.njit(cache=True, parallel=True)
def _pairs(boxes_a, boxes_b, ids_b, start, members, origin, inverse, dims):
    counts = np.zeros(len(ids_b) + 1, dtype=np.int64)
    none = np.empty((0, 2), dtype=np.int32)
    for i in nb.prange(len(ids_b)):
        counts[i + 1] = _visit(boxes_a, boxes_b, ids_b[i], start, members, origin, inverse, dims, none, 0)
    for i in range(1, len(counts)):
        counts[i] += counts[i - 1]
    out = np.empty((counts[-1], 2), dtype=np.int32)
    for i in nb.prange(len(ids_b)):
        _visit(boxes_a, boxes_b, ids_b[i], start, members, origin, inverse, dims, out, counts[i])
    return out


def mean_edge_length(vertices: np.ndarray, faces: np.ndarray, sample: int = 20000) -> float:
    """Mean edge length (mm) over up to ``sample`` evenly spaced faces."""
    step = max(1, len(faces) // sample)
    tri = vertices[faces[::step]]
    return float(np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).mean())


def candidate_pairs(
    va: np.ndarray,
    fa: np.ndarray,
    vb: np.ndarray,
    fb: np.ndarray,
    margin_mm: float = 0.0,
    cell_factor: float = 1.5,
) -> Broadphase:
    """Face pairs of mesh A (``va`` (na, 3) float64 mm, ``fa`` (ma, 3) int32) and mesh B whose
    boxes (grown by ``margin_mm``) overlap; each pair once, sorted by B face then cell."""
    va, vb = np.ascontiguousarray(va, dtype=np.float64), np.ascontiguousarray(vb, dtype=np.float64)
    fa, fb = np.ascontiguousarray(fa, dtype=np.int32), np.ascontiguousarray(fb, dtype=np.int32)
    empty = Broadphase(np.zeros((0, 2), dtype=np.int32), 0, 0, 0.0, (0, 0, 0))
    if len(fa) == 0 or len(fb) == 0:
        return empty
    half = 0.5 * margin_mm  # each box grows by half: boxes within margin_mm overlap
    lo = np.maximum(va.min(axis=0), vb.min(axis=0)) - margin_mm
    hi = np.minimum(va.max(axis=0), vb.max(axis=0)) + margin_mm
    if np.any(lo > hi):
        return empty
    boxes_a, boxes_b = face_boxes(va, fa, half), face_boxes(vb, fb, half)
    ids_a, ids_b = _faces_touching(boxes_a, lo, hi), _faces_touching(boxes_b, lo, hi)
    if len(ids_a) == 0 or len(ids_b) == 0:
        return Broadphase(empty.pairs, len(ids_a), len(ids_b), 0.0, (0, 0, 0))
    edge = 0.5 * (mean_edge_length(va, fa[ids_a]) + mean_edge_length(vb, fb[ids_b]))
    extent = np.maximum(hi - lo, 1e-9)
    cell = max(cell_factor * edge + margin_mm, float(np.cbrt(np.prod(extent) / MAX_CELLS)), 1e-9)
    dims = np.maximum(np.ceil(extent / cell).astype(np.int64), 1)
    start, members = _bucket(boxes_a, ids_a, lo, 1.0 / cell, dims)
    pairs = _pairs(boxes_a, boxes_b, ids_b, start, members, lo, 1.0 / cell, dims)
    return Broadphase(pairs, len(ids_a), len(ids_b), cell, (int(dims[0]), int(dims[1]), int(dims[2])))
