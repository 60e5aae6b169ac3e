"""geometry/connect/drafting.py — remove from a fragment what locks it in: the draft of an undercut.

A fragment F that cannot slide out along ``d`` meets material of the fixed parts S on the way.
Relative to F, S sweeps along ``−d``; F must not hold any of that swept volume, grown by the
print clearance ``c``. With K = the hull of a cube of half-side ``c`` at 0 and at ``−T d``
(a convex body holding the ball of radius ``c`` swept over the travel ``T``), the volume to
remove is F ∩ (S ⊕ K). Since F and S do not overlap, every point of F in S ⊕ K lies in f ⊕ K
for some face f of S (the segment from it to S crosses S's boundary), and only the faces of S
that the slide brings within the clearance of F matter, each over the stretch of the path where
it does (``swept_faces``: sampled along the path). Each f ⊕ K is one convex hull; their union
is subtracted from F by exact Boolean (manifold3d). The cut is what the slide makes necessary,
nothing outside it; its depth (the Hausdorff distance of the two surfaces) is reported.

Shapes: vertices (n, 3) float64 mm, faces (m, 3) int; direction (3,) unit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonegraph.geometry.mesh.neighbourhood import faces_touching
from bonegraph.geometry.mesh.solid import manifold_solid, solid_arrays
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

CUBE = np.array([[x, y, z] for x in (-1.0, 1.0) for y in (-1.0, 1.0) for z in (-1.0, 1.0)])


@dataclass(frozen=True)
class Draft:
    """The drafted fragment (``vertices``, ``faces``), the ``volume_mm3`` removed and its ``depth_mm``
    (Hausdorff distance between the input and drafted surfaces), ``faces_swept`` of the fixed parts."""

    vertices: np.ndarray
    faces: np.ndarray
    volume_mm3: float
    depth_mm: float
    faces_swept: int


def swept_faces(
    moving_query: SurfaceQuery, moving_box: tuple[np.ndarray, np.ndarray], fixed: tuple[np.ndarray, np.ndarray],
    direction: np.ndarray, travel_mm: float, clearance_mm: float,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(face ids (k,), from mm (k,), to mm (k,))``: the faces of ``fixed`` that come within
    ``clearance_mm`` of the moving part on its slide along ``direction`` over ``travel_mm`` (its
    surface in ``moving_query``, its box ``moving_box``: only the fixed corners in the box swept
    along the path are asked), and the stretch of the path over which each does. Relative to the
    moving part the fixed corners slide along ``−d``; sampled every ``clearance_mm`` of the path, a
    corner that comes within the clearance somewhere lies within 1.5 × clearance of the moving part
    at a sample (distance changes no faster than the travel); a face is met when a corner lies
    within that plus the longest edge of its faces, since their interior may pass nearer; its
    stretch runs from its corners' first such sample to their last, one sample more each way."""
    vf, ff = fixed
    corners = vf[ff]
    longest = np.zeros(len(vf))  # per vertex: the longest edge of its faces
    np.maximum.at(longest, ff, np.linalg.norm(corners - np.roll(corners, 1, axis=1), axis=2).max(axis=1)[:, None])
    reach = 1.5 * clearance_mm + longest
    lo, hi = moving_box
    ends = np.array([lo, hi, lo + travel_mm * direction, hi + travel_mm * direction])
    pad = reach[:, None]
    ask = np.flatnonzero(np.all((vf >= ends.min(axis=0) - pad) & (vf <= ends.max(axis=0) + pad), axis=1))
    first, last = np.full(len(vf), np.inf), np.full(len(vf), -np.inf)
    for t in np.arange(0.0, travel_mm + clearance_mm, clearance_mm):  # tens of path samples, one batch each
        near = ask[moving_query.distance(vf[ask] - t * direction) <= reach[ask]]
        first[near] = np.minimum(first[near], t)
        last[near] = t
    ids = np.flatnonzero(faces_touching(ff, np.isfinite(first)))
    start = np.clip(first[ff[ids]].min(axis=1) - clearance_mm, 0.0, travel_mm)
    stop = np.clip(last[ff[ids]].max(axis=1) + clearance_mm, 0.0, travel_mm)
    return ids, start, stop


def swept_hulls(
    vertices: np.ndarray, faces: np.ndarray, start_mm: np.ndarray, stop_mm: np.ndarray, direction: np.ndarray,
    clearance_mm: float,
):
    """manifold3d union of f ⊕ K for the given faces, each K over its own stretch of the path (from
    ``start_mm`` to ``stop_mm``, (k,) each; see the module doc)."""
    import manifold3d

    cube = CUBE * clearance_mm  # (8, 3)
    ends = np.concatenate([cube[None] - start_mm[:, None, None] * direction,
                           cube[None] - stop_mm[:, None, None] * direction], axis=1)  # (k, 16, 3)
    bodies = (vertices[faces][:, :, None, :] + ends[:, None]).reshape(len(faces), -1, 3)  # (k, 48, 3)
    hulls = [manifold3d.Manifold.hull_points(body) for body in bodies]  # one convex hull per swept face
    return manifold3d.Manifold.batch_boolean(hulls, manifold3d.OpType.Add)


def draft_fragment(
    moving: tuple[np.ndarray, np.ndarray],
    fixed: dict[str, tuple[np.ndarray, np.ndarray]],
    direction: np.ndarray,
    travel_mm: float,
    clearance_mm: float,
    name: str = "fragment",
) -> Draft:
    """``moving`` minus the volume that the ``fixed`` parts sweep through it when it slides along
    ``direction`` over ``travel_mm``, grown by ``clearance_mm`` (see the module doc). The largest
    closed piece is kept."""
    import manifold3d

    direction = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
    moving_query = SurfaceQuery(*moving)
    cutters, swept = [], 0
    for vf, ff in fixed.values():  # a handful of parts
        box = (moving[0].min(axis=0), moving[0].max(axis=0))
        ids, start, stop = swept_faces(moving_query, box, (vf, ff), direction, travel_mm, clearance_mm)
        if len(ids):
            cutters.append(swept_hulls(vf, ff[ids], start, stop, direction, clearance_mm))
            swept += len(ids)
    solid = manifold_solid(*moving, name)
    if not cutters:
        return Draft(*moving, 0.0, 0.0, 0)
    cut = manifold3d.Manifold.batch_boolean([solid, *cutters], manifold3d.OpType.Subtract)
    pieces = cut.decompose()
    if not pieces:
        return Draft(np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int32), float(solid.volume()), np.inf, swept)
    kept = max(pieces, key=lambda piece: piece.volume())
    vertices, faces = solid_arrays(kept)
    depth = max(float(moving_query.distance(vertices).max()),
                float(SurfaceQuery(vertices, faces).distance(moving[0]).max()))
    return Draft(vertices, faces, float(solid.volume() - kept.volume()), depth, swept)
