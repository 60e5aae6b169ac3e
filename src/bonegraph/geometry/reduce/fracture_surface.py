"""geometry/reduce/fracture_surface.py — find a fragment's fracture surface: its rough, non-cortical faces.

The cortex of a bone is smooth at the scale of a few millimetres once curvature is allowed
for; a fracture surface is not. Per vertex, a quadric height field ``h = ax² + bxy + cy² + dx
+ ey + f`` is fitted (least squares) to the vertices within ``radius_mm`` in the frame of their
principal axes (the local plane fit: the least principal axis is the height), and the RMS of
its residuals is the vertex's *roughness* (mm). The quadric absorbs the bending of the shaft and
of the condyles, so a cortex 12 mm in radius scores ~0.02 mm where a plane fit gives ~0.1 mm,
while roughness at the sampling scale stays. A face is rough when the mean roughness of its
corners is at least ``roughness_mm``; the rough set is closed by ``close_rings`` vertex rings
(dilated, then eroded: pits and ridges of a fracture that fit a quadric are taken in) and
edge-connected groups below ``min_area_mm2`` are dropped (ridges and spots on the cortex).
On the LHDL femur cut by a rough oblique surface (native 1.4 mm edges) the fracture faces
score median ~0.2 mm, 95 % of the cortex below 0.06 mm (``bench/bench_reduce_auto.py``
reports precision and recall against the cut faces).
"""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.mesh.neighbourhood import grow, label_regions, vertex_adjacency
from bonegraph.geometry.mesh.topology import face_areas, vertex_normals

ROUGHNESS_MM = 0.12  # mm: the default rough-face threshold (FractureOptions and the match node share it)
MIN_NEIGHBOURS = 6  # a quadric has 6 coefficients: fewer neighbours leave it undetermined


def vertex_roughness(vertices: np.ndarray, faces: np.ndarray, radius_mm: float, facing_deg: float = 60.0) -> np.ndarray:
    """(n,) float64 mm: RMS residual of the local quadric fit at each vertex of (``vertices`` (n, 3) mm,
    ``faces`` (m, 3) int).

    The fit takes the vertices within ``radius_mm`` whose normal is within ``facing_deg`` of the
    vertex's own, so that the cortex beside a fracture crest is fitted without the fracture
    surface across the crest. Vertices with fewer than ``MIN_NEIGHBOURS`` get 0 (too sparse to tell).
    """
    from scipy.spatial import cKDTree

    vertices = np.asarray(vertices, dtype=np.float64)
    normals = vertex_normals(vertices, faces)
    neighbours = cKDTree(vertices).query_ball_point(vertices, radius_mm, return_sorted=True)
    counts = np.fromiter((len(ids) for ids in neighbours), dtype=np.int64, count=len(vertices))
    members = np.concatenate([np.asarray(ids, dtype=np.int64) for ids in neighbours])
    owners = np.repeat(np.arange(len(vertices)), counts)
    alike = np.einsum("ij,ij->i", normals[members], normals[owners]) >= np.cos(np.radians(facing_deg))
    members, owners = members[alike], owners[alike]
    counts = np.bincount(owners, minlength=len(vertices))
    starts = np.concatenate([[0], np.cumsum(counts)[:-1]])
    offsets = vertices[members] - vertices[owners]
    centred = offsets - (np.add.reduceat(offsets, starts, axis=0) / counts[:, None])[owners]
    covariance = np.add.reduceat(centred[:, :, None] * centred[:, None, :], starts, axis=0)
    _, axes = np.linalg.eigh(covariance)  # columns by ascending spread: the first is the normal
    local = np.einsum("kij,ki->kj", axes[owners], offsets)
    height, x, y = local[:, 0], local[:, 1], local[:, 2]
    design = np.stack([x * x, x * y, y * y, x, y, np.ones_like(x)], axis=1)
    normal_matrix = np.add.reduceat(design[:, :, None] * design[:, None, :], starts, axis=0)
    right = np.add.reduceat(design * height[:, None], starts, axis=0)
    scale = radius_mm**2 * 1e-9  # Tikhonov: keeps the solve finite where neighbours are degenerate
    coefficients = np.linalg.solve(normal_matrix + scale * np.eye(6), right[:, :, None])[:, :, 0]
    residual = height - np.einsum("ki,ki->k", design, coefficients[owners])
    roughness = np.sqrt(np.add.reduceat(residual**2, starts) / counts)
    roughness[counts < MIN_NEIGHBOURS] = 0.0
    return roughness


def smooth_face_normals(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m, 3) unit outward normals of the faces, each the mean of its corners' ``vertex_normals`` (so the
    marching-cubes staircase does not tilt it)."""
    normals = vertex_normals(vertices, faces)[faces].mean(axis=1)
    return normals / np.maximum(np.linalg.norm(normals, axis=1), 1e-12)[:, None]


def fracture_faces(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    radius_mm: float = 3.0,
    roughness_mm: float = ROUGHNESS_MM,
    close_rings: int = 1,
    min_area_mm2: float = 20.0,
) -> np.ndarray:
    """(m,) bool: the faces of (``vertices`` (n, 3) mm, ``faces`` (m, 3) int) on a fracture surface."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    rough_vertex = vertex_roughness(vertices, faces, radius_mm)
    rough_face = rough_vertex[faces].mean(axis=1) >= roughness_mm
    return tidy_surface(vertices, faces, rough_face, close_rings, min_area_mm2)


def tidy_surface(vertices: np.ndarray, faces: np.ndarray, marked: np.ndarray, close_rings: int,
                 min_area_mm2: float) -> np.ndarray:
    """(m,) bool: the ``marked`` (m,) faces closed by ``close_rings`` vertex rings (dilated, then eroded), in
    edge-connected groups of at least ``min_area_mm2``."""
    adjacency = vertex_adjacency(faces, len(vertices))
    corners = np.zeros(len(vertices), dtype=bool)
    corners[faces[marked].ravel()] = True
    closed = ~grow(~grow(corners, adjacency, close_rings), adjacency, close_rings)
    in_surface = closed[faces].all(axis=1) | marked
    return in_surface & large_regions(faces, in_surface, face_areas(vertices, faces), min_area_mm2)


def large_regions(faces: np.ndarray, mask: np.ndarray, areas: np.ndarray, min_area_mm2: float) -> np.ndarray:
    """(m,) bool: the ``mask`` faces in edge-connected groups of at least ``min_area_mm2`` (``areas`` (m,) mm²)."""
    ids = np.flatnonzero(mask)
    out = np.zeros(len(faces), dtype=bool)
    if len(ids) == 0:
        return out
    # faces are joined through shared edges: a face graph whose nodes are faces, via their vertices
    corner_faces = np.repeat(ids, 3)
    corners = faces[ids].ravel()
    vertex_count = int(corners.max()) + 1
    import scipy.sparse as sp

    incidence = sp.csr_matrix((np.ones(len(corners)), (corner_faces, corners)), shape=(len(faces), vertex_count))
    shared = (incidence @ incidence.T).tocsr()
    shared.data = (shared.data >= 2).astype(np.float64)  # two shared corners: a shared edge
    shared.eliminate_zeros()
    count, labels = label_regions(shared, mask)
    region_area = np.bincount(labels[ids], weights=areas[ids], minlength=count)
    out[ids] = region_area[labels[ids]] >= min_area_mm2
    return out
