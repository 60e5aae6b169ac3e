"""geometry/mesh/decimation.py — quadric edge-collapse decimation to a face budget or an error bound.

PyMeshLab's quadric edge collapse, topology-preserving by default (no collapse that changes
genus or opens the surface), with optimal vertex placement; one fresh ``MeshSet`` per call.
The filter has no error bound of its own: ``decimate_to_error`` bisects the face budget
against the measured Hausdorff distance.
"""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.mesh.convert import current_arrays, meshset
from bonegraph.geometry.mesh.validation import checked_mesh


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


def decimate_to_error(
    vertices: np.ndarray,
    faces: np.ndarray,
    max_error_mm: float,
    *,
    steps: int = 7,
    name: str = "mesh",
    **options,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Fewest faces found whose symmetric (vertex) Hausdorff distance stays <= ``max_error_mm``.

    Bisects the face budget geometrically between 4 and the input's face count, ``steps``
    decimations from the original each (``options`` as for ``decimate``). Returns
    ``(vertices, faces, hausdorff_mm)``; the input itself (error 0) if no budget passes.
    """
    from bonegraph.geometry.spatial.deviation import deviation

    vertices, faces = checked_mesh(vertices, faces, name)
    best = (vertices, faces, 0.0)
    low, high = 4.0, float(len(faces))
    for _ in range(steps):
        budget = int(round(np.sqrt(low * high)))
        if budget >= len(best[1]):
            break
        out_v, out_f = decimate(vertices, faces, budget, name=name, **options)
        error = deviation(out_v, out_f, vertices, faces).hausdorff_mm
        if error <= max_error_mm:
            best, high = (out_v, out_f, error), float(budget)
        else:
            low = float(budget)
    return best
