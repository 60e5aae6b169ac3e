"""geometry/connect/assembly_plan.py — the order in which the printed fragments go together, and how.

Worked out backwards, as a disassembly: the base (``base``, e.g. the reduction reference; else the largest
fragment) stays; of the others, the smallest that slides out of all the rest along one proved
direction (``slide_direction``) comes out first, and so on, so a fragment trapped between two
others stays until they are gone and is placed first. Reversed, that is the assembly: each
fragment slides in along the opposite of its ``direction_out``, free of every fragment placed
before it. When no remaining fragment is free, the first (least material in the way along its
best locked direction, as rays estimate it) that a draft frees is drafted (``drafting``: the volume the others
sweep through it, grown by the clearance, or the volume it sweeps through them, so that a thin
fragment keeps its shape: ``draft_from``) and proved again. A draft deeper than ``max_draft_mm`` or
one that leaves a wall thinner than ``min_wall_mm`` where the part was thicker is not kept; with
drafting off, or no draft kept, the fragment is reported blocked in one line and the plan goes on.

Shapes: vertices (n, 3) float64 mm, faces (m, 3) int; directions (3,) unit.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from bonegraph.geometry.connect.drafting import Draft, draft_fragment
from bonegraph.geometry.connect.slide_direction import SlideChoice, SlideSettings, slide_direction
from bonegraph.geometry.connect.sweep import Sweep, clear_travel, slide_out
from bonegraph.geometry.measure.gap_distance import boxes_touch
from bonegraph.geometry.mesh.topology import signed_volume

Mesh = tuple[np.ndarray, np.ndarray]
DRAFT_ROUNDS = 3  # drafts of one fragment at most, each on what the previous left in the way
DRAFT_DIRECTIONS = 3  # locked directions tried for a draft, least material in the way first


@dataclass(frozen=True)
class PlanSettings:
    """Plan rules: the ``slide`` search, ``base`` (empty: the largest), drafting and its limits (mm)."""

    slide: SlideSettings = field(default_factory=SlideSettings)
    base: str = ""
    draft: bool = True
    draft_from: str = "either"  # moving: the fragment is cut; placed: the parts it goes onto; either: moving first
    clearance_mm: float = 0.15
    max_draft_mm: float = 2.0
    min_wall_mm: float = 0.8


@dataclass(frozen=True)
class PlanStep:
    """One fragment placed: ``direction_out`` (3,) unit (None for the base), the fragments it goes
    ``onto`` (touching ones placed before it), its ``travel_mm`` until clear, the least clearance
    ``min_clearance_mm`` on the way, ``status`` (base | free | drafted | blocked), the ``drafted_mm3``
    removed, its ``draft_depth_mm`` and the ``drafted_parts`` cut, a one-line ``warning`` when
    blocked, ``seconds`` spent."""

    fragment: str
    direction_out: np.ndarray | None
    onto: tuple[str, ...]
    travel_mm: float = 0.0
    min_clearance_mm: float | None = None
    status: str = "base"
    drafted_mm3: float = 0.0
    draft_depth_mm: float = 0.0
    drafted_parts: tuple[str, ...] = ()
    warning: str = ""
    seconds: float = 0.0

    def record(self) -> dict:
        """The step as JSON data (``direction_out`` a list or None)."""
        out = {k: getattr(self, k) for k in self.__dataclass_fields__}
        out["direction_out"] = None if self.direction_out is None else [float(x) for x in self.direction_out]
        out["onto"] = list(self.onto)
        out["drafted_parts"] = list(self.drafted_parts)
        return out


@dataclass(frozen=True)
class AssemblyPlan:
    """``steps`` first placed first, and the ``fragments`` {name: (V, F)} as drafted."""

    steps: list[PlanStep]
    fragments: dict[str, Mesh]

    @property
    def assembles(self) -> bool:
        return all(step.status != "blocked" for step in self.steps)

    @property
    def problems(self) -> list[str]:
        return [step.warning for step in self.steps if step.status == "blocked"]


def touching(a: Mesh, others: dict[str, Mesh], contact_mm: float) -> dict[str, Mesh]:
    """The ``others`` whose box comes within ``contact_mm`` of ``a``'s (the candidates it rests on)."""
    return {name: mesh for name, mesh in others.items() if boxes_touch(a[0], mesh[0], contact_mm)}


def blocked_warning(name: str, choice: SlideChoice, why: str) -> str:
    met = choice.sweep
    return (f"{name!r} cannot slide out of {met.met!r}: along the best direction tried it meets it after "
            f"{met.met_at_mm:.2f} mm ({choice.tried} directions proved); {why}")


def free_step(name: str, choice: SlideChoice, onto: tuple[str, ...], seconds: float) -> PlanStep:
    return PlanStep(name, choice.direction, onto, choice.sweep.travel_mm, choice.sweep.min_gap_mm, "free",
                    seconds=seconds)


def draft_round(
    name: str, meshes: dict[str, Mesh], others: list[str], direction: np.ndarray, side: str, clearance_mm: float
) -> dict[str, Draft]:
    """One draft that frees ``name`` along ``direction``: cut from it the volume the ``others`` sweep
    through it (``side`` moving), or from each of the others the volume it sweeps through them
    (placed: the fragment keeps its shape, the parts it goes onto take the cut)."""
    travel = clear_travel(meshes[name][0], [meshes[n][0] for n in others], direction)
    if side == "moving":
        return {name: draft_fragment(meshes[name], {n: meshes[n] for n in others}, direction, travel, clearance_mm,
                                     name)}
    cuts = {n: draft_fragment(meshes[n], {name: meshes[name]}, -direction, travel, clearance_mm, n) for n in others}
    return {n: cut for n, cut in cuts.items() if cut.volume_mm3 > 0}


def draft_refusal(cuts: dict[str, Draft], before: dict[str, Mesh], s: PlanSettings) -> str:
    """Why a round of ``cuts`` cannot be kept ("" when it can): deeper than ``s.max_draft_mm``, a part
    that would not read back clean from its STL even repaired (``readback.printable_shells``), or a
    wall it leaves thinner than ``s.min_wall_mm`` where the part was thicker ``before`` (as the plan
    received it)."""
    from bonegraph.geometry.measure.wall_thickness import thin_regions
    from bonegraph.geometry.mesh.readback import printable_shells

    for part, cut in cuts.items():
        if cut.depth_mm > s.max_draft_mm:
            return f"a cut {cut.depth_mm:.2f} mm deep in {part!r} (max_draft_mm {s.max_draft_mm})"
        if printable_shells(part, cut.vertices, cut.faces, 0.0)[1]["problems"]:  # as io.export_print reads it
            return f"{part!r} not reading back clean from its STL"
        thin = [r for r in thin_regions(cut.vertices, cut.faces, s.min_wall_mm, before[part]) if r.new]
        if thin:
            return (f"walls down to {min(r.min_mm for r in thin):.2f} mm in {part!r} "
                    f"(min_wall_mm {s.min_wall_mm})")
    return ""


def drafted_side(
    name: str, meshes: dict[str, Mesh], others: list[str], direction: np.ndarray, side: str, s: PlanSettings,
    received: dict[str, Mesh],
) -> tuple[dict[str, Mesh], float, float, Sweep | None, str]:
    """Draft ``side`` (up to ``DRAFT_ROUNDS`` rounds, each on what the last proof still met) until
    ``name`` slides out: ``(drafted meshes, mm³, depth mm, the free sweep or None, why not)``."""
    drafted, volume, depth = {}, 0.0, 0.0
    for _ in range(DRAFT_ROUNDS):
        current = {**meshes, **drafted}
        cuts = draft_round(name, current, others, direction, side, s.clearance_mm)
        refused = draft_refusal(cuts, received, s)
        if refused:
            return {}, volume, depth, None, f"drafting the {side} side would leave {refused}"
        volume += sum(cut.volume_mm3 for cut in cuts.values())
        depth = max([depth, *(cut.depth_mm for cut in cuts.values())])
        drafted.update({part: (cut.vertices, cut.faces) for part, cut in cuts.items()})
        current = {**meshes, **drafted}
        sweep = slide_out(current[name], {n: current[n] for n in others}, direction, s.slide.min_gap_mm,
                          s.slide.min_step_mm)
        if sweep.free:
            return drafted, volume, depth, sweep, ""
    return {}, volume, depth, None, f"{DRAFT_ROUNDS} drafts of the {side} side ({volume:.1f} mm³) did not free it"


def drafted_step(
    name: str, meshes: dict[str, Mesh], others: dict[str, Mesh], choice: SlideChoice, onto: tuple[str, ...],
    s: PlanSettings, started: float, received: dict[str, Mesh],
) -> PlanStep:
    """Draft along the ``DRAFT_DIRECTIONS`` locked directions with least material in the way, each
    on the side ``s.draft_from`` names (with "either" the moving fragment, then the placed ones;
    ``drafted_side``) and keep the first draft that frees it; its meshes replace theirs in
    ``meshes``. Nothing is cut when none does; the reasons given are the best direction's."""
    sides = ("moving", "placed") if s.draft_from == "either" else (s.draft_from,)
    reasons = []
    for direction in choice.locked[:DRAFT_DIRECTIONS]:  # a few directions, each a few Boolean drafts
        for side in sides:
            drafted, volume, depth, sweep, why = drafted_side(name, meshes, list(others), direction, side, s,
                                                                received)
            if sweep is not None:
                meshes.update(drafted)
                return PlanStep(name, direction, onto, sweep.travel_mm, sweep.min_gap_mm, "drafted", volume,
                                depth, tuple(drafted), seconds=time.perf_counter() - started)
            reasons.append(why)
    along = ", ".join(f"{x:.2f}" for x in choice.direction)
    why = (f"along ({along}) {'; '.join(reasons[:len(sides)])} (and so along the next "
           f"{min(DRAFT_DIRECTIONS, len(choice.locked)) - 1} directions); raise max_draft_mm or reduce the fracture "
           "differently")
    return PlanStep(name, direction, onto, choice.sweep.travel_mm, choice.sweep.min_gap_mm, "blocked",
                    warning=blocked_warning(name, choice, why), seconds=time.perf_counter() - started)


def locked_step(
    stuck: dict[str, tuple], meshes: dict[str, Mesh], s: PlanSettings, received: dict[str, Mesh]
) -> tuple[str, PlanStep]:
    """When no fragment left is free: the first of the ``stuck`` ones {name: (choice, others, onto,
    started)}, least material in the way first, that a draft frees (``drafted_step``); when none
    is (or drafting is off), the least locked one, blocked."""
    order = sorted(stuck, key=lambda n: stuck[n][0].blocked_mm3)
    if s.draft:
        first = None
        for name in order:  # the few fragments left, each drafted at most a few times
            choice, others, onto, started = stuck[name]
            step = drafted_step(name, meshes, others, choice, onto, s, started, received)
            if step.status == "drafted":
                return name, step
            first = first or (name, step)
        return first
    choice, _, onto, started = stuck[order[0]]
    why = "set draft true to cut the undercut away"
    return order[0], PlanStep(order[0], choice.direction, onto, choice.sweep.travel_mm, choice.sweep.min_gap_mm,
                              "blocked", warning=blocked_warning(order[0], choice, why),
                              seconds=time.perf_counter() - started)


def plan_assembly(
    fragments: dict[str, Mesh], s: PlanSettings, reference: dict[str, Mesh] | None = None
) -> AssemblyPlan:
    """The assembly plan of ``fragments`` {name: (V, F)} in their assembled pose (module doc); a
    draft's walls are judged against ``reference`` {name: (V, F)} where it has the part (the parts
    as the print export judges them), else against the fragment as received."""
    meshes = dict(fragments)
    volumes = {name: abs(signed_volume(*mesh)) for name, mesh in meshes.items()}
    base = s.base or max(volumes, key=volumes.get)
    present = list(meshes)
    taken_out: list[PlanStep] = []
    while len(present) > 1:  # one fragment out per round (a handful of rounds)
        stuck = {}
        for name in sorted((n for n in present if n != base), key=volumes.get):
            started = time.perf_counter()
            others = {n: meshes[n] for n in present if n != name}
            neighbours = touching(meshes[name], others, s.slide.contact_mm)
            choice = slide_direction(meshes[name], neighbours, others, s.slide)
            onto = tuple(n for n in present if n in neighbours)
            if choice.sweep.free:
                step = free_step(name, choice, onto, time.perf_counter() - started)
                break
            stuck[name] = (choice, others, onto, started)
        else:
            name, step = locked_step(stuck, meshes, s, {**fragments, **(reference or {})})
        present.remove(name)
        taken_out.append(step)
    return AssemblyPlan([PlanStep(base, None, ()), *reversed(taken_out)], meshes)
