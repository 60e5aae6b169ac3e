"""geometry/mesh/smoothing.py — Laplacian, Taubin and HC smoothing as sparse operators, maskable.

All three iterate one sparse matrix-vector product per step with the uniform *umbrella*
operator ``A`` (each vertex to the mean of its neighbours; a vertex on a hole's rim
averages only its rim neighbours, so holes keep their outline). A vertex ``mask``
((n,) bool, True = may move) turns rows outside it into identity rows, so vertices outside
the mask never move — exactly, not approximately. PyMeshLab's filters offer no mask for HC
and only a selection-by-expression for the others; the sparse form gives the exact
guarantee, runs in linear time per step and needs no MeshSet.

- ``laplacian_smooth``: x <- x + lambda (A x - x), shrinks.
- ``taubin_smooth``: alternate lambda > 0 and mu < -lambda: low-pass without shrinking.
- ``hc_smooth``: Vollmer-Mencl-Mueller HC (Laplacian, then push back towards the previous
  and original positions): keeps the volume.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from bonegraph.geometry.mesh.topology import edge_topology, face_areas, signed_volume, vertex_normals


def umbrella_operator(faces: np.ndarray, n_vertices: int, mask: np.ndarray | None = None) -> sp.csr_matrix:
    """(n, n) sparse row-stochastic neighbour-mean operator; identity rows outside ``mask``.

    Rim vertices (on edges used by one face) average only their rim neighbours; isolated
    vertices keep their position. Only faces touching ``mask`` are looked at (they hold
    every edge of a movable vertex), so a small mask on a big mesh is cheap.
    """
    if mask is not None:
        faces = np.asarray(faces)[np.asarray(mask, dtype=bool)[np.asarray(faces)].any(axis=1)]
    topo = edge_topology(faces)
    edges = topo.edges
    rim_edge = topo.face_count == 1
    on_rim = np.zeros(n_vertices, dtype=bool)
    on_rim[edges[rim_edge].reshape(-1)] = True
    rows = np.concatenate([edges[:, 0], edges[:, 1]])
    cols = np.concatenate([edges[:, 1], edges[:, 0]])
    use = np.concatenate([rim_edge, rim_edge]) | ~on_rim[rows]
    rows, cols = rows[use], cols[use]
    movable = np.ones(n_vertices, dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    degree = np.bincount(rows, minlength=n_vertices)
    fixed = ~movable | (degree == 0)
    keep = ~fixed[rows]
    rows, cols = rows[keep], cols[keep]
    weights = 1.0 / degree[rows]
    identity = np.flatnonzero(fixed)
    rows = np.concatenate([rows, identity])
    cols = np.concatenate([cols, identity])
    weights = np.concatenate([weights, np.ones(len(identity))])
    return sp.csr_matrix((weights, (rows, cols)), shape=(n_vertices, n_vertices))


def _checked_mask(mask: np.ndarray | None, n_vertices: int) -> np.ndarray | None:
    if mask is None:
        return None
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != (n_vertices,):
        raise ValueError(f"vertex mask must be ({n_vertices},) bool, got {mask.shape}")
    return mask


def _pinned(result: np.ndarray, original: np.ndarray, mask: np.ndarray | None) -> np.ndarray:
    if mask is not None:
        result[~mask] = original[~mask]
    return result


def limit_displacement(before: np.ndarray, after: np.ndarray, max_mm: float) -> np.ndarray:
    """``after`` (n, 3) with each vertex's move from ``before`` shortened to at most ``max_mm``.

    Every output vertex then lies within ``max_mm`` of its input position (on the input
    surface) and vice versa, which bounds the vertex Hausdorff distance by ``max_mm``.
    """
    move = np.asarray(after) - np.asarray(before)
    length = np.linalg.norm(move, axis=1, keepdims=True)
    scale = np.minimum(1.0, max_mm / np.maximum(length, 1e-300))
    return before + move * scale


def _umbrella_steps(
    vertices: np.ndarray, faces: np.ndarray, weights: tuple[float, ...], iterations: int, mask: np.ndarray | None
) -> np.ndarray:
    """``iterations`` rounds of umbrella steps x += w (L x - x), one per weight in ``weights``."""
    vertices = np.asarray(vertices, dtype=np.float64)
    mask = _checked_mask(mask, len(vertices))
    operator = umbrella_operator(faces, len(vertices), mask)
    x = vertices.copy()
    for _ in range(iterations):
        for weight in weights:
            x += weight * (operator @ x - x)
    return _pinned(x, vertices, mask)


def laplacian_smooth(
    vertices: np.ndarray,
    faces: np.ndarray,
    iterations: int = 10,
    lam: float = 1.0,
    mask: np.ndarray | None = None,
) -> np.ndarray:
    """(n, 3) float64 mm vertices after ``iterations`` umbrella steps of weight ``lam``."""
    return _umbrella_steps(vertices, faces, (lam,), iterations, mask)


def taubin_smooth(
    vertices: np.ndarray,
    faces: np.ndarray,
    iterations: int = 10,
    lam: float = 0.5,
    mu: float = -0.53,
    mask: np.ndarray | None = None,
) -> np.ndarray:
    """(n, 3) float64 mm vertices after ``iterations`` Taubin lambda/mu step pairs."""
    return _umbrella_steps(vertices, faces, (lam, mu), iterations, mask)


def hc_smooth(
    vertices: np.ndarray,
    faces: np.ndarray,
    iterations: int = 10,
    alpha: float = 0.0,
    beta: float = 0.5,
    mask: np.ndarray | None = None,
) -> np.ndarray:
    """(n, 3) float64 mm vertices after ``iterations`` HC-Laplacian steps (Vollmer et al. 1999).

    ``alpha`` pulls towards the original positions, ``beta`` weighs a vertex's own
    correction against its neighbours' mean correction.
    """
    original = np.asarray(vertices, dtype=np.float64)
    mask = _checked_mask(mask, len(original))
    operator = umbrella_operator(faces, len(original), mask)
    q = original.copy()
    for _ in range(iterations):
        p = operator @ q
        b = p - (alpha * original + (1.0 - alpha) * q)
        q = p - (beta * b + (1.0 - beta) * (operator @ b))
    return _pinned(q, original, mask)


def restore_volume(
    vertices: np.ndarray, faces: np.ndarray, target_mm3: float, mask: np.ndarray | None = None, steps: int = 3
) -> np.ndarray:
    """(n, 3) vertices moved along their normals by one common offset so that the closed mesh
    encloses ``target_mm3`` again; only ``mask`` vertices move (Newton steps, dV/d(offset) ~ area).
    """
    x = np.array(vertices, dtype=np.float64)
    movable = np.ones(len(x), dtype=bool) if mask is None else np.asarray(mask, dtype=bool)
    for _ in range(steps):
        normals = vertex_normals(x, faces)
        normals[~movable] = 0.0
        moving_faces = movable[np.asarray(faces)].any(axis=1)
        area = face_areas(x, np.asarray(faces)[moving_faces]).sum()
        if area <= 0:
            break
        x += normals * ((target_mm3 - signed_volume(x, faces)) / area)
    return x


SMOOTHERS = {"laplacian": laplacian_smooth, "taubin": taubin_smooth, "hc": hc_smooth}


def displacement_summary(before: np.ndarray, after: np.ndarray) -> dict:
    """max / RMS vertex displacement (mm) between two (n, 3) position arrays of one mesh."""
    moved = np.linalg.norm(np.asarray(after) - np.asarray(before), axis=1)
    return {
        "displacement_max_mm": float(moved.max()) if len(moved) else 0.0,
        "displacement_rms_mm": float(np.sqrt(np.mean(moved**2))) if len(moved) else 0.0,
        "moved_vertices": int(np.count_nonzero(moved > 0)),
    }


def revert_new_self_intersections(
    before: np.ndarray, after: np.ndarray, faces: np.ndarray, rounds: int = 4
) -> tuple[np.ndarray, int, int]:
    """Put back the vertices of faces that smoothing made self-intersecting.

    ``before`` / ``after`` (n, 3) mm positions of one mesh ``faces`` (m, 3). Faces that
    intersect after but not before get their vertices' original positions, repeated up to
    ``rounds`` times (a put-back face can still cross a moved neighbour). Returns
    ``(positions, reverted_vertices, new_intersecting_faces_left)``.
    """
    from bonegraph.geometry.mesh.self_intersections import self_intersecting_faces

    faces = np.asarray(faces)
    existing = np.zeros(len(faces), dtype=bool)
    existing[self_intersecting_faces(before, faces)] = True
    result = np.array(after, dtype=np.float64)
    reverted = np.zeros(len(result), dtype=bool)
    for attempt in range(rounds + 1):
        new = np.zeros(len(faces), dtype=bool)
        new[self_intersecting_faces(result, faces)] = True
        new &= ~existing
        if not new.any() or attempt == rounds:
            break
        corners = np.unique(faces[new])
        result[corners] = before[corners]
        reverted[corners] = True
    return result, int(reverted.sum()), int(new.sum())
