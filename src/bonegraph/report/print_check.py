"""report/print_check.py — is each part printable: watertight, manifold, thick enough, big enough.

Walls are measured by ``geometry.measure.wall_thickness`` (a ray per vertex along its inward normal,
the lower median over each one-ring). The thin regions (thinner than ``min_wall_mm``, at least
``min_area_mm2``) are listed with their centroid, area and thinnest wall; given the part's
reference (the cleaned input), a region that was already thin there is pre-existing and only
reported, while a region made thin by processing is a problem, except on the rim of a pin hole
(within ``PIN_RIM_MM`` of a pin: where a channel meets the fracture surface at a slant its lip is a
sharp edge, and connect.pins has already checked the wall around the hole).
"""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.measure.wall_thickness import MIN_AREA_MM2, ThinRegion

PIN_RIM_MM = 1.0  # a thin region whose vertices lie this near a pin (median) is a pin hole's rim


def print_readiness(
    name: str,
    vertices: np.ndarray,
    faces: np.ndarray,
    min_wall_mm: float,
    min_volume_mm3: float,
    reference: tuple[np.ndarray, np.ndarray] | None = None,
    min_area_mm2: float = MIN_AREA_MM2,
    pins: list[tuple[np.ndarray, np.ndarray]] = (),
) -> tuple[dict, list[str], list[str]]:
    """(numbers, problems, notes) for one part; ``problems`` is empty when it is ready to print,
    ``notes`` names the thin walls the reference already had (no reference: every thin wall is new)
    and those on the rim of a hole for one of the ``pins`` (V, F)."""
    from bonegraph.geometry.measure.wall_thickness import measure_walls, thin_regions, thinnest_wall
    from bonegraph.geometry.mesh.topology import mesh_report

    report = mesh_report(vertices, faces)
    manifold = report["nonmanifold_edges"] == 0 and report["nonmanifold_vertices"] == 0
    walls = measure_walls(vertices, faces) if len(faces) else None
    regions = thin_regions(vertices, faces, min_wall_mm, reference, min_area_mm2, walls) if walls else []
    rims = {id(r) for r in regions if r.new and _at_pin(vertices[r.vertices], pins)}
    new = [r for r in regions if r.new and id(r) not in rims]
    old = [r for r in regions if not r.new]
    at_pins = [r for r in regions if id(r) in rims]
    numbers = {
        "faces": report["faces"],
        "watertight": report["watertight"],
        "manifold": manifold,
        "volume_mm3": report["volume_mm3"],
        "wall_mm": thinnest_wall(walls, regions, min_wall_mm) if walls else 0.0,
        "thin_regions": [{**r.as_dict(), "pin_hole_rim": id(r) in rims} for r in regions],
        "thin_area_new_mm2": float(sum(r.area_mm2 for r in new)),
        "thin_area_pre_existing_mm2": float(sum(r.area_mm2 for r in old)),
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
    if new:
        problems.append(
            f"{name}: processing made walls thin: {_regions_text(new)} < min_wall_mm {min_wall_mm}; "
            "too thin to print (mesh.thicken can offset them)"
        )
    notes = []
    if old:
        notes.append(
            f"{name}: the input already had thin walls: {_regions_text(old)} < min_wall_mm {min_wall_mm} "
            "(kept as in the input; mesh.thicken can offset them)"
        )
    if at_pins:
        notes.append(
            f"{name}: pin hole rims are thin: {_regions_text(at_pins)} < min_wall_mm {min_wall_mm} "
            "(the lip where a channel meets the surface; connect.pins checked the wall around the hole)"
        )
    return numbers, problems, notes


def _at_pin(points: np.ndarray, pins: list[tuple[np.ndarray, np.ndarray]]) -> bool:
    """True when the median distance of ``points`` (k, 3) mm to the nearest pin surface is within
    ``PIN_RIM_MM``."""
    from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

    if not len(pins) or not len(points):
        return False
    nearest = np.min([SurfaceQuery(*pin).distance(points) for pin in pins], axis=0)
    return bool(np.median(nearest) <= PIN_RIM_MM)


def _regions_text(regions: list[ThinRegion]) -> str:
    """'2 regions, 14.2 mm² in all, down to 0.31 mm (largest 12.0 mm² at (1.0, 2.0, 3.0) mm)'."""
    largest = regions[0]
    where = ", ".join(f"{x:.1f}" for x in largest.centroid_mm)
    return (
        f"{len(regions)} region{'s' if len(regions) > 1 else ''}, {sum(r.area_mm2 for r in regions):.1f} mm² "
        f"in all, down to {min(r.min_mm for r in regions):.2f} mm (largest {largest.area_mm2:.1f} mm² at "
        f"({where}) mm)"
    )
