"""geometry/removal/split_choice.py — which split of a pair's overlap, and which method, keeps both parts printable.

A pair method (``method(va, fa, vb, fb, share_a, names, deadline, local)`` → ``(va, fa, vb, fb, details)``)
gives up ``share_a`` of the overlap on A and the rest on B, with ``local`` vertex by vertex off the
walls it would shave thin (``local_shares``; the methods that project). Where the asked split leaves
a fragment *crushed* (less than ``min_volume_share`` of its input volume, or inside out), *unclean*
(the pair fails ``pair_check``) or *newly thin* (walls below ``min_wall_mm`` where the pair's input
was thicker), the whole overlap goes to one side instead: the thicker side first (median wall), then,
where both are still crushed or unclean, the other. The first result that is none of the three is
kept; else the best by, in turn, not crushed, clean, least newly thin area (another split must
leave a tenth less, ``Judged.beaten_by``), least overlap volume. Where that is still newly thin the
asked split is tried once more, local, and kept only where it is clean, uncrushed, leaves no newly
thin wall at all and keeps as much of the smaller share of volume (within ``LOCAL_VOLUME_SLACK``;
``Judged.replaces``). FracSegNet 004 LI: no thin wall where the others leave 2.8–6.2 mm², max
deviation 1.88 → 0.54 mm, no lip trimmed. The volume rule: a fragment sunk into a host with thin
walls around it otherwise takes the whole overlap (sunk_104375's fragment lost 49 % by the Boolean,
where the best other split left a lip the trim took, 3.9 %; avulsion 469456 36 % instead of 22 %).
Less thin area is not enough: where the local split leaves some, it is a sliver of its one-sided
zones folding on a wedge-shaped rim, which the lip trim cannot cut (the LHDL tibia and pelvis, 1.6 /
3.1 mm² down to 0.05 mm, stopped the export), while the even split's larger lips are trimmed. It
comes last because, tried first, it changed which fragment later pairs of avulsion 466654 took
volume from until one was left too small to trim.
A newly thin lip is mostly trimmed afterwards (``thin_trim``), so the other extreme is not tried for
thin walls alone: on the LHDL pelvis it was less thin before the trim and more after. A
``Fallback`` method is chosen the same way where the kept result is still crushed, unclean or
newly thin (``thin_share``), and kept when it is neither crushed nor unclean and, for a result
that was only thin, leaves less newly thin area; a chain of them (the Laplacian's: the projection,
then the Boolean cut) falls back in turn.

The walls of the pair's inputs are measured once, and only when some result has thin vertices
(``PairWalls``); each candidate's proof is kept with it, so the caller need not take it again.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from functools import cached_property

import numpy as np

from bonegraph.geometry.measure.wall_thickness import Walls, measure_walls, thin_regions
from bonegraph.geometry.mesh.topology import signed_volume
from bonegraph.geometry.removal.overlap_check import pair_check, passes_check

PairMethod = Callable[..., tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict]]


@dataclass(frozen=True)
class SplitRules:
    """What a pair's result must keep: walls (mm), clearance (mm), the share of each input volume."""

    min_wall_mm: float
    clearance_mm: float
    min_volume_share: float


class PairWalls:
    """The pair's two current meshes (V, F) before the method, their walls measured on first use,
    and the volumes (mm³) of the fragments' removal inputs (``input_a``, ``input_b``)."""

    def __init__(self, a: tuple, b: tuple, input_a: tuple, input_b: tuple) -> None:
        self.meshes = (a, b)
        self.input_volumes = (signed_volume(*input_a), signed_volume(*input_b))

    @cached_property
    def walls(self) -> tuple[Walls, Walls]:
        return measure_walls(*self.meshes[0]), measure_walls(*self.meshes[1])

    def median_wall(self, side: int) -> float:
        """Median wall thickness (mm) of one side's mesh: which side of the pair is the thicker."""
        thickness = self.walls[side].thickness
        finite = np.isfinite(thickness)
        return float(np.median(thickness[finite])) if finite.any() else 0.0

    def new_thin_area(self, side: int, mesh: tuple, min_wall_mm: float) -> float:
        """mm² of the walls of ``mesh`` (V, F) thinner than ``min_wall_mm`` where this side's mesh
        was thicker (``wall_thickness.thin_regions``)."""
        walls = measure_walls(*mesh)
        if not (walls.thickness < min_wall_mm).any():
            return 0.0
        regions = thin_regions(
            *mesh, min_wall_mm, self.meshes[side], walls=walls, reference_walls=self.walls[side]
        )
        return float(sum(r.area_mm2 for r in regions if r.new))


@dataclass(frozen=True)
class Judged:
    """One candidate result of a pair, with what it keeps."""

    result: tuple  # (va, fa, vb, fb, details)
    split: float  # share of the overlap the later fragment (B) gave up
    thin_mm2: float  # newly thin area (mm²), both sides
    kept_share: float  # the smaller share of its input volume either fragment kept
    check: dict  # pair_check of the result
    rules: SplitRules
    local: bool = False  # split vertex by vertex off the thin walls (``local_shares``; column split_local)

    @property
    def crushed(self) -> bool:
        return self.kept_share < self.rules.min_volume_share

    @property
    def clean(self) -> bool:
        return passes_check(self.check, self.rules.clearance_mm)

    def good(self, thin_matters: bool = True) -> bool:
        return self.clean and not self.crushed and not (thin_matters and self.thin_mm2 > 0)

    def rank(self) -> tuple:
        return (not self.crushed, self.clean, -self.thin_mm2, -abs(self.check["overlap_volume_mm3"]))

    def beaten_by(self, other: Judged) -> bool:
        """``other`` is kept instead: it is less crushed or unclean, or as good on those and leaves at
        most ``THIN_GAIN`` of this one's newly thin area (about as much is no reason to move the
        whole overlap to one side, which costs deviation: on the shallow LHDL femur 9.1 → 8.6 mm²
        newly thin took the max deviation from 1.80 to 2.28 mm; avulsion 491142's fragments,
        22.1 → 17.1 mm², keep the move)."""
        if other.rank()[:2] != self.rank()[:2]:
            return other.rank() > self.rank()
        return other.thin_mm2 < self.thin_mm2 and other.thin_mm2 <= THIN_GAIN * self.thin_mm2

    def replaces(self, best: Judged) -> bool:
        """This local split is kept instead of ``best`` (the other splits' kept result): it leaves no
        newly thin wall, is clean and uncrushed, and keeps as much of the smaller volume share, within
        ``LOCAL_VOLUME_SLACK`` (module docstring)."""
        return self.good() and self.kept_share >= best.kept_share - LOCAL_VOLUME_SLACK


@dataclass(frozen=True)
class Fallback:
    """A pair method for a pair the one before it leaves crushed, unclean or newly thin.
    ``thin_share``: the share of the earlier result's newly thin area it may leave at most to replace
    a result that is only newly thin (1: any less, 0: none; None: thin walls alone never call it)."""

    method: PairMethod
    thin_share: float | None = 1.0


THIN_GAIN = 0.9  # another split replaces a newly thin one only where it leaves a tenth less thin area
LOCAL_VOLUME_SLACK = 0.01  # the local split may keep at most this share of a fragment's volume less


def _kept(tried: list[Judged]) -> Judged:
    """The first of ``tried`` (the asked split first) that no later one beats."""
    best = tried[0]
    for other in tried[1:]:
        if best.beaten_by(other):
            best = other
    return best


def judge(result: tuple, split: float, walls: PairWalls, rules: SplitRules, local: bool = False) -> Judged:
    """A pair method's ``result`` (split ``local``ly or not) measured against the pair's inputs (``walls``)."""
    meshes = (result[:2], result[2:4])
    thin = sum(walls.new_thin_area(side, mesh, rules.min_wall_mm) for side, mesh in enumerate(meshes))
    kept = min(signed_volume(*mesh) / volume for mesh, volume in zip(meshes, walls.input_volumes, strict=True))
    return Judged(result, split, thin, kept, pair_check(*result[:4], rules.clearance_mm), rules, local)


def choose_split(
    method: PairMethod,
    walls: PairWalls,
    share_a: float,
    names: tuple,
    deadline,
    rules: SplitRules,
    fallbacks: tuple[Fallback, ...] = (),
    local_split: bool = False,
) -> Judged:
    """The kept result of ``method`` on the pair (module docstring), else of the first of ``fallbacks``,
    chosen the same way with the rest of them as its own fallbacks. ``local_split``: ``method`` splits
    locally when asked (the fallbacks, which project, always do)."""
    a, b = walls.meshes
    shares = [share_a]
    if 0.0 < share_a < 1.0:  # a split of 0 or 1 already names the fragment that keeps its shape
        thicker_a = walls.median_wall(0) >= walls.median_wall(1)
        shares += [1.0, 0.0] if thicker_a else [0.0, 1.0]
    tried = [judge(method(*a, *b, shares[0], names, deadline, False), 1.0 - shares[0], walls, rules)]
    for share in shares[1:]:
        best = _kept(tried)
        if best.good() or (best.clean and not best.crushed and len(tried) > 1):
            break  # the other extreme is for a pair both earlier splits left crushed or unclean
        tried.append(judge(method(*a, *b, share, names, deadline, False), 1.0 - share, walls, rules))
    best = _kept(tried)
    if local_split and rules.min_wall_mm > 0 and len(shares) > 1 and best.thin_mm2 > 0:
        local = judge(method(*a, *b, share_a, names, deadline, True), 1.0 - share_a, walls, rules, local=True)
        best = local if local.replaces(best) else best
    if not fallbacks or best.good(fallbacks[0].thin_share is not None):
        return best
    fallback = fallbacks[0]
    other = choose_split(fallback.method, walls, share_a, names, deadline, rules, fallbacks[1:], local_split=True)
    if not other.clean or other.crushed:
        return best
    if best.crushed or not best.clean:
        return other
    return other if other.thin_mm2 < best.thin_mm2 and other.thin_mm2 <= fallback.thin_share * best.thin_mm2 else best
