"""geometry/mesh/neighbourhood.py — vertex neighbourhoods of a mesh and umbrella steps over them.

``vertex_adjacency`` (edge graph), ``grow`` (k-ring dilation), ``faces_touching``,
``label_regions`` (edge-connected groups) and ``UmbrellaOperator`` (umbrella-Laplacian steps on
the free vertices, the others held): shared by the removal methods, the surface offset and the
wall measures.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components


def vertex_adjacency(faces: np.ndarray, n_vertices: int) -> sp.csr_matrix:
    """(n, n) float64 CSR with 1 where two vertices share an edge of ``faces`` (m, 3) int."""
    faces = np.asarray(faces, dtype=np.int64)
    rows = np.concatenate([faces[:, 0], faces[:, 1], faces[:, 2]])
    cols = np.concatenate([faces[:, 1], faces[:, 2], faces[:, 0]])
    graph = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(n_vertices, n_vertices)).tocsr()
    graph = graph + graph.T
    graph.data[:] = 1.0
    return graph


def grow(mask: np.ndarray, adjacency: sp.csr_matrix, rings: int) -> np.ndarray:
    """(n,) bool ``mask`` dilated by ``rings`` edge rings over ``adjacency`` (n, n), or until it
    covers its connected components (a large ``rings`` then costs their diameter, not ``rings``)."""
    out = np.asarray(mask, dtype=bool).copy()
    count = np.count_nonzero(out)
    for _ in range(rings):  # each ring is a sparse product over all vertices
        out |= (adjacency @ out.astype(np.float64)) > 0
        count, before = np.count_nonzero(out), count
        if count == before:
            break
    return out


def faces_touching(faces: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(m,) bool faces of ``faces`` (m, 3) with at least one vertex in ``mask`` (n,) bool."""
    return mask[faces].any(axis=1)


class UmbrellaOperator:
    """Umbrella steps restricted to the ``free`` vertices of a mesh, the others held fixed.

    ``adjacency`` (n, n) CSR, ``free`` (n,) bool. ``step(vertices, iterations, weight)`` updates
    the free rows of ``vertices`` (n, 3) mm in place with ``x ← x + weight · (mean nbr − x)``;
    with ``only`` (n,) bool just those free rows move, the other free ones held like the fixed
    ones (the operator of ``free & only`` without building it).
    """

    def __init__(self, adjacency: sp.csr_matrix, free: np.ndarray) -> None:
        self.free = np.flatnonzero(free)
        self.fixed = np.flatnonzero(~np.asarray(free, dtype=bool))
        rows = adjacency[self.free]
        degree = np.asarray(rows.sum(axis=1)).ravel()
        scale = sp.diags(1.0 / np.maximum(degree, 1.0))
        self.free_part = (scale @ rows[:, self.free]).tocsr()
        self.fixed_part = (scale @ rows[:, self.fixed]).tocsr()

    def step(self, vertices: np.ndarray, iterations: int, weight: float, only: np.ndarray | None = None) -> None:
        if len(self.free) == 0 or iterations <= 0:
            return
        pinned = self.fixed_part @ vertices[self.fixed]
        x = vertices[self.free]
        rate = weight if only is None else weight * only[self.free][:, None]
        for _ in range(iterations):  # each iteration is one sparse product over all free vertices
            x += rate * (self.free_part @ x + pinned - x)
        vertices[self.free] = x


def label_regions(adjacency: sp.csr_matrix, mask: np.ndarray) -> tuple[int, np.ndarray]:
    """Edge-connected groups of the ``mask`` (n,) vertices: ``(count, labels (n,) int, -1 off)``."""
    ids = np.flatnonzero(mask)
    labels = np.full(len(mask), -1, dtype=np.int64)
    if len(ids) == 0:
        return 0, labels
    count, sub = connected_components(adjacency[ids][:, ids], directed=False)
    labels[ids] = sub
    return int(count), labels
