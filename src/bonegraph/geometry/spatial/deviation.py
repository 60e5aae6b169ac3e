"""geometry/spatial/deviation.py — how far an output fragment moved from its input surface.

The reference study's Table 2: for every vertex of the output mesh, the distance to the
input (reference) surface, summarised as max, RMS and mean with a histogram — over the
whole fragment and over the vertices outside the fracture zone (where nothing should move); the
zone is the input's, carried to the output by ``zone_on_output``.
The per-vertex value is signed (negative = the output lies inside the input solid, i.e.
material was removed); the statistics use its magnitude. ``hausdorff_mm`` adds the reverse
direction (input vertices to the output surface), so a removed feature also shows.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonegraph.geometry.spatial.signed_distance import SurfaceQuery


def distance_summary(distance: np.ndarray, bin_edges: np.ndarray) -> dict:
    """max / RMS / mean of |distance| (k,) mm plus histogram ``counts`` over ``bin_edges`` (b+1,).

    Values beyond the last edge are counted in the last bin.
    """
    magnitude = np.abs(distance)
    counts = np.histogram(np.minimum(magnitude, bin_edges[-1]), bins=bin_edges)[0]
    if len(magnitude) == 0:
        return {"vertices": 0, "max_mm": 0.0, "rms_mm": 0.0, "mean_mm": 0.0, "histogram": counts.tolist()}
    return {
        "vertices": int(len(magnitude)),
        "max_mm": float(magnitude.max()),
        "rms_mm": float(np.sqrt(np.mean(magnitude**2))),
        "mean_mm": float(magnitude.mean()),
        "histogram": counts.tolist(),
    }


def zone_on_output(
    vertices: np.ndarray,
    faces: np.ndarray,
    reference_vertices: np.ndarray,
    reference_faces: np.ndarray,
    reference_zone: np.ndarray,
) -> np.ndarray:
    """(n,) bool: the fracture zone (r,) bool of the reference (the step's input) carried to the
    output (V (n, 3) mm, F (m, 3)).

    With the reference's faces (the step only moved vertices) vertex ``i`` is reference vertex
    ``i``; otherwise an output vertex is in the zone when its closest reference face has a zone
    corner. The zone belongs to the input: a fracture surface the step pulled far from the other
    fragment is still fracture surface.
    """
    zone = np.asarray(reference_zone, dtype=bool)
    if len(vertices) == len(reference_vertices) and np.array_equal(faces, reference_faces):
        return zone
    _, face, _ = SurfaceQuery(reference_vertices, reference_faces).closest_points(vertices)
    return zone[np.asarray(reference_faces)[face]].any(axis=1)


@dataclass(frozen=True)
class Deviation:
    """``deviation_mm`` (n,) signed per output vertex; ``overall`` / ``outside_zone`` summaries."""

    deviation_mm: np.ndarray
    overall: dict
    outside_zone: dict
    hausdorff_mm: float
    bin_edges: np.ndarray


def deviation(
    vertices: np.ndarray,
    faces: np.ndarray,
    reference_vertices: np.ndarray,
    reference_faces: np.ndarray,
    *,
    zone: np.ndarray | None = None,
    bin_edges: np.ndarray | None = None,
) -> Deviation:
    """Deviation of output (V (n, 3) mm, F (m, 3)) from the reference surface (closed for the sign).

    ``zone`` (n,) bool marks fracture-zone vertices of the output (excluded from
    ``outside_zone``); ``bin_edges`` default to 0–1 mm in 0.05 mm steps.
    """
    edges = np.linspace(0.0, 1.0, 21) if bin_edges is None else np.asarray(bin_edges, dtype=np.float64)
    signed = SurfaceQuery(reference_vertices, reference_faces).signed_distance(vertices)
    back = np.abs(SurfaceQuery(vertices, faces).signed_distance(reference_vertices))
    outside = np.ones(len(vertices), dtype=bool) if zone is None else ~np.asarray(zone, dtype=bool)
    overall = distance_summary(signed, edges)
    return Deviation(
        deviation_mm=signed,
        overall=overall,
        outside_zone=distance_summary(signed[outside], edges),
        hausdorff_mm=float(max(overall["max_mm"], back.max(initial=0.0))),
        bin_edges=edges,
    )
