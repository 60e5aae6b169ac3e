"""report/figures.py — the pictures of the report, as (caption, PNG bytes) pairs.

- the assembled fragments from two sides, fracture zones coloured by signed gap
  (vertex scalar ``gap_mm`` written by ``evaluate.gap_overlap``; red = overlap, blue = gap),
- each fracture zone seen face-on (the zone of the first fragment of each pair, taken from
  the vertex scalar ``gap_partner`` = index of the counterpart fragment),
- a histogram of the signed gap per pair, the deviation map (vertex scalar ``deviation_mm``
  of ``evaluate.deviation``, when the fragments carry it) and the deviation histogram;
- where the graph reduced the fragments, the fragments before and after the reduction.
"""

from __future__ import annotations

import numpy as np

from bonegraph.artifacts import Fragments
from bonegraph.report.render import (
    DEFAULT_DISPLAY_FACES,
    GREYS,
    Layer,
    cluster_decimate,
    render_counts,
    render_histogram,
    render_layers,
    rotation_looking_along,
    view_rotation,
)

GAP = "gap_mm"
DEVIATION = "deviation_mm"
PARTNER = "gap_partner"
DEVIATION_CMAP = "magma_r"


def assembled_figures(fragments: Fragments, limit_mm: float) -> list[tuple[str, bytes]]:
    """Two views of all fragments with their zones coloured by signed gap."""
    budget = max(2_000, DEFAULT_DISPLAY_FACES // max(1, len(fragments.meshes)))
    layers = []
    for i, mesh in enumerate(fragments.meshes):  # reduced once, drawn from both sides
        v, f, s = cluster_decimate(mesh.vertices, mesh.faces, mesh.vertex_scalars.get(GAP), budget)
        layers.append(Layer(v, f, s, GREYS[i % len(GREYS)]))
    out = []
    for caption, azimuth in (("Assembled fragments, front", -60.0), ("Assembled fragments, back", 120.0)):
        png = render_layers(layers, rotation=view_rotation(azimuth, 20.0), title=caption, limit_mm=limit_mm)
        out.append((caption + " (fracture zones coloured by signed gap: red = overlap, blue = gap)", png))
    return out


def reduction_figures(before: Fragments, after: Fragments) -> list[tuple[str, bytes]]:
    """The fragments as loaded and as the reduction placed them, the same view and scale, each
    fragment in the same grey in both (the fragments of ``after`` found in ``before``)."""
    names = [n for n in after.names if n in before.names]
    if not names:
        return []
    budget = max(2_000, DEFAULT_DISPLAY_FACES // len(names))
    rotation = view_rotation(-60.0, 20.0)
    states = []
    for fragments in (before, after):
        layers = []
        for i, name in enumerate(names):
            v, f, _ = cluster_decimate(fragments[name].vertices, fragments[name].faces, None, budget)
            layers.append(Layer(v, f, None, GREYS[i % len(GREYS)]))
        states.append(layers)
    screen = np.concatenate([layer.vertices for layers in states for layer in layers]) @ rotation.T
    extent = (screen[:, :2].min(axis=0), screen[:, :2].max(axis=0))
    out = []
    for caption, layers in (("Before the reduction (as loaded)", states[0]), ("After the reduction", states[1])):
        png = render_layers(layers, rotation=rotation, title=caption, extent=extent)
        out.append((caption + ", front; both pictures at the same scale, each fragment in the same grey", png))
    return out


def zone_layer(fragments: Fragments, a: str, b: str) -> tuple[Layer, np.ndarray] | None:
    """A's faces facing B (gap_partner == index of B) and their mean outward normal; None if none."""
    mesh = fragments[a]
    if GAP not in mesh.vertex_scalars or PARTNER not in mesh.vertex_scalars:
        return None
    partner = mesh.vertex_scalars[PARTNER] == fragments.names.index(b)
    faces = mesh.faces[partner[mesh.faces].all(axis=1)]
    if len(faces) == 0:
        return None
    tri = mesh.vertices[faces]
    normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]).sum(axis=0)
    if np.linalg.norm(normal) == 0:
        return None
    return Layer(mesh.vertices, faces, mesh.vertex_scalars[GAP]), normal / np.linalg.norm(normal)


def pair_zones(fragments: Fragments, pairs: list[str]):
    """For each ``"a|b"`` of ``pairs`` whose fragments are here and whose zone faces exist:
    ``(pair, a, b, layer, normal)`` (``zone_layer`` of A facing B)."""
    for pair in pairs:
        a, b = pair.split("|")
        found = zone_layer(fragments, a, b) if a in fragments.names and b in fragments.names else None
        if found is not None:
            yield pair, a, b, *found


def zone_figures(fragments: Fragments, pairs: list[str], limit_mm: float) -> list[tuple[str, bytes]]:
    """Face-on view of each pair's fracture zone (on its first fragment)."""
    out = []
    for _, a, b, layer, normal in pair_zones(fragments, pairs):
        caption = f"Fracture zone of {a} facing {b}"
        png = render_layers(
            [layer], rotation=rotation_looking_along(-normal), title=caption, limit_mm=limit_mm
        )
        out.append((caption + ", seen face-on (signed gap to " + b + ")", png))
    return out


def gap_histogram(fragments: Fragments, pairs: list[str]) -> list[tuple[str, bytes]]:
    """One histogram of the signed gap of both zones, per pair."""
    series = {}
    for pair in pairs:
        a, b = pair.split("|")
        values = []
        for own, other in ((a, b), (b, a)):
            if own in fragments.names and other in fragments.names:
                scalars = fragments[own].vertex_scalars
                if GAP in scalars and PARTNER in scalars:
                    values.append(scalars[GAP][scalars[PARTNER] == fragments.names.index(other)])
        if values:
            series[pair] = np.concatenate(values)
    if not series:
        return []
    png = render_histogram(
        series, xlabel="signed gap (mm): < 0 overlap, > 0 gap", title="Signed gap per pair"
    )
    return [("Signed gap over the fracture zones, per pair", png)]


def deviation_histogram(deviation: dict | None) -> list[tuple[str, bytes]]:
    """Deviation histogram per fragment from the ``evaluate.deviation`` record."""
    entries = (deviation or {}).get("fragments", {})
    if not entries:
        return []
    edges = np.asarray(next(iter(entries.values()))["bin_edges"], dtype=np.float64)
    counts = {name: np.asarray(e["overall"]["histogram"], dtype=np.float64) for name, e in entries.items()}
    png = render_counts(
        edges, counts, xlabel="distance to the input surface (mm)", title="Deviation per fragment"
    )
    return [("Deviation of each output fragment from its input (last bin holds everything beyond)", png)]


def deviation_scale_mm(fragments: Fragments) -> float:
    """Top of the deviation colour scale (mm): the highest 99th percentile of |``deviation_mm``|
    over the fragments, at least 0.05 mm."""
    highest = 0.0
    for mesh in fragments.meshes:
        values = mesh.vertex_scalars.get(DEVIATION)
        if values is not None and len(values):
            highest = max(highest, float(np.percentile(np.abs(values), 99)))
    return max(highest, 0.05)


def deviation_figures(fragments: Fragments) -> list[tuple[str, bytes]]:
    """Deviation map: every fragment coloured by |``deviation_mm``| (set by evaluate.deviation)."""
    if not any(DEVIATION in mesh.vertex_scalars for mesh in fragments.meshes):
        return []
    budget = max(2_000, DEFAULT_DISPLAY_FACES // max(1, len(fragments.meshes)))
    layers = []
    for i, mesh in enumerate(fragments.meshes):
        values = mesh.vertex_scalars.get(DEVIATION)
        magnitude = None if values is None else np.abs(values)
        v, f, s = cluster_decimate(mesh.vertices, mesh.faces, magnitude, budget)
        layers.append(Layer(v, f, s, GREYS[i % len(GREYS)]))
    top = deviation_scale_mm(fragments)
    caption = "Deviation map"
    png = render_layers(
        layers,
        rotation=view_rotation(-60.0, 20.0),
        title=caption,
        cmap_name=DEVIATION_CMAP,
        scalar_range=(0.0, top),
        scalar_label="distance to the input (mm)",
    )
    return [
        (
            f"{caption}: distance of each output vertex to its input surface (colour scale to the "
            f"99th percentile, {top:.2f} mm)",
            png,
        )
    ]


def report_figures(fragments: Fragments, pairs: list[str], deviation: dict | None, limit_mm: float = 1.0):
    """Every picture of the report, in order."""
    return (
        assembled_figures(fragments, limit_mm)
        + zone_figures(fragments, pairs, limit_mm)
        + gap_histogram(fragments, pairs)
        + deviation_figures(fragments)
        + deviation_histogram(deviation)
    )
