"""geometry/spatial/face_gaps.py — exact distances between nearby triangles of two meshes.

The removal methods test vertices and edge midpoints against the other fragment; two long
edges can still pass each other nearer than the clearance with every sample clear (a coarse
fragment's 2 mm edges beside a host's fine ones: 0.18 mm at a 0.2 mm clearance, measured).
Here every face pair whose boxes come within the clearance (``broadphase.candidate_pairs``)
gets its exact distance: 0 if they cross (``tri_tri``'s exact test), else the smallest of its
6 corner–triangle and 9 edge–edge distances (float64, serial numba kernel; a pair whose
corners all lie beyond the other's plane by the limit is skipped first), with the closest
points' direction and the corners that carry them (the corner, the two ends of an edge, or the
nearest feature of a triangle).
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from bonegraph.geometry.spatial.broadphase import candidate_pairs
from bonegraph.geometry.spatial.kernel_arrays import COORDS, F8, FACES, I8, array_type, coords, indices
from bonegraph.geometry.spatial.kernels import kernel
from bonegraph.geometry.spatial.signed_distance import FEATURE_EDGE, FEATURE_INSIDE, closest_on_triangle
from bonegraph.geometry.spatial.tri_tri import triangle_pair_intersects


@nb.njit(cache=True, nogil=True, inline="always")
def _clamp01(value):
    return min(max(value, 0.0), 1.0)


@nb.njit(cache=True, nogil=True)
def segment_segment(p0, p1, q0, q1):
    """``(squared distance mm², s, t)`` between the segments ``p0 p1`` and ``q0 q1`` (each (3,)
    mm), closest at ``p0 + s (p1 − p0)`` and ``q0 + t (q1 − q0)`` (Ericson's clamped solve,
    degenerate segments answered by their points)."""
    d1x, d1y, d1z = p1[0] - p0[0], p1[1] - p0[1], p1[2] - p0[2]
    d2x, d2y, d2z = q1[0] - q0[0], q1[1] - q0[1], q1[2] - q0[2]
    rx, ry, rz = p0[0] - q0[0], p0[1] - q0[1], p0[2] - q0[2]
    a = d1x * d1x + d1y * d1y + d1z * d1z
    e = d2x * d2x + d2y * d2y + d2z * d2z
    f = d2x * rx + d2y * ry + d2z * rz
    tiny = 1e-30
    if a <= tiny and e <= tiny:
        s, t = 0.0, 0.0
    elif a <= tiny:
        s, t = 0.0, _clamp01(f / e)
    else:
        c = d1x * rx + d1y * ry + d1z * rz
        if e <= tiny:
            s, t = _clamp01(-c / a), 0.0
        else:
            b = d1x * d2x + d1y * d2y + d1z * d2z
            denominator = a * e - b * b
            s = _clamp01((b * f - c * e) / denominator) if denominator > tiny else 0.0
            t = (b * s + f) / e
            if t < 0.0:
                s, t = _clamp01(-c / a), 0.0
            elif t > 1.0:
                s, t = _clamp01((b - c) / a), 1.0
    gx = rx + d1x * s - d2x * t
    gy = ry + d1y * s - d2y * t
    gz = rz + d1z * s - d2z * t
    return gx * gx + gy * gy + gz * gz, s, t


@nb.njit(cache=True, nogil=True)
def _feature_corners(feature, out, row):
    """Mark in ``out[row]`` (3,) bool the triangle corners of a ``closest_on_triangle`` feature."""
    if feature < FEATURE_EDGE:
        out[row, feature] = True
    elif feature < FEATURE_INSIDE:
        out[row, feature - FEATURE_EDGE] = True
        out[row, (feature - FEATURE_EDGE + 1) % 3] = True
    else:
        out[row, 0], out[row, 1], out[row, 2] = True, True, True


@nb.njit(cache=True, nogil=True)
def _beyond_plane(v, t, w, u, limit):
    """True when the corners of triangle ``u`` of ``w`` all lie farther than ``limit`` mm on one
    side of the plane of triangle ``t`` of ``v`` (then the two triangles are farther apart)."""
    ox, oy, oz = v[t[0], 0], v[t[0], 1], v[t[0], 2]
    e1x, e1y, e1z = v[t[1], 0] - ox, v[t[1], 1] - oy, v[t[1], 2] - oz
    e2x, e2y, e2z = v[t[2], 0] - ox, v[t[2], 1] - oy, v[t[2], 2] - oz
    nx, ny, nz = e1y * e2z - e1z * e2y, e1z * e2x - e1x * e2z, e1x * e2y - e1y * e2x
    length = np.sqrt(nx * nx + ny * ny + nz * nz)
    if length == 0.0:
        return False
    low, high = np.inf, -np.inf
    for c in range(3):
        d = ((w[u[c], 0] - ox) * nx + (w[u[c], 1] - oy) * ny + (w[u[c], 2] - oz) * nz) / length
        low, high = min(low, d), max(high, d)
    return low > limit or high < -limit


@kernel(COORDS, FACES, COORDS, FACES, array_type(I8, 2), F8)
def _pair_gaps(va, fa, vb, fb, pairs, limit):
    """Per face pair (k, 2): distance mm (``inf`` where a plane of one shows it is farther than
    ``limit``, 0 where they cross or touch), unit direction from B's closest point to A's
    (k, 3; zero at distance 0), and the (k, 3) bool corners of each face that carry the closest
    points (all six for crossing faces)."""
    k = len(pairs)
    gap = np.full(k, np.inf)
    direction = np.zeros((k, 3))
    corners_a = np.zeros((k, 3), dtype=np.bool_)
    corners_b = np.zeros((k, 3), dtype=np.bool_)
    t1, t2 = np.empty((3, 3)), np.empty((3, 3))
    for row in range(k):
        ta, tb = fa[pairs[row, 0]], fb[pairs[row, 1]]
        if _beyond_plane(vb, tb, va, ta, limit) or _beyond_plane(va, ta, vb, tb, limit):
            continue
        for c in range(3):
            for d in range(3):
                t1[c, d], t2[c, d] = va[ta[c], d], vb[tb[c], d]
        if triangle_pair_intersects(t1, t2, 0.0)[0]:  # crossing or touching: distance 0
            gap[row] = 0.0
            corners_a[row, :], corners_b[row, :] = True, True
            continue
        best, kind, ia, ib, feature = np.inf, 0, 0, 0, 0
        px = py = pz = qx = qy = qz = 0.0
        for c in range(3):  # corners of A against triangle B, then corners of B against triangle A
            d2, cx, cy, cz, f = closest_on_triangle(va[ta[c]], vb, tb[0], tb[1], tb[2])
            if d2 < best:
                best, kind, ia, feature = d2, 0, c, f
                px, py, pz, qx, qy, qz = va[ta[c], 0], va[ta[c], 1], va[ta[c], 2], cx, cy, cz
            d2, cx, cy, cz, f = closest_on_triangle(vb[tb[c]], va, ta[0], ta[1], ta[2])
            if d2 < best:
                best, kind, ib, feature = d2, 1, c, f
                px, py, pz, qx, qy, qz = cx, cy, cz, vb[tb[c], 0], vb[tb[c], 1], vb[tb[c], 2]
        for i in range(3):  # edge i of A against edge j of B
            for j in range(3):
                a0, a1 = va[ta[i]], va[ta[(i + 1) % 3]]
                b0, b1 = vb[tb[j]], vb[tb[(j + 1) % 3]]
                d2, s, t = segment_segment(a0, a1, b0, b1)
                if d2 < best:
                    best, kind, ia, ib = d2, 2, i, j
                    px, py, pz = a0[0] + s * (a1[0] - a0[0]), a0[1] + s * (a1[1] - a0[1]), a0[2] + s * (a1[2] - a0[2])
                    qx, qy, qz = b0[0] + t * (b1[0] - b0[0]), b0[1] + t * (b1[1] - b0[1]), b0[2] + t * (b1[2] - b0[2])
        gap[row] = np.sqrt(best)
        if gap[row] > 0.0:
            direction[row, 0] = (px - qx) / gap[row]
            direction[row, 1] = (py - qy) / gap[row]
            direction[row, 2] = (pz - qz) / gap[row]
        if kind == 0:
            corners_a[row, ia] = True
            _feature_corners(feature, corners_b, row)
        elif kind == 1:
            corners_b[row, ib] = True
            _feature_corners(feature, corners_a, row)
        else:
            corners_a[row, ia], corners_a[row, (ia + 1) % 3] = True, True
            corners_b[row, ib], corners_b[row, (ib + 1) % 3] = True, True
    return gap, direction, corners_a, corners_b


@dataclass(frozen=True)
class FaceGaps:
    """Face pairs of A and B nearer than the limit: ``faces`` (k, 2) (face of A, face of B),
    ``gap`` (k,) mm, ``direction`` (k, 3) unit from B's closest point to A's (zero where they
    touch), ``corners_a`` / ``corners_b`` (k, 3) bool the corners of each face that carry the
    closest points."""

    faces: np.ndarray
    gap: np.ndarray
    direction: np.ndarray
    corners_a: np.ndarray
    corners_b: np.ndarray

    def vertices(self, faces_a: np.ndarray, faces_b: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(rows_a, ids_a, rows_b, ids_b)`` flattened: the pair row and vertex id of every
        carrying corner of A's faces ``faces_a`` (m, 3), then of B's."""
        rows_a, corner_a = np.nonzero(self.corners_a)
        rows_b, corner_b = np.nonzero(self.corners_b)
        ids_a = faces_a[self.faces[rows_a, 0], corner_a]
        ids_b = faces_b[self.faces[rows_b, 1], corner_b]
        return rows_a, ids_a, rows_b, ids_b


def face_gaps(va: np.ndarray, fa: np.ndarray, vb: np.ndarray, fb: np.ndarray, limit_mm: float) -> FaceGaps:
    """Every face pair of A (``va`` (na, 3) mm, ``fa`` (ma, 3)) and B nearer than ``limit_mm``,
    with its exact distance (see the module doc)."""
    va, vb, fa, fb = coords(va), coords(vb), indices(fa), indices(fb)
    pairs = candidate_pairs(va, fa, vb, fb, margin_mm=limit_mm).pairs.astype(np.int64)
    gap, direction, corners_a, corners_b = _pair_gaps(va, fa, vb, fb, pairs, limit_mm)
    near = gap < limit_mm
    return FaceGaps(pairs[near], gap[near], direction[near], corners_a[near], corners_b[near])
