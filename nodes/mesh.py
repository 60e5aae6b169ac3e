"""Mesh toolkit: inspect print-readiness, clean, close holes, smooth (3 variants), decimate, remesh, thicken.

Every node works per fragment and reports what it found or changed in a ``Table``
(one row per fragment). Topology-changing steps (clean, fill_holes, decimate, remesh)
drop per-vertex scalars and colours; smoothing keeps them.
"""

from __future__ import annotations

import numpy as np

from bonegraph.artifacts import Fragments, Mesh, Record, Table
from bonegraph.errors import InputDataError, ParamError
from bonegraph.params import Params, param
from bonegraph.registry import node


class InspectParams(Params):
    self_intersections: bool = param(True, "Count self-intersecting faces (PyMeshLab grid test)")


@node(
    "mesh.inspect",
    version=1,
    inputs={"fragments": Fragments},
    outputs={"report": Table},
    params=InspectParams,
    libraries=("pymeshlab",),
)
def inspect(*, fragments: Fragments, params: InspectParams) -> dict:
    """Print-readiness per fragment: counts, holes, non-manifold parts, orientation, volume, area, bbox."""
    from bonegraph.geometry.mesh.self_intersections import self_intersecting_faces
    from bonegraph.geometry.mesh.topology import mesh_report

    rows = []
    for name, mesh in fragments.items():
        report = mesh_report(mesh.vertices, mesh.faces)
        low, high = report.pop("bbox_min_mm"), report.pop("bbox_max_mm")
        row = {"fragment": name, **report}
        row.update({f"bbox_min_{axis}_mm": value for axis, value in zip("xyz", low, strict=True)})
        row.update({f"bbox_max_{axis}_mm": value for axis, value in zip("xyz", high, strict=True)})
        if params.self_intersections and mesh.n_faces:
            row["self_intersecting_faces"] = len(self_intersecting_faces(mesh.vertices, mesh.faces, name))
        row["print_ready"] = bool(
            row["watertight"]
            and row["consistently_oriented"]
            and row["nonmanifold_vertices"] == 0
            and row["volume_mm3"] > 0
        )
        rows.append(row)
    return {"report": Table(tuple(rows), "mesh inspection")}


class CleanParams(Params):
    merge_tolerance_mm: float = param(
        0.0, "Merge vertices closer than this (0: exact duplicates only)", unit="mm", ge=0
    )
    min_faces: int = param(
        20, "Drop open components (loose triangles, fins) with fewer faces; closed ones are judged by volume", ge=0
    )
    min_volume_mm3: float = param(
        1.0, "Drop components enclosing less volume; a closed one with this much is kept at any face count",
        unit="mm3", ge=0,
    )
    remove_internal_shells: bool = param(True, "Drop components enclosed by another (cancellous remnants)")


@node(
    "mesh.clean",
    version=2,
    inputs={"fragments": Fragments},
    outputs={"fragments": Fragments, "report": Table},
    params=CleanParams,
    libraries=("pymeshlab", "open3d-cpu"),
)
def clean(*, fragments: Fragments, params: CleanParams) -> dict:
    """Repair duplicates and non-manifold parts, orient outward, drop specks and internal shells.

    A fragment made only of specks is dropped from the output (``dropped`` in the report); one
    whose faces are all degenerate (zero area) stops the run naming it (fragments are named
    after their input files).
    """
    from bonegraph.geometry.mesh.cleaning import clean_mesh

    rows, out = [], {}
    for name, mesh in fragments.items():
        vertices, faces, report = clean_mesh(
            mesh.vertices,
            mesh.faces,
            merge_tolerance_mm=params.merge_tolerance_mm,
            min_faces=params.min_faces,
            min_volume_mm3=params.min_volume_mm3,
            remove_internal_shells=params.remove_internal_shells,
            name=name,
        )
        if len(faces):
            out[name] = Mesh(vertices, faces)
        rows.append({"fragment": name, **report, "dropped": not len(faces)})
    if not out:
        raise InputDataError(
            f"mesh.clean: every fragment is below min_faces={params.min_faces} / "
            f"min_volume_mm3={params.min_volume_mm3} ({', '.join(fragments.names)}); lower them"
        )
    return {"fragments": Fragments.from_dict(out), "report": Table(tuple(rows), "mesh cleaning")}


class FillHolesParams(Params):
    max_hole_edges: int = param(1000, "Close holes whose rim has at most this many edges", ge=3)
    refine: bool = param(True, "Split the patch to the mesh's median edge length")
    fair_iterations: int = param(20, "Umbrella smoothing steps of the new patch vertices only", ge=0, le=1000)


@node(
    "mesh.fill_holes",
    version=1,
    inputs={"fragments": Fragments},
    outputs={"fragments": Fragments, "report": Table},
    params=FillHolesParams,
    libraries=("pymeshlab",),
)
def fill_holes(*, fragments: Fragments, params: FillHolesParams) -> dict:
    """Close boundary loops up to a size with a refined, faired patch; report holes left open."""
    from bonegraph.geometry.mesh.hole_filling import fill_holes as close_holes

    rows, out = [], {}
    for name, mesh in fragments.items():
        vertices, faces, report = close_holes(
            mesh.vertices,
            mesh.faces,
            max_hole_edges=params.max_hole_edges,
            refine=params.refine,
            fair_iterations=params.fair_iterations,
            name=name,
        )
        out[name] = mesh if report["holes_before"] == 0 else Mesh(vertices, faces)
        warning = (
            ""
            if report["watertight"]
            else (
                f"not watertight: {report['holes_after']} holes left open (largest "
                f"{report['largest_open_hole_edges']} edges; raise max_hole_edges), "
                f"{report['nonmanifold_edges']} non-manifold edges (run mesh.clean first)"
            )
        )
        rows.append({"fragment": name, **report, "warning": warning})
    return {"fragments": Fragments.from_dict(out), "report": Table(tuple(rows), "hole filling")}


class MeasuredParams(Params):
    """Nodes that move the surface can measure how far (opt-in: it costs two BVH queries)."""

    surface_deviation: bool = param(
        False, "Also measure distances to the input surface (max, RMS, Hausdorff; builds two BVHs)"
    )


class SmoothParams(MeasuredParams):
    """What every ``mesh.smooth`` variant shares."""

    iterations: int = param(10, "Smoothing steps", ge=1, le=10000)
    mask_scalar: str = param("", "Smooth only vertices whose per-vertex scalar of this name is > 0")
    max_displacement_mm: float = param(
        0.0, "If > 0: no vertex moves farther than this (bounds the Hausdorff distance)", unit="mm", ge=0
    )
    avoid_self_intersections: bool = param(
        False, "Put back the vertices of faces that smoothing made self-intersecting (PyMeshLab test)"
    )
    preserve_volume: bool = param(
        False,
        "Closed meshes: move smoothed vertices along their normals to restore the volume (before the limit)",
    )
    keep_extent: bool = param(
        True,
        "No vertex leaves the input's bounding box: a bone the scan's field of view cut keeps its caps at "
        "half a voxel beyond the outermost slice (Taubin's inflating step pushed their rims past it)",
    )


class LaplacianParams(SmoothParams):
    lam: float = param(1.0, "Step weight towards the neighbour mean", gt=0, le=1)


class TaubinParams(SmoothParams):
    lam: float = param(0.5, "Shrinking step weight", gt=0, le=1)
    mu: float = param(-0.53, "Inflating step weight (more negative than -lam)", ge=-1, lt=0)


class HCParams(SmoothParams):
    alpha: float = param(0.0, "Pull towards the original positions", ge=0, le=1)
    beta: float = param(0.5, "Own correction weight against the neighbours' mean correction", ge=0, le=1)
    preserve_volume: bool = param(
        True,
        "Closed meshes: move smoothed vertices along their normals to restore the volume (before the limit)",
    )


SMOOTH_PORTS = {
    "inputs": {"fragments": Fragments, "mask": Record | None},
    "outputs": {"fragments": Fragments, "deviation": Table},
}


def vertex_mask(name: str, mesh: Mesh, mask: Record | None, scalar: str) -> np.ndarray | None:
    """(n,) bool movable vertices of one fragment, or None for the whole fragment.

    ``mask`` Record: ``{fragment: [vertex ids that may move]}``; a fragment it omits does
    not move. ``scalar``: vertices whose scalar is > 0 may move (combined by AND).
    """
    movable = None
    if mask is not None:
        ids = np.asarray(mask.data.get(name, []), dtype=np.int64)
        if len(ids) and (ids.min() < 0 or ids.max() >= mesh.n_vertices):
            raise InputDataError(f"smoothing mask for {name!r}: vertex ids outside 0..{mesh.n_vertices - 1}")
        movable = np.zeros(mesh.n_vertices, dtype=bool)
        movable[ids] = True
    if scalar:
        if scalar not in mesh.vertex_scalars:
            raise ParamError(
                f"mask_scalar: fragment {name!r} has no vertex scalar {scalar!r}; "
                f"have {sorted(mesh.vertex_scalars)}"
            )
        by_scalar = mesh.vertex_scalars[scalar] > 0
        movable = by_scalar if movable is None else movable & by_scalar
    return movable


def smooth_fragments(fragments: Fragments, mask: Record | None, params, variant: str, **options) -> dict:
    """Shared body of the ``mesh.smooth`` variants: smooth, then measure what moved."""
    from bonegraph.geometry.mesh.smoothing import (
        SMOOTHERS,
        displacement_summary,
        limit_displacement,
        restore_volume,
        revert_new_self_intersections,
    )
    from bonegraph.geometry.mesh.topology import is_watertight, signed_volume
    from bonegraph.geometry.mesh.validation import checked_mesh
    from bonegraph.geometry.spatial.deviation import deviation

    rows, out = [], {}
    for name, mesh in fragments.items():
        checked_mesh(mesh.vertices, mesh.faces, name)
        movable = vertex_mask(name, mesh, mask, params.mask_scalar)
        vertices = SMOOTHERS[variant](mesh.vertices, mesh.faces, params.iterations, mask=movable, **options)
        before = signed_volume(mesh.vertices, mesh.faces)
        closed = is_watertight(mesh.faces)
        restorable = movable
        if params.keep_extent:
            low, high = mesh.vertices.min(axis=0), mesh.vertices.max(axis=0)
            vertices = np.clip(vertices, low, high)
            inside_box = ~((vertices == low) | (vertices == high)).any(axis=1)  # the volume step keeps those held on it
            restorable = inside_box if movable is None else movable & inside_box
        if params.preserve_volume and closed:
            vertices = restore_volume(vertices, mesh.faces, before, restorable)
        if params.max_displacement_mm > 0:  # after the volume step, so the limit holds exactly
            vertices = limit_displacement(mesh.vertices, vertices, params.max_displacement_mm)
        checks = {}
        if params.avoid_self_intersections:
            vertices, reverted, left = revert_new_self_intersections(mesh.vertices, vertices, mesh.faces)
            checks = {"reverted_vertices": reverted, "new_self_intersecting_faces": left}
        out[name] = mesh.replace(vertices=vertices)
        after = signed_volume(vertices, mesh.faces)
        row = {
            "fragment": name,
            "variant": variant,
            "smoothed_vertices": mesh.n_vertices if movable is None else int(movable.sum()),
            **displacement_summary(mesh.vertices, vertices),
            "volume_change_pct": 100.0 * (after - before) / before if before else 0.0,
            "volume_restored": bool(params.preserve_volume and closed),
            **checks,
        }
        if params.surface_deviation:
            surface = deviation(vertices, mesh.faces, mesh.vertices, mesh.faces)
            row.update(
                deviation_max_mm=surface.overall["max_mm"],
                deviation_rms_mm=surface.overall["rms_mm"],
                hausdorff_mm=surface.hausdorff_mm,
            )
        rows.append(row)
    return {"fragments": Fragments.from_dict(out), "deviation": Table(tuple(rows), f"{variant} smoothing")}


@node("mesh.smooth.laplacian", version=2, interface="mesh.smooth", params=LaplacianParams, **SMOOTH_PORTS)
def smooth_laplacian(*, fragments: Fragments, mask: Record | None, params: LaplacianParams) -> dict:
    """Umbrella-Laplacian smoothing (shrinks), optionally only inside a vertex mask; reports deviation."""
    return smooth_fragments(fragments, mask, params, "laplacian", lam=params.lam)


@node("mesh.smooth.taubin", version=2, interface="mesh.smooth", params=TaubinParams, **SMOOTH_PORTS)
def smooth_taubin(*, fragments: Fragments, mask: Record | None, params: TaubinParams) -> dict:
    """Taubin lambda/mu smoothing (no shrinking), optionally only inside a vertex mask; reports deviation."""
    return smooth_fragments(fragments, mask, params, "taubin", lam=params.lam, mu=params.mu)


@node("mesh.smooth.hc", version=2, interface="mesh.smooth", params=HCParams, **SMOOTH_PORTS)
def smooth_hc(*, fragments: Fragments, mask: Record | None, params: HCParams) -> dict:
    """HC-Laplacian smoothing (volume-preserving), optionally only inside a vertex mask; reports deviation."""
    return smooth_fragments(fragments, mask, params, "hc", alpha=params.alpha, beta=params.beta)


def resampling_row(name: str, mesh: Mesh, vertices: np.ndarray, faces: np.ndarray, measure: bool) -> dict:
    """Report row of a node that re-triangulates: face counts, volume change, Hausdorff (opt-in)."""
    from bonegraph.geometry.mesh.topology import signed_volume
    from bonegraph.geometry.spatial.deviation import deviation

    before = signed_volume(mesh.vertices, mesh.faces)
    row = {
        "fragment": name,
        "faces_in": mesh.n_faces,
        "faces_out": len(faces),
        "volume_change_pct": 100.0 * (signed_volume(vertices, faces) - before) / before if before else 0.0,
    }
    if measure:
        row["hausdorff_mm"] = deviation(vertices, faces, mesh.vertices, mesh.faces).hausdorff_mm
    return row


class DecimateParams(MeasuredParams):
    target_faces: int = param(100000, "Face budget per fragment (fragments already below are kept)", ge=4)
    target_fraction: float = param(
        0.0, "If > 0: budget as a fraction of each fragment's faces instead", ge=0, le=1
    )
    max_error_mm: float = param(
        0.0,
        "If > 0: instead of a budget, the fewest faces (bisection) keeping Hausdorff <= this",
        unit="mm",
        ge=0,
    )
    preserve_topology: bool = param(True, "Forbid collapses that change genus or open the surface")
    quality_threshold: float = param(0.3, "Penalise collapses producing slivers (0..1)", ge=0, le=1)


@node(
    "mesh.decimate",
    version=1,
    inputs={"fragments": Fragments},
    outputs={"fragments": Fragments, "report": Table},
    params=DecimateParams,
    libraries=("pymeshlab",),
)
def decimate(*, fragments: Fragments, params: DecimateParams) -> dict:
    """Quadric edge-collapse decimation to a face budget or an error bound, topology-preserving."""
    from bonegraph.geometry.mesh.decimation import decimate as collapse
    from bonegraph.geometry.mesh.decimation import decimate_to_error

    options = {"preserve_topology": params.preserve_topology, "quality_threshold": params.quality_threshold}
    rows, out = [], {}
    for name, mesh in fragments.items():
        if params.max_error_mm > 0:
            vertices, faces, _ = decimate_to_error(
                mesh.vertices, mesh.faces, params.max_error_mm, name=name, **options
            )
        else:
            budget = (
                max(4, round(params.target_fraction * mesh.n_faces))
                if params.target_fraction
                else params.target_faces
            )
            vertices, faces = collapse(mesh.vertices, mesh.faces, budget, name=name, **options)
        unchanged = len(faces) == mesh.n_faces
        out[name] = mesh if unchanged else Mesh(vertices, faces)
        rows.append(resampling_row(name, mesh, vertices, faces, params.surface_deviation and not unchanged))
    return {"fragments": Fragments.from_dict(out), "report": Table(tuple(rows), "decimation")}


class RemeshParams(MeasuredParams):
    edge_length_mm: float = param(1.0, "Target edge length", unit="mm", gt=0)
    iterations: int = param(10, "Remeshing passes", ge=1, le=100)
    feature_angle_deg: float = param(30.0, "Keep edges sharper than this", unit="deg", ge=0, le=180)
    max_surface_distance_mm: float = param(
        0.1, "Largest allowed distance from the input surface", unit="mm", gt=0
    )


@node(
    "mesh.remesh",
    version=1,
    inputs={"fragments": Fragments},
    outputs={"fragments": Fragments, "report": Table},
    params=RemeshParams,
    libraries=("pymeshlab",),
)
def remesh(*, fragments: Fragments, params: RemeshParams) -> dict:
    """Isotropic explicit remeshing to a target edge length (PyMeshLab); reports faces and volume."""
    from bonegraph.geometry.mesh.remeshing import isotropic_remesh

    rows, out = [], {}
    for name, mesh in fragments.items():
        vertices, faces = isotropic_remesh(
            mesh.vertices,
            mesh.faces,
            params.edge_length_mm,
            iterations=params.iterations,
            feature_angle_deg=params.feature_angle_deg,
            max_surface_distance_mm=params.max_surface_distance_mm,
            name=name,
        )
        out[name] = Mesh(vertices, faces)
        rows.append(resampling_row(name, mesh, vertices, faces, params.surface_deviation))
    return {"fragments": Fragments.from_dict(out), "report": Table(tuple(rows), "remeshing")}


class ThickenParams(Params):
    min_wall_mm: float = param(0.8, "Offset walls thinner than this up to it (as io.export_print)", unit="mm", gt=0)
    rounds: int = param(6, "Measure-and-offset rounds per fragment", ge=1, le=50)
    blend_rings: int = param(3, "Rings of neighbours the offset fades out over", ge=0, le=50)
    min_thin_area_mm2: float = param(
        1.0, "Thin regions covering less surface are not counted in the report", unit="mm2", ge=0
    )


@node(
    "mesh.thicken",
    version=1,
    inputs={"fragments": Fragments},
    outputs={"fragments": Fragments, "report": Table},
    params=ThickenParams,
    libraries=("open3d-cpu", "pymeshlab"),
)
def thicken(*, fragments: Fragments, params: ThickenParams) -> dict:
    """Offset walls thinner than ``min_wall_mm`` outward on both sides up to it, blended into the
    surroundings; reports regions, thinnest wall before / after (``wall_thickness.thinnest_wall``,
    as io.export_print counts it), deviation from the input surface and the closure checks."""
    from bonegraph.geometry.measure.wall_thickening import thicken_walls
    from bonegraph.geometry.measure.wall_thickness import measure_walls, thin_regions, thinnest_wall
    from bonegraph.geometry.mesh.topology import is_watertight
    from bonegraph.geometry.mesh.validation import checked_mesh
    from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

    rows, out = [], {}
    for name, mesh in fragments.items():
        checked_mesh(mesh.vertices, mesh.faces, name)
        walls = measure_walls(mesh.vertices, mesh.faces)
        before = walls.thickness
        regions = thin_regions(mesh.vertices, mesh.faces, params.min_wall_mm, None, params.min_thin_area_mm2, walls)
        if not (before < params.min_wall_mm).any():
            out[name], after, result, deviation = mesh, walls, None, np.zeros(mesh.n_vertices)
        else:
            result = thicken_walls(mesh.vertices, mesh.faces, params.min_wall_mm, params.rounds, params.blend_rings)
            out[name] = mesh.replace(vertices=result.vertices)
            after = measure_walls(result.vertices, mesh.faces)
            deviation = SurfaceQuery(mesh.vertices, mesh.faces).distance(result.vertices)
        left = thin_regions(out[name].vertices, mesh.faces, params.min_wall_mm, None, params.min_thin_area_mm2, after)
        rows.append(
            {
                "fragment": name,
                "thin_regions_before": len(regions),
                "thin_area_before_mm2": float(sum(r.area_mm2 for r in regions)),
                "min_wall_before_mm": thinnest_wall(walls, regions, params.min_wall_mm),
                "min_wall_after_mm": thinnest_wall(after, left, params.min_wall_mm),
                "thin_regions_after": len(left),
                "rounds": result.rounds if result else 0,
                "deviation_max_mm": float(deviation.max()) if len(deviation) else 0.0,
                "deviation_rms_mm": float(np.sqrt(np.mean(deviation**2))) if len(deviation) else 0.0,
                "watertight_after": bool(is_watertight(mesh.faces)),
                "reverted_vertices": result.reverted_vertices if result else 0,
                "new_self_intersecting_faces": result.new_self_intersecting_faces if result else 0,
                "warning": _thicken_warning(left, result, params.min_wall_mm),
            }
        )
    return {"fragments": Fragments.from_dict(out), "report": Table(tuple(rows), "wall thickening")}


def _thicken_warning(left: list, result, min_wall_mm: float) -> str:
    """One line on what mesh.thicken could not do for a fragment ('' when nothing is left)."""
    problems = []
    if left:
        problems.append(
            f"{len(left)} thin regions left (down to {min(r.min_mm for r in left):.2f} mm < {min_wall_mm} mm); "
            "raise rounds or blend_rings"
        )
    if result is not None and result.new_self_intersecting_faces:
        problems.append(f"{result.new_self_intersecting_faces} faces self-intersect after the offset")
    return "; ".join(problems)
