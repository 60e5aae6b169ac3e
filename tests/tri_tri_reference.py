"""Exact rational reference for the triangle pair test: closed triangles meet iff an edge of one
meets the other (``Fraction`` arithmetic, no tolerance)."""

from __future__ import annotations

from fractions import Fraction


def sub(a, b):
    return [a[i] - b[i] for i in range(3)]


def cross(a, b):
    return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]


def _dot(a, b):
    return sum(a[i] * b[i] for i in range(3))


def _point_in_triangle(x, tri, normal):
    signs = [_dot(cross(sub(tri[(i + 1) % 3], tri[i]), sub(x, tri[i])), normal) for i in range(3)]
    return all(s >= 0 for s in signs) or all(s <= 0 for s in signs)


def _segments_meet_in_plane(a, b, c, d, normal):
    """Closed coplanar segments ab, cd share a point."""

    def side(p, q, r):
        return _dot(cross(sub(q, p), sub(r, p)), normal)

    def on(p, q, r):  # r collinear with pq: inside its box
        return all(min(p[i], q[i]) <= r[i] <= max(p[i], q[i]) for i in range(3))

    o1, o2, o3, o4 = side(a, b, c), side(a, b, d), side(c, d, a), side(c, d, b)
    if ((o1 > 0 > o2) or (o1 < 0 < o2)) and ((o3 > 0 > o4) or (o3 < 0 < o4)):
        return True
    return (
        (o1 == 0 and on(a, b, c))
        or (o2 == 0 and on(a, b, d))
        or (o3 == 0 and on(c, d, a))
        or (o4 == 0 and on(c, d, b))
    )


def _segment_meets_triangle(u, w, tri):
    normal = cross(sub(tri[1], tri[0]), sub(tri[2], tri[0]))
    du, dw = _dot(sub(u, tri[0]), normal), _dot(sub(w, tri[0]), normal)
    if (du > 0 and dw > 0) or (du < 0 and dw < 0):
        return False
    if du == 0 and dw == 0:
        if _point_in_triangle(u, tri, normal) or _point_in_triangle(w, tri, normal):
            return True
        return any(_segments_meet_in_plane(u, w, tri[i], tri[(i + 1) % 3], normal) for i in range(3))
    t = du / (du - dw)
    x = [u[i] + t * (w[i] - u[i]) for i in range(3)]
    return _point_in_triangle(x, tri, normal)


def reference_intersects(t1, t2) -> bool:
    a = [[Fraction(c) for c in p] for p in t1]
    b = [[Fraction(c) for c in p] for p in t2]
    return any(_segment_meets_triangle(a[i], a[(i + 1) % 3], b) for i in range(3)) or any(
        _segment_meets_triangle(b[i], b[(i + 1) % 3], a) for i in range(3)
    )
