"""geometry/mesh/remeshing.py — isotropic explicit remeshing to a target edge length (PyMeshLab).

Split / collapse / flip / tangential relaxation passes, each projected back on the input
surface and limited to ``max_surface_distance_mm`` from it; sharp features above
``feature_angle_deg`` are kept. One fresh ``MeshSet`` per call.
"""

from __future__ import annotations

import numpy as np

from bonegraph.backends import pymeshlab
from bonegraph.geometry.mesh.convert import current_arrays, meshset
from bonegraph.geometry.mesh.validation import checked_mesh


def isotropic_remesh(
    vertices: np.ndarray,
    faces: np.ndarray,
    edge_length_mm: float,
    *,
    iterations: int = 10,
    feature_angle_deg: float = 30.0,
    max_surface_distance_mm: float = 0.1,
    name: str = "mesh",
) -> tuple[np.ndarray, np.ndarray]:
    """(V, F) remeshed to edges of about ``edge_length_mm``; ``vertices`` (n, 3) float64 mm."""
    vertices, faces = checked_mesh(vertices, faces, name)
    pml = pymeshlab()
    ms = meshset(vertices, faces, name)
    ms.meshing_isotropic_explicit_remeshing(
        iterations=int(iterations),
        targetlen=pml.PureValue(float(edge_length_mm)),
        featuredeg=float(feature_angle_deg),
        checksurfdist=True,
        maxsurfdist=pml.PureValue(float(max_surface_distance_mm)),
    )
    return current_arrays(ms)
