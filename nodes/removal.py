"""Overlap removal: three interchangeable variants of ``overlap.remove`` with a print clearance.

- ``overlap.remove.laplacian``: the reference method, iterative umbrella-Laplacian flattening
  of each overlap region + one ring (region boundary fixed); a pair it leaves crushed (below
  ``min_volume_share``) or unclean falls back to the projection (column ``fallback`` = "project");
- ``overlap.remove.project``: penetrating vertices projected to the clearance along the other
  fragment's normal, relaxed and re-projected, then those that ended well beyond the clearance
  pulled back part of the way (a snug fit); nothing outside region + one ring moves; a pair it
  leaves crushed, unclean or newly thin falls back to the Boolean cut where that leaves less newly
  thin area (column ``fallback`` = "boolean");
- ``overlap.remove.boolean``: the later fragment cut by the exact Boolean difference (manifold3d)
  with the earlier one grown by the clearance, the earlier one having first given up its share
  of the overlap by projection (it keeps its faces); sliver pieces dropped and the seam's sliver
  faces collapsed or flipped away (columns ``seam_repairs``, ``seam_degenerate_faces``: an angle
  below 1°); a pair whose cut fails the proof, or would consume a fragment larger than a speck,
  falls back to the projection of its inputs (column ``fallback`` = "project").

Pairs are processed in reduction ``order`` (earlier fragments are references; ``split`` is the
share of each pair's overlap the later fragment gives up). After every pass all pairs whose
boxes meet are checked, and pairs still too near are processed again (``passes``), so fixing
A–B cannot leave a new A–C overlap unseen. A pair still failing after the last pass (a host
pushed clear of one fragment towards another) gets one of its fragments projected clear of its
neighbours at once (``geometry.removal.neighbour_settle``; column ``settled_fragment``).
The ``report`` has one row per checked pair with the
proof (``overlap_check.pair_check``) and the cost (deviation: each input vertex's distance to the
output surface, the same measure for every variant, beside the RMS the split asks for,
``deviation_rms_needed_mm``; the displacement where the faces were kept;
faces, watertightness and folded faces (count, area) before and after, seconds);
a pair that still fails after the last pass has ``passed`` False and a ``warning`` saying what
is left (never a silent success).
Walls: where a pair makes a fragment newly thinner than ``min_wall_mm`` (``geometry.measure.wall_thickness``:
a thin region of the output where its input was thicker; a small fragment sunk deeper than half its
thickness), keeps less than ``min_volume_share`` of its volume or is left unclean, a pair with a split
between 0 and 1 is redone with the whole overlap given to the thicker side (median wall), then, where both leave
it crushed or unclean, to the other (``geometry.removal.split_choice``; column ``split_used``); per
fragment the report has ``min_wall_before_mm`` / ``min_wall_after_mm`` and the area, count and
thinnest of the regions left newly thin (``new_thin_*``), and the row warns in one line naming a
fragment left so. With ``trim_thin`` (the default) the lips left newly thin after all passes are cut
off (``geometry.removal.thin_trim``: only material goes, so the proof cannot get worse; it is taken again);
``thin_trimmed_regions`` / ``thin_trimmed_mm3`` per fragment say how many and how much.
The optional ``overlap`` input (from ``overlap.detect``) supplies the fracture zone (its face
labels) for the "outside the fracture zone" deviation when it describes these meshes; otherwise
the zone is the input vertices within ``zone_mm`` of another fragment. The methods recompute the
penetration they need against the current meshes (they change them pair after pair).
"""

from __future__ import annotations

import collections
import functools
import time
from typing import TYPE_CHECKING

import numpy as np

from bonegraph.artifacts import Fragments, Table
from bonegraph.artifacts.overlap import OverlapMap
from bonegraph.errors import BonegraphError, ParamError
from bonegraph.params import Params, param
from bonegraph.registry import node

if TYPE_CHECKING:
    from bonegraph.geometry.removal.split_choice import Fallback, PairMethod

INPUTS = {"fragments": Fragments, "overlap": OverlapMap | None}
OUTPUTS = {"fragments": Fragments, "report": Table}


class RemoveParams(Params):
    clearance_mm: float = param(0.2, "Print clearance left between fragments", unit="mm", ge=0.0, le=5.0)
    order: tuple[str, ...] = param(
        (), "Reduction order (fragment names; unnamed ones follow in input order); earlier = reference"
    )
    split: float = param(
        0.5,
        "Share of each pair's overlap removed from the later fragment (1: the earlier keeps its shape)",
        ge=0.0,
        le=1.0,
    )
    passes: int = param(3, "Passes over the pairs until every pair passes the check", ge=1, le=10)
    zone_mm: float = param(
        1.0, "Fracture zone: input vertices within this distance of another fragment", unit="mm", gt=0.0
    )
    min_wall_mm: float = param(
        0.8,
        "Thinnest printable wall (as io.export_print): a pair that makes a fragment thinner is redone with "
        "the split moved to the other side (unless split is 0 or 1); thin walls left are reported and warned",
        unit="mm",
        ge=0.0,
    )
    speck_mm3: float = param(
        20.0,
        "Fragments enclosing less than this with most of them inside another are specks: dropped, with a warning",
        unit="mm3",
        ge=0.0,
    )
    min_volume_share: float = param(
        0.5, "Least share of its input volume each output fragment keeps; less stops the run", ge=0.0, le=1.0
    )
    time_limit_s: float = param(
        60.0, "Seconds the removal may take before it stops with the pair it was on", unit="s", gt=0.0
    )
    fallback: bool = param(
        True,
        "A pair this variant leaves crushed or unclean (the Laplacian: also newly thin; the Boolean: a cut that "
        "consumes a fragment) is done by another method (column fallback), and a pair still unclean after the passes "
        "gets one fragment projected clear of all its neighbours (column settled_fragment); off: the variant alone, "
        "as published (the projection still settles)",
    )
    trim_thin: bool = param(
        True,
        "Cut off the walls thinner than min_wall_mm that the removal left where the input was thicker (lips: "
        "what a ball of min_wall_mm / 2 does not fit into, geometry.removal.thin_trim); off: they are reported and "
        "warned",
    )


class LaplacianParams(RemoveParams):
    iterations: int = param(5000, "Umbrella iterations cap per pair", ge=1, le=100000)
    batch: int = param(25, "Iterations between penetration re-tests", ge=1, le=1000)
    weight: float = param(1.0, "Umbrella step weight (1: move to the neighbour mean)", gt=0.0, le=1.0)


class ProjectParams(RemoveParams):
    rounds: int = param(
        12, "Relax-and-reproject rounds per phase (displacement relax, then position relax)", ge=1, le=100
    )
    relax_iterations: int = param(3, "Constrained umbrella steps per round", ge=0, le=100)
    tolerance_mm: float = param(0.005, "Aim this far beyond the clearance", unit="mm", ge=0.0, le=0.1)


class BooleanParams(RemoveParams):
    min_volume_mm3: float = param(0.01, "Drop Boolean pieces (slivers) enclosing less", unit="mm3", ge=0.0)
    seam_min_angle_deg: float = param(
        2.0,
        "Repair cut-seam faces with a smaller angle (needles: edge collapse, caps: edge flip; 0: off)",
        unit="deg",
        ge=0.0,
        le=10.0,
    )


def _ordered(fragments: Fragments, order: tuple[str, ...]) -> list[str]:
    unknown = [n for n in order if n not in fragments.names]
    if unknown or len(set(order)) != len(order):
        raise ParamError(
            f"order: {unknown or 'repeated names'} not usable; name each fragment at most once, from "
            f"{list(fragments.names)}"
        )
    return list(order) + [n for n in fragments.names if n not in order]


def _boxes_meet(va: np.ndarray, vb: np.ndarray, reach: float) -> bool:
    return bool(
        np.all(va.min(axis=0) - reach <= vb.max(axis=0)) and np.all(vb.min(axis=0) - reach <= va.max(axis=0))
    )


def _input_distances(original: dict, pairs: list, reach_mm: float) -> dict:
    """(n,) mm signed distance of each input fragment's vertices to each input fragment it is
    paired with, keyed ``(x, y)``, exact wherever below ``reach_mm`` (``clearance_field``; one
    query per fragment): the zone, the needed moves and the former overlap all read it."""
    from bonegraph.geometry.removal.overlap_check import clearance_field
    from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

    queries = {n: SurfaceQuery(*original[n]) for pair in pairs for n in pair}
    return {
        (x, y): clearance_field(original[x][0], queries[y], *original[y], reach_mm)
        for a, b in pairs
        for x, y in ((a, b), (b, a))
    }


def _fracture_zones(fragments: Fragments, overlap: OverlapMap | None, distances: dict, zone_mm: float) -> dict:
    """(n,) bool fracture-zone vertices per fragment: the detector's labelled faces when ``overlap``
    matches the meshes, else the vertices within ``zone_mm`` of a fragment they are paired with
    (``distances`` from ``_input_distances``, exact up to at least ``zone_mm``)."""
    zone = {n: np.zeros(fragments[n].n_vertices, dtype=bool) for n in fragments}
    matches = overlap is not None and all(
        n in overlap.fragments
        and overlap.n_vertices[overlap.fragments.index(n)] == fragments[n].n_vertices
        and overlap.n_faces[overlap.fragments.index(n)] == fragments[n].n_faces
        for n in fragments
    )
    if matches:
        for n in fragments:
            zone[n][fragments[n].faces[overlap.zone(n) > 0].ravel()] = True
        return zone
    for (x, _), sd in distances.items():
        zone[x] |= sd <= zone_mm
    return zone


def _specks(fragments: Fragments, names: list[str], params: RemoveParams) -> list[dict]:
    """The fragments below ``speck_mm3`` whose vertices lie mostly inside (or within the
    clearance of) another fragment: the removal would consume them. One row each, with its
    volume (mm³), the share of its vertices inside and the warning."""
    from bonegraph.geometry.mesh.topology import signed_volume
    from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

    specks = []
    for n in names:
        v, f = fragments[n].vertices, fragments[n].faces
        volume = signed_volume(v, f)
        if volume >= params.speck_mm3:
            continue
        inside = np.zeros(len(v), dtype=bool)
        for m in names:
            if m != n and _boxes_meet(v, fragments[m].vertices, params.clearance_mm):
                other = SurfaceQuery(fragments[m].vertices, fragments[m].faces)
                inside |= other.signed_distance(v) < params.clearance_mm
        share = float(inside.mean()) if len(v) else 1.0
        if share > 0.5:
            specks.append(_speck_row(n, volume, share, f"{share:.0%} of it inside another fragment", params))
    return specks


def _speck_row(name: str, volume_mm3: float, inside_share: float, why: str, params: RemoveParams) -> dict:
    return {
        "dropped": name,
        "volume_mm3": volume_mm3,
        "inside_share": inside_share,
        "warning": f"{name}: a {volume_mm3:.1f} mm3 speck ({why}) dropped: below speck_mm3 {params.speck_mm3}",
    }


def _check_volumes(original: dict, current: dict, params: RemoveParams, variant: str) -> None:
    """Stop when an output fragment is inside out or kept less than ``min_volume_share`` of its
    input volume (mm³), naming it and what to try."""
    from bonegraph.geometry.mesh.topology import signed_volume

    for n, (v0, f0) in original.items():
        before, after = signed_volume(v0, f0), signed_volume(*current[n])
        if after <= 0.0 or after < params.min_volume_share * before:
            raise BonegraphError(
                f"{variant}: {n} kept {after:.1f} of its {before:.1f} mm3 (min_volume_share "
                f"{params.min_volume_share}); give the overlap to the other fragment (split, order), try another "
                "overlap.remove variant, or check the reduction"
            )


def _remove(
    fragments: Fragments,
    overlap: OverlapMap | None,
    params: RemoveParams,
    method: PairMethod,
    keeps_faces: bool,
    instead: str,
    variant: str,
    fallbacks: tuple[Fallback, ...] = (),
    projects: bool = False,
    local_split: bool = False,
) -> dict:
    """Run ``method(va, fa, vb, fb, share_a, names, deadline, local)`` over the pairs in order, check,
    repeat; the whole removal within ``time_limit_s``; ``fallbacks`` (same call, in turn) for a pair
    that ``method`` leaves crushed or unclean, and ``local`` (where ``method`` has a ``local_split``) for
    one its even split leaves newly thin (``split_choice.choose_split``). Pairs still unclean after
    the passes are settled by projection (``_settled``) when ``method`` ``projects`` or with the
    ``fallback`` param on; with it off, no ``fallbacks`` are tried."""
    from bonegraph.geometry.mesh.topology import is_watertight, nonmanifold_vertices, signed_volume
    from bonegraph.geometry.removal.boolean_ops import FragmentConsumed
    from bonegraph.geometry.removal.overlap_check import deviation, passes_check
    from bonegraph.geometry.removal.split_choice import PairWalls, SplitRules, choose_split
    from bonegraph.geometry.removal.time_limit import Deadline, TimeLimitExceeded
    from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

    deadline = Deadline.after(params.time_limit_s)
    fallbacks = fallbacks if params.fallback else ()
    names = _ordered(fragments, params.order)
    specks = _specks(fragments, names, params)
    names = [n for n in names if n not in {row["dropped"] for row in specks}]
    original = {n: (fragments[n].vertices, fragments[n].faces) for n in names}
    current = dict(original)
    c = params.clearance_mm
    pairs = [
        (a, b)
        for i, a in enumerate(names)
        for b in names[i + 1 :]
        if _boxes_meet(original[a][0], original[b][0], c + params.zone_mm)
    ]
    seconds = dict.fromkeys(pairs, 0.0)
    info: dict = {p: {} for p in pairs}
    checks: dict = {}
    consumed: dict = {}  # specks a Boolean cut left nothing of: name -> their row
    proofs: dict = {}  # pair -> (mesh a, mesh b, pair_check) of its last result
    rules = SplitRules(params.min_wall_mm, c, params.min_volume_share)
    todo = list(pairs)
    for number in range(params.passes):
        for a, b in todo:
            if {a, b} & consumed.keys():
                continue
            start = time.perf_counter()
            try:
                deadline.check("the removal")
                walls = PairWalls(current[a], current[b], original[a], original[b])
                kept = choose_split(
                    method, walls, 1.0 - params.split, (a, b), deadline, rules, fallbacks, local_split
                )
            except TimeLimitExceeded as exc:
                raise BonegraphError(
                    f"{variant}: pair {a}|{b}, pass {number + 1} of {params.passes}: {exc} (time_limit_s); try "
                    f"{instead}, fewer passes, a decimated input, or a larger time_limit_s"
                ) from None
            except FragmentConsumed as exc:
                volume = signed_volume(*original[exc.name])
                if volume >= params.speck_mm3:
                    raise
                consumed[exc.name] = _speck_row(exc.name, volume, 1.0, "the removal consumed it", params)
                continue
            seconds[(a, b)] += time.perf_counter() - start
            va, fa, vb, fb, details = kept.result
            current[a], current[b] = (va, fa), (vb, fb)
            proofs[(a, b)] = (current[a], current[b], kept.check)
            info[(a, b)] = _split_kept(
                info[(a, b)], {**details, "split_used": kept.split, "split_local": kept.local}, params.split
            )
        names = [n for n in names if n not in consumed]
        pairs = [p for p in pairs if not set(p) & consumed.keys()]
        checks = {(a, b): _proof(proofs, current, a, b, c) for a, b in pairs}
        todo = [p for p in pairs if not passes_check(checks[p], c)]
        if not todo:
            break
    specks += consumed.values()
    original = {n: original[n] for n in names}
    trims: dict = {}  # name -> (thin regions cut, mm3 cut)
    if params.trim_thin:
        _trimmed(trims, current, original, params, deadline)
        _recheck(checks, current, pairs, trims.keys(), c)
    settled = set()
    if (projects or params.fallback) and not all(passes_check(checks[p], c) for p in pairs):
        settled = _settled(current, pairs, checks, info, params, deadline)
        if settled and params.trim_thin:
            _trimmed(trims, current, {n: original[n] for n in settled}, params, deadline)
            _recheck(checks, current, pairs, settled, c)
    _check_volumes(original, current, params, variant)

    distances = _input_distances(original, pairs, max(c, params.zone_mm))
    zone = _fracture_zones(fragments, overlap, distances, params.zone_mm)
    needed = _needed_moves(original, pairs, distances, c, params.split)
    meshes, stats = {}, {}
    for n in names:
        (v0, f0), (v1, f1) = original[n], current[n]
        _, dev = deviation(v0, f0, v1, f1, zone[n])
        dev["deviation_rms_needed_mm"] = float(np.sqrt(np.mean(needed[n] ** 2)))
        same_faces = f1 is f0 or (f1.shape == f0.shape and np.array_equal(f1, f0))
        if keeps_faces and same_faces:
            moved = np.linalg.norm(v1 - v0, axis=1)
        else:
            moved = np.abs(SurfaceQuery(v0, f0).signed_distance(v1))
        closed = lambda f: bool(is_watertight(f) and len(nonmanifold_vertices(f)) == 0)  # noqa: E731
        closed_before = closed(f0)
        stats[n] = {
            **dev,
            "faces_before": len(f0),
            "faces_after": len(f1),
            "watertight_before": closed_before,
            "watertight_after": closed_before if same_faces else closed(f1),
            **_folds(v0, f0, "before"),
            **_folds(v1, f1, "after"),
            **_walls(original[n], current[n], params.min_wall_mm),
            "thin_trimmed_regions": trims.get(n, (0, 0.0))[0],
            "thin_trimmed_mm3": trims.get(n, (0, 0.0))[1],
        }
        mesh = fragments[n]
        if keeps_faces and same_faces:
            meshes[n] = mesh.replace(
                vertices=v1, vertex_scalars={**mesh.vertex_scalars, "displacement_mm": moved}
            )
        else:
            meshes[n] = mesh.replace(
                vertices=v1, faces=f1, vertex_scalars={"displacement_mm": moved}, vertex_colors=None
            )
        stats[n]["moved"] = moved
    kept_faces = {n for n in names if np.array_equal(current[n][1], original[n][1])}  # vertex ids still match
    rows = []
    for a, b in pairs:
        passed = passes_check(checks[(a, b)], c)
        row = {
            "pair": f"{a}|{b}",
            **checks[(a, b)],
            "clearance_mm": c,
            "passed": passed,
            "warning": "; ".join(
                ([] if passed else [_failure(checks[(a, b)], c, params.passes, instead)])
                + [_thinned(n, stats[n], params.min_wall_mm) for n in (a, b) if stats[n]["new_thin_area_mm2"] > 0]
            ),
            "former_overlap_gap_mean_mm": _former_gap(current, meshes, distances, a, b, kept_faces),
            "seconds": seconds[(a, b)],
            **info[(a, b)],
            "settled_fragment": next((n for n in (a, b) if n in settled), ""),
        }
        for side, n in (("a", a), ("b", b)):
            row.update({f"{k}_{side}": v for k, v in stats[n].items() if k != "moved"})
        rows.append(row)
    kept = [n for n in fragments.names if n in meshes]
    out = Fragments(tuple(kept), tuple(meshes[n] for n in kept))
    return {"fragments": out, "report": Table(tuple(rows + specks), f"overlap removal, clearance {c} mm")}


def _recheck(checks: dict, current: dict, pairs: list, changed, clearance_mm: float) -> None:
    """Take ``pair_check`` again, into ``checks``, of every pair with a fragment in ``changed``."""
    from bonegraph.geometry.removal.overlap_check import pair_check

    checks.update({(a, b): pair_check(*current[a], *current[b], clearance_mm) for a, b in pairs if {a, b} & changed})


def _settled(current: dict, pairs: list, checks: dict, info: dict, params: RemoveParams, deadline) -> set:
    """After the passes, a pair still failing gets one fragment projected clear of its neighbours
    with the whole deficit on it (``neighbour_settle``): first the fragment that gave up the larger
    share (``split_used``; at 0.5 the one with more neighbours), then the other; each against the
    neighbours it fails with, then against all of them at once. The first that clears at least one
    of the fragment's failing pairs and fails none that passed is kept (in ``current`` and ``checks``,
    in place). The names of the fragments moved so."""
    from bonegraph.geometry.removal.neighbour_settle import settle_against
    from bonegraph.geometry.removal.overlap_check import pair_check, passes_check
    from bonegraph.geometry.removal.time_limit import TimeLimitExceeded

    c = params.clearance_mm
    degree = collections.Counter(n for pair in pairs for n in pair)  # neighbours per fragment
    settled = set()
    for a, b in pairs:
        if passes_check(checks[(a, b)], c):
            continue
        split = info[(a, b)].get("split_used", params.split)
        first = a if split < 0.5 or (split == 0.5 and degree[a] >= degree[b]) else b
        for mover in (first, b if first == a else a):
            own = [p for p in pairs if mover in p]
            failing = [p for p in own if not passes_check(checks[p], c)]
            for group in (failing, own) if len(failing) < len(own) else (own,):
                neighbours = [current[x if y == mover else y] for x, y in group]
                try:
                    vertices, _ = settle_against(*current[mover], neighbours, c, deadline)
                except TimeLimitExceeded as exc:
                    raise BonegraphError(
                        f"pair {a}|{b}, settling {mover}: {exc} (time_limit_s); try a larger time_limit_s"
                    ) from None
                moved = {**current, mover: (vertices, current[mover][1])}
                after = {p: pair_check(*moved[p[0]], *moved[p[1]], c) for p in own}
                fixed = [p for p in failing if passes_check(after[p], c)]
                if fixed and all(passes_check(after[p], c) for p in own if p not in failing):
                    current[mover] = moved[mover]
                    checks.update(after)
                    settled.add(mover)
                    break
            if passes_check(checks[(a, b)], c):
                break
    return settled


def _trimmed(trims: dict, current: dict, original: dict, params: RemoveParams, deadline) -> None:
    """Cut off the lips the removal left thinner than ``min_wall_mm`` where the input (``original``:
    the fragments to trim) was thicker (``thin_trim.trim_new_thin``), in ``current`` in place; adds
    the regions and mm³ cut to ``trims`` (name -> (regions, mm³)). A trim that would leave a
    fragment less than ``min_volume_share`` of its input (a fragment the removal crushed, not a lip)
    is not made: its thin walls stay, reported and warned."""
    from bonegraph.geometry.mesh.topology import signed_volume
    from bonegraph.geometry.removal.thin_trim import trim_new_thin
    from bonegraph.geometry.removal.time_limit import TimeLimitExceeded

    for n in original:
        least = params.min_volume_share * signed_volume(*original[n])
        try:
            trimmed = trim_new_thin(*current[n], original[n], params.min_wall_mm, least, deadline)
        except TimeLimitExceeded as exc:
            raise BonegraphError(
                f"{n}: {exc} (time_limit_s); try a larger time_limit_s, or trim_thin false and mesh.thicken"
            ) from None
        if trimmed.regions:
            current[n] = (trimmed.vertices, trimmed.faces)
            regions, volume = trims.get(n, (0, 0.0))
            trims[n] = (regions + trimmed.regions, volume + trimmed.volume_mm3)


def _proof(proofs: dict, current: dict, a: str, b: str, clearance_mm: float) -> dict:
    """``pair_check`` of the pair's current meshes: the one taken with its last result when no
    later pair has changed either fragment since, else taken now."""
    from bonegraph.geometry.removal.overlap_check import pair_check

    mesh_a, mesh_b, check = proofs.get((a, b), (None, None, None))
    if mesh_a is current[a] and mesh_b is current[b]:
        return check
    return pair_check(*current[a], *current[b], clearance_mm)


def _split_kept(previous: dict, details: dict, split: float) -> dict:
    """A pair's ``details`` of its latest pass, with the ``split_used`` of an earlier pass that moved
    the split (a later pass starts from the moved result and needs no move of its own)."""
    moved = previous.get("split_used", split)
    return details if moved == split else {**details, "split_used": moved}


def _walls(before: tuple, after: tuple, min_wall_mm: float) -> dict:
    """Thinnest wall (mm, ``wall_thickness.thinnest_wall``: thin spots under 1 mm² left out) of a
    fragment's input and output and the area (mm²), count and thinnest of the regions the removal
    made thinner than ``min_wall_mm``."""
    from bonegraph.geometry.measure.wall_thickness import measure_walls, thin_regions, thinnest_wall

    walls = measure_walls(*before), measure_walls(*after)
    regions = (
        thin_regions(*before, min_wall_mm, walls=walls[0]),
        thin_regions(*after, min_wall_mm, before, walls=walls[1]),
    )
    new = [r for r in regions[1] if r.new]
    return {
        "min_wall_before_mm": thinnest_wall(walls[0], regions[0], min_wall_mm),
        "min_wall_after_mm": thinnest_wall(walls[1], regions[1], min_wall_mm),
        "new_thin_regions": len(new),
        "new_thin_area_mm2": float(sum(r.area_mm2 for r in new)),
        "new_thin_min_mm": min((r.min_mm for r in new), default=None),
    }


def _thinned(name: str, stats: dict, min_wall_mm: float) -> str:
    """One line naming a fragment the removal left with walls thinner than ``min_wall_mm``."""
    return (
        f"{name}: the removal left {stats['new_thin_regions']} region(s), {stats['new_thin_area_mm2']:.1f} mm², "
        f"thinner than its input, down to {stats['new_thin_min_mm']:.2f} mm < min_wall_mm {min_wall_mm}; "
        "try overlap.remove.boolean with split 0 (or 1 when the earlier fragment is the thin one), or mesh.thicken"
    )


def _folds(vertices: np.ndarray, faces: np.ndarray, when: str) -> dict:
    """Folded faces of a fragment (``topology.folded_faces``): how many, and their area (mm²:
    the seam's needle faces count many at a small area)."""
    from bonegraph.geometry.mesh.topology import face_areas, folded_faces

    folded = folded_faces(vertices, faces)
    return {
        f"folded_faces_{when}": int(np.count_nonzero(folded)),
        f"folded_area_mm2_{when}": float(face_areas(vertices, faces)[folded].sum()),
    }


def _needed_moves(original: dict, pairs: list, distances: dict, clearance_mm: float, split: float) -> dict:
    """(n,) mm per fragment: its share of each input vertex's deficit to the clearance
    (``share × (clearance − signed distance)`` where positive, the largest over its pairs; the
    later fragment's share is ``split``; ``distances`` from ``_input_distances``). The RMS of
    that is what the split asks of the fragment before any smoothing: with a small fragment
    sharing a deep overlap it already exceeds what the deviation goal allows, and only a larger
    share for the host lowers it."""
    needed = {n: np.zeros(len(v)) for n, (v, _) in original.items()}
    for a, b in pairs:
        for x, y, share in ((a, b, 1.0 - split), (b, a, split)):
            deficit = np.clip(clearance_mm - distances[(x, y)], 0.0, None)
            needed[x] = np.maximum(needed[x], share * deficit)
    return needed


def _failure(check: dict, clearance_mm: float, passes: int, instead: str) -> str:
    """One line saying what is left of a pair that failed the check and what to do (``instead``:
    the variants to try)."""
    return (
        f"NOT CLEAN after {passes} passes: {check['inside_vertices_a']}/{check['inside_vertices_b']} "
        f"vertices inside, {check['overlap_volume_mm3']:.3g} mm3 overlap, "
        f"gap {check['min_surface_gap_mm']:.3f} mm (clearance {clearance_mm} mm); do not print as is: "
        f"raise passes, try {instead}, or fix the reduction"
    )


def _former_gap(current, meshes, distances: dict, a: str, b: str, kept_faces: set) -> float:
    """Mean gap (mm) to the other output fragment over the vertices of both that were inside the
    other input (fragments in ``kept_faces``, whose faces the removal kept; ``distances`` from
    ``_input_distances``), or that moved and now face it within 2 mm (Boolean seams, trimmed lips)."""
    from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

    gaps = []
    for x, y in ((a, b), (b, a)):
        vx, vy = current[x][0], current[y]
        if x in kept_faces:
            sd = SurfaceQuery(*vy).signed_distance(vx[distances[(x, y)] < 0])
        else:
            points = vx[meshes[x].vertex_scalars["displacement_mm"] > 1e-6]
            sd = SurfaceQuery(*vy).signed_distance(points)
            sd = sd[sd < 2.0]
        gaps.append(sd)
    values = np.concatenate(gaps)
    return float(values.mean()) if len(values) else float("nan")


def _pair(va, fa, vb, fb, share_a: float, params: RemoveParams, local: bool):
    """The ``RemovalPair`` with ``params``' clearance, split locally off thin walls when ``local``."""
    from bonegraph.geometry.removal.pair_setup import RemovalPair

    return RemovalPair(va, fa, vb, fb, params.clearance_mm, share_a, params.min_wall_mm if local else 0.0)


def _projected(va, fa, vb, fb, share_a: float, params: RemoveParams, deadline, details: dict, local: bool) -> tuple:
    """The clearance projection (default rounds) of a pair another variant could not clear, as a
    pair method's result: (va, fa, vb, fb, details with ``fallback`` "project")."""
    from bonegraph.geometry.removal.clearance_projection import project_pair

    result = project_pair(_pair(va, fa, vb, fb, share_a, params, local), deadline=deadline)
    va, fa, vb, fb, own = _same_faces(result, fa, fb)
    return va, fa, vb, fb, {**details, **own, "fallback": "project"}


def _cut(params: RemoveParams, va, fa, vb, fb, share_a: float, names: tuple, deadline, local: bool) -> tuple:
    """A pair method once ``params`` is bound (``functools.partial``): the Boolean removal (default
    slivers and seam repair) of a pair the projection could not clear, as a pair method's result
    (``fallback`` "boolean"); the pair as it came where the cut would consume a fragment (the
    caller then keeps its own result)."""
    from bonegraph.geometry.removal.boolean_ops import FragmentConsumed, boolean_pair
    from bonegraph.geometry.removal.clearance_projection import project_pair

    defaults = BooleanParams()
    try:
        result = boolean_pair(
            _pair(va, fa, vb, fb, share_a, params, local),
            defaults.min_volume_mm3,
            defaults.seam_min_angle_deg,
            names,
            deadline=deadline,
            project=project_pair,
        )
    except FragmentConsumed:
        return va, fa, vb, fb, {"fallback": "boolean"}
    details = {"fallback": "boolean" if not result.fallback else "project"}
    return result.va, result.fa, result.vb, result.fb, details


def _same_faces(result, fa: np.ndarray, fb: np.ndarray) -> tuple:
    from bonegraph.geometry.mesh.neighbourhood import label_regions, vertex_adjacency

    remaining = sum(
        label_regions(vertex_adjacency(f, len(mask)), mask)[0]
        for f, mask in ((fa, result.remaining_a), (fb, result.remaining_b))
    )
    details = {"converged": result.converged, "iterations": result.iterations, "remaining_regions": remaining}
    return result.va, fa, result.vb, fb, details


@node(
    "overlap.remove.laplacian",
    version=11,
    interface="overlap.remove",
    inputs=INPUTS,
    outputs=OUTPUTS,
    params=LaplacianParams,
    libraries=("open3d-cpu", "manifold3d"),
)
def remove_laplacian(*, fragments: Fragments, overlap: OverlapMap | None, params: LaplacianParams) -> dict:
    """Reference method: iterative umbrella-Laplacian flattening of each overlap region + one ring;
    a pair the flattening leaves crushed, unclean (a fragment sunk deep: flattening cannot carve a
    pocket) or newly thin is done as ``overlap.remove.project`` does it instead: the clearance
    projection (column ``fallback`` = "project"), and where that is newly thin the Boolean cut ("boolean")."""
    from bonegraph.geometry.removal.laplacian_flatten import laplacian_flatten_pair
    from bonegraph.geometry.removal.pair_setup import RemovalPair
    from bonegraph.geometry.removal.split_choice import Fallback

    def method(va, fa, vb, fb, share_a, names, deadline, local):  # flattening has no local split
        result = laplacian_flatten_pair(
            RemovalPair(va, fa, vb, fb, params.clearance_mm, share_a),
            params.iterations,
            params.batch,
            params.weight,
            deadline,
        )
        va, fa, vb, fb, details = _same_faces(result, fa, fb)
        return va, fa, vb, fb, {**details, "fallback": ""}

    def projection(va, fa, vb, fb, share_a, names, deadline, local):
        return _projected(va, fa, vb, fb, share_a, params, deadline, {}, local)

    instead = "overlap.remove.project or overlap.remove.boolean"
    fallbacks = (Fallback(projection), Fallback(functools.partial(_cut, params), 0.0))
    return _remove(fragments, overlap, params, method, True, instead, "overlap.remove.laplacian", fallbacks)


@node(
    "overlap.remove.project",
    version=11,
    interface="overlap.remove",
    inputs=INPUTS,
    outputs=OUTPUTS,
    params=ProjectParams,
    libraries=("open3d-cpu", "manifold3d"),
)
def remove_project(*, fragments: Fragments, overlap: OverlapMap | None, params: ProjectParams) -> dict:
    """Clearance projection: penetrating vertices pushed to the clearance, relaxed, re-projected; a
    pair it leaves crushed, unclean or newly thin is cut by the Boolean instead where that is clean and
    leaves less newly thin area (column ``fallback`` = "boolean")."""
    from bonegraph.geometry.removal.clearance_projection import project_pair
    from bonegraph.geometry.removal.split_choice import Fallback

    def method(va, fa, vb, fb, share_a, names, deadline, local):
        result = project_pair(
            _pair(va, fa, vb, fb, share_a, params, local),
            params.rounds,
            params.relax_iterations,
            params.tolerance_mm,
            deadline=deadline,
        )
        va, fa, vb, fb, details = _same_faces(result, fa, fb)
        return va, fa, vb, fb, {**details, "fallback": ""}

    instead, variant = "overlap.remove.boolean", "overlap.remove.project"
    fallbacks = (Fallback(functools.partial(_cut, params), 0.0),)
    return _remove(fragments, overlap, params, method, True, instead, variant, fallbacks, True, local_split=True)


@node(
    "overlap.remove.boolean",
    version=12,
    interface="overlap.remove",
    inputs=INPUTS,
    outputs=OUTPUTS,
    params=BooleanParams,
    libraries=("open3d-cpu", "manifold3d"),
)
def remove_boolean(*, fragments: Fragments, overlap: OverlapMap | None, params: BooleanParams) -> dict:
    """The later fragment minus the earlier one (after its projected share) grown by the clearance;
    a pair whose cut would consume a fragment larger than a speck (``speck_mm3``) is projected instead
    (column ``fallback`` = "project")."""
    from bonegraph.geometry.mesh.topology import signed_volume
    from bonegraph.geometry.removal.boolean_ops import FragmentConsumed, boolean_pair
    from bonegraph.geometry.removal.clearance_projection import project_pair

    def method(va, fa, vb, fb, share_a, names, deadline, local):
        try:
            result = boolean_pair(
                _pair(va, fa, vb, fb, share_a, params, local),
                params.min_volume_mm3,
                params.seam_min_angle_deg,
                names,
                deadline=deadline,
                project=project_pair,
            )
        except FragmentConsumed as exc:
            volume = signed_volume(fragments[exc.name].vertices, fragments[exc.name].faces)
            if volume < params.speck_mm3 or not params.fallback:
                raise  # a speck (as input): dropped by the removal, with its warning row
            cut_columns = {"slivers_dropped": 0, "seam_repairs": 0, "seam_degenerate_faces": 0}
            projected = _projected(va, fa, vb, fb, share_a, params, deadline, cut_columns, local)
            kept = projected[:2] if exc.name == names[0] else projected[2:4]
            if signed_volume(*kept) < params.min_volume_share * volume:
                raise  # the projection cannot keep it either: the cut's reason stands
            return projected
        details = {
            "slivers_dropped": result.slivers_dropped,
            "seam_repairs": result.seam_repairs,
            "seam_degenerate_faces": result.seam_degenerate_faces,
            "fallback": result.fallback,
        }
        return result.va, result.fa, result.vb, result.fb, details

    return _remove(
        fragments, overlap, params, method, False, "overlap.remove.project", "overlap.remove.boolean", local_split=True
    )
