"""geometry/connect/pins.py — cylindrical pins across fracture interfaces, and the holes they need.

For a pair of assembled fragments A, B the *contact zone* is the part of A within
``contact_mm`` of B (signed distance, overlap included). Pins are placed at the
area-weighted centroid(s) of that zone (k-means clusters when the area asks for several),
the axis along the zone's mean outward normal of A (so from A into B), or, given an assembly
plan, along the direction in which the later-placed fragment of the pair slides in (every pin of
that fragment parallel to it, so it can be seated), half the pin in each fragment; a pin refused
there moves to the cluster's sites farthest from the cortex, and an automatic count that still
does not fit is lowered by one pin at a time.
Before anything is cut, the hole surface (diameter + diametral tolerance) is sampled and its
signed distance to both fragments checked: every sample must lie in bone (or in the fracture
gap) at least ``min_wall_mm`` from the outer cortex (the surface of the
fragment farther than ``fracture_reach_mm`` from the counterpart: the fracture surface itself,
gaps included, is no wall); otherwise the pin is refused. A refused pin, or an interface with
less contact than ``min_contact_area_mm2``, is *skipped*: listed with the reason and the best
site tried, while the other interfaces get their pins (``required`` stops instead).
Holes are cut by exact Boolean difference (manifold3d); the pins are closed cylinders.

Shapes: vertices (n, 3) float64 mm, faces (m, 3) int; axis unit (3,).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonegraph.errors import InputDataError
from bonegraph.geometry.measure.gap_distance import boxes_touch, near_signed_distance, vertex_areas
from bonegraph.geometry.mesh.solid import manifold_solid, solid_arrays
from bonegraph.geometry.mesh.topology import vertex_normals
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery


def frame_along(axis: np.ndarray) -> np.ndarray:
    """(3, 3) rotation whose third column is the unit ``axis`` (3,) (right-handed)."""
    z = np.asarray(axis, dtype=np.float64) / np.linalg.norm(axis)
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


@dataclass(frozen=True)
class PinPlacement:
    """One pin: ``centre`` (3,) mm on the interface, unit ``axis`` (3,) from A into B."""

    name: str
    fragment_a: str
    fragment_b: str
    centre: np.ndarray
    axis: np.ndarray
    contact_area_mm2: float


def contact_clusters(
    vertices: np.ndarray, faces: np.ndarray, distance: np.ndarray, contact_mm: float, count: int, seed: int,
    axis: np.ndarray | None = None,
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """(sites (k, 3), axis (3,), area mm²) per cluster of A's contact zone (``distance`` (n,) to
    B): the candidate pin centres of the cluster, each zone point moved halfway across its local
    gap/overlap along the axis, the one nearest the area-weighted centroid first. The axis is the
    cluster's mean normal, or the given unit ``axis`` (3,) for every cluster (turned from A into B)."""
    from scipy.cluster.vq import kmeans2

    zone = np.flatnonzero(distance <= contact_mm)
    areas = vertex_areas(vertices, faces)[zone]
    normals = vertex_normals(vertices, faces)[zone]
    points = vertices[zone]
    if count > 1 and len(zone) > count:
        _, labels = kmeans2(points, count, minit="++", seed=seed)
    else:
        labels = np.zeros(len(zone), dtype=np.int64)
    clusters = []
    for k in np.unique(labels):  # one iteration per pin
        mine = labels == k
        w = areas[mine]
        centroid = (points[mine] * w[:, None]).sum(axis=0) / w.sum()
        mean_normal = (normals[mine] * w[:, None]).sum(axis=0)
        if axis is not None:
            along = np.asarray(axis, dtype=np.float64) * (1.0 if mean_normal @ axis >= 0 else -1.0)
        elif np.linalg.norm(mean_normal) < 1e-6 * w.sum():
            continue  # a zone folded onto itself has no direction to drill along
        else:
            along = mean_normal / np.linalg.norm(mean_normal)
        sites = points[mine] + 0.5 * distance[zone][mine][:, None] * along
        order = np.argsort(np.linalg.norm(points[mine] - centroid, axis=1), kind="stable")
        clusters.append((sites[order], along, float(w.sum())))
    return clusters


def hole_surface_samples(
    centre: np.ndarray, axis: np.ndarray, radius: float, half_depth: float, spacing_mm: float = 0.5
) -> np.ndarray:
    """(k, 3) mm points on the closed hole cylinder: rings every ``spacing_mm`` plus both end discs."""
    rotation = frame_along(axis)
    n_around = max(12, int(np.ceil(2 * np.pi * radius / spacing_mm)))
    angles = np.linspace(0.0, 2 * np.pi, n_around, endpoint=False)
    stations = np.linspace(-half_depth, half_depth, max(3, int(np.ceil(2 * half_depth / spacing_mm)) + 1))
    ring = np.column_stack([np.cos(angles), np.sin(angles)]) * radius
    side = np.column_stack([np.tile(ring, (len(stations), 1)), np.repeat(stations, n_around)])
    radii = np.linspace(0.0, radius, max(2, int(np.ceil(radius / spacing_mm)) + 1))
    disc = (radii[:, None, None] * np.column_stack([np.cos(angles), np.sin(angles)])[None]).reshape(-1, 2)
    caps = np.concatenate([np.column_stack([disc, np.full(len(disc), z)]) for z in (-half_depth, half_depth)])
    local = np.concatenate([side, caps])
    return centre + local @ rotation.T


@dataclass(frozen=True)
class InterfaceSurfaces:
    """Queries for one pair: full closed surfaces of A and B and their cortex (outside contact)."""

    a: SurfaceQuery
    b: SurfaceQuery
    cortex_a: SurfaceQuery | None
    cortex_b: SurfaceQuery | None


def cortex_query(vertices: np.ndarray, faces: np.ndarray, distance: np.ndarray, reach_mm: float):
    """SurfaceQuery of the faces not wholly within ``reach_mm`` of the counterpart (None if none)."""
    keep = ~(distance[faces] <= reach_mm).all(axis=1)
    return SurfaceQuery(vertices, faces[keep]) if keep.any() else None


def cortex_wall(points: np.ndarray, surfaces: InterfaceSurfaces, gap_mm: float) -> np.ndarray:
    """(k,) mm wall between each hole-surface point (k, 3) and the outer cortex.

    A point in A (or B) gets its distance to that fragment's cortex; a point in the fracture
    gap (outside both, sd_A + sd_B <= ``gap_mm``) gets +inf; a point outside the bone gets minus its
    distance to the bone, so any negative value is a breakthrough.
    """
    sd_a = surfaces.a.signed_distance(points)
    sd_b = surfaces.b.signed_distance(points)
    in_a = sd_a <= 0
    in_b = (sd_b <= 0) & ~in_a
    wall = np.full(len(points), np.inf)
    for mask, cortex in ((in_a, surfaces.cortex_a), (in_b, surfaces.cortex_b)):
        if cortex is not None and mask.any():
            wall[mask] = np.abs(cortex.signed_distance(points[mask]))
    outside = ~in_a & ~in_b & (sd_a + sd_b > gap_mm)
    wall[outside] = -np.minimum(sd_a, sd_b)[outside]
    return wall


def best_site(
    sites: np.ndarray, axis: np.ndarray, surfaces: InterfaceSurfaces, radius: float, half_depth: float, s: PinSettings
) -> tuple[np.ndarray, float]:
    """``(centre (3,), wall mm)``: the first of a cluster's ``sites`` (k, 3) whose hole (``radius``,
    ``half_depth`` mm along ``axis``) leaves ``s.min_wall_mm`` of cortex: the central site, else
    up to ``RELOCATION_SITES`` others, those farthest from the cortex first; else the best tried."""

    def wall_at(centre: np.ndarray) -> float:
        samples = hole_surface_samples(centre, axis, radius, half_depth)
        return float(cortex_wall(samples, surfaces, 2 * s.contact_mm).min())

    best = sites[0], wall_at(sites[0])
    if best[1] >= s.min_wall_mm or len(sites) == 1:
        return best
    depth = np.full(len(sites), np.inf)  # each site's distance to the nearer cortex of the two
    for cortex in (surfaces.cortex_a, surfaces.cortex_b):
        if cortex is not None:
            depth = np.minimum(depth, np.abs(cortex.signed_distance(sites)))
    for centre in sites[1:][np.argsort(-depth[1:], kind="stable")[:RELOCATION_SITES]]:
        wall = wall_at(centre)
        if wall >= s.min_wall_mm:
            return centre, wall
        if wall > best[1]:
            best = centre, wall
    return best


RELOCATION_SITES = 8  # other sites of a contact cluster tried when its central one is refused


def cylinder(centre: np.ndarray, axis: np.ndarray, diameter: float, length: float, segments: int):
    """manifold3d.Manifold closed cylinder centred on ``centre`` along unit ``axis``."""
    import manifold3d

    body = manifold3d.Manifold.cylinder(length, diameter / 2, diameter / 2, segments, True)
    affine = np.column_stack([frame_along(axis), centre])  # (3, 4)
    return body.transform(affine)


@dataclass(frozen=True)
class PinSettings:
    """Pin geometry and placement rules (lengths mm, areas mm²)."""

    diameter_mm: float = 3.0
    length_mm: float = 10.0
    tolerance_mm: float = 0.2
    min_wall_mm: float = 1.0
    contact_mm: float = 0.5
    fracture_reach_mm: float = 2.0
    count: int = 0
    area_per_pin_mm2: float = 150.0
    max_count: int = 3
    min_contact_area_mm2: float = 20.0
    segments: int = 48
    seed: int = 0
    required: bool = False


@dataclass(frozen=True)
class PinResult:
    """Fragments with holes, the pins as closed meshes, one row per pin, one per pin skipped.

    A skipped row has ``pin`` (the refused pin's name, "" for too little contact),
    ``fragment_a`` / ``fragment_b``, ``reason``, the best site tried ``x_mm`` / ``y_mm`` /
    ``z_mm`` with its ``min_wall_mm`` (None when no site was tried) and ``contact_area_mm2``."""

    fragments: dict[str, tuple[np.ndarray, np.ndarray]]
    pins: dict[str, tuple[np.ndarray, np.ndarray]]
    rows: list[dict]
    skipped: list[dict]


def interface_name(a: str, b: str) -> str:
    return f"{a}-{b}"


def skipped_row(
    pin: str, name_a: str, name_b: str, reason: str, area: float, site: np.ndarray | None = None,
    wall: float | None = None,
) -> dict:
    """One ``PinResult.skipped`` row (see there)."""
    x, y, z = (None, None, None) if site is None else site
    return {"pin": pin, "fragment_a": name_a, "fragment_b": name_b, "reason": reason,
            "x_mm": x, "y_mm": y, "z_mm": z, "min_wall_mm": wall, "contact_area_mm2": area}


def refusal(wall: float, s: PinSettings) -> str:
    """Why a hole whose least wall is ``wall`` mm is refused."""
    what = f"breaks through the cortex by {-wall:.2f} mm" if wall < 0 else f"leaves {wall:.2f} mm of wall"
    return f"its hole {what} at the best site of its contact zone (min_wall_mm {s.min_wall_mm})"


def plan_interface(
    name_a: str, va: np.ndarray, fa: np.ndarray, name_b: str, vb: np.ndarray, fb: np.ndarray, s: PinSettings,
    axis: np.ndarray | None = None,
) -> tuple[list[tuple[PinPlacement, float]], list[dict]]:
    """Checked placements (with their measured wall mm) for the interface A|B, and the pins skipped;
    every pin along the unit ``axis`` (3,) when given (the assembly direction), else its cluster's normal.

    No contact: nothing either way. Less contact than ``s.min_contact_area_mm2``: one skipped
    row. With an automatic count (``s.count`` 0) an interface whose pins do not all fit is
    planned again with one pin fewer (fewer, larger contact clusters); what still does not fit
    (a single pin, or any of an explicit count) is skipped, or stops the run when ``s.required``."""
    qa, qb = SurfaceQuery(va, fa), SurfaceQuery(vb, fb)
    reach = max(s.contact_mm, s.fracture_reach_mm)
    d_ab = near_signed_distance(qb, vb, fb, va, reach)
    contact = d_ab <= s.contact_mm
    area = float(vertex_areas(va, fa)[contact].sum())
    if area == 0:
        return [], []
    if area < s.min_contact_area_mm2:
        reason = f"{area:.1f} mm² of contact, less than min_contact_area_mm2 {s.min_contact_area_mm2}"
        return [], [skipped_row("", name_a, name_b, reason, area)]
    count = s.count or int(np.clip(round(area / s.area_per_pin_mm2), 1, s.max_count))
    d_ba = near_signed_distance(qa, va, fa, vb, reach)
    surfaces = InterfaceSurfaces(qa, qb, cortex_query(va, fa, d_ab, reach), cortex_query(vb, fb, d_ba, reach))
    hole_radius = (s.diameter_mm + s.tolerance_mm) / 2
    half_depth = s.length_mm / 2 + s.tolerance_mm / 2
    while True:
        placed, refused = [], []
        clusters = contact_clusters(va, fa, d_ab, s.contact_mm, count, s.seed, axis)
        for n, (sites, along, cluster_area) in enumerate(clusters, 1):
            name = f"pin_{interface_name(name_a, name_b)}_{n}"
            centre, wall = best_site(sites, along, surfaces, hole_radius, half_depth, s)
            if wall >= s.min_wall_mm:
                placed.append((PinPlacement(name, name_a, name_b, centre, along, cluster_area), wall))
            else:
                refused.append(skipped_row(name, name_a, name_b, refusal(wall, s), cluster_area, centre, wall))
        if not refused:
            return placed, []
        if s.count or count == 1:
            break
        count -= 1
    if s.required:
        row = refused[0]
        where = ", ".join(f"{row[k]:.1f}" for k in ("x_mm", "y_mm", "z_mm"))
        raise InputDataError(
            f"{row['pin']} at ({where}) mm between {name_a!r} and {name_b!r}: {row['reason']}; lower length_mm / "
            "diameter_mm or min_wall_mm, or set required false to go on without this pin"
        )
    return placed, refused


def place_pins(
    fragments: dict[str, tuple[np.ndarray, np.ndarray]], settings: PinSettings,
    axes: dict[frozenset, np.ndarray] | None = None,
) -> PinResult:
    """Pins across every interface of ``fragments`` {name: (V, F)}; holes cut in both sides; the
    pins that have no safe site are skipped (see ``plan_interface``). ``axes`` {frozenset((a, b)):
    unit (3,)} fixes the axis of every pin of an interface (the assembly direction of its later part)."""
    import manifold3d

    names = list(fragments)
    placed: list[tuple[PinPlacement, float]] = []
    skipped: list[dict] = []
    for i, a in enumerate(names):  # loops over fragment pairs (a handful), never over triangles
        for b in names[i + 1 :]:
            (va, fa), (vb, fb) = fragments[a], fragments[b]
            if boxes_touch(va, vb, settings.contact_mm):
                axis = (axes or {}).get(frozenset((a, b)))
                fitting, refused = plan_interface(a, va, fa, b, vb, fb, settings, axis)
                placed += fitting
                skipped += refused
    hole_d = settings.diameter_mm + settings.tolerance_mm
    hole_len = settings.length_mm + settings.tolerance_mm
    holes: dict[str, list] = {name: [] for name in names}
    pins, rows = {}, []
    for pin, wall in placed:
        hole = cylinder(pin.centre, pin.axis, hole_d, hole_len, settings.segments)
        holes[pin.fragment_a].append(hole)
        holes[pin.fragment_b].append(hole)
        pins[pin.name] = solid_arrays(
            cylinder(pin.centre, pin.axis, settings.diameter_mm, settings.length_mm, settings.segments)
        )
        rows.append(
            {
                "pin": pin.name,
                "fragment_a": pin.fragment_a,
                "fragment_b": pin.fragment_b,
                "x_mm": pin.centre[0],
                "y_mm": pin.centre[1],
                "z_mm": pin.centre[2],
                "axis_x": pin.axis[0],
                "axis_y": pin.axis[1],
                "axis_z": pin.axis[2],
                "diameter_mm": settings.diameter_mm,
                "hole_diameter_mm": hole_d,
                "length_mm": settings.length_mm,
                "contact_area_mm2": pin.contact_area_mm2,
                "min_wall_mm": wall,
            }
        )
    out = {}
    for name in names:
        if holes[name]:
            solid = manifold_solid(*fragments[name], name)
            cut = manifold3d.Manifold.batch_boolean([solid, *holes[name]], manifold3d.OpType.Subtract)
            out[name] = solid_arrays(cut)
        else:
            out[name] = fragments[name]
    return PinResult(out, pins, rows, skipped)
