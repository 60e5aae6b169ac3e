"""geometry/connect/slide_direction.py — the one direction along which a fragment leaves the others.

Candidates cover the sphere (``directions.sphere_directions``), with the contact's mean opening
direction (``Contact.mean_opening``: a plane cut's normal exactly); it and the ones that drive
least into the contact zone are kept (``Contact.undercut_area``), ranked by what rays see in the way
(``directions.blocked_volume``) and then by how squarely they leave the contact. The best ranked
are proved by the exact slide (``sweep.slide_out``); among the proved ones the largest least
clearance along the path wins (a path that never comes nearer than the assembled pose ends the
search). Without contact (a part that touches nothing) the direction is away from the others'
centroid, proved the same way.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonegraph.geometry.connect.directions import blocked_volume, contact_faces, sphere_directions
from bonegraph.geometry.connect.sweep import Sweep, slide_out
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery


@dataclass(frozen=True)
class SlideSettings:
    """How directions are searched and proved (mm, counts)."""

    min_gap_mm: float = 0.1  # least clearance the slide keeps (less is a collision)
    min_step_mm: float = 0.05  # shortest step of the proof (the path keeps min_gap_mm - min_step_mm)
    contact_mm: float = 1.0  # faces this near another part are the contact zone
    directions: int = 2000  # candidates over the sphere
    keep: int = 16  # of them ray-tested (the least undercut)
    proofs: int = 2  # free directions proved, the best kept
    max_tries: int = 8  # directions proved at most before giving up


@dataclass(frozen=True)
class SlideChoice:
    """The chosen unit ``direction`` (3,) out, its ``sweep``, the candidates' ``tried`` count, the
    ``blocked_mm3`` rays saw along it and the contact area ``contact_mm2``; when none is free,
    ``locked`` (k, 3) the tried directions, least material in the way first (``direction`` first)."""

    direction: np.ndarray
    sweep: Sweep
    tried: int
    blocked_mm3: float
    contact_mm2: float
    locked: np.ndarray


def ranked_directions(
    moving: tuple[np.ndarray, np.ndarray],
    neighbours: list[tuple[np.ndarray, np.ndarray]],
    others: list[tuple[np.ndarray, np.ndarray]],
    s: SlideSettings,
) -> tuple[np.ndarray, np.ndarray, float]:
    """``(directions (k, 3), blocked mm³ (k,), contact mm²)`` best first for ``moving`` against the
    ``neighbours`` it touches (``others``: every part left, for the no-contact case)."""
    queries = [SurfaceQuery(v, f) for v, f in neighbours]
    boxes = [(v.min(axis=0), v.max(axis=0)) for v, _ in neighbours]
    contact = contact_faces(*moving, list(zip(queries, boxes, strict=True)), s.contact_mm)
    if contact.area_mm2 == 0:
        away = moving[0].mean(axis=0) - np.mean([v.mean(axis=0) for v, _ in others], axis=0)
        return (away / max(np.linalg.norm(away), 1e-12))[None], np.zeros(1), 0.0
    candidates = np.concatenate([contact.mean_opening()[None], sphere_directions(s.directions)])
    candidates = candidates[np.linalg.norm(candidates, axis=1) > 0.5]
    undercut, opening = contact.undercut_area(candidates), contact.opening(candidates)
    least_undercut = np.lexsort((-opening, undercut))[: s.keep]
    kept = np.concatenate([[0], least_undercut[least_undercut != 0]])  # the mean opening always stays
    blocked = blocked_volume(moving, SurfaceQuery(*moving), neighbours, queries, candidates[kept])
    order = np.lexsort((-opening[kept], undercut[kept], blocked))
    return candidates[kept][order], blocked[order], contact.area_mm2


def slide_direction(
    moving: tuple[np.ndarray, np.ndarray],
    neighbours: dict[str, tuple[np.ndarray, np.ndarray]],
    others: dict[str, tuple[np.ndarray, np.ndarray]],
    s: SlideSettings,
) -> SlideChoice:
    """The best proved direction for ``moving`` (V, F) out of ``others`` {name: (V, F)} (those it
    touches in ``neighbours``); when none is free, the tried one with the least material in the way
    (the least draft, ``sweep.free`` False)."""
    directions, blocked, contact_area = ranked_directions(
        moving, list(neighbours.values()), list(others.values()), s
    )
    free, stuck = [], []
    for k, direction in enumerate(directions[: s.max_tries]):  # a few exact proofs
        sweep = slide_out(moving, others, direction, s.min_gap_mm, s.min_step_mm)
        (free if sweep.free else stuck).append((sweep, k))
        if len(free) >= s.proofs or (sweep.free and sweep.min_gap_mm >= sweep.start_gap_mm - 1e-3):
            break  # enough proved, or a path that never comes nearer than the assembled pose (none does better)
    if free:
        sweep, k = max(free, key=lambda item: (round(item[0].min_gap_mm, 3), -item[1]))
    else:
        sweep, k = min(stuck, key=lambda item: (blocked[item[1]], item[1]))
    tried = len(free) + len(stuck)
    locked = np.array([directions[j] for j in sorted((j for _, j in stuck), key=lambda j: (blocked[j], j))])
    return SlideChoice(directions[k], sweep, tried, float(blocked[k]), contact_area,
                       locked if not free else np.zeros((0, 3)))
