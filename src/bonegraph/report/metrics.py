"""report/metrics.py — the one metrics document behind report.html and metrics.json.

Stable keys (documented; tools may rely on them, new keys may be added beside them):

- ``fragments.<name>.faces`` int, ``.watertight`` bool, ``.volume_mm3`` float, plus ``vertices``,
  ``manifold``, ``components``, ``area_mm2`` and, when the input fragments are given,
  ``faces_before``.
- ``pairs.<a>|<b>.overlap_volume_before_mm3``, ``.overlap_volume_after_mm3`` (exact A ∩ B),
  ``.max_overlap_depth_mm``, ``.gap_mean_mm``, ``.gap_max_mm`` (after), plus ``gap_median_mm``,
  ``gap_p95_mm``, ``coverage``, ``overlap_area_mm2``, ``protocol_gap_mean_mm``,
  ``protocol_gap_max_mm``. A value is ``null`` when that evaluation was not given.
- ``deviation.<name>.max_mm``, ``.rms_mm``, plus ``mean_mm``, ``outside_zone_max_mm``,
  ``outside_zone_rms_mm``, ``hausdorff_mm``.
- ``pins.<pin>``: the row of ``connect.pins`` (position, axis, diameters, wall) of each pin placed.
- ``pins.skipped``: list, one entry per pin that ``connect.pins`` skipped (no safe site, or
  too little contact): ``pair`` (``a|b``), ``pin``, ``reason``, the best site tried ``x_mm`` /
  ``y_mm`` / ``z_mm`` and its ``min_wall_mm`` (null when no site was tried), ``contact_area_mm2``.
  Pin names start with ``pin_``, so ``skipped`` names no pin.
- ``assembly``: the plan of ``connect.assembly`` (``sequence``, ``assembles``, ``problems``,
  ``seconds``), each step of its ``sequence`` with ``pins``, the names of the placed pins that join
  its fragment to one it goes onto (they go in with it); ``null`` when no plan was given.

Inputs are the ``Record`` documents of ``evaluate.gap_overlap`` ({"pairs": {"a|b": stats}})
and ``evaluate.deviation`` ({"fragments": {name: {"overall": ..., "outside_zone": ...}}}).
"""

from __future__ import annotations

import numpy as np

from bonegraph.artifacts import Fragments

PAIR_KEYS_AFTER = (
    "max_overlap_depth_mm",
    "gap_mean_mm",
    "gap_max_mm",
    "gap_median_mm",
    "gap_p95_mm",
    "coverage",
    "overlap_area_mm2",
    "protocol_gap_mean_mm",
    "protocol_gap_max_mm",
)


def fragment_metrics(fragments: Fragments, reference: Fragments | None) -> dict:
    """``fragments.<name>`` entries: topology and size of each output mesh.

    ``manifold`` here means no edge with three or more faces; io.export_print's check also
    looks at non-manifold vertices.
    """
    from bonegraph.geometry.mesh.topology import connected_components, edge_topology, signed_volume, surface_area

    out = {}
    for name, mesh in fragments.items():
        topo = edge_topology(mesh.faces)
        entry = {
            "faces": mesh.n_faces,
            "vertices": mesh.n_vertices,
            "watertight": bool(mesh.n_faces > 0 and np.all(topo.face_count == 2)),
            "manifold": topo.n_nonmanifold_edges == 0,
            "components": connected_components(mesh.faces, mesh.n_vertices)[0],
            "volume_mm3": signed_volume(mesh.vertices, mesh.faces),
            "area_mm2": surface_area(mesh.vertices, mesh.faces),
        }
        if reference is not None and name in reference.names:
            entry["faces_before"] = reference[name].n_faces
        out[name] = entry
    return out


def pair_metrics(gap: dict | None, gap_before: dict | None) -> dict:
    """``pairs.<a>|<b>`` entries from the after (and before) gap/overlap evaluations."""
    after = (gap or {}).get("pairs", {})
    before = (gap_before or {}).get("pairs", {})
    out = {}
    for key in sorted(set(after) | set(before)):
        now, then = after.get(key), before.get(key)
        entry = {
            "overlap_volume_before_mm3": then.get("overlap_volume_mm3") if then else None,
            "overlap_volume_after_mm3": now.get("overlap_volume_mm3") if now else None,
        }
        entry.update({k: (now.get(k) if now else None) for k in PAIR_KEYS_AFTER})
        if then:
            entry["max_overlap_depth_before_mm"] = then.get("max_overlap_depth_mm")
        out[key] = entry
    return out


def deviation_metrics(deviation: dict | None) -> dict:
    """``deviation.<name>`` entries from the ``evaluate.deviation`` record."""
    out = {}
    for name, entry in (deviation or {}).get("fragments", {}).items():
        overall, outside = entry["overall"], entry["outside_zone"]
        out[name] = {
            "max_mm": overall["max_mm"],
            "rms_mm": overall["rms_mm"],
            "mean_mm": overall["mean_mm"],
            "outside_zone_max_mm": outside["max_mm"],
            "outside_zone_rms_mm": outside["rms_mm"],
            "hausdorff_mm": entry["hausdorff_mm"],
        }
    return out


def collect_metrics(
    fragments: Fragments,
    *,
    reference: Fragments | None = None,
    gap: dict | None = None,
    gap_before: dict | None = None,
    deviation: dict | None = None,
    pins: list[dict] | None = None,
    assembly: dict | None = None,
) -> dict:
    """The metrics document (see module doc for the keys); ``assembly`` the connect.assembly plan's data."""
    return {
        "fragments": fragment_metrics(fragments, reference),
        "pairs": pair_metrics(gap, gap_before),
        "deviation": deviation_metrics(deviation),
        "pins": pin_metrics(pins or []),
        "assembly": {**assembly, "sequence": assembly_steps(assembly, pins or [])} if assembly else None,
    }


def assembly_steps(plan: dict, pin_rows: list[dict]) -> list[dict]:
    """The steps of an assembly plan's ``sequence``, each with ``pins``: the placed pins (rows of the
    connect.pins table) between its fragment and a fragment in its ``onto``, in table order."""
    placed = [row for row in pin_rows if row.get("status") != "skipped"]
    return [{**step, "pins": [row["pin"] for row in placed if _joins_onto(row, step)]} for step in plan["sequence"]]


def _joins_onto(row: dict, step: dict) -> bool:
    """Whether the pin of ``row`` joins the step's fragment to one of those it goes onto."""
    a, b = row["fragment_a"], row["fragment_b"]
    return (a == step["fragment"] and b in step["onto"]) or (b == step["fragment"] and a in step["onto"])


SKIPPED_PIN_KEYS = ("pin", "reason", "x_mm", "y_mm", "z_mm", "min_wall_mm", "contact_area_mm2")


def pin_metrics(rows: list[dict]) -> dict:
    """``pins.<pin>`` for the pins placed and ``pins.skipped`` from the rows of the connect.pins table."""
    placed = {row["pin"]: dict(row) for row in rows if row.get("status") != "skipped"}
    skipped = [
        {"pair": f"{row['fragment_a']}|{row['fragment_b']}", **{k: row.get(k) for k in SKIPPED_PIN_KEYS}}
        for row in rows
        if row.get("status") == "skipped"
    ]
    return {**placed, "skipped": skipped}


def placed_pins(metrics: dict) -> list[dict]:
    """The ``pins.<pin>`` entries of a metrics document (every key but ``skipped``)."""
    return [entry for name, entry in metrics["pins"].items() if name != "skipped"]


def metric_warnings(metrics: dict, deviation_warn_mm: float = 0.5) -> list[str]:
    """Plain-language warnings: open or non-manifold parts, residual overlap, large deviation, pins skipped,
    the assembly plan's problems."""
    warnings = []
    for name, entry in metrics["fragments"].items():
        if not entry["watertight"]:
            warnings.append(f"fragment {name!r} is not watertight: it cannot be printed as a solid")
        if not entry["manifold"]:
            warnings.append(f"fragment {name!r} has non-manifold edges or vertices")
    for pair, entry in metrics["pairs"].items():
        volume = entry["overlap_volume_after_mm3"]
        if volume is not None and volume > 1e-3:
            warnings.append(f"pair {pair}: {volume:.3f} mm³ of overlap remain (the parts will not assemble)")
    for name, entry in metrics["deviation"].items():
        if entry["outside_zone_max_mm"] > deviation_warn_mm:
            warnings.append(
                f"fragment {name!r} moved up to {entry['outside_zone_max_mm']:.2f} mm outside the input's "
                f"fracture zone (more than {deviation_warn_mm} mm): bone away from the fracture changed shape"
            )
    for entry in metrics["pins"]["skipped"]:
        warnings.append(f"pair {entry['pair']}: {entry['pin'] or 'no pin'} skipped: {entry['reason']}")
    for problem in (metrics["assembly"] or {}).get("problems", []):
        warnings.append(f"assembly: {problem}")
    return warnings
