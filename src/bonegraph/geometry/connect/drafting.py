"""geometry/connect/drafting.py — remove from a fragment what locks it in: the draft of an undercut.

A fragment F that cannot slide out along ``d`` meets material of the fixed parts S on the way.
Relative to F, S sweeps along ``−d``; F must not hold any of that swept volume, grown by the
print clearance ``c``. With K = the hull of a cube of half-side ``c`` at 0 and at ``−T d``
(a convex body holding the ball of radius ``c`` swept over the travel ``T``), the volume to
remove is F ∩ (S ⊕ K). Since F and S do not overlap, every point of F in S ⊕ K lies in f ⊕ K
for some face f of S (the segment from it to S crosses S's boundary), and only the faces of S
that the slide meets matter: those hit by F's vertex rays along ``d`` and those whose vertices'
rays along ``−d`` hit F, grown by ``RINGS`` edge rings. Each f ⊕ K is one convex hull; their union
is subtracted from F by exact Boolean (manifold3d). The cut is what the slide makes necessary,
nothing outside it; its depth (the Hausdorff distance of the two surfaces) is reported.

Shapes: vertices (n, 3) float64 mm, faces (m, 3) int; direction (3,) unit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonegraph.geometry.mesh.neighbourhood import faces_touching, grow, vertex_adjacency
from bonegraph.geometry.mesh.solid import manifold_solid, solid_arrays
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

RINGS = 2  # edge rings of faces added around the faces the rays meet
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
    moving: tuple[np.ndarray, np.ndarray], moving_query: SurfaceQuery,
    fixed: tuple[np.ndarray, np.ndarray], fixed_query: SurfaceQuery, direction: np.ndarray, travel_mm: float,
) -> np.ndarray:
    """Face ids of ``fixed`` that the slide of ``moving`` along ``direction`` over ``travel_mm`` meets."""
    vm, _ = moving
    vf, ff = fixed
    t, hit = fixed_query.first_hit_faces(vm, np.broadcast_to(direction, vm.shape))
    met = np.zeros(len(ff), dtype=bool)
    met[hit[(hit >= 0) & (t <= travel_mm)]] = True
    back = moving_query.first_hit(vf, np.broadcast_to(-direction, vf.shape)) <= travel_mm
    met |= faces_touching(ff, back)
    corners = np.zeros(len(vf), dtype=bool)
    corners[ff[met].ravel()] = True
    return np.flatnonzero(faces_touching(ff, grow(corners, vertex_adjacency(ff, len(vf)), RINGS)))


def swept_hulls(vertices: np.ndarray, faces: np.ndarray, direction: np.ndarray, travel_mm: float, clearance_mm: float):
    """manifold3d union of f ⊕ K for the given faces (see the module doc)."""
    import manifold3d

    k = np.concatenate([CUBE * clearance_mm, CUBE * clearance_mm - travel_mm * direction])  # (16, 3)
    bodies = (vertices[faces][:, :, None, :] + k[None, None]).reshape(len(faces), -1, 3)  # (m, 48, 3)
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
        ids = swept_faces(moving, moving_query, (vf, ff), SurfaceQuery(vf, ff), direction, travel_mm)
        if len(ids):
            cutters.append(swept_hulls(vf, ff[ids], direction, travel_mm, clearance_mm))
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
