"""geometry/removal/seam_repair.py — removes sliver triangles (needles and caps) along a Boolean seam.

A Boolean difference cuts faces along the intersection curve; where the curve passes near a
corner or runs along an edge it leaves slivers: needles (one very short edge) and caps (one
angle near 180°). The femur cut leaves ~490 faces with an angle below 1°, whose normals are
noise (they read as folds and trouble slicers). Each sliver among the faces given is removed
by the remesher's local operations:

- a needle collapses its shortest edge, if shorter than ``max_collapse_mm``: the merged vertex
  takes the position of an endpoint that is to be kept (``keep``: the input's own vertices, so
  the uncut surface does not move) or the midpoint;
- a cap (largest angle above 120°) whose obtuse corner lies within ``max_collapse_mm`` of the
  opposite edge flips that edge (or, that failing, collapses its shortest like a needle).

Either way the surface moves by at most ``max_collapse_mm``.

An operation is applied only if the surface stays a closed 2-manifold (the link condition;
a flipped edge must not exist already), no face around it turns by more than 60° and none
becomes a sliver (a smallest angle below ``min_angle_deg``); a face that was a sliver already
need only agree with the normal of the faces around the change. A sliver that no operation
may remove stays (the caller counts them with ``degenerate_faces``).

Serial numba kernel; vertex→face lists in a pool of linked nodes that tolerates stale entries
(a face listed under a vertex it no longer has is skipped), so collapses merge lists and flips
add to them without removals.
"""

from __future__ import annotations

from typing import NamedTuple

import numba as nb
import numpy as np

from bonegraph.geometry.mesh.topology import edge_topology, nonmanifold_vertices
from bonegraph.geometry.spatial.kernel_arrays import B1, F8, I8, array_type
from bonegraph.geometry.spatial.kernels import kernel

NEIGHBOUR_CAP = 96  # faces / vertices gathered around one vertex; an operation beyond it is skipped
COS_TURN = 0.5  # cos 60°: the most a face may turn in one operation
CAP_ANGLE = np.radians(120.0)  # a sliver whose largest angle exceeds this is a cap


@nb.njit(cache=True, nogil=True, inline="always")
def _sub(a, b):
    return a[0] - b[0], a[1] - b[1], a[2] - b[2]


@nb.njit(cache=True, nogil=True, inline="always")
def _cross(u, w):
    return u[1] * w[2] - u[2] * w[1], u[2] * w[0] - u[0] * w[2], u[0] * w[1] - u[1] * w[0]


@nb.njit(cache=True, nogil=True)
def _normal(p0, p1, p2):
    """Unnormalised normal (twice the area vector) of the triangle p0 p1 p2."""
    return np.array(_cross(_sub(p1, p0), _sub(p2, p0)))


@nb.njit(cache=True, nogil=True)
def _angles(p0, p1, p2):
    """(3,) corner angles (rad) of the triangle p0 p1 p2; 0 at a zero-length edge."""
    out = np.zeros(3)
    pts = (p0, p1, p2)
    for k in range(3):
        a = pts[k]
        b = pts[(k + 1) % 3]
        c = pts[(k + 2) % 3]
        u = np.array(_sub(b, a))
        w = np.array(_sub(c, a))
        nu = np.sqrt(u @ u)
        nw = np.sqrt(w @ w)
        if nu > 0.0 and nw > 0.0:
            out[k] = np.arccos(min(1.0, max(-1.0, (u @ w) / (nu * nw))))
    return out


@nb.njit(cache=True, nogil=True)
def _faces_of(v, lists, faces, alive, out):
    """Fill ``out`` with the distinct live faces having corner ``v``; their count, or -1 when
    more than ``len(out)``."""
    head, node_face, node_next, _ = lists
    count = 0
    node = head[v]
    while node >= 0:
        f = node_face[node]
        node = node_next[node]
        if not alive[f] or (faces[f, 0] != v and faces[f, 1] != v and faces[f, 2] != v):
            continue
        seen = False
        for k in range(count):
            if out[k] == f:
                seen = True
                break
        if seen:
            continue
        if count == len(out):
            return -1
        out[count] = f
        count += 1
    return count


@nb.njit(cache=True, nogil=True)
def _push(v, f, lists):
    """List face ``f`` under vertex ``v``; False when the pool is full."""
    head, node_face, node_next, used = lists
    if used[0] == len(node_face):
        return False
    node = used[0]
    used[0] += 1
    node_face[node] = f
    node_next[node] = head[v]
    head[v] = node
    return True


@nb.njit(cache=True, nogil=True)
def _has_vertex(faces, f, v):
    return faces[f, 0] == v or faces[f, 1] == v or faces[f, 2] == v


@nb.njit(cache=True, nogil=True)
def _third(faces, f, u, v):
    for k in range(3):
        w = faces[f, k]
        if w != u and w != v:
            return w
    return -1


@nb.njit(cache=True, nogil=True)
def _try_collapse(u, v, vertices, faces, alive, keep, complete, touched, lists, min_angle, buf_u, buf_v):
    """Collapse edge u–v onto u (see the module doc); True if applied."""
    if keep[v] and not keep[u]:
        u, v = v, u
    if (keep[u] and keep[v]) or not (complete[u] and complete[v]):
        return False
    nu = _faces_of(u, lists, faces, alive, buf_u)
    nv = _faces_of(v, lists, faces, alive, buf_v)
    if nu < 0 or nv < 0:
        return False
    # the two faces of the edge, and the link condition: u and v share exactly their two third vertices
    shared = 0
    thirds = np.full(2, -1)
    for i in range(nv):
        if _has_vertex(faces, buf_v[i], u):
            if shared == 2:
                return False
            thirds[shared] = _third(faces, buf_v[i], u, v)
            shared += 1
    if shared != 2 or thirds[0] == thirds[1]:
        return False
    for i in range(nu):
        for k in range(3):
            a = faces[buf_u[i], k]
            if a == u or a == v:
                continue
            for j in range(nv):
                if _has_vertex(faces, buf_v[j], a):
                    if a != thirds[0] and a != thirds[1]:
                        return False
                    break
    target = vertices[u].copy() if keep[u] else 0.5 * (vertices[u] + vertices[v])
    reference = np.zeros(3)
    for i in range(nu):
        f = buf_u[i]
        reference += _normal(vertices[faces[f, 0]], vertices[faces[f, 1]], vertices[faces[f, 2]])
    for i in range(nv):
        f = buf_v[i]
        reference += _normal(vertices[faces[f, 0]], vertices[faces[f, 1]], vertices[faces[f, 2]])
    for side in range(2):
        count = nu if side == 0 else nv
        buf = buf_u if side == 0 else buf_v
        for i in range(count):
            f = buf[i]
            if _has_vertex(faces, f, u) and _has_vertex(faces, f, v):
                continue  # removed with the edge
            old = (vertices[faces[f, 0]], vertices[faces[f, 1]], vertices[faces[f, 2]])
            new = [old[0], old[1], old[2]]
            for k in range(3):
                if faces[f, k] == u or faces[f, k] == v:
                    new[k] = target
            if not _acceptable(old, (new[0], new[1], new[2]), reference, min_angle):
                return False
    for d in range(3):  # element by element: array-to-array assignment compiles numba's shape-check error path
        vertices[u, d] = target[d]
    touched[u] = True
    complete[v] = False  # v is gone: no face has it any more
    for i in range(nv):
        f = buf_v[i]
        if _has_vertex(faces, f, u):
            alive[f] = False
            continue
        for k in range(3):
            if faces[f, k] == v:
                faces[f, k] = u
        _push(u, f, lists)  # room is checked before each operation
    return True


@nb.njit(cache=True, nogil=True)
def _acceptable(old, new, reference, min_angle):
    """Whether a face may go from corners ``old`` to ``new``: a sliver before must agree with
    ``reference``; any other must not turn by more than 60° nor become a sliver."""
    n_old = _normal(old[0], old[1], old[2])
    n_new = _normal(new[0], new[1], new[2])
    len_new = np.sqrt(n_new @ n_new)
    if len_new == 0.0:
        return False
    if _angles(old[0], old[1], old[2]).min() < min_angle:  # a sliver already: it stays a candidate
        return n_new @ reference > 0.0
    if _angles(new[0], new[1], new[2]).min() < min_angle:
        return False
    return n_old @ n_new > COS_TURN * np.sqrt(n_old @ n_old) * len_new


@nb.njit(cache=True, nogil=True)
def _try_flip(f, o, vertices, faces, alive, complete, touched, lists, min_angle, max_height, buf):
    """Flip the edge of face ``f`` facing its corner ``o`` (at most ``max_height`` mm from it:
    the surface moves by no more); True if applied."""
    k = 0
    while faces[f, k] != o:
        k += 1
    p = faces[f, (k + 1) % 3]
    q = faces[f, (k + 2) % 3]
    if not (complete[o] and complete[q]):
        return False
    edge = vertices[q] - vertices[p]
    height = _normal(vertices[p], vertices[q], vertices[o])
    if height @ height > max_height * max_height * (edge @ edge):  # |edge × (o − p)| / |edge|
        return False
    count = _faces_of(q, lists, faces, alive, buf)
    if count < 0:
        return False
    g = -1
    for i in range(count):
        h = buf[i]
        if h != f and _has_vertex(faces, h, p):
            if g >= 0:
                return False
            g = h
    if g < 0:
        return False
    w = _third(faces, g, p, q)
    count = _faces_of(o, lists, faces, alive, buf)
    if count < 0 or w == o:
        return False
    for i in range(count):
        if _has_vertex(faces, buf[i], w):
            return False  # the new edge o–w exists already
    po, pp, pq, pw = vertices[o], vertices[p], vertices[q], vertices[w]
    old_min = min(_angles(po, pp, pq).min(), _angles(pq, pp, pw).min())
    new_1, new_2 = (po, pp, pw), (po, pw, pq)
    if min(_angles(po, pp, pw).min(), _angles(po, pw, pq).min()) <= old_min:
        return False
    reference = _normal(pq, pp, pw)
    scale = np.sqrt(reference @ reference)
    for tri in (new_1, new_2):
        n = _normal(tri[0], tri[1], tri[2])
        if n @ reference <= COS_TURN * scale * np.sqrt(n @ n):
            return False
    touched[o] = touched[p] = touched[q] = touched[w] = True
    faces[f, 0], faces[f, 1], faces[f, 2] = o, p, w
    faces[g, 0], faces[g, 1], faces[g, 2] = o, w, q
    _push(w, f, lists)
    _push(o, g, lists)
    return True


@kernel(
    array_type(F8, 2, False), array_type(I8, 2, False), array_type(B1, 1, False), array_type(B1, 1),
    array_type(B1, 1, False), F8, F8, I8,
)
def _repair(vertices, faces, candidate, keep, complete, min_angle, max_collapse, passes):
    """Kernel of ``repaired_seam``: ``vertices`` / ``faces`` / ``candidate`` / ``complete``
    modified in place. Only the faces of ``complete`` (n,) bool vertices are listed, and only
    those vertices are operated on. Returns (live faces, vertices moved or re-linked,
    collapses, flips); a collapsed-away vertex ends with ``complete`` False."""
    n = len(vertices)
    m = len(faces)
    alive = np.ones(m, dtype=np.bool_)
    touched = np.zeros(n, dtype=np.bool_)
    listed = np.zeros(m, dtype=np.bool_)
    for f in range(m):
        listed[f] = complete[faces[f, 0]] or complete[faces[f, 1]] or complete[faces[f, 2]]
    pool = 6 * np.count_nonzero(listed) + 4 * NEIGHBOUR_CAP  # the lists, and as much again for the operations
    head = np.full(n, -1, dtype=np.int64)
    node_face = np.empty(pool, dtype=np.int64)
    node_next = np.empty(pool, dtype=np.int64)
    used = np.zeros(1, dtype=np.int64)
    lists = (head, node_face, node_next, used)  # vertex -> first node; node -> face, next node; nodes used
    for f in range(m):
        if listed[f]:
            for k in range(3):
                _push(faces[f, k], f, lists)
    buf_u = np.empty(NEIGHBOUR_CAP, dtype=np.int64)
    buf_v = np.empty(NEIGHBOUR_CAP, dtype=np.int64)
    collapses = 0
    flips = 0
    for _ in range(passes):
        changed = 0
        for f in range(m):
            if not (candidate[f] and alive[f]):
                continue
            if used[0] + 2 * NEIGHBOUR_CAP >= pool:  # one operation adds at most NEIGHBOUR_CAP nodes
                return alive, touched, collapses, flips
            a, b, c = faces[f, 0], faces[f, 1], faces[f, 2]
            angles = _angles(vertices[a], vertices[b], vertices[c])
            if angles.min() >= min_angle:
                candidate[f] = False
                continue
            corner = np.argmax(angles)
            small = np.argmin(angles)  # the shortest edge faces the smallest angle
            u, v = faces[f, (small + 1) % 3], faces[f, (small + 2) % 3]
            d = vertices[u] - vertices[v]
            done = False
            if angles[corner] > CAP_ANGLE:
                o = faces[f, corner]
                done = _try_flip(f, o, vertices, faces, alive, complete, touched, lists, min_angle, max_collapse, buf_u)
                flips += done
            if not done and np.sqrt(d @ d) <= max_collapse:
                done = _try_collapse(
                    u, v, vertices, faces, alive, keep, complete, touched, lists, min_angle, buf_u, buf_v
                )
                collapses += done
            if done:
                changed += 1
                for w in (a, b, c):  # the faces around the change may now be (or stop being) slivers
                    count = _faces_of(w, lists, faces, alive, buf_v)
                    for i in range(max(count, 0)):
                        candidate[buf_v[i]] = True
        if changed == 0:
            break
    return alive, touched, collapses, flips


class SeamRepair(NamedTuple):
    """``vertices`` (k, 3) float64 mm, ``faces`` (m', 3) int32, ``keep`` (k,) bool (the kept
    vertices, renumbered) and ``operations`` (collapses + flips) of ``repaired_seam``."""

    vertices: np.ndarray
    faces: np.ndarray
    keep: np.ndarray
    operations: int


def repaired_seam(
    vertices: np.ndarray,
    faces: np.ndarray,
    candidate: np.ndarray,
    keep: np.ndarray,
    min_angle_deg: float = 2.0,
    max_collapse_mm: float = 0.05,
    passes: int = 6,
) -> SeamRepair:
    """The closed 2-manifold (``vertices`` (n, 3) float64 mm, ``faces`` (m, 3), every vertex
    used) with its slivers among ``candidate`` (m,) bool faces (a smallest angle below
    ``min_angle_deg``) collapsed or flipped away, ``keep`` (n,) bool vertices never moved and
    collapsed-away vertices dropped. The operations reach the candidates' vertices and their
    neighbours. The input comes back unchanged (operations 0) if the result were not a closed
    2-manifold."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces)
    keep = np.asarray(keep, dtype=np.bool_)
    unchanged = SeamRepair(vertices, faces.astype(np.int32), keep, 0)
    work_v, work_f = vertices.copy(), faces.astype(np.int64)
    near = np.zeros(len(vertices), dtype=np.bool_)
    near[work_f[candidate]] = True
    complete = np.zeros(len(vertices), dtype=np.bool_)
    complete[work_f[near[work_f].any(axis=1)]] = True  # the candidates' vertices and their neighbours
    operated_on = complete.copy()
    alive, touched, collapses, flips = _repair(
        work_v,
        work_f,
        np.array(candidate, dtype=np.bool_),
        keep,
        complete,
        np.radians(min_angle_deg),
        float(max_collapse_mm),
        int(passes),
    )
    if collapses + flips == 0:
        return unchanged
    work_f = work_f[alive]
    if not stays_manifold(work_f, touched):
        return unchanged
    remains = ~(operated_on & ~complete)  # a collapsed-away vertex leaves ``complete``
    renumber = np.cumsum(remains) - 1
    return SeamRepair(work_v[remains], renumber[work_f].astype(np.int32), keep[remains], int(collapses + flips))


def stays_manifold(faces: np.ndarray, touched: np.ndarray) -> bool:
    """Whether ``faces`` (m, 3) are a closed 2-manifold around the ``touched`` (n,) bool
    vertices: every edge at one of them has two faces and each has one fan (elsewhere the
    operations changed nothing)."""
    local = faces[touched[faces].any(axis=1)]
    topo = edge_topology(local)
    at_touched = touched[topo.edges].any(axis=1)
    if np.any(topo.face_count[at_touched] != 2):
        return False
    return not touched[nonmanifold_vertices(local, len(touched), topo)].any()
