"""geometry/mesh/hole_filling.py — close boundary loops up to a size, with a refined, faired patch.

PyMeshLab's ``meshing_close_holes`` triangulates each rim of at most ``max_hole_edges``
edges (rejecting patches that would self-intersect); with ``refine``, midpoint subdivision
of the new faces only splits the patch down to 1.5x the mesh's median edge length (the
filter's own ``refinehole`` option is ~100x slower on CT-size meshes). The new interior
vertices (appended after the original ones) are then faired by umbrella smoothing
restricted to them, so the original surface never moves. Holes larger than the limit stay
open and are reported.
"""

from __future__ import annotations

import numpy as np

from bonegraph.backends import pymeshlab
from bonegraph.errors import InputDataError
from bonegraph.geometry.mesh.convert import current_arrays, meshset
from bonegraph.geometry.mesh.smoothing import laplacian_smooth
from bonegraph.geometry.mesh.topology import EdgeTopology, boundary_loops, edge_topology, orient_faces
from bonegraph.geometry.mesh.validation import checked_mesh


def median_edge_length(vertices: np.ndarray, faces: np.ndarray, topo: EdgeTopology | None = None) -> float:
    """Median edge length in mm of (V, F)."""
    edges = (topo if topo is not None else edge_topology(faces)).edges
    return float(np.median(np.linalg.norm(vertices[edges[:, 0]] - vertices[edges[:, 1]], axis=1)))


def fill_holes(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    max_hole_edges: int = 1000,
    refine: bool = True,
    fair_iterations: int = 20,
    name: str = "mesh",
) -> tuple[np.ndarray, np.ndarray, dict]:
    """(V, F) with holes of up to ``max_hole_edges`` rim edges closed; and a report.

    ``vertices`` (n, 3) float64 mm, ``faces`` (m, 3) int. The original vertices keep their
    index and position; new vertices follow them. Report keys: holes_before, holes_after,
    largest_open_hole_edges, faces_added, vertices_added, nonmanifold_edges, watertight.
    """
    vertices, faces = checked_mesh(vertices, faces, name)
    topo = edge_topology(faces)
    if topo.n_nonmanifold_edges:
        raise InputDataError(
            f"{name}: {topo.n_nonmanifold_edges} non-manifold edges; run mesh.clean before mesh.fill_holes"
        )
    holes_before, _ = boundary_loops(faces, topo)
    report = {"holes_before": holes_before, "faces_added": 0, "vertices_added": 0}
    if holes_before:
        ms = meshset(vertices, faces, name)
        ms.meshing_close_holes(
            maxholesize=int(max_hole_edges), selfintersection=True, refinehole=False, newfaceselected=True
        )
        if refine and ms.current_mesh().selected_face_number():
            ms.meshing_surface_subdivision_midpoint(
                iterations=8,
                threshold=pymeshlab().PureValue(1.5 * median_edge_length(vertices, faces, topo)),
                selected=True,
            )
        filled_v, filled_f = current_arrays(ms)
        if len(filled_v) < len(vertices) or not np.array_equal(filled_v[: len(vertices)], vertices):
            raise RuntimeError(f"{name}: hole filling moved original vertices; report this mesh")
        new = np.arange(len(filled_v)) >= len(vertices)
        if new.any() and fair_iterations:
            filled_v = laplacian_smooth(filled_v, filled_f, fair_iterations, mask=new)
        topo = edge_topology(filled_f)
        if topo.n_misoriented_edges:  # the filter follows the rim's winding; this is a safety net
            filled_f, _ = orient_faces(filled_v, filled_f)
        report.update(faces_added=len(filled_f) - len(faces), vertices_added=int(new.sum()))
        vertices, faces = filled_v, filled_f
    holes_after, sizes = boundary_loops(faces, topo)
    report.update(
        holes_after=holes_after,
        largest_open_hole_edges=int(sizes[0]) if holes_after else 0,
        nonmanifold_edges=topo.n_nonmanifold_edges,
        watertight=bool(np.all(topo.face_count == 2)),
    )
    return vertices, faces, report
