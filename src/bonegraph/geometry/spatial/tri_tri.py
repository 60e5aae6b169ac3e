"""geometry/spatial/tri_tri.py — exact-predicate triangle–triangle intersection over candidate face pairs.

Devillers–Guigue ("Fast and robust triangle-triangle overlap test using orientation
predicates", JGT 2003): every decision is the sign of a 3x3 orientation determinant, no
intermediate construction. Triangles are *closed* sets: touching at a vertex or along an edge
counts as intersecting; coplanar pairs are decided in 2D (edge crossings + containment).

``tolerance_mm`` makes touching robust: a vertex whose distance to the other triangle's plane is
at most ``tolerance_mm`` is treated as lying on that plane, so near-touching and near-coplanar
configurations are decided consistently instead of by rounding noise. With ``tolerance_mm = 0``
the plane signs are those of the float64 determinants (exact except within rounding error of
zero, i.e. only for configurations degenerate to ~1e-12 mm).

Kernels are serial numba ``@njit(cache=True, nogil=True)`` (pairs of fragments run in parallel
threads instead); the first call compiles or loads the on-disk cache.
"""

from __future__ import annotations

import numba as nb
import numpy as np

from bonegraph.geometry.spatial.kernel_arrays import B1, COORDS, F8, FACES, array_type
from bonegraph.geometry.spatial.kernels import kernel


@nb.njit(cache=True)
def _orient(ax, ay, az, bx, by, bz, cx, cy, cz, dx, dy, dz):
    """det[b-a, c-a, d-a]: > 0 when d is on the side of (a, b, c) its normal points to."""
    ux, uy, uz = bx - ax, by - ay, bz - az
    vx, vy, vz = cx - ax, cy - ay, cz - az
    wx, wy, wz = dx - ax, dy - ay, dz - az
    return wx * (uy * vz - uz * vy) + wy * (uz * vx - ux * vz) + wz * (ux * vy - uy * vx)


@nb.njit(cache=True)
def orient3d(a, b, c, d):
    return _orient(a[0], a[1], a[2], b[0], b[1], b[2], c[0], c[1], c[2], d[0], d[1], d[2])


@nb.njit(cache=True)
def _snap(value, scale):
    """Sign of a plane determinant, zero within ``scale`` (= tolerance x normal length)."""
    if value > scale:
        return 1.0
    if value < -scale:
        return -1.0
    return 0.0


@nb.njit(cache=True)
def _lone_vertex(dp, dq, dr):
    """``(rotation, flip)`` that brings the triangle (p, q, r) with plane signs ``dp``, ``dq``, ``dr``
    to Devillers–Guigue's canonical form: after rotating the corners by ``rotation`` (0: p q r,
    1: q r p, 2: r p q) the first corner is alone on its side of the other plane (or on it), and
    ``flip`` says the *other* triangle's last two corners swap so that this side is positive.
    Signs not all zero (coplanar pairs are decided in 2D)."""
    if dp > 0.0:
        if dq > 0.0:
            return 2, True
        if dr > 0.0:
            return 1, True
        return 0, False
    if dp < 0.0:
        if dq < 0.0:
            return 2, False
        if dr < 0.0:
            return 1, False
        return 0, True
    if dq < 0.0:
        if dr >= 0.0:
            return 1, True
        return 0, False
    if dq > 0.0:
        if dr > 0.0:
            return 0, True
        return 1, False
    if dr > 0.0:
        return 2, False
    return 2, True


@nb.njit(cache=True)
def _tri_tri_3d(t1, t2, d1, d2):
    """Non-coplanar closed triangles ``t1``, ``t2`` (3, 3) intersect, given the signs ``d1`` (3-tuple)
    of t1's corners against t2's plane and ``d2`` of t2's against t1's (neither all zero).

    Both triangles are brought to canonical form (``_lone_vertex``: a rotation of each, and a
    swap of the other's last two corners), then their intervals on the planes' common line
    overlap iff two orientation signs say so."""
    rot1, swap2 = _lone_vertex(d1[0], d1[1], d1[2])
    # t2's corners in the order the flip leaves them, and their signs
    b = (0, 2, 1) if swap2 else (0, 1, 2)
    rot2, swap1 = _lone_vertex(d2[b[0]], d2[b[1]], d2[b[2]])
    p1, q1, r1 = t1[rot1], t1[(rot1 + 1) % 3], t1[(rot1 + 2) % 3]
    if swap1:
        q1, r1 = r1, q1
    p2, q2, r2 = t2[b[rot2]], t2[b[(rot2 + 1) % 3]], t2[b[(rot2 + 2) % 3]]
    if orient3d(q1, p2, p1, q2) > 0.0:
        return False
    return not orient3d(p1, p2, r1, r2) > 0.0


@nb.njit(cache=True)
def _orient2d(ax, ay, bx, by, cx, cy):
    return (bx - ax) * (cy - ay) - (by - ay) * (cx - ax)


@nb.njit(cache=True)
def _sign2d(value, scale):
    if value > scale:
        return 1
    if value < -scale:
        return -1
    return 0


@nb.njit(cache=True)
def _segments_meet_2d(ax, ay, bx, by, cx, cy, dx, dy, scale):
    """Closed segments ab and cd share a point (signs zero within ``scale``)."""
    o1 = _sign2d(_orient2d(ax, ay, bx, by, cx, cy), scale)
    o2 = _sign2d(_orient2d(ax, ay, bx, by, dx, dy), scale)
    o3 = _sign2d(_orient2d(cx, cy, dx, dy, ax, ay), scale)
    o4 = _sign2d(_orient2d(cx, cy, dx, dy, bx, by), scale)
    if o1 * o2 < 0 and o3 * o4 < 0:
        return True
    if (o1 * o2 > 0) or (o3 * o4 > 0):
        return False
    # at least one endpoint is (nearly) on the other segment's line: check boxes
    return (
        min(ax, bx) <= max(cx, dx)
        and min(cx, dx) <= max(ax, bx)
        and min(ay, by) <= max(cy, dy)
        and min(cy, dy) <= max(ay, by)
    )


@nb.njit(cache=True)
def _point_in_triangle_2d(px, py, ax, ay, bx, by, cx, cy, scale):
    s1 = _sign2d(_orient2d(ax, ay, bx, by, px, py), scale)
    s2 = _sign2d(_orient2d(bx, by, cx, cy, px, py), scale)
    s3 = _sign2d(_orient2d(cx, cy, ax, ay, px, py), scale)
    has_neg = s1 < 0 or s2 < 0 or s3 < 0
    has_pos = s1 > 0 or s2 > 0 or s3 > 0
    return not (has_neg and has_pos)


@nb.njit(cache=True)
def _coplanar_2d(t1, t2, normal, scale):
    """Coplanar closed triangles overlap: project on the plane dropping normal's largest axis."""
    nx, ny, nz = abs(normal[0]), abs(normal[1]), abs(normal[2])
    if nx >= ny and nx >= nz:
        i, j = 1, 2
    elif ny >= nz:
        i, j = 0, 2
    else:
        i, j = 0, 1
    for e in range(3):
        a, b = t1[e], t1[(e + 1) % 3]
        for f in range(3):
            c, d = t2[f], t2[(f + 1) % 3]
            if _segments_meet_2d(a[i], a[j], b[i], b[j], c[i], c[j], d[i], d[j], scale):
                return True
    if _point_in_triangle_2d(
        t1[0][i], t1[0][j], t2[0][i], t2[0][j], t2[1][i], t2[1][j], t2[2][i], t2[2][j], scale
    ):
        return True
    return _point_in_triangle_2d(
        t2[0][i], t2[0][j], t1[0][i], t1[0][j], t1[1][i], t1[1][j], t1[2][i], t1[2][j], scale
    )


@nb.njit(cache=True)
def _normal(a, b, c):
    """(b - a) x (c - a) as a 3-tuple (scalars: no array to allocate per pair)."""
    ux, uy, uz = b[0] - a[0], b[1] - a[1], b[2] - a[2]
    vx, vy, vz = c[0] - a[0], c[1] - a[1], c[2] - a[2]
    return uy * vz - uz * vy, uz * vx - ux * vz, ux * vy - uy * vx


@nb.njit(cache=True)
def _sq_norm(n):
    return n[0] * n[0] + n[1] * n[1] + n[2] * n[2]


@nb.njit(cache=True)
def triangle_pair_intersects(t1, t2, tolerance):
    """(hit, coplanar) for closed triangles ``t1``, ``t2`` (3, 3) float64 mm."""
    p1, q1, r1 = t1[0], t1[1], t1[2]
    p2, q2, r2 = t2[0], t2[1], t2[2]
    n2 = _normal(p2, q2, r2)
    scale2 = tolerance * np.sqrt(_sq_norm(n2))
    dp1 = _snap(orient3d(p2, q2, r2, p1), scale2)
    dq1 = _snap(orient3d(p2, q2, r2, q1), scale2)
    dr1 = _snap(orient3d(p2, q2, r2, r1), scale2)
    if dp1 * dq1 > 0.0 and dp1 * dr1 > 0.0:
        return False, False
    n1 = _normal(p1, q1, r1)
    scale1 = tolerance * np.sqrt(_sq_norm(n1))
    dp2 = _snap(orient3d(p1, q1, r1, p2), scale1)
    dq2 = _snap(orient3d(p1, q1, r1, q2), scale1)
    dr2 = _snap(orient3d(p1, q1, r1, r2), scale1)
    if dp2 * dq2 > 0.0 and dp2 * dr2 > 0.0:
        return False, False
    if (dp1 == 0.0 and dq1 == 0.0 and dr1 == 0.0) or (dp2 == 0.0 and dq2 == 0.0 and dr2 == 0.0):
        # tolerance in the 2D test: orient2d is an area, so scale by the longest edge
        scale = tolerance * np.sqrt(max(_sq_len(p1, q1), _sq_len(q1, r1), _sq_len(r1, p1)))
        return _coplanar_2d(t1, t2, n1 if _sq_norm(n1) >= _sq_norm(n2) else n2, scale), True
    return _tri_tri_3d(t1, t2, (dp1, dq1, dr1), (dp2, dq2, dr2)), False


@nb.njit(cache=True)
def _sq_len(a, b):
    return (a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2 + (a[2] - b[2]) ** 2


@kernel(COORDS, FACES, COORDS, FACES, FACES, F8, array_type(B1, 1, False), array_type(B1, 1, False))
def _test_pairs(va, fa, vb, fb, pairs, tolerance, hit, coplanar):
    t1 = np.empty((3, 3))
    t2 = np.empty((3, 3))
    for k in range(len(pairs)):
        ia, ib = pairs[k, 0], pairs[k, 1]
        for c in range(3):
            for d in range(3):
                t1[c, d] = va[fa[ia, c], d]
                t2[c, d] = vb[fb[ib, c], d]
        h, cp = triangle_pair_intersects(t1, t2, tolerance)
        hit[k] = h
        coplanar[k] = cp


def triangles_intersect(
    va: np.ndarray,
    fa: np.ndarray,
    vb: np.ndarray,
    fb: np.ndarray,
    pairs: np.ndarray,
    tolerance_mm: float = 0.0,
) -> tuple[np.ndarray, np.ndarray]:
    """Exact test of candidate pairs between mesh A (``va`` (na, 3) mm, ``fa`` (ma, 3) int32)
    and mesh B; ``pairs`` (k, 2) int32 face ids (into fa, fb).

    Returns ``hit`` (k,) bool and ``coplanar`` (k,) bool (the pair was decided in 2D).
    """
    pairs = np.ascontiguousarray(pairs, dtype=np.int32).reshape(-1, 2)
    hit = np.zeros(len(pairs), dtype=np.bool_)
    coplanar = np.zeros(len(pairs), dtype=np.bool_)
    if len(pairs):
        _test_pairs(
            np.ascontiguousarray(va, dtype=np.float64),
            np.ascontiguousarray(fa, dtype=np.int32),
            np.ascontiguousarray(vb, dtype=np.float64),
            np.ascontiguousarray(fb, dtype=np.int32),
            pairs,
            float(tolerance_mm),
            hit,
            coplanar,
        )
    return hit, coplanar


@nb.njit(cache=True)
def _plane_value(p, origin, normal):
    """(p - origin) . normal for ``p``, ``origin`` (3,) and ``normal`` (3-tuple)."""
    return (p[0] - origin[0]) * normal[0] + (p[1] - origin[1]) * normal[1] + (p[2] - origin[2]) * normal[2]


@nb.njit(cache=True)
def _plane_crossing(t, d, direction, ends):
    """Extent of triangle ``t`` (3, 3) ∩ the other plane along ``direction`` (3-tuple), given
    the corners' plane values ``d`` (3-tuple): (tmin, tmax), their points written to ``ends`` (2, 3)."""
    tmin, tmax = np.inf, -np.inf
    for a in range(3):
        b = (a + 1) % 3
        if d[a] == 0.0:
            x, y, z = t[a, 0], t[a, 1], t[a, 2]
        elif d[a] * d[b] < 0.0:
            s = d[a] / (d[a] - d[b])
            x = t[a, 0] + s * (t[b, 0] - t[a, 0])
            y = t[a, 1] + s * (t[b, 1] - t[a, 1])
            z = t[a, 2] + s * (t[b, 2] - t[a, 2])
        else:
            continue
        value = x * direction[0] + y * direction[1] + z * direction[2]
        if value < tmin:
            tmin = value
            ends[0, 0], ends[0, 1], ends[0, 2] = x, y, z
        if value > tmax:
            tmax = value
            ends[1, 0], ends[1, 1], ends[1, 2] = x, y, z
    return tmin, tmax


@kernel(COORDS, FACES, COORDS, FACES, FACES, array_type(F8, 3, False))
def _segments(va, fa, vb, fb, pairs, segments):
    t1 = np.empty((3, 3))
    t2 = np.empty((3, 3))
    ends1 = np.empty((2, 3))
    ends2 = np.empty((2, 3))
    for k in range(len(pairs)):
        for c in range(3):
            for d in range(3):
                t1[c, d] = va[fa[pairs[k, 0], c], d]
                t2[c, d] = vb[fb[pairs[k, 1], c], d]
        n1 = _normal(t1[0], t1[1], t1[2])
        n2 = _normal(t2[0], t2[1], t2[2])
        direction = (n1[1] * n2[2] - n1[2] * n2[1], n1[2] * n2[0] - n1[0] * n2[2], n1[0] * n2[1] - n1[1] * n2[0])
        d1 = (_plane_value(t1[0], t2[0], n2), _plane_value(t1[1], t2[0], n2), _plane_value(t1[2], t2[0], n2))
        d2 = (_plane_value(t2[0], t1[0], n1), _plane_value(t2[1], t1[0], n1), _plane_value(t2[2], t1[0], n1))
        for e in range(2):
            for d in range(3):
                ends1[e, d], ends2[e, d] = 0.0, 0.0
        lo1, hi1 = _plane_crossing(t1, d1, direction, ends1)
        lo2, hi2 = _plane_crossing(t2, d2, direction, ends2)
        # element by element: array-to-array assignment would compile numba's shape-check error path
        for d in range(3):
            segments[k, 0, d] = ends1[0, d] if lo1 >= lo2 else ends2[0, d]
            segments[k, 1, d] = ends1[1, d] if hi1 <= hi2 else ends2[1, d]


def intersection_segments(
    va: np.ndarray, fa: np.ndarray, vb: np.ndarray, fb: np.ndarray, pairs: np.ndarray, coplanar: np.ndarray
) -> np.ndarray:
    """(k, 2, 3) float64 mm end points of the intersection segment of each *intersecting* pair.

    ``pairs`` (k, 2) int32 must be pairs the exact test reported; coplanar pairs (``coplanar``
    (k,) bool) overlap in an area, not a segment, and get NaN.
    """
    pairs = np.ascontiguousarray(pairs, dtype=np.int32).reshape(-1, 2)
    segments = np.zeros((len(pairs), 2, 3))
    if len(pairs):
        _segments(
            np.ascontiguousarray(va, dtype=np.float64),
            np.ascontiguousarray(fa, dtype=np.int32),
            np.ascontiguousarray(vb, dtype=np.float64),
            np.ascontiguousarray(fb, dtype=np.int32),
            pairs,
            segments,
        )
    segments[np.asarray(coplanar, dtype=bool)] = np.nan
    return segments
