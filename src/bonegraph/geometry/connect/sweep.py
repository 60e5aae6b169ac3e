"""geometry/connect/sweep.py — the exact proof that a part slides out along one direction.

The moving part is translated along the unit direction by conservative advancement: at each
travel ``t`` the exact least distance ``g`` between it and the fixed parts is measured with the
project's face-pair kernel (``face_gaps``: exact triangle–triangle test, then every corner–face
and edge–edge distance of the face pairs whose boxes come near). A translation by ``s`` mm
changes that distance by at most ``s``, so the next step is ``max(g − min_gap_mm, min_step_mm)``
(never longer than the window ``face_gaps`` searched): between two steps the distance stays
above ``min_gap_mm − min_step_mm`` (> 0), so nothing passes unseen between the samples. The
search window follows the gap: a little wider than the last gap while parts are near (few face
pairs to measure along walls that run parallel to the path), doubling while nothing is in it. The
slide ends once every fixed part lies wholly behind the moving one along the direction
(further travel only draws them apart); a sample nearer than ``min_gap_mm`` ends it as met.

Shapes: vertices (n, 3) float64 mm, faces (m, 3) int; direction (3,) unit.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonegraph.geometry.spatial.face_gaps import face_gaps

MAX_WINDOW_MM = 4.0  # the widest face-pair search window
NEAR_WINDOW = 1.25  # the window's width over the last gap while a part lies inside it


@dataclass(frozen=True)
class Sweep:
    """One slide: ``travel_mm`` until clear (or until it met a part), the least exact distance
    ``min_gap_mm`` seen on the way (mm) and ``start_gap_mm`` in the assembled pose (no path keeps
    more), ``met`` the fixed part nearer than the limit (None: free) and ``met_at_mm`` where,
    ``steps`` the distance evaluations it took."""

    travel_mm: float
    min_gap_mm: float
    start_gap_mm: float
    met: str | None
    met_at_mm: float | None
    steps: int

    @property
    def free(self) -> bool:
        return self.met is None


def clear_travel(moving: np.ndarray, fixed: list[np.ndarray], direction: np.ndarray) -> float:
    """mm the ``moving`` vertices (n, 3) slide along ``direction`` until every ``fixed`` vertex set
    lies wholly behind them (0 when it already does)."""
    start = float((moving @ direction).min())
    ahead = max((float((v @ direction).max()) for v in fixed), default=start)
    return max(0.0, ahead - start)


def box_gap(lo_a: np.ndarray, hi_a: np.ndarray, lo_b: np.ndarray, hi_b: np.ndarray) -> float:
    """mm between two axis-aligned boxes (0 when they overlap): a lower bound of their contents' distance."""
    return float(np.linalg.norm(np.maximum(0.0, np.maximum(lo_a - hi_b, lo_b - hi_a))))


def slide_out(
    moving: tuple[np.ndarray, np.ndarray],
    fixed: dict[str, tuple[np.ndarray, np.ndarray]],
    direction: np.ndarray,
    min_gap_mm: float,
    min_step_mm: float,
    max_travel_mm: float = np.inf,
) -> Sweep:
    """Slide ``moving`` (V, F) along unit ``direction`` (3,) out of the ``fixed`` parts {name: (V, F)}
    (see the module doc); ``max_travel_mm`` stops a long slide early (the path beyond is not proved)."""
    if not 0 < min_step_mm < min_gap_mm:
        raise ValueError(f"slide_out: min_step_mm {min_step_mm} must lie in (0, min_gap_mm {min_gap_mm})")
    direction = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
    vm, fm = moving
    lo_m, hi_m = vm.min(axis=0), vm.max(axis=0)
    boxes = {name: (v.min(axis=0), v.max(axis=0)) for name, (v, _) in fixed.items()}
    travel = min(clear_travel(vm, [v for v, _ in fixed.values()], direction), max_travel_mm)
    least_window = min_gap_mm + 2 * min_step_mm
    t, least, start, steps, window = 0.0, np.inf, None, 0, 2 * least_window
    while True:
        shift = t * direction
        nearest, near_name = np.inf, None
        for name, (vf, ff) in fixed.items():  # a handful of parts, never a loop over triangles
            lo_f, hi_f = boxes[name]
            bound = box_gap(lo_m + shift, hi_m + shift, lo_f, hi_f)
            if bound >= window:
                gap = bound
            else:
                gaps = face_gaps(vm + shift, fm, vf, ff, window).gap
                gap = float(gaps.min()) if len(gaps) else window
            if gap < nearest:
                nearest, near_name = gap, name
        steps += 1
        least = min(least, nearest)
        start = nearest if start is None else start
        if nearest < min_gap_mm:
            return Sweep(t, least, start, near_name, t, steps)
        if t >= travel:
            return Sweep(travel, least, start, None, None, steps)
        t = min(travel, t + max(min(nearest, window) - min_gap_mm, min_step_mm))
        grow = 2.0 if nearest >= window else NEAR_WINDOW
        window = float(np.clip(grow * nearest, least_window, MAX_WINDOW_MM))
