"""geometry/mesh/cleaning.py — turn a messy CT surface into clean, coherently oriented shells.

Steps, in order: merge close vertices, drop duplicate and zero-area faces, repair
non-manifold edges (fins are removed) and vertices (pinches are split) with PyMeshLab in
one fresh ``MeshSet``; then, in numpy, orient every shell coherently and outward, drop
small components and components enclosed by another one (internal shells). Every step
reports what it changed.

A component is judged by what it is: a *closed* one (every edge shared by two of its faces)
encloses a volume, and is kept from ``min_volume_mm3`` up whatever its face count (a 10 mm
cube is 12 faces); an *open* one has no well-defined volume (its signed volume depends on
where the origin is), so loose triangles and fins are caught by ``min_faces`` as well.
"""

from __future__ import annotations

import numpy as np

from bonegraph.backends import pymeshlab
from bonegraph.errors import InputDataError
from bonegraph.geometry.mesh.convert import current_arrays, meshset
from bonegraph.geometry.mesh.internal_shells import enclosed_components
from bonegraph.geometry.mesh.topology import connected_components, edge_topology, orient_faces, signed_volumes
from bonegraph.geometry.mesh.validation import checked_mesh


def submesh(
    vertices: np.ndarray, faces: np.ndarray, keep: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Faces ``faces[keep]`` with unreferenced vertices removed.

    Returns ``(vertices (n', 3), faces (m', 3) int32, kept_vertex_ids (n',))``; kept vertices
    keep their relative order, so per-vertex data is ``data[kept_vertex_ids]``.
    """
    kept_faces = np.asarray(faces)[keep]
    used, remapped = np.unique(kept_faces, return_inverse=True)
    return np.asarray(vertices)[used], remapped.reshape(-1, 3).astype(np.int32), used


def repair_with_pymeshlab(
    vertices: np.ndarray, faces: np.ndarray, merge_tolerance_mm: float, name: str = "mesh"
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Merge vertices, drop duplicate/null faces, fix non-manifold edges and vertices.

    ``merge_tolerance_mm`` 0 merges only exactly coincident vertices. Returns the repaired
    ``(vertices, faces)`` and counts of what each step removed or added.
    """
    ms = meshset(vertices, faces, name)
    mesh = ms.current_mesh
    counts = {}

    def step(key: str, filter_name: str, **kwargs) -> None:
        before_v, before_f = mesh().vertex_number(), mesh().face_number()
        getattr(ms, filter_name)(**kwargs)
        counts[key] = (
            (before_v - mesh().vertex_number())
            if key.endswith("vertices")
            else (before_f - mesh().face_number())
        )

    if merge_tolerance_mm > 0:
        step(
            "merged_vertices",
            "meshing_merge_close_vertices",
            threshold=pymeshlab().PureValue(merge_tolerance_mm),
        )
    else:
        step("merged_vertices", "meshing_remove_duplicate_vertices")
    step("duplicate_faces", "meshing_remove_duplicate_faces")
    step("zero_area_faces", "meshing_remove_null_faces")
    step("nonmanifold_edge_faces", "meshing_repair_non_manifold_edges", method="Remove Faces")
    step("split_nonmanifold_vertices", "meshing_repair_non_manifold_vertices", vertdispratio=0.0)
    counts["split_nonmanifold_vertices"] *= -1
    step("unreferenced_vertices", "meshing_remove_unreferenced_vertices")
    vertices, faces = current_arrays(ms)
    return vertices, faces, counts


def closed_components(faces: np.ndarray, labels: np.ndarray, count: int) -> np.ndarray:
    """(count,) bool: every edge of component c (``labels`` (m,) of ``faces`` (m, 3)) has two faces."""
    topo = edge_topology(faces)
    open_faces = (topo.face_count[topo.face_edge] != 2).any(axis=1)
    return np.bincount(labels, weights=open_faces, minlength=count) == 0


def clean_mesh(
    vertices: np.ndarray,
    faces: np.ndarray,
    *,
    merge_tolerance_mm: float = 0.0,
    min_faces: int = 20,
    min_volume_mm3: float = 1.0,
    remove_internal_shells: bool = True,
    name: str = "mesh",
) -> tuple[np.ndarray, np.ndarray, dict]:
    """Clean (V, F): repaired, outward shells, without specks and internal shells.

    ``vertices`` (n, 3) float64 mm, ``faces`` (m, 3) int. Components enclosing less than
    ``min_volume_mm3`` are dropped, and so are open components with fewer than ``min_faces``
    faces (a mesh made only of such specks comes back with 0 faces). Returns ``(vertices,
    faces int32, report)``. Raises ``InputDataError`` naming ``name`` when every face is
    degenerate (zero area, or collapsed by the vertex merge).
    """
    vertices, faces = checked_mesh(vertices, faces, name)
    report: dict = {"faces_in": len(faces), "vertices_in": len(vertices)}
    vertices, faces, counts = repair_with_pymeshlab(vertices, faces, merge_tolerance_mm, name)
    if not len(faces):
        merged = f" once vertices closer than {merge_tolerance_mm} mm are merged" if merge_tolerance_mm > 0 else ""
        raise InputDataError(
            f"{name}: all {report['faces_in']} faces are degenerate (zero area{merged}), so the input holds no "
            "surface; export it again from the segmentation (in mm) or leave the file out"
        )
    report.update(counts)
    faces, flipped = orient_faces(vertices, faces)
    report["flipped_faces"] = flipped
    count, labels = connected_components(faces, len(vertices))
    size = np.bincount(labels, minlength=count)
    volume = np.abs(np.bincount(labels, weights=signed_volumes(vertices, faces), minlength=count))
    small = (volume < min_volume_mm3) | ((size < min_faces) & ~closed_components(faces, labels, count))
    internal = np.zeros(count, dtype=bool)
    if remove_internal_shells and count > 1:
        internal = enclosed_components(vertices, faces, labels) & ~small
        internal[0] = False
    report["small_components_removed"] = int(small.sum())
    report["internal_shells_removed"] = int(internal.sum())
    report["internal_shell_volume_mm3"] = float(volume[internal].sum())
    vertices, faces, _ = submesh(vertices, faces, ~(small | internal)[labels])
    report.update(
        faces_out=len(faces),
        vertices_out=len(vertices),
        components_out=int(count - small.sum() - internal.sum()),
    )
    return vertices, faces, report
