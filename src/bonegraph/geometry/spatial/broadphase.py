"""geometry/spatial/broadphase.py — candidate face pairs between two meshes (boxes + uniform cell grid).

1. The intersection bounding box (IBB) of the two meshes' boxes (grown by ``margin_mm``):
   only faces whose boxes touch it can meet the other mesh.
2. A uniform grid over the IBB with cells about ``cell_factor`` x the mean edge length; mesh A's
   faces are bucketed by the cells their boxes cover (counting sort).
3. Every face of B visits the cells its box covers and pairs with the A faces there whose boxes
   overlap its own. A pair is emitted only in the cell holding the low corner of the two boxes'
   overlap, so each pair appears exactly once without a dedup pass.

All loops are serial numba kernels (``cache=True, nogil=True``: fragment pairs run in threads).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from bonegraph.geometry.spatial.kernel_arrays import COORDS, F8, FACES, I8, IDS, array_type, coords, indices
from bonegraph.geometry.spatial.kernels import kernel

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


def vertex_bounds(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(lo (3,), hi (3,)) float64 bounding box of ``vertices`` (n, 3) (numpy: a kernel of its own
    would cost a compile and a cache load per process for a sub-millisecond reduction)."""
    columns = [vertices[:, d] for d in range(3)]  # per column: 20x faster than min(axis=0) on (n, 3)
    return np.array([c.min() for c in columns]), np.array([c.max() for c in columns])


@kernel(COORDS, FACES, array_type(F8, 1), array_type(F8, 1), F8)
def boxes_touching(vertices, faces, lo, hi, margin):
    """Faces whose boxes (grown by ``margin`` mm) touch the box [lo, hi], in one pass.

    Returns ``ids`` (k,) int32 and their boxes (k, 6) float64 [min xyz, max xyz].
    """
    ids = np.empty(len(faces), dtype=np.int32)
    boxes = np.empty((len(faces), 6))
    n = 0
    for f in range(len(faces)):
        inside = True
        for d in range(3):
            a = vertices[faces[f, 0], d]
            b = vertices[faces[f, 1], d]
            c = vertices[faces[f, 2], d]
            low = min(a, b, c) - margin
            high = max(a, b, c) + margin
            if low > hi[d] or high < lo[d]:
                inside = False
                break
            boxes[n, d] = low
            boxes[n, d + 3] = high
        if inside:
            ids[n] = f
            n += 1
    return ids[:n].copy(), boxes[:n].copy()


@kernel(COORDS, FACES, IDS)
def face_boxes(vertices, faces, ids):
    """(k, 6) float64 boxes [min xyz, max xyz] of the faces ``ids`` (k,) of (V, F), in one pass."""
    boxes = np.empty((len(ids), 6))
    for n in range(len(ids)):
        f = ids[n]
        for d in range(3):
            a, b, c = vertices[faces[f, 0], d], vertices[faces[f, 1], d], vertices[faces[f, 2], d]
            boxes[n, d] = min(a, b, c)
            boxes[n, d + 3] = max(a, b, c)
    return boxes


@nb.njit(cache=True, inline="always")
def cell_index(value, origin, inverse, count):
    c = int((value - origin) * inverse)
    return min(max(c, 0), count - 1)


@nb.njit(cache=True, nogil=True)
def cell_span(box, origin, inverse, nx, ny, nz):
    """First and last cell index along x, y, z covered by one box (6,) = (min xyz, max xyz)."""
    return (
        cell_index(box[0], origin[0], inverse, nx),
        cell_index(box[3], origin[0], inverse, nx),
        cell_index(box[1], origin[1], inverse, ny),
        cell_index(box[4], origin[1], inverse, ny),
        cell_index(box[2], origin[2], inverse, nz),
        cell_index(box[5], origin[2], inverse, nz),
    )


@kernel(COORDS, array_type(F8, 1), F8, array_type(I8, 1))
def bucket_boxes(boxes, origin, inverse, dims):
    """Counting sort of ``boxes`` (k, 6) into the cells they cover: (start, members)."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    start = np.zeros(nx * ny * nz + 1, dtype=np.int64)
    for f in range(len(boxes)):
        x0, x1, y0, y1, z0, z1 = cell_span(boxes[f], origin, inverse, nx, ny, nz)
        for x in range(x0, x1 + 1):
            for y in range(y0, y1 + 1):
                for z in range(z0, z1 + 1):
                    start[(x * ny + y) * nz + z + 1] += 1
    for c in range(1, len(start)):
        start[c] += start[c - 1]
    fill = start[:-1].copy()
    members = np.empty(start[-1], dtype=np.int32)
    for f in range(len(boxes)):
        x0, x1, y0, y1, z0, z1 = cell_span(boxes[f], origin, inverse, nx, ny, nz)
        for x in range(x0, x1 + 1):
            for y in range(y0, y1 + 1):
                for z in range(z0, z1 + 1):
                    c = (x * ny + y) * nz + z
                    members[fill[c]] = f
                    fill[c] += 1
    return start, members


@nb.njit(cache=True, nogil=True)
def _visit(boxes_a, boxes_b, fb, start, members, origin, inverse, dims, out, offset):
    """Pairs of B face ``fb`` with the A faces sharing its cells (count only if ``out`` empty)."""
    nx, ny, nz = dims[0], dims[1], dims[2]
    x0, x1, y0, y1, z0, z1 = cell_span(boxes_b[fb], origin, inverse, nx, ny, nz)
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
                        cell_index(max(boxes_a[fa, 0], boxes_b[fb, 0]), origin[0], inverse, nx) != x
                        or cell_index(max(boxes_a[fa, 1], boxes_b[fb, 1]), origin[1], inverse, ny) != y
                        or cell_index(max(boxes_a[fa, 2], boxes_b[fb, 2]), origin[2], inverse, nz) != z
                    ):
                        continue
                    if len(out):
                        out[offset + n, 0] = fa
                        out[offset + n, 1] = fb
                    n += 1
    return n


@kernel(COORDS, IDS, COORDS, IDS, array_type(I8, 1), IDS, array_type(F8, 1), F8, array_type(I8, 1))
def _pairs(boxes_a, ids_a, boxes_b, ids_b, start, members, origin, inverse, dims):
    """All overlapping (A, B) box pairs as (k, 2) int32 global face ids."""
    counts = np.zeros(len(boxes_b) + 1, dtype=np.int64)
    none = np.empty((0, 2), dtype=np.int32)
    for i in range(len(boxes_b)):
        # the offset is not used while counting; a variable, not the literal 0, keeps one signature
        counts[i + 1] = _visit(boxes_a, boxes_b, i, start, members, origin, inverse, dims, none, counts[i])
    for i in range(1, len(counts)):
        counts[i] += counts[i - 1]
    out = np.empty((counts[-1], 2), dtype=np.int32)
    for i in range(len(boxes_b)):
        _visit(boxes_a, boxes_b, i, start, members, origin, inverse, dims, out, counts[i])
    for k in range(len(out)):
        out[k, 0] = ids_a[out[k, 0]]
        out[k, 1] = ids_b[out[k, 1]]
    return out


@kernel(COORDS, FACES, IDS)
def mean_edge_length(vertices, faces, ids):
    """Mean edge length (mm) of the faces ``ids`` (k,) of (V, F)."""
    total = 0.0
    for f in ids:
        for c in range(3):
            a, b = faces[f, c], faces[f, (c + 1) % 3]
            total += np.sqrt(
                (vertices[a, 0] - vertices[b, 0]) ** 2
                + (vertices[a, 1] - vertices[b, 1]) ** 2
                + (vertices[a, 2] - vertices[b, 2]) ** 2
            )
    return total / max(3 * len(ids), 1)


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
    va, vb, fa, fb = coords(va), coords(vb), indices(fa), indices(fb)
    empty = Broadphase(np.zeros((0, 2), dtype=np.int32), 0, 0, 0.0, (0, 0, 0))
    if len(fa) == 0 or len(fb) == 0:
        return empty
    half = 0.5 * margin_mm  # each box grows by half: boxes within margin_mm overlap
    lo_a, hi_a = vertex_bounds(va)
    lo_b, hi_b = vertex_bounds(vb)
    lo = np.maximum(lo_a, lo_b) - margin_mm
    hi = np.minimum(hi_a, hi_b) + margin_mm
    if np.any(lo > hi):
        return empty
    ids_a, boxes_a = boxes_touching(va, fa, lo, hi, half)
    ids_b, boxes_b = boxes_touching(vb, fb, lo, hi, half)
    if len(ids_a) == 0 or len(ids_b) == 0:
        return Broadphase(empty.pairs, len(ids_a), len(ids_b), 0.0, (0, 0, 0))
    edge = 0.5 * (mean_edge_length(va, fa, indices(ids_a)) + mean_edge_length(vb, fb, indices(ids_b)))
    extent = np.maximum(hi - lo, 1e-9)
    cell = max(cell_factor * edge + margin_mm, float(np.cbrt(np.prod(extent) / MAX_CELLS)), 1e-9)
    dims = np.maximum(np.ceil(extent / cell).astype(np.int64), 1)
    start, members = bucket_boxes(coords(boxes_a), lo, 1.0 / cell, dims)
    pairs = _pairs(boxes_a, ids_a, boxes_b, ids_b, start, members, lo, 1.0 / cell, dims)
    return Broadphase(pairs, len(ids_a), len(ids_b), cell, (int(dims[0]), int(dims[1]), int(dims[2])))
