"""geometry/overlap/overlap_regions.py — where two closed fragments overlap: penetration and regions.

For a pair (A, B) of closed, outward-oriented meshes (mm):

- **near faces**: faces whose boxes touch the two meshes' intersection box grown by the contact
  distance; every other face is outside the other solid (it is outside the other's box).
- **inside / depth**: vertices of edges leading to faces beyond the near set are outside;
  the in/out state spreads along the near faces' edges and flips at every crossing of the
  other surface (exact edge–triangle tests against the owner face's intersecting pairs), so
  no ray casting is needed except one ray test per piece no walk reaches (a fragment wholly
  inside the other's box). Depth = distance (mm) of an inside vertex to the other
  surface (exact grid search over the other's faces near the box, ``signed_distance.
  bounded_distances``; Open3D on the whole surface only for points deeper than the margin).
- **regions**: faces that intersect or lie inside the other solid, grouped by edge adjacency
  per side (connected components by union-find), and linked across sides by their
  intersecting face pairs: one region = one connected piece of the overlap at face
  resolution (Boolean slivers much smaller than a face that touch a larger piece's faces are
  counted in that piece).
- **volume**: by the divergence theorem over the overlap solid's boundary, i.e. the parts of
  A's faces inside B and of B's faces inside A, each intersecting face clipped exactly by its
  intersection segments and the in/out state along its edges (numba kernel). For transversal
  intersections this is the exact volume of A ∩ B (float64 rounding only).
- **boundary loops**: the edges between region faces and the rest of the side's surface,
  labelled by loop (connected components of those edges; on a closed manifold every loop of
  a face set's border is closed).
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import numba as nb
import numpy as np

from bonegraph.geometry.mesh.validation import checked_mesh
from bonegraph.geometry.overlap.fracture_zone import fracture_zone_labels
from bonegraph.geometry.overlap.intersections import Intersections, intersecting_faces
from bonegraph.geometry.spatial.broadphase import boxes_touching, vertex_bounds
from bonegraph.geometry.spatial.kernel_arrays import B1, COORDS, F8, FACES, I1, I8, IDS, array_type, coords, indices
from bonegraph.geometry.spatial.kernels import kernel
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery, all_faces_distances, bounded_distances
from bonegraph.geometry.spatial.tri_tri import orient3d

# up to this many points deeper than the search margin are measured against every face of the
# other fragment instead of building a BVH of it (4 points x 256k faces ~ 20 ms here)
FEW_POINTS = 64


@dataclass(frozen=True)
class SideOverlap:
    """One fragment's view of a pair overlap (n vertices, m faces of this fragment).

    ``near_faces`` (k,) int32 faces near the other fragment; ``distance_mm`` (n,) float64 distance
    of each vertex to the other surface (NaN for vertices of no near face); ``depth_mm`` (n,)
    float64, > 0 for vertices inside the other solid, else 0; ``penetrating`` (p,) int32 those
    vertices; ``intersecting`` (q,) int32 faces crossing the other surface; ``face_region`` (m,)
    int32 pair-region id of faces intersecting or inside the other solid, -1 elsewhere;
    ``zone`` (m,) uint8 fracture-zone label (``fracture_zone.ZONE_*``); ``boundary_edges`` (e, 2)
    int32 vertex pairs on region borders, ``boundary_loop`` (e,) int32 loop id of each,
    ``loop_region`` (L,) int32 region of each loop; ``face_volume_mm3`` (m,) float64 signed
    contribution of each face to the overlap volume.
    """

    near_faces: np.ndarray
    distance_mm: np.ndarray
    depth_mm: np.ndarray
    penetrating: np.ndarray
    intersecting: np.ndarray
    face_region: np.ndarray
    zone: np.ndarray
    boundary_edges: np.ndarray
    boundary_loop: np.ndarray
    loop_region: np.ndarray
    face_volume_mm3: np.ndarray


@dataclass(frozen=True)
class PairOverlap:
    """Overlap of fragments A and B: intersections, both sides, per-region statistics.

    ``regions`` is a dict of (r,) arrays: ``area_a_mm2``, ``area_b_mm2`` (area of the region's
    faces on each side), ``max_depth_mm``, ``mean_depth_mm`` (over penetrating vertices of both
    sides), ``volume_mm3``, ``faces_a``, ``faces_b``, ``vertices_a``, ``vertices_b`` (counts).
    ``timing`` in seconds: ``search_s``, ``penetration_s``, ``regions_s``, ``zone_s``.
    """

    intersections: Intersections
    a: SideOverlap
    b: SideOverlap
    regions: dict[str, np.ndarray]
    timing: dict[str, float]

    @property
    def n_regions(self) -> int:
        return len(self.regions["volume_mm3"])

    @property
    def overlap_volume_mm3(self) -> float:
        return float(self.regions["volume_mm3"].sum())


def edge_face_pairs(faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Edges of ``faces`` (k, 3): ``(edges (3k, 2) sorted vertex pairs, owner (3k,) local face,
    match (3k,) index of the other half-edge of the same edge or -1)`` (manifold edges)."""
    edges = np.sort(faces[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2).astype(np.int64), axis=1)
    owner = np.repeat(np.arange(len(faces)), 3)
    key = edges[:, 0] * (int(edges.max(initial=0)) + 1) + edges[:, 1]
    order = np.argsort(key, kind="stable")
    same = key[order[1:]] == key[order[:-1]]
    match = np.full(len(edges), -1, dtype=np.int64)
    first, second = order[:-1][same], order[1:][same]
    match[first], match[second] = second, first
    return edges, owner, match


def _components(n: int, i: np.ndarray, j: np.ndarray) -> np.ndarray:
    """(n,) int32 connected-component label of an undirected graph with edges (i, j), numbered in
    the order of each component's lowest node (as scipy's ``connected_components``; a kernel here
    spares the detection scipy.sparse's import, ~0.5 s in a fresh process)."""
    return _component_labels(n, indices(i), indices(j))


@nb.njit(cache=True, nogil=True)
def _root(parent, v):
    while parent[v] != v:
        parent[v] = parent[parent[v]]  # path halving
        v = parent[v]
    return v


@kernel(I8, IDS, IDS)
def _component_labels(n, i, j):
    """Union-find whose every root is its component's lowest node, then labels in node order."""
    parent = np.arange(n)
    for e in range(len(i)):
        a, b = _root(parent, i[e]), _root(parent, j[e])
        if a != b:
            parent[max(a, b)] = min(a, b)
    labels = np.empty(n, dtype=np.int32)
    count = 0
    for v in range(n):
        r = _root(parent, v)
        if r == v:
            labels[v] = count
            count += 1
        else:
            labels[v] = labels[r]
    return labels


@nb.njit(cache=True, nogil=True)
def _cross(a, b):
    """a x b as a 3-tuple (``a``, ``b``: (3,) arrays or 3-tuples; scalars, no array temporaries)."""
    return a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]


@nb.njit(cache=True, nogil=True)
def _minus(a, b):
    return a[0] - b[0], a[1] - b[1], a[2] - b[2]


@nb.njit(cache=True, nogil=True)
def _dot(a, b):
    """a . b summed as numpy's ``(a * b).sum()`` does (from 0.0, in order): the same bits."""
    return 0.0 + a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


@nb.njit(cache=True, nogil=True)
def _crossing_params(u, w, v_other, f_other, other_ids, params):
    """Sorted distinct parameters t in (0, 1) where segment u + t (w - u) crosses the faces
    ``other_ids`` of the other mesh; returns how many were written to ``params``.

    Decided by orientation signs of the segment against each triangle edge (the same
    determinant, negated, for the two triangles sharing an edge), so a crossing through an
    edge of the other mesh is found by at least one triangle, and counted once."""
    n = 0
    for s in other_ids:
        q0 = v_other[f_other[s, 0]]
        q1 = v_other[f_other[s, 1]]
        q2 = v_other[f_other[s, 2]]
        du = orient3d(q0, q1, q2, u)
        dw = orient3d(q0, q1, q2, w)
        if du * dw >= 0.0:
            continue
        s0 = orient3d(u, w, q0, q1)
        s1 = orient3d(u, w, q1, q2)
        s2 = orient3d(u, w, q2, q0)
        if (s0 >= 0.0 and s1 >= 0.0 and s2 >= 0.0) or (s0 <= 0.0 and s1 <= 0.0 and s2 <= 0.0):
            if n < len(params):
                params[n] = du / (du - dw)
                n += 1
    for i in range(1, n):  # insertion sort of a few crossings (numba's quicksort takes seconds to compile)
        value = params[i]
        j = i - 1
        while j >= 0 and params[j] > value:
            params[j + 1] = params[j]
            j -= 1
        params[j + 1] = value
    distinct = 0
    for i in range(n):
        if i == 0 or params[i] - params[distinct - 1] > 1e-12:
            params[distinct] = params[i]
            distinct += 1
    return distinct


@kernel(
    COORDS, FACES, COORDS, FACES, FACES, IDS, array_type(F8, 3), array_type(B1, 1), array_type(F8, 1),
    array_type(F8, 1, False),
)
def _clipped_volumes(v_own, f_own, v_other, f_other, pairs, other_ids, segments, inside, origin, out):
    """Add to ``out[face]`` the divergence-theorem volume of the part of each intersecting own
    face inside the other solid. ``pairs`` (k, 2) (own face, other face) sorted by own face,
    ``other_ids`` (k,) its second column (contiguous: ``_crossing_params`` then compiles for one
    layout), ``segments`` (k, 2, 3) their intersection segments, ``inside`` (n_own,) vertex states."""
    k = 0
    params = np.empty(len(pairs) + 1)
    while k < len(pairs):
        face = pairs[k, 0]
        end = k
        while end < len(pairs) and pairs[end, 0] == face:
            end += 1
        corners = (
            _minus(v_own[f_own[face, 0]], origin),
            _minus(v_own[f_own[face, 1]], origin),
            _minus(v_own[f_own[face, 2]], origin),
        )
        normal = _cross(_minus(corners[1], corners[0]), _minus(corners[2], corners[0]))
        length = np.sqrt(_dot(normal, normal))
        if length == 0.0:
            k = end
            continue
        unit = (normal[0] / length, normal[1] / length, normal[2] / length)
        acc_x, acc_y, acc_z = 0.0, 0.0, 0.0
        for s in range(k, end):
            if np.isnan(segments[s, 0, 0]):
                continue
            other = pairs[s, 1]
            q0 = _minus(v_other[f_other[other, 0]], origin)
            q1 = _minus(v_other[f_other[other, 1]], origin)
            q2 = _minus(v_other[f_other[other, 2]], origin)
            other_normal = _cross(_minus(q1, q0), _minus(q2, q0))
            a, b = _minus(segments[s, 0], origin), _minus(segments[s, 1], origin)
            # the inside part lies on the left of the segment seen from the own normal
            if _dot(_minus(b, a), _cross(normal, other_normal)) < 0.0:
                a, b = b, a
            c = _cross(a, b)
            acc_x, acc_y, acc_z = acc_x + c[0], acc_y + c[1], acc_z + c[2]
        for e in range(3):
            u, w = corners[e], corners[(e + 1) % 3]
            n_params = _crossing_params(
                v_own[f_own[face, e]],
                v_own[f_own[face, (e + 1) % 3]],
                v_other,
                f_other,
                other_ids[k:end],
                params,
            )
            state = inside[f_own[face, e]]
            start = u
            for i in range(n_params):
                t = params[i]
                x = (u[0] + t * (w[0] - u[0]), u[1] + t * (w[1] - u[1]), u[2] + t * (w[2] - u[2]))
                if state:
                    c = _cross(start, x)
                    acc_x, acc_y, acc_z = acc_x + c[0], acc_y + c[1], acc_z + c[2]
                state = not state
                start = x
            if state:
                c = _cross(start, w)
                acc_x, acc_y, acc_z = acc_x + c[0], acc_y + c[1], acc_z + c[2]
        out[face] += _dot(unit, corners[0]) * _dot(unit, (acc_x, acc_y, acc_z)) / 6.0
        k = end


def _tetra_volumes(vertices: np.ndarray, faces: np.ndarray, origin: np.ndarray) -> np.ndarray:
    """(m,) signed volumes mm³ of the tetrahedra (origin, face)."""
    p = vertices[faces] - origin
    return np.einsum("ij,ij->i", p[:, 0], np.cross(p[:, 1], p[:, 2])) / 6.0


@kernel(COORDS, FACES, COORDS, FACES, array_type(I8, 2), IDS, array_type(I8, 1), IDS)
def _edge_parity(v_own, f_own, v_other, f_other, edges, owner, pair_start, pair_other):
    """(E,) int8 parity of the number of times each edge (u, w) crosses the other surface.

    Every crossing point lies on a face of the other mesh that intersects the edge's owner
    face, so only the owner's pairs (``pair_other[pair_start[f]:pair_start[f + 1]]``) are
    tested (``_crossing_params``)."""
    parity = np.zeros(len(edges), dtype=np.int8)
    params = np.empty(64)
    for e in range(len(edges)):
        face = owner[e]
        first, last = pair_start[face], pair_start[face + 1]
        if first == last:
            continue
        count = _crossing_params(
            v_own[edges[e, 0]], v_own[edges[e, 1]], v_other, f_other, pair_other[first:last], params
        )
        parity[e] = count % 2
    return parity


@kernel(array_type(I1, 1, False), array_type(I8, 1), array_type(I8, 1), array_type(I1, 1), array_type(I8, 1))
def _propagate(state, indptr, indices, flip, seeds):
    """Spread vertex ``state`` (n,) int8 (0 outside, 1 inside, -1 unknown) from ``seeds`` along
    edges by breadth-first walk, flipping where an edge crosses the other surface (in place)."""
    queue = np.empty(len(state), dtype=np.int64)
    head, tail = 0, 0
    for v in seeds:
        queue[tail] = v
        tail += 1
    while head < tail:
        v = queue[head]
        head += 1
        for k in range(indptr[v], indptr[v + 1]):
            w = indices[k]
            if state[w] < 0:
                state[w] = state[v] ^ flip[k]
                queue[tail] = w
                tail += 1


def _offsets(keys: np.ndarray, n: int) -> np.ndarray:
    """(n + 1,) int64 CSR offsets of the keys 0..n-1 once they are sorted."""
    return np.concatenate([[0], np.cumsum(np.bincount(keys, minlength=n))]).astype(np.int64)


def _inside_vertices(
    vertices: np.ndarray,
    faces: np.ndarray,
    near: np.ndarray,
    crossing: np.ndarray,
    pairs: np.ndarray,
    v_other: np.ndarray,
    f_other: np.ndarray,
    full_query,
) -> tuple[np.ndarray, np.ndarray]:
    """``(inside (n,) bool, inside_face (k,) bool over near faces)`` w.r.t. the other solid.

    ``near`` (k,) int32 near faces, ``crossing`` (k,) bool: the near face intersects the other
    surface; ``pairs`` (p, 2) (own face, other face) sorted by own face. Vertices of edges to
    faces beyond the near set are outside; states spread along edges, flipping at each
    crossing of the other surface. For pieces no walk reaches (a fragment entirely inside the
    other's box) one vertex per piece gets a ray-parity test on ``full_query()``.
    """
    local = faces[near]
    edges, owner, match = edge_face_pairs(local)
    unique = (match < 0) | (np.arange(len(edges)) < match)
    edges, owner_local, match_u = edges[unique], owner[unique], match[unique]
    calm_edge = ~crossing[owner_local] | ((match_u >= 0) & ~crossing[owner[np.maximum(match_u, 0)]])
    pair_start = _offsets(pairs[:, 0], len(faces))
    todo = np.flatnonzero(~calm_edge)
    parity = np.zeros(len(edges), dtype=np.int8)
    parity[todo] = _edge_parity(
        vertices, faces, v_other, f_other, edges[todo], near[owner_local[todo]], pair_start, indices(pairs[:, 1])
    )
    n = len(vertices)
    both = np.concatenate([edges, edges[:, ::-1]])
    order = np.argsort(both[:, 0], kind="stable")
    indptr = _offsets(both[:, 0], n)
    neighbours, flips = both[order, 1], np.concatenate([parity, parity])[order]
    state = np.full(n, -1, dtype=np.int8)
    seeds = np.unique(edges[match_u < 0].ravel())
    state[seeds] = 0
    _propagate(state, indptr, neighbours, flips, seeds)
    used = np.unique(local.ravel())
    lost = used[state[used] < 0]
    if len(lost):
        # pieces no walk reaches (e.g. a fragment wholly inside the other's box): one ray
        # test per connected piece, then the same walk from there
        piece = _components(n, both[:, 0], both[:, 1])[lost]
        _, first = np.unique(piece, return_index=True)
        seeds = lost[first].astype(np.int64)
        state[seeds] = full_query().occupancy(vertices[seeds], rays=5)
        _propagate(state, indptr, neighbours, flips, seeds)
    inside = state == 1
    inside_face = ~crossing & inside[local[:, 0]]
    return inside, inside_face


def _local_distance(
    vertices: np.ndarray,
    points_ids: np.ndarray,
    inside: np.ndarray,
    v_other: np.ndarray,
    f_other: np.ndarray,
    lo: np.ndarray,
    hi: np.ndarray,
    contact_mm: float,
    full_query,
) -> np.ndarray:
    """(n,) distance mm of vertices ``points_ids`` to the other surface, NaN elsewhere.

    A grid search over the other's faces within the box [lo, hi] answers first, up to
    ``contact_mm`` for outside points and up to the box border for inside ones; a result is
    exact when it is no larger than the point's distance to the box border (anything outside
    is farther). Inside points beyond that are measured against every face of the other (a
    few) or on ``full_query()`` (many); outside ones
    farther than ``contact_mm`` are left NaN (not in contact)."""
    distance = np.full(len(vertices), np.nan)
    if len(points_ids) == 0:
        return distance
    box_faces, box_bounds = boxes_touching(v_other, f_other, lo, hi, 0.0)
    points = vertices[points_ids]
    room = np.minimum(points - lo, hi - points).min(axis=1)
    radius = np.where(inside[points_ids], room, np.minimum(room, contact_mm))
    local = bounded_distances(points, v_other, f_other, box_faces, box_bounds, radius)
    exact = local <= room
    distance[points_ids[exact]] = local[exact]
    deep = points_ids[~exact & inside[points_ids]]
    if 0 < len(deep) <= FEW_POINTS:
        distance[deep] = all_faces_distances(vertices[deep], v_other, f_other)
    elif len(deep):
        distance[deep] = full_query().distance(vertices[deep])
    return distance


def _side_regions(faces: np.ndarray, near: np.ndarray, region_face: np.ndarray) -> np.ndarray:
    """(k,) int32 component label of region faces among ``near`` (k,), -1 for others."""
    members = np.flatnonzero(region_face)
    label = np.full(len(near), -1, dtype=np.int32)
    if len(members) == 0:
        return label
    edges, owner, match = edge_face_pairs(faces[near[members]])
    linked = match >= 0
    label[members] = _components(len(members), owner[linked], owner[match[linked]])
    return label


def _boundary_loops(faces: np.ndarray, face_region: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Region border edges (e, 2), their loop ids (e,) and each loop's region (L,)."""
    members = np.flatnonzero(face_region >= 0)
    if len(members) == 0:
        return np.zeros((0, 2), dtype=np.int32), np.zeros(0, dtype=np.int32), np.zeros(0, dtype=np.int32)
    local = faces[members]
    directed = local[:, [0, 1, 1, 2, 2, 0]].reshape(-1, 2)
    edges, owner, match = edge_face_pairs(local)
    region = face_region[members]
    border = (match < 0) | (region[owner] != region[owner[np.maximum(match, 0)]])
    border_edges = directed[border]
    vertices, compact = np.unique(border_edges, return_inverse=True)
    compact = compact.reshape(-1, 2)
    vertex_loop = _components(len(vertices), compact[:, 0], compact[:, 1])
    loop = vertex_loop[compact[:, 0]]
    loop_region = np.zeros(int(loop.max(initial=-1)) + 1, dtype=np.int32)
    loop_region[loop] = region[owner[border]]
    return border_edges.astype(np.int32), loop, loop_region


def _side(
    vertices: np.ndarray,
    faces: np.ndarray,
    near: np.ndarray,
    pairs: np.ndarray,
    v_other: np.ndarray,
    f_other: np.ndarray,
    box: tuple[np.ndarray, np.ndarray],
    contact_mm: float,
    full_query,
) -> dict:
    """Distances, inside states and region faces of one fragment; ``pairs`` (own, other)."""
    crossing = np.isin(near, pairs[:, 0])
    inside, inside_face = _inside_vertices(
        vertices, faces, near, crossing, pairs, v_other, f_other, full_query
    )
    near_vertices = np.unique(faces[near].ravel())
    distance = _local_distance(
        vertices, near_vertices, inside, v_other, f_other, *box, contact_mm, full_query
    )
    depth = np.where(inside, np.nan_to_num(distance), 0.0)
    return {
        "crossing": crossing,
        "distance": distance,
        "inside": inside,
        "depth": depth,
        "region_face": crossing | inside_face,
    }


class _LazyQuery:
    """A full-surface ``SurfaceQuery``, built only if some point needs it."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray) -> None:
        self._arrays = (vertices, faces)
        self._query: SurfaceQuery | None = None

    def __call__(self) -> SurfaceQuery:
        if self._query is None:
            self._query = SurfaceQuery(*self._arrays)
        return self._query


def detect_pair_overlap(
    va: np.ndarray,
    fa: np.ndarray,
    vb: np.ndarray,
    fb: np.ndarray,
    contact_distance_mm: float = 0.5,
    tolerance_mm: float = 0.0,
    search_margin_mm: float = 3.0,
) -> PairOverlap:
    """Overlap of closed meshes A (``va`` (na, 3) float64 mm, ``fa`` (ma, 3) int32) and B.

    ``contact_distance_mm``: faces within it of the other fragment form the fracture surface
    (``fracture_zone``); ``tolerance_mm`` is passed to the exact intersection test;
    ``search_margin_mm``: distances are searched among the other fragment's faces within this
    margin of the near box first (deeper points fall back to the whole surface).
    """
    va, fa = checked_mesh(va, fa, "fragment A")
    vb, fb = checked_mesh(vb, fb, "fragment B")
    timing = {}
    start = time.perf_counter()
    found = intersecting_faces(va, fa, vb, fb, tolerance_mm)
    timing["search_s"] = time.perf_counter() - start

    start = time.perf_counter()
    lo_a, hi_a = vertex_bounds(va)
    lo_b, hi_b = vertex_bounds(vb)
    reach = contact_distance_mm + tolerance_mm
    lo, hi = np.maximum(lo_a, lo_b) - reach, np.minimum(hi_a, hi_b) + reach
    near_a = boxes_touching(va, fa, lo, hi, 0.0)[0]
    near_b = boxes_touching(vb, fb, lo, hi, 0.0)[0]
    box = (lo - search_margin_mm, hi + search_margin_mm)
    pairs_b = found.pairs[np.lexsort((found.pairs[:, 0], found.pairs[:, 1]))][:, ::-1]
    side_a = _side(va, fa, near_a, found.pairs, vb, fb, box, reach, _LazyQuery(vb, fb))
    side_b = _side(vb, fb, near_b, np.ascontiguousarray(pairs_b), va, fa, box, reach, _LazyQuery(va, fa))
    timing["penetration_s"] = time.perf_counter() - start

    start = time.perf_counter()
    label_a = _side_regions(fa, near_a, side_a["region_face"])
    label_b = _side_regions(fb, near_b, side_b["region_face"])
    count_a = int(label_a.max(initial=-1)) + 1
    count_b = int(label_b.max(initial=-1)) + 1
    face_label_a = np.full(len(fa), -1, dtype=np.int64)
    face_label_a[near_a] = label_a
    face_label_b = np.full(len(fb), -1, dtype=np.int64)
    face_label_b[near_b] = label_b
    pairs = found.pairs
    region_of = _components(count_a + count_b, face_label_a[pairs[:, 0]], count_a + face_label_b[pairs[:, 1]])
    # number the merged regions 0..r-1 in order of first appearance
    _, first, region_of = np.unique(region_of, return_index=True, return_inverse=True)
    region_of = np.argsort(np.argsort(first))[region_of].astype(np.int32)
    lookup = np.append(region_of, -1).astype(np.int32)  # label -1 -> the sentinel
    face_region_a = lookup[face_label_a]
    face_region_b = lookup[np.where(face_label_b >= 0, count_a + face_label_b, -1)]

    origin = 0.5 * (lo + hi)
    volume_a = _face_volumes(va, fa, vb, fb, pairs, found.segments, side_a, face_region_a, origin)
    order_b = np.lexsort((pairs[:, 0], pairs[:, 1]))
    volume_b = _face_volumes(
        vb, fb, va, fa, pairs[order_b][:, ::-1], found.segments[order_b], side_b, face_region_b, origin
    )
    n_regions = len(first)
    regions = _region_statistics(
        n_regions, va, fa, vb, fb, face_region_a, face_region_b, side_a, side_b, volume_a, volume_b
    )
    loops_a = _boundary_loops(fa, face_region_a)
    loops_b = _boundary_loops(fb, face_region_b)
    timing["regions_s"] = time.perf_counter() - start

    start = time.perf_counter()
    zone_a = fracture_zone_labels(
        fa, near_a, side_a["distance"], side_a["inside"], found.faces_a, contact_distance_mm
    )
    zone_b = fracture_zone_labels(
        fb, near_b, side_b["distance"], side_b["inside"], found.faces_b, contact_distance_mm
    )
    timing["zone_s"] = time.perf_counter() - start

    def side(near, info, crossing_faces, face_region, zone, loops, volume):
        return SideOverlap(
            near_faces=near,
            distance_mm=info["distance"],
            depth_mm=info["depth"],
            penetrating=np.flatnonzero(info["inside"]).astype(np.int32),
            intersecting=crossing_faces.astype(np.int32),
            face_region=face_region,
            zone=zone,
            boundary_edges=loops[0],
            boundary_loop=loops[1],
            loop_region=loops[2],
            face_volume_mm3=volume,
        )

    return PairOverlap(
        intersections=found,
        a=side(near_a, side_a, found.faces_a, face_region_a, zone_a, loops_a, volume_a),
        b=side(near_b, side_b, found.faces_b, face_region_b, zone_b, loops_b, volume_b),
        regions=regions,
        timing=timing,
    )


def _face_volumes(v_own, f_own, v_other, f_other, pairs, segments, info, face_region, origin):
    """(m,) overlap-volume contribution of each own face: clipped if intersecting, whole if inside."""
    volume = np.zeros(len(f_own))
    whole = np.flatnonzero(face_region >= 0)
    whole = whole[~np.isin(whole, pairs[:, 0])]
    volume[whole] = _tetra_volumes(v_own, f_own[whole], origin)
    if len(pairs):
        own, other = (coords(v_own), indices(f_own)), (coords(v_other), indices(f_other))
        _clipped_volumes(
            *own, *other, indices(pairs), indices(pairs[:, 1]), coords(segments), info["inside"], origin, volume
        )
    return volume


def _region_statistics(n, va, fa, vb, fb, region_a, region_b, side_a, side_b, volume_a, volume_b) -> dict:
    """Per-region (n,) arrays: areas, depths, volume, face and vertex counts."""
    from bonegraph.geometry.mesh.topology import face_areas

    def per_region(labels, values):
        keep = labels >= 0
        return np.bincount(labels[keep], weights=values[keep], minlength=n)

    def region_area(vertices, faces, labels):
        keep = np.flatnonzero(labels >= 0)
        return np.bincount(labels[keep], weights=face_areas(vertices, faces[keep]), minlength=n)

    def vertex_region(faces, labels, count):
        region = np.full(count, -1, dtype=np.int64)
        keep = labels >= 0
        region[faces[keep].ravel()] = np.repeat(labels[keep], 3)
        return region

    vertex_a = vertex_region(fa, region_a, len(va))
    vertex_b = vertex_region(fb, region_b, len(vb))
    depth_labels = np.concatenate([vertex_a[side_a["inside"]], vertex_b[side_b["inside"]]])
    depths = np.concatenate([side_a["depth"][side_a["inside"]], side_b["depth"][side_b["inside"]]])
    keep = depth_labels >= 0
    depth_labels, depths = depth_labels[keep], depths[keep]
    max_depth = np.zeros(n)
    np.maximum.at(max_depth, depth_labels, depths)
    depth_count = np.bincount(depth_labels, minlength=n)
    mean_depth = np.bincount(depth_labels, weights=depths, minlength=n) / np.maximum(depth_count, 1)
    return {
        "area_a_mm2": region_area(va, fa, region_a),
        "area_b_mm2": region_area(vb, fb, region_b),
        "max_depth_mm": max_depth,
        "mean_depth_mm": mean_depth,
        "volume_mm3": per_region(region_a, volume_a) + per_region(region_b, volume_b),
        "faces_a": np.bincount(region_a[region_a >= 0], minlength=n),
        "faces_b": np.bincount(region_b[region_b >= 0], minlength=n),
        "vertices_a": np.bincount(vertex_a[vertex_a >= 0], minlength=n),
        "vertices_b": np.bincount(vertex_b[vertex_b >= 0], minlength=n),
    }
