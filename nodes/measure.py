"""Evaluation nodes: gap/overlap across the fracture zones, deviation from the input surfaces."""

from __future__ import annotations

from typing import Literal

import numpy as np

from bonegraph.artifacts import Fragments, Mesh, Record, Table
from bonegraph.artifacts.overlap import OverlapMap
from bonegraph.errors import InputDataError
from bonegraph.params import Params, param
from bonegraph.registry import node


class GapOverlapParams(Params):
    zone_mm: float = param(
        1.0,
        "A vertex within this distance of the counterpart (or inside it) is in the fracture zone",
        unit="mm",
        gt=0,
        le=20,
    )
    coverage_mm: float = param(0.5, "Coverage counts the zone area within this distance", unit="mm", gt=0, le=10)
    n_locations: int = param(10, "Points along the fracture line for the reference study's protocol", ge=1, le=1000)
    zone_label: str = param(
        "fracture_zone",
        "Vertex scalar (> 0.5 = fracture surface) that replaces the distance rule when present",
    )
    label_reach_mm: float = param(
        5.0,
        "With labels: labelled vertices farther than this from the counterpart are ignored",
        unit="mm",
        gt=0,
    )
    volume_method: Literal["auto", "boolean", "surface"] = param(
        "auto",
        "Overlap volume: exact Boolean intersection (manifold3d), or the divergence theorem over the "
        "clipped zone surfaces (no Boolean: 0.3 % off at 0.3 mm edges, up to 10 % at 1.2 mm); auto = Boolean "
        "for pairs up to boolean_max_faces faces",
    )
    boolean_max_faces: int = param(100_000, "Largest pair (faces of both) that 'auto' intersects by Boolean", ge=0)


def checked_fragments(fragments: Fragments, where: str) -> None:
    """InputDataError naming the fragment if any mesh is empty."""
    for name, mesh in fragments.items():
        if mesh.n_faces == 0 or mesh.n_vertices == 0:
            raise InputDataError(f"{where}: fragment {name!r} has no faces; drop it or fix the step before")


def overlap_zone_labels(fragments: Fragments, overlap: OverlapMap) -> dict[str, np.ndarray]:
    """{name: (n,) bool} vertices of faces that ``overlap`` labels as fracture zone (any label > 0)."""
    labels = {}
    for name, mesh in fragments.items():
        if name not in overlap.fragments:
            continue
        i = overlap.fragments.index(name)
        if (overlap.n_vertices[i], overlap.n_faces[i]) != (mesh.n_vertices, mesh.n_faces):
            raise InputDataError(
                f"evaluate.gap_overlap: the overlap map of {name!r} is for another mesh "
                f"({overlap.n_faces[i]} faces, this one has {mesh.n_faces}); "
                "wire overlap.detect on the same fragments"
            )
        zone = np.zeros(mesh.n_vertices, dtype=bool)
        zone[mesh.faces[overlap.zone(name) > 0].ravel()] = True
        labels[name] = zone
    return labels


def reference_zones(fragments: Fragments, reference: Fragments, zone_label: str) -> dict[str, np.ndarray]:
    """{name: (n,) bool} the fracture zone of each fragment's reference mesh carried to the fragment
    (``deviation.zone_on_output``), for the fragments whose reference has a zone."""
    from bonegraph.geometry.spatial.deviation import zone_on_output

    zones = {}
    for name, mesh in fragments.items():
        zone = reference_zone(reference[name], zone_label) if name in reference.names else None
        if zone is not None:
            zones[name] = zone_on_output(
                mesh.vertices, mesh.faces, reference[name].vertices, reference[name].faces, zone
            )
    return zones


def reference_zone(reference: Mesh, zone_label: str) -> np.ndarray | None:
    """(r,) bool fracture zone of a reference mesh: its ``zone_label`` scalar > 0.5, else its finite
    ``gap_mm`` (evaluate.gap_overlap on the input), else None (no zone known)."""
    scalars = reference.vertex_scalars
    if zone_label in scalars:
        return scalars[zone_label] > 0.5
    if "gap_mm" in scalars:
        return np.isfinite(scalars["gap_mm"])
    return None


@node(
    "evaluate.gap_overlap",
    version=2,
    inputs={"fragments": Fragments, "overlap": OverlapMap | None, "reference": Fragments | None},
    outputs={"fragments": Fragments, "table": Table, "metrics": Record},
    params=GapOverlapParams,
    libraries=("open3d-cpu", "manifold3d"),
)
def gap_overlap(
    *, fragments: Fragments, overlap: OverlapMap | None, params: GapOverlapParams, reference: Fragments | None = None
) -> dict:
    """Signed gap of every fracture-zone vertex to its counterpart: gap/overlap/coverage statistics per pair.

    Zones come from the vertex scalar ``zone_label``, else from ``reference`` (the step's input
    as evaluated before it: its zone carried to these meshes, so a fracture face the step pulled
    farther than ``zone_mm`` from the other fragment is still measured), else from the
    fracture-zone face labels of ``overlap`` (overlap.detect on these same meshes), else from
    the distance rule.
    Adds vertex scalars ``gap_mm`` (NaN outside the zones) and ``gap_partner`` (index of the
    counterpart) to the fragments; the record holds {"pairs": {"a|b": statistics}}.
    """
    from bonegraph.geometry.measure.gap_distance import fragments_gap

    checked_fragments(fragments, "evaluate.gap_overlap")
    labels = overlap_zone_labels(fragments, overlap) if overlap is not None else {}
    labels.update(reference_zones(fragments, reference, params.zone_label) if reference is not None else {})
    labels.update(
        {
            name: mesh.vertex_scalars[params.zone_label] > 0.5
            for name, mesh in fragments.items()
            if params.zone_label in mesh.vertex_scalars
        }
    )
    result = fragments_gap(
        {name: (mesh.vertices, mesh.faces) for name, mesh in fragments.items()},
        labels=labels,
        label_reach_mm=params.label_reach_mm,
        zone_mm=params.zone_mm,
        coverage_mm=params.coverage_mm,
        n_locations=params.n_locations,
        volume_method=params.volume_method,
        boolean_max_faces=params.boolean_max_faces,
    )
    pairs = {}
    for key, pair in result.pairs.items():
        a, b = key.split("|")
        pairs[key] = {
            **pair.stats,
            "sides": {a: pair.a.stats, b: pair.b.stats},
            "protocol_points_mm": pair.protocol_points.tolist(),
            "protocol_gap_mm": pair.protocol_gap_mm.tolist(),
        }
    out = Fragments.from_dict(
        {
            name: mesh.replace(
                vertex_scalars={
                    **mesh.vertex_scalars,
                    "gap_mm": result.gap_mm[name],
                    "gap_partner": result.partner[name],
                }
            )
            for name, mesh in fragments.items()
        }
    )
    rows = tuple({"pair": key, **{k: v for k, v in entry.items() if np.isscalar(v)}} for key, entry in pairs.items())
    record = {"zone_mm": params.zone_mm, "coverage_mm": params.coverage_mm, "pairs": pairs}
    return {"fragments": out, "table": Table(rows, "gap and overlap per pair"), "metrics": Record(record)}


class DeviationParams(Params):
    zone_label: str = param(
        "fracture_zone", "Vertex scalar of the reference (> 0.5 = fracture zone) excluded from 'outside zone'"
    )
    max_mm: float = param(1.0, "Histogram range (beyond it falls into the last bin)", unit="mm", gt=0)
    bins: int = param(20, "Histogram bins", ge=1, le=1000)


@node(
    "evaluate.deviation",
    version=2,
    inputs={"fragments": Fragments, "reference": Fragments},
    outputs={"fragments": Fragments, "table": Table, "metrics": Record},
    params=DeviationParams,
    libraries=("open3d-cpu",),
)
def deviation(*, fragments: Fragments, reference: Fragments, params: DeviationParams) -> dict:
    """Distance of each output fragment to its input: max, RMS, mean, histogram; overall and off the zone.

    Adds the signed vertex scalar ``deviation_mm`` (negative = material removed). The zone is
    the reference's (the step's input: wire evaluate.gap_overlap's fragments of the input), from
    its ``zone_label``, else its ``gap_mm``; a zone measured on the output would drop exactly the
    fracture surfaces the step pulled away from the other fragment. No zone: outside = everything.
    """
    from bonegraph.geometry.spatial.deviation import deviation as measure

    checked_fragments(fragments, "evaluate.deviation")
    missing = [n for n in fragments.names if n not in reference.names]
    if missing:
        raise InputDataError(
            f"evaluate.deviation: fragments {missing} have no reference "
            f"(reference has {list(reference.names)}); "
            "wire the same fragments before and after the step"
        )
    edges = np.linspace(0.0, params.max_mm, params.bins + 1)
    zones = reference_zones(fragments, reference, params.zone_label)
    meshes, entries, rows = {}, {}, []
    for name, mesh in fragments.items():
        scalars, ref = mesh.vertex_scalars, reference[name]
        zone = zones.get(name)
        result = measure(mesh.vertices, mesh.faces, ref.vertices, ref.faces, zone=zone, bin_edges=edges)
        meshes[name] = mesh.replace(vertex_scalars={**scalars, "deviation_mm": result.deviation_mm})
        entries[name] = {
            "overall": result.overall,
            "outside_zone": result.outside_zone,
            "hausdorff_mm": result.hausdorff_mm,
            "bin_edges": edges.tolist(),
        }
        rows.append(
            {
                "fragment": name,
                **{k: v for k, v in result.overall.items() if k != "histogram"},
                **{f"outside_zone_{k}": v for k, v in result.outside_zone.items() if k != "histogram"},
                "hausdorff_mm": result.hausdorff_mm,
            }
        )
    return {
        "fragments": Fragments.from_dict(meshes),
        "table": Table(tuple(rows), "deviation from the input"),
        "metrics": Record({"fragments": entries}),
    }
