"""geometry/decimation.py — quadric edge-collapse decimation to a face budget (PyMeshLab).

Topology-preserving by default (no collapse that changes genus or opens the surface), with
optimal vertex placement; one fresh ``MeshSet`` per call.
"""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.convert import current_arrays, meshset
from bonegraph.geometry.validation import checked_mesh


def decimate(
    vertices: np.ndarray,
    faces: np.ndarray,
    target_faces: int,
    *,
    preserve_topology: bool = True,
    preserve_boundary: bool = True,
    quality_threshold: float = 0.3,
    name: str = "mesh",
) -> tuple[np.ndarray, np.ndarray]:
    """(V, F) reduced to about ``target_faces`` faces by quadric edge collapse.

    ``vertices`` (n, 3) float64 mm, ``faces`` (m, 3) int; a mesh already within budget is
    returned unchanged. ``quality_threshold`` (0..1) penalises collapses making slivers.
    """
    vertices, faces = checked_mesh(vertices, faces, name)
    if len(faces) <= target_faces:
        return vertices, faces
    ms = meshset(vertices, faces, name)
    ms.meshing_decimation_quadric_edge_collapse(
        targetfacenum=int(target_faces),
        qualitythr=float(quality_threshold),
        preserveboundary=bool(preserve_boundary),
        preservenormal=True,
        preservetopology=bool(preserve_topology),
        optimalplacement=True,
        planarquadric=True,
        autoclean=True,
    )
    return current_arrays(ms)
