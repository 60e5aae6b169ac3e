"""report/print_check.py — is each part printable: watertight, manifold, thick enough, big enough.

Wall thickness is measured by casting a ray from (just inside) every sampled vertex along
its inward normal to the opposite side of the part (Open3D RaycastingScene, one batched
call). A single ray at a sharp rim can graze the surface, so the reported ``wall_mm`` is the
1st percentile of those thicknesses, not the raw minimum.
"""

from __future__ import annotations

import numpy as np

WALL_PERCENTILE = 1.0


def wall_thickness(vertices: np.ndarray, faces: np.ndarray, max_samples: int = 20_000) -> np.ndarray:
    """(k,) mm thickness along the inward normal at up to ``max_samples`` evenly strided vertices."""
    from bonegraph.backends import open3d
    from bonegraph.geometry.pins import vertex_normals

    o3d = open3d()
    normals = vertex_normals(vertices, faces)
    step = max(1, len(vertices) // max_samples)
    ids = np.arange(0, len(vertices), step)
    ids = ids[np.linalg.norm(normals[ids], axis=1) > 0.5]
    origin = vertices.min(axis=0)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        o3d.core.Tensor(np.ascontiguousarray(vertices - origin, dtype=np.float32)),
        o3d.core.Tensor(np.ascontiguousarray(faces, dtype=np.uint32)),
    )
    start = vertices[ids] - origin - 1e-3 * normals[ids]
    rays = np.concatenate([start, -normals[ids]], axis=1).astype(np.float32)
    hit = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(np.float64) + 1e-3
    return hit[np.isfinite(hit)]


def print_readiness(
    name: str, vertices: np.ndarray, faces: np.ndarray, min_wall_mm: float, min_volume_mm3: float
) -> tuple[dict, list[str]]:
    """(numbers, problems) for one part; ``problems`` is empty when it is ready to print."""
    from bonegraph.geometry.topology import mesh_report

    report = mesh_report(vertices, faces)
    manifold = report["nonmanifold_edges"] == 0 and report["nonmanifold_vertices"] == 0
    thickness = wall_thickness(vertices, faces) if len(faces) else np.zeros(0)
    wall = float(np.percentile(thickness, WALL_PERCENTILE)) if len(thickness) else 0.0
    numbers = {
        "faces": report["faces"],
        "watertight": report["watertight"],
        "manifold": manifold,
        "volume_mm3": report["volume_mm3"],
        "wall_mm": wall,
    }
    problems = []
    if not report["watertight"]:
        problems.append(f"{name}: not watertight ({report['boundary_edges']} open edges); fill holes first")
    if not manifold:
        problems.append(
            f"{name}: not manifold ({report['nonmanifold_edges']} edges, "
            f"{report['nonmanifold_vertices']} vertices); repair the mesh first"
        )
    if report["volume_mm3"] < min_volume_mm3:
        problems.append(f"{name}: volume {report['volume_mm3']:.1f} mm³ < min_volume_mm3 {min_volume_mm3}")
    if wall < min_wall_mm:
        problems.append(f"{name}: walls down to {wall:.2f} mm < min_wall_mm {min_wall_mm}; too thin to print")
    return numbers, problems
