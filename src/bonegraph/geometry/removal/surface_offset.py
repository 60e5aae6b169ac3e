"""geometry/removal/surface_offset.py — a closed surface grown outward by a distance (mm), vertex by vertex.

Each vertex moves along a unit direction ``d`` by ``distance / min_f(d · n_f)`` over its faces
``f`` (the factor capped at ``1 / MIN_COSINE``): every incident face plane then moves by at least
``distance`` at each corner, so the whole moved triangle lies at least that far beyond its old
plane, and the grown surface contains the surface's Minkowski sum with a ball wherever no cap
binds. ``d`` is the area-weighted normal, except where that leaves an incident face nearly
edge-on (cosine below ``REFINE_BELOW``: the corners of thin walls, rough or folded fracture
faces): there ``d`` is refined towards the direction that maximises the smallest ``d · n_f``.
On the femur bench fragments that leaves no vertex below the cap (2 of 128k below 0.25); a
capped vertex (a needle-sharp spike) is where the offset may fall short, and the proof measures.

On a rough surface the offsets of neighbouring vertices cross (the grown surface folds over
itself: 162 self-intersecting faces for the femur's fracture fragment at 0.2 mm), and a Boolean
with such a tool keeps material inside the folds. ``relax`` evens the offsets out where the
tool can meet the other fragment, each step followed by the least lift along the vertex's
direction that moves every incident face plane by the distance again.
"""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.mesh.neighbourhood import UmbrellaOperator, vertex_adjacency
from bonegraph.geometry.mesh.topology import face_cross

MIN_COSINE = 0.1  # the smallest d · n_f the factor honours (moves of at most 10 × distance)
REFINE_BELOW = 0.5  # directions whose factor would exceed 2 are refined (shorter spikes)
REFINE_STEPS = 30  # subgradient steps of the max-min direction
RELAX_STEPS = 10  # umbrella steps on the offsets of the ``relax`` vertices, each followed by a lift


def _unit(vectors: np.ndarray) -> np.ndarray:
    return vectors / np.maximum(np.linalg.norm(vectors, axis=1, keepdims=True), 1e-300)


def _maximin_directions(
    start: np.ndarray, face_normals: np.ndarray, group: np.ndarray, starts: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Per vertex (k groups of rows) the best direction found from ``start`` (k, 3) for the
    largest smallest dot with its ``face_normals`` (r, 3) (rows of vertex ``group`` (r,),
    sorted by it, each group beginning at ``starts`` (k,)), and that smallest dot (k,).

    Subgradient ascent on the sphere: each step turns the direction towards the face it is
    most edge-on to, with shrinking steps; the best direction seen is kept, so the result is
    never worse than the start."""
    direction = start.copy()
    best, best_low = start.copy(), np.full(len(start), -np.inf)
    for step in range(REFINE_STEPS + 1):
        dots = np.einsum("ij,ij->i", direction[group], face_normals)
        order = np.lexsort((dots, group))  # within each group, the most edge-on face first
        worst = order[starts]
        low = dots[worst]
        better = low > best_low
        best[better], best_low[better] = direction[better], low[better]
        direction = _unit(direction + (0.3 / np.sqrt(1.0 + step)) * face_normals[worst])
    return best, best_low


def offset_directions(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(directions (n, 3) unit, cosines (n,))``: each vertex's offset direction ``d`` and the
    smallest ``d · n_f`` over its faces (1 for a vertex without faces)."""
    faces = np.asarray(faces)
    cross = face_cross(vertices, faces)
    n = len(vertices)
    corners = faces.ravel()  # face j's corners are rows 3j, 3j + 1, 3j + 2
    corner_face = np.repeat(np.arange(len(faces)), 3)
    direction = _unit(np.stack([np.bincount(corners, np.repeat(cross[:, j], 3), minlength=n) for j in range(3)], 1))
    face_normal = _unit(cross)
    dots = np.einsum("ij,ij->i", direction[corners], face_normal[corner_face])
    cosine = np.full(n, 1.0)
    np.minimum.at(cosine, corners, dots)
    poor = cosine < REFINE_BELOW
    if poor.any():
        owner, normals, group, starts = _incidences(faces, vertices, poor)
        ids = owner[starts]
        direction[ids], cosine[ids] = _maximin_directions(direction[ids], normals, group, starts)
    return direction, cosine


def _incidences(faces: np.ndarray, vertices: np.ndarray, mask: np.ndarray):
    """The corners of ``faces`` at ``mask`` vertices grouped by vertex: ``(owner (r,), unit face
    normals (r, 3), group (r,), starts (k,))`` (rows sorted by owner, group k begins at starts[k])."""
    corners = faces.ravel()
    rows = np.flatnonzero(mask[corners])
    rows = rows[np.argsort(corners[rows], kind="stable")]
    owner = corners[rows]
    starts = np.flatnonzero(np.r_[True, owner[1:] != owner[:-1]])
    group = np.repeat(np.arange(len(starts)), np.diff(np.r_[starts, len(rows)]))
    return owner, _unit(face_cross(vertices, faces[rows // 3])), group, starts


def _relaxed_offsets(
    vertices: np.ndarray,
    faces: np.ndarray,
    offsets: np.ndarray,
    directions: np.ndarray,
    relax: np.ndarray,
    distance: float,
) -> np.ndarray:
    """(n, 3) mm ``offsets`` with those of the ``relax`` (n,) bool vertices evened out, each
    step followed by the least lift along the vertex's own ``directions`` (n, 3) that moves
    every incident face plane by ``distance`` again (see the module doc); a vertex lifted
    farther than the cap allows keeps its own offset."""
    local = faces[relax[faces].any(axis=1)]
    smooth = UmbrellaOperator(vertex_adjacency(local, len(vertices)), relax)
    owner, normals, _, starts = _incidences(local, vertices, relax)
    ids = owner[starts]
    along = np.maximum(np.einsum("ij,ij->i", directions[owner], normals), MIN_COSINE)
    relaxed = offsets.copy()
    for _ in range(RELAX_STEPS):
        smooth.step(relaxed, 1, 0.5)
        deficit = (distance - np.einsum("ij,ij->i", relaxed[owner], normals)) / along
        lift = np.maximum(np.maximum.reduceat(deficit, starts), 0.0)
        relaxed[ids] += lift[:, None] * directions[ids]
    too_far = np.linalg.norm(relaxed, axis=1) > distance / MIN_COSINE
    relaxed[too_far] = offsets[too_far]
    return relaxed


def offset_vertices(
    vertices: np.ndarray, faces: np.ndarray, distance: float, relax: np.ndarray | None = None
) -> np.ndarray:
    """(n, 3) mm ``vertices`` of the closed surface (``faces`` (m, 3)) moved outward by
    ``distance`` mm so that each face plane moves by at least ``distance`` (where no cap binds);
    the offsets of the ``relax`` (n,) bool vertices, when given, evened out (module doc)."""
    faces = np.asarray(faces)
    direction, cosine = offset_directions(vertices, faces)
    offsets = direction * (distance / np.clip(cosine, MIN_COSINE, 1.0))[:, None]
    if relax is not None and relax.any():
        offsets = _relaxed_offsets(vertices, faces, offsets, direction, relax, distance)
    return vertices + offsets
