"""geometry/mesh/topology.py — edge and vertex incidence of a triangle mesh, in linear time.

Everything here works on ``faces`` (m, 3) int indices (and ``vertices`` (n, 3) float64 mm
where geometry is needed) with sorting and sparse graphs only: no loop over triangles and
no quadratic test. A *closed* (watertight) mesh has every edge shared by exactly two
faces; it is *consistently oriented* when each such edge is traversed once in each
direction; a *non-manifold vertex* has more than one fan of faces around it.

Main entry points: ``edge_topology(faces)``, ``is_watertight(faces)``,
``connected_components(faces)``, ``orient_faces(vertices, faces)``, ``mesh_report(V, F)``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class EdgeTopology:
    """Undirected edges of a mesh and how faces use them.

    ``edges`` (e, 2) int64 sorted vertex pairs (lo < hi); ``face_count`` (e,) faces per edge;
    ``face_edge`` (m, 3) edge id of face corner-edge k (from corner k to corner k+1);
    ``same_direction`` (e,) bool: some two faces traverse the edge the same way;
    ``half_edge_order`` (3m,) half-edge ids (rows of ``directed_edges``) grouped by edge.
    """

    edges: np.ndarray
    face_count: np.ndarray
    face_edge: np.ndarray
    same_direction: np.ndarray
    half_edge_order: np.ndarray

    def consecutive_pairs(self) -> tuple[np.ndarray, np.ndarray]:
        """Half-edge ids ``(a, b)`` of neighbours in ``half_edge_order`` that share an edge."""
        order = self.half_edge_order
        edge_of = self.face_edge.reshape(-1)
        same = edge_of[order[1:]] == edge_of[order[:-1]]
        return order[:-1][same], order[1:][same]

    @property
    def boundary_edges(self) -> np.ndarray:
        """(b, 2) edges used by exactly one face (the rims of holes)."""
        return self.edges[self.face_count == 1]

    @property
    def nonmanifold_edges(self) -> np.ndarray:
        """(k, 2) edges used by three or more faces."""
        return self.edges[self.face_count > 2]

    @property
    def n_boundary_edges(self) -> int:
        return int(np.count_nonzero(self.face_count == 1))

    @property
    def n_nonmanifold_edges(self) -> int:
        return int(np.count_nonzero(self.face_count > 2))

    @property
    def n_misoriented_edges(self) -> int:
        """Manifold edges whose two faces traverse them the same way (orientation flips)."""
        return int(np.count_nonzero(self.same_direction & (self.face_count == 2)))


def distinct_corners(faces: np.ndarray) -> np.ndarray:
    """(m,) bool: the faces (m, 3) whose three corners are three different vertices."""
    return (faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2]) & (faces[:, 2] != faces[:, 0])


def side_by_side(meshes: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """One (V, F) holding every mesh (V (n, 3) mm, F (m, 3)) of ``meshes``, faces renumbered."""
    offsets = np.cumsum([0] + [len(v) for v, _ in meshes[:-1]])
    vertices = np.concatenate([v for v, _ in meshes])
    faces = np.concatenate([f + offset for (_, f), offset in zip(meshes, offsets, strict=True)])
    return vertices, faces


def directed_edges(faces: np.ndarray) -> np.ndarray:
    """(3m, 2) int64 half-edges ``(f[k], f[k+1])``, face-major: row 3*i+k belongs to face i."""
    faces = np.asarray(faces, dtype=np.int64)
    return np.stack([faces, np.roll(faces, -1, axis=1)], axis=2).reshape(-1, 2)


def _edge_keys(pairs: np.ndarray, n: int) -> np.ndarray:
    """(k,) int64 key of each unordered vertex pair, ``lo * n + hi``."""
    lo = np.minimum(pairs[:, 0], pairs[:, 1])  # the axis=1 reductions cost several times more
    hi = np.maximum(pairs[:, 0], pairs[:, 1])
    return lo * np.int64(n) + hi


def unique_edges(pairs: np.ndarray, n: int) -> np.ndarray:
    """(e, 2) int64 the distinct unordered vertex pairs of ``pairs`` (k, 2) (ids < ``n``), lo < hi."""
    keys = np.unique(_edge_keys(np.asarray(pairs, dtype=np.int64), n))
    return np.stack([keys // n, keys % n], axis=1)


def edge_topology(faces: np.ndarray) -> EdgeTopology:
    """Undirected edges of ``faces`` (m, 3) int with face counts and orientation agreement."""
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    half = directed_edges(faces)
    n = int(faces.max()) + 1 if faces.size else 1
    keys = _edge_keys(half, n)
    order = np.argsort(keys)
    sorted_keys = keys[order]
    first = np.ones(len(keys), dtype=bool)
    first[1:] = sorted_keys[1:] != sorted_keys[:-1]
    inverse = np.empty(len(keys), dtype=np.int64)
    inverse[order] = np.cumsum(first) - 1
    unique = sorted_keys[first]
    count = np.diff(np.append(np.flatnonzero(first), len(keys)))
    edges = np.stack([unique // n, unique % n], axis=1)
    # two faces run an edge the same way when it has two half-edges going lo -> hi (or hi -> lo)
    forward = np.bincount(inverse, weights=half[:, 0] < half[:, 1], minlength=len(unique))
    same_direction = (forward >= 2) | (count - forward >= 2)
    return EdgeTopology(edges, count.astype(np.int64), inverse.reshape(-1, 3), same_direction, order)


def is_watertight(faces: np.ndarray) -> bool:
    """True when every edge of ``faces`` (m, 3) is shared by exactly two faces (and m > 0)."""
    faces = np.asarray(faces).reshape(-1, 3)
    if len(faces) == 0:
        return False
    return bool(np.all(edge_topology(faces).face_count == 2))


def graph_components(n: int, rows: np.ndarray, cols: np.ndarray) -> tuple[int, np.ndarray]:
    """``(count, labels (n,))`` connected components of the undirected graph on nodes 0..n-1 with
    edges (``rows``, ``cols``) (scipy's ``connected_components``; scipy.sparse is imported here, on
    first use: ~0.25 s in a fresh process, which ``face_areas`` and the like need not pay)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components as csgraph_components

    graph = sp.coo_matrix((np.ones(len(rows), dtype=np.int8), (rows, cols)), shape=(n, n))
    return csgraph_components(graph, directed=False)


def connected_components(faces: np.ndarray, n_vertices: int | None = None) -> tuple[int, np.ndarray]:
    """Components of faces connected through shared vertices.

    Returns ``(count, labels)`` with ``labels`` (m,) int64 in ``0..count-1``, numbered by
    decreasing face count (label 0 is the largest component; ties by first face).
    """
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        return 0, np.zeros(0, dtype=np.int64)
    n = max(int(faces.max()) + 1, n_vertices or 0)
    half = directed_edges(faces)
    _, vertex_labels = graph_components(n, half[:, 0], half[:, 1])
    raw = vertex_labels[faces[:, 0]]
    _, raw = np.unique(raw, return_inverse=True)
    sizes = np.bincount(raw)
    first = np.empty(len(sizes), dtype=np.int64)
    first[raw[::-1]] = np.arange(len(faces))[::-1]  # the last write wins: the first face of each
    rank = np.lexsort((first, -sizes))
    relabel = np.empty_like(rank)
    relabel[rank] = np.arange(len(rank))
    return len(sizes), relabel[raw].astype(np.int64)


def nonmanifold_vertices(
    faces: np.ndarray, n_vertices: int | None = None, topo: EdgeTopology | None = None
) -> np.ndarray:
    """(k,) int64 vertices whose incident faces form more than one edge-connected fan.

    Corners (face, vertex) are joined when their faces share an edge through the vertex;
    a vertex with several corner groups is a pinch point (e.g. two cones touching at a tip).
    """
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        return np.zeros(0, dtype=np.int64)
    n = max(int(faces.max()) + 1, n_vertices or 0)
    topo = topo if topo is not None else edge_topology(faces)
    m = len(faces)
    corner = np.arange(3 * m).reshape(m, 3)
    # faces meeting at an edge (consecutive half-edges of it) join their corners at both ends
    start_corner = corner.reshape(-1)
    end_corner = np.roll(corner, -1, axis=1).reshape(-1)
    start_vertex = faces.reshape(-1)
    a, b = topo.consecutive_pairs()
    a_corners = np.stack([start_corner[a], end_corner[a]], axis=1)
    b_corners = np.stack([start_corner[b], end_corner[b]], axis=1)
    swap = start_vertex[a_corners[:, 0]] != start_vertex[b_corners[:, 0]]
    b_corners[swap] = b_corners[swap][:, ::-1]
    rows = np.concatenate([a_corners[:, 0], a_corners[:, 1]])
    cols = np.concatenate([b_corners[:, 0], b_corners[:, 1]])
    fan_count, corner_labels = graph_components(3 * m, rows, cols)
    # a fan's corners all sit on one vertex, so fans per vertex = fans whose vertex it is
    fan_vertex = np.empty(fan_count, dtype=np.int64)
    fan_vertex[corner_labels] = start_vertex
    fans_per_vertex = np.bincount(fan_vertex, minlength=n)
    return np.flatnonzero(fans_per_vertex > 1).astype(np.int64)


def orientation_flips(faces: np.ndarray, topo: EdgeTopology | None = None) -> tuple[np.ndarray, bool]:
    """Per-face flips that make every component coherently oriented, and orientability.

    Solves the orientation as a 2-colouring over manifold edges: face ``f`` and its mirror
    ``f'`` are graph nodes; neighbours that agree join ``f-g``, neighbours that disagree join
    ``f-g'``. Returns ``(flip (m,) bool, orientable)``; ``orientable`` is False when some
    component forces a face to equal its own mirror (a Moebius-like band), in which case the
    flips are still the best effort from the spanning labelling.
    """
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    m = len(faces)
    if m == 0:
        return np.zeros(0, dtype=bool), True
    topo = topo if topo is not None else edge_topology(faces)
    half = directed_edges(faces)
    first, second = topo.consecutive_pairs()
    manifold = topo.face_count[topo.face_edge.reshape(-1)[first]] == 2
    first, second = first[manifold], second[manifold]
    f, g = first // 3, second // 3
    agree = half[first, 0] != half[second, 0]  # opposite traversal = consistent
    rows = np.concatenate([f, f + m])
    cols = np.concatenate([np.where(agree, g, g + m), np.where(agree, g + m, g)])
    _, labels = graph_components(2 * m, rows, cols)
    plus, minus = labels[:m], labels[m:]
    orientable = bool(np.all(plus != minus))
    return plus > minus, orientable


def signed_volumes(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m,) float64 mm³ signed tetra volume of each face with the origin (sum = mesh volume).

    Vertices are centred on their bounding box first so the sum is accurate far from origin.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0)) if len(vertices) else 0.0
    tri = (vertices - centre)[np.asarray(faces, dtype=np.int64)]
    return np.einsum("ij,ij->i", tri[:, 0], np.cross(tri[:, 1], tri[:, 2])) / 6.0


def signed_volume(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Enclosed volume in mm³ of a closed mesh (positive when normals point outward)."""
    return float(signed_volumes(vertices, faces).sum())


def face_cross(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m, 3) mm²: ``(v1 − v0) × (v2 − v0)`` of each face (twice its area along its normal),
    written out per component (``np.cross`` on (m, 3) rows costs several times more)."""
    v0, v1, v2 = (vertices[faces[:, k]] for k in range(3))
    e1, e2 = v1 - v0, v2 - v0
    cross = np.empty_like(e1)
    cross[:, 0] = e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1]
    cross[:, 1] = e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2]
    cross[:, 2] = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    return cross


def vertex_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(n, 3) unit area-weighted vertex normals of (``vertices`` (n, 3), ``faces`` (m, 3)); zero rows for
    unreferenced vertices."""
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    cross = face_cross(np.asarray(vertices, dtype=np.float64), faces)
    corners = faces.reshape(-1)
    normals = np.stack([np.bincount(corners, np.repeat(cross[:, k], 3), minlength=len(vertices)) for k in range(3)],
                       axis=1)
    length = np.linalg.norm(normals, axis=1, keepdims=True)
    return np.divide(normals, length, out=np.zeros_like(normals), where=length > 0)


def face_areas(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m,) float64 mm² area of each face."""
    cross = face_cross(np.asarray(vertices, dtype=np.float64), np.asarray(faces, dtype=np.int64).reshape(-1, 3))
    return 0.5 * np.linalg.norm(cross, axis=1)


def folded_faces(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m,) bool faces turned against the surface around them: the face's normal opposes the
    area-weighted normal of the faces sharing a corner with it (a local fold, which a print
    carries as a self-overlap). A degenerate face never counts; the faces along a knife edge
    can (both sides weigh in)."""
    cross = face_cross(vertices, faces)
    corner_sums = np.column_stack(
        [
            sum(np.bincount(faces[:, k], weights=cross[:, axis], minlength=len(vertices)) for k in range(3))
            for axis in range(3)
        ]
    )
    around = corner_sums[faces[:, 0]] + corner_sums[faces[:, 1]] + corner_sums[faces[:, 2]] - 3.0 * cross
    return np.einsum("ij,ij->i", cross, around) < 0.0


def surface_area(vertices: np.ndarray, faces: np.ndarray) -> float:
    """Total surface area in mm²."""
    return float(face_areas(vertices, faces).sum())


def orient_faces(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, int]:
    """Faces (m, 3) int32 made coherent per component and outward (positive volume per shell).

    Returns ``(faces, n_flipped)``. Shells with zero volume (open sheets) keep the majority
    orientation of their original faces.
    """
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    flip, _ = orientation_flips(faces)
    # keep the orientation most faces already had, then fix the sign of each shell's volume
    count, labels = connected_components(faces, len(vertices))
    flipped_share = np.bincount(labels, weights=flip, minlength=count) / np.bincount(labels, minlength=count)
    flip ^= (flipped_share > 0.5)[labels]
    oriented = np.where(flip[:, None], faces[:, ::-1], faces)
    volume = np.bincount(labels, weights=signed_volumes(vertices, oriented), minlength=count)
    inward = volume < 0
    flip ^= inward[labels]
    oriented = np.where(flip[:, None], faces[:, ::-1], faces)
    return oriented.astype(np.int32), int(np.count_nonzero(flip))


def mesh_report(vertices: np.ndarray, faces: np.ndarray) -> dict:
    """Print-readiness numbers of (V, F): counts, holes, non-manifold parts, volume, area, bbox.

    ``vertices`` (n, 3) float64 mm, ``faces`` (m, 3) int. Keys: faces, vertices, components,
    boundary_edges, nonmanifold_edges, nonmanifold_vertices, misoriented_edges, watertight,
    orientable, consistently_oriented, volume_mm3, area_mm2, bbox_min_mm, bbox_max_mm.
    """
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64).reshape(-1, 3)
    topo = edge_topology(faces)
    count, _ = connected_components(faces, len(vertices))
    _, orientable = orientation_flips(faces, topo)
    watertight = len(faces) > 0 and bool(np.all(topo.face_count == 2))
    used = np.zeros(len(vertices), dtype=bool)
    used[faces.reshape(-1)] = True
    bbox = vertices[used] if used.any() else np.zeros((1, 3))
    return {
        "faces": len(faces),
        "vertices": len(vertices),
        "unreferenced_vertices": int(len(vertices) - used.sum()),
        "components": count,
        "boundary_edges": topo.n_boundary_edges,
        "nonmanifold_edges": topo.n_nonmanifold_edges,
        "nonmanifold_vertices": len(nonmanifold_vertices(faces, len(vertices), topo)),
        "misoriented_edges": topo.n_misoriented_edges,
        "watertight": watertight,
        "orientable": orientable,
        "consistently_oriented": not np.any(topo.same_direction),
        "volume_mm3": signed_volume(vertices, faces) if len(faces) else 0.0,
        "area_mm2": surface_area(vertices, faces),
        "bbox_min_mm": bbox.min(axis=0).tolist(),
        "bbox_max_mm": bbox.max(axis=0).tolist(),
    }


def boundary_loops(faces: np.ndarray, topo: EdgeTopology | None = None) -> tuple[int, np.ndarray]:
    """Holes of a mesh: ``(count, sizes)`` of connected rims of boundary edges.

    ``sizes`` (count,) int64 number of boundary edges per rim, largest first.
    """
    rim = (topo if topo is not None else edge_topology(faces)).boundary_edges
    if len(rim) == 0:
        return 0, np.zeros(0, dtype=np.int64)
    used, pairs = np.unique(rim, return_inverse=True)
    pairs = pairs.reshape(-1, 2)
    count, labels = graph_components(len(used), pairs[:, 0], pairs[:, 1])
    sizes = np.sort(np.bincount(labels[pairs[:, 0]], minlength=count))[::-1]
    return count, sizes.astype(np.int64)
