"""geometry/removal/pair_parts.py — the parts of two fragments that removing their overlap can touch.

Removing the overlap of fragments A and B moves only vertices near the other fragment, so the
removal methods work on each fragment's *part*: the faces with a vertex inside the *window*
(the intersection of the two bounding boxes, grown by a margin), numbered locally. A part
vertex inside the window is *inner*: every face around it is in the part; a vertex of A
outside the window is outside B's box grown by the margin, so farther than that from B.

Distances to a fragment are answered from its part (``PartDistance``): a point ``room`` mm
inside the window is farther than ``room`` − the longest edge from every face outside the
part, so the part's answer is the whole fragment's up to there; the whole fragment is asked
(Open3D, built on first use) only beyond. Signs far from the other fragment spread along
edges instead (``signed_distances``): an edge cannot cross a surface between two points both
farther from it than the edge is long.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

from bonegraph.geometry.mesh.topology import directed_edges, unique_edges
from bonegraph.geometry.removal.overlap_check import (
    PatchQuery,
    face_neighbours,
    in_box,
    longest_edge,
    outward_direction,
)
from bonegraph.geometry.spatial.broadphase import vertex_bounds
from bonegraph.geometry.spatial.kernel_arrays import COORDS, F8, FACES, array_type, coords, indices
from bonegraph.geometry.spatial.kernels import kernel
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery


def window(va: np.ndarray, vb: np.ndarray, margin_mm: float) -> tuple[np.ndarray, np.ndarray]:
    """``(lo (3,), hi (3,))`` mm: the intersection of the boxes of ``va`` and ``vb`` (n, 3) mm
    grown by ``margin_mm`` (empty, lo > hi on some axis, when they are farther apart)."""
    (lo_a, hi_a), (lo_b, hi_b) = vertex_bounds(va), vertex_bounds(vb)
    return np.maximum(lo_a, lo_b) - margin_mm, np.minimum(hi_a, hi_b) + margin_mm


def room_inside(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(k,) mm how far ``points`` (k, 3) lie inside the box [lo, hi] (negative outside)."""
    return np.minimum(points - lo, hi - points).min(axis=1)


def box_gap(points: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """(k,) mm distance of ``points`` (k, 3) to the box [lo, hi] (0 inside)."""
    return np.linalg.norm(np.maximum(np.maximum(lo - points, points - hi), 0.0), axis=1)


@kernel(COORDS, FACES, array_type(F8, 1), array_type(F8, 1))
def window_faces(vertices, faces, lo, hi):
    """``(inside (n,) bool, face_ids (f,) int64)``: the ``vertices`` (n, 3) mm inside the box
    [lo, hi] and the ``faces`` (m, 3) with a corner among them, in one pass over each."""
    inside = np.empty(len(vertices), dtype=np.bool_)
    for v in range(len(vertices)):
        inside[v] = (
            lo[0] <= vertices[v, 0] <= hi[0] and lo[1] <= vertices[v, 1] <= hi[1] and lo[2] <= vertices[v, 2] <= hi[2]
        )
    ids = np.empty(len(faces), dtype=np.int64)
    n = 0
    for f in range(len(faces)):
        if inside[faces[f, 0]] or inside[faces[f, 1]] or inside[faces[f, 2]]:
            ids[n] = f
            n += 1
    return inside, ids[:n].copy()


class Part:
    """The faces of one fragment (``vertices`` (n, 3) mm, ``faces`` (m, 3)) with a vertex in the
    window [lo, hi]: ``ids`` (k,) int64 its vertices, ``face_ids`` (f,) its faces, ``faces``
    (f, 3) in local numbering, ``vertices`` (k, 3) mm a copy, ``inner`` (k,) bool the vertices
    inside the window (all their faces are here), ``box`` the whole fragment's (lo, hi),
    ``edge_mm`` the part's longest edge."""

    def __init__(self, vertices: np.ndarray, faces: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> None:
        self.whole = (coords(vertices), indices(faces))
        inside, self.face_ids = window_faces(*self.whole, lo, hi)
        self.ids, local = np.unique(self.whole[1][self.face_ids], return_inverse=True)
        self.faces = local.reshape(-1, 3).astype(np.int64)
        self.vertices = self.whole[0][self.ids]
        self.inner = inside[self.ids]
        self.box = vertex_bounds(self.whole[0])
        self.edge_mm = longest_edge(self.vertices, self.faces) if len(self.faces) else 0.0
        self._query: SurfaceQuery | None = None
        self._local_faces: np.ndarray | None = None
        self._neighbours: np.ndarray | None = None

    def neighbours(self) -> np.ndarray:
        """(f, 3) int64 ``face_neighbours`` of the part's faces (-1 across its rim)."""
        if self._neighbours is None:
            self._neighbours = face_neighbours(self.faces)
        return self._neighbours

    def query(self) -> SurfaceQuery:
        """The whole fragment's ``SurfaceQuery`` (built on first use)."""
        if self._query is None:
            self._query = SurfaceQuery(*self.whole)
        return self._query

    def local_faces(self) -> np.ndarray:
        """(m,) int64: the local id of every face of the whole fragment, -1 outside the part."""
        if self._local_faces is None:
            self._local_faces = np.full(len(self.whole[1]), -1, dtype=np.int64)
            self._local_faces[self.face_ids] = np.arange(len(self.face_ids))
        return self._local_faces

    def scatter(self, local: np.ndarray, whole: np.ndarray) -> np.ndarray:
        """A copy of ``whole`` (n, ...) with ``local`` (k, ...) at the part's vertices."""
        out = np.array(whole)
        out[self.ids] = local
        return out


class PartDistance:
    """Signed distance (mm, negative inside) to the whole of a fragment, answered from its
    ``part`` for points inside the window [lo, hi] (see the module docstring)."""

    def __init__(self, part: Part, lo: np.ndarray, hi: np.ndarray) -> None:
        self.part, self.lo, self.hi = part, lo, hi
        self.patch = PatchQuery(part.vertices, part.faces, np.ones(len(part.faces), dtype=bool), part.neighbours())

    def signed_distance(self, points: np.ndarray, radius_mm: float | np.ndarray) -> np.ndarray:
        """(k,) mm signed distance of ``points`` (k, 3) mm, exact within ``radius_mm`` (scalar or
        (k,)), ``inf`` for points farther than that from the fragment (inside or outside)."""
        radius = np.broadcast_to(np.asarray(radius_mm, dtype=np.float64), len(points))
        if len(points) == 0:
            return np.zeros(0)
        sure = np.minimum(radius, room_inside(points, self.lo, self.hi) - self.part.edge_mm)
        sd, _, face = self.patch.signed_distance(points, np.maximum(sure, 0.0))
        unsure = np.flatnonzero((face < 0) & (sure < radius))
        if len(unsure):
            whole = self.part.query().signed_distance(points[unsure])
            sd[unsure] = np.where(np.abs(whole) <= radius[unsure], whole, np.inf)
        return sd


def signed_distances(part: Part, other: PartDistance, reach_mm: float) -> np.ndarray:
    """(k,) mm signed distance of ``part``'s vertices to the other fragment, exact wherever it
    is below ``reach_mm`` and for every vertex inside the other; ``inf`` for the vertices
    known to be farther outside.

    Inner vertices near the other's box are searched within ``max(reach, longest edge)``; of
    those not found, the ones outside the other's box are outside, and the ones inside it
    (farther than any edge is long) take the side of a known neighbour across the graph of such
    vertices; a group with no known neighbour asks the whole other fragment once; vertices found
    inside get their exact distance from it.
    """
    v = part.vertices
    sd = np.full(len(v), np.inf)
    radius = max(reach_mm, part.edge_mm) + 1e-6
    gap = box_gap(v, *other.part.box)
    ids = np.flatnonzero(part.inner & (gap < radius))
    if len(ids) == 0:
        return sd
    found = other.signed_distance(v[ids], radius)
    sd[ids] = found
    far_inside_box = np.zeros(len(v), dtype=bool)
    far_inside_box[ids[np.isinf(found) & (gap[ids] == 0.0)]] = True
    if far_inside_box.any():
        inside = far_side(v, part.faces, far_inside_box, np.where(np.isinf(sd), 1, np.sign(sd)), other)
        deep = np.flatnonzero(inside)
        if len(deep):
            sd[deep] = other.part.query().signed_distance(v[deep])
    return sd


def far_side(
    vertices: np.ndarray, faces: np.ndarray, far: np.ndarray, sign: np.ndarray, other: PartDistance
) -> np.ndarray:
    """(k,) bool: the ``far`` (k,) bool vertices of (``vertices`` (k, 3) mm, ``faces``), each
    farther from the other fragment than any edge is long, that lie inside it, given the
    ``sign`` (k,) (+1 outside, -1 inside) of every vertex that is not far. A group of far
    vertices joined by edges is on one side, that of its known neighbours; a group with none
    (or, from rounding, with both) asks the whole other fragment about one of its vertices."""
    edges = unique_edges(directed_edges(faces), len(vertices))
    ids = np.flatnonzero(far)
    index = np.full(len(far), -1, dtype=np.int64)
    index[ids] = np.arange(len(ids))
    within = edges[far[edges].all(axis=1)]
    graph = sp.coo_matrix(
        (np.ones(len(within)), (index[within[:, 0]], index[within[:, 1]])), shape=(len(ids), len(ids))
    )
    count, group = connected_components(graph, directed=False)
    border = edges[far[edges].sum(axis=1) == 1]
    far_end = np.where(far[border[:, 0]], border[:, 0], border[:, 1])
    known_end = np.where(far[border[:, 0]], border[:, 1], border[:, 0])
    outside, inside = np.zeros(count, dtype=bool), np.zeros(count, dtype=bool)
    outside[group[index[far_end[sign[known_end] > 0]]]] = True
    inside[group[index[far_end[sign[known_end] < 0]]]] = True
    ask = np.flatnonzero(outside == inside)
    if len(ask):
        first = np.zeros(count, dtype=np.int64)
        first[group[::-1]] = np.arange(len(ids))[::-1]  # the first vertex of every group
        inside[ask] = other.part.query().occupancy(vertices[ids[first[ask]]])
    result = np.zeros(len(far), dtype=bool)
    result[ids] = inside[group]
    return result


class MovingSurface:
    """Signed distance to a closed fragment of which only some vertices of its ``part`` move.

    ``moved_faces`` (f,) bool the part's faces touching vertices that may move,
    ``buffer_faces`` (f,) bool a superset (the moved faces and a few rings around them).

    ``near_points`` (k, 3) mm, when given, are where the queries will come from (the other
    fragment's free vertices) and ``reach_mm`` how far: the *piece* = the buffer and every face
    with a vertex within ``reach_mm`` + the longest edge of a near point is then queried alone,
    at its current positions (``PatchQuery``). Any face outside the piece is farther than
    ``reach_mm − |p − nearest near point|`` from a query point ``p``, so the piece's answer is the
    whole fragment's wherever it is nearer than that bound; the other points (and every point
    without ``near_points``) take the whole-fragment path: the part's original surface where its
    closest face is unmoved, else the buffer at its current positions, the nearer answer winning.
    """

    def __init__(
        self,
        part: Part,
        moved_faces: np.ndarray,
        buffer_faces: np.ndarray,
        near_points: np.ndarray | None = None,
        reach_mm: float = 0.0,
    ) -> None:
        self.part = part
        self.moved_faces = np.asarray(moved_faces, dtype=bool)
        self.buffer_faces = np.asarray(buffer_faces, dtype=bool) | self.moved_faces
        self.tree = None
        piece = self.buffer_faces
        if near_points is not None and len(near_points):
            from scipy.spatial import cKDTree

            grown = reach_mm + part.edge_mm
            self.tree = cKDTree(near_points)
            candidates = np.flatnonzero(in_box(part.vertices, near_points, grown))
            distance, _ = self.tree.query(part.vertices[candidates], distance_upper_bound=grown)
            close = np.zeros(len(part.vertices), dtype=bool)
            close[candidates[np.isfinite(distance)]] = True
            piece = piece | close[part.faces].any(axis=1)
            self.exact_within = reach_mm
        self.buffer = PatchQuery(part.vertices, part.faces, self.buffer_faces, part.neighbours())
        self.piece = PatchQuery(part.vertices, part.faces, piece, part.neighbours()) if self.tree else None

    def signed_distance(
        self,
        points: np.ndarray,
        current: np.ndarray,
        radius_mm: float | np.ndarray = np.inf,
        spread_mm: float | np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(sd (k,) mm, outward (k, 3) unit, face (k,) int64)`` of ``points`` (k, 3) mm to the
        fragment whose part's vertices are now ``current`` (p, 3) mm, and the part's face
        nearest each (-1: a face outside the part); ``inf`` and face -1 for points with no face
        within ``radius_mm`` (scalar or (k,)) — outside, when the caller knows none can lie
        deeper inside than that (points the piece cannot answer get the whole fragment's exact
        answer, within the radius or not). ``spread_mm`` (scalar or (k,)), when given, bounds
        each point's distance to the near points: only answers beyond the reach less that are
        checked against them."""
        if len(points) == 0:
            return np.zeros(0), np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
        if self.piece is None:
            return self._whole(points, current)
        radius = np.broadcast_to(np.minimum(radius_mm, self.exact_within), len(points))
        sd, outward, face = self.piece.at(current).signed_distance(points, radius)
        needed = np.where(face >= 0, np.abs(sd), radius)  # how far the piece must be exact
        surely = self.exact_within - spread_mm if spread_mm is not None else -np.inf
        check = np.flatnonzero(needed > surely)
        if len(check):
            near = self.tree.query(points[check], distance_upper_bound=self.exact_within)[0]
            unsure = check[needed[check] > self.exact_within - near]  # the piece is exact up to here
            if len(unsure):
                sd[unsure], outward[unsure], face[unsure] = self._whole(points[unsure], current)
        return sd, outward, face

    def _whole(self, points: np.ndarray, current: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """The whole-fragment answer: original where its closest face is unmoved, else the buffer."""
        sd_original, closest, whole_faces, normals = self.part.query().signed_closest_points(points)
        dir_original = outward_direction(points - closest, sd_original, normals)
        original_faces = self.part.local_faces()[whole_faces]
        sd_patch, dir_patch, patch_faces = self.buffer.at(current).signed_distance(points)
        unmoved = (original_faces < 0) | ~self.moved_faces[np.maximum(original_faces, 0)]
        use_original = unmoved & (np.abs(sd_original) <= np.abs(sd_patch))
        sd = np.where(use_original, sd_original, sd_patch)
        outward = np.where(use_original[:, None], dir_original, dir_patch)
        return sd, outward, np.where(use_original, original_faces, patch_faces)
