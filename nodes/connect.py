"""Connector nodes: the assembly plan (order, one slide direction per fragment, undercuts drafted),
and cylindrical pins across the fracture interfaces along it, holes cut in both fragments."""

from __future__ import annotations

import time
from typing import Literal

from bonegraph.artifacts import Fragments, Mesh, Record, Table
from bonegraph.errors import InputDataError
from bonegraph.params import Params, param
from bonegraph.registry import node


class PinParams(Params):
    enabled: bool = param(True, "Cut pins; false passes the fragments through unchanged, with no pins")
    required: bool = param(
        False,
        "Stop the run when an interface has no safe pin site (default: that interface gets no pin, with a warning)",
    )
    diameter_mm: float = param(3.0, "Pin diameter", unit="mm", gt=0, le=20)
    length_mm: float = param(10.0, "Pin length (half in each fragment)", unit="mm", gt=0, le=100)
    tolerance_mm: float = param(
        0.2, "Diametral print tolerance: the hole is this much wider (and deeper)", unit="mm", ge=0, le=2
    )
    min_wall_mm: float = param(
        1.0, "Least bone between a hole and the outer cortex; closer pins are skipped", unit="mm", ge=0, le=20
    )
    contact_mm: float = param(
        0.5,
        "Vertices this close to the counterpart (or inside it) form the contact zone",
        unit="mm",
        gt=0,
        le=10,
    )
    fracture_reach_mm: float = param(
        2.0,
        "Surface this close to the counterpart is fracture surface, not cortex, for the wall check",
        unit="mm",
        gt=0,
        le=20,
    )
    count: int = param(
        0,
        "Pins per interface; 0 = one per area_per_pin_mm2 of contact, fewer where the bone cannot hold them",
        ge=0,
        le=20,
    )
    area_per_pin_mm2: float = param(150.0, "Contact area per pin when count is 0", unit="mm2", gt=0)
    max_count: int = param(3, "Most pins per interface when count is 0", ge=1, le=20)
    min_contact_area_mm2: float = param(20.0, "Interfaces with less contact get no pin", unit="mm2", ge=0)
    segments: int = param(48, "Facets around a pin or hole", ge=8, le=512)
    seed: int = param(0, "Seed of the k-means split of a contact zone into several pins", ge=0)


class AssemblyParams(Params):
    base: str = param("", "Fragment placed first and never moved (empty: the largest)")
    draft: bool = param(
        True, "Cut away the undercut that locks a fragment in (false: report it blocked in one line)"
    )
    draft_from: Literal["either", "moving", "placed"] = param(
        "either",
        "Which side the draft cuts: the fragment that slides in (moving), the fragments it goes onto "
        "(placed: a thin fragment that must keep its shape, as with the removal's split 0), or either "
        "(moving, else placed when that cut is too deep or thins a wall)",
    )
    clearance_mm: float = param(
        0.15,
        "Sliding clearance a draft leaves around the material that sweeps past (above min_gap_mm; the parts keep "
        "the removal's clearance where they rest)", unit="mm", gt=0, le=2,
    )
    max_draft_mm: float = param(
        2.0, "Deepest draft allowed (Hausdorff distance of the cut); deeper ones leave the fragment blocked",
        unit="mm", gt=0, le=50,
    )
    min_wall_mm: float = param(
        0.8, "A draft that leaves a wall thinner than this where the part was thicker is not kept "
        "(as io.export_print judges walls)", unit="mm", ge=0, le=10,
    )
    min_gap_mm: float = param(
        0.1, "Least distance a fragment keeps to the placed ones along its whole slide", unit="mm", gt=0, le=2
    )
    min_step_mm: float = param(
        0.05, "Shortest step of the exact slide proof (below min_gap_mm)", unit="mm", gt=0, le=1
    )
    contact_mm: float = param(
        1.0, "Faces this near another fragment form the contact whose normals prune the directions",
        unit="mm", gt=0, le=10,
    )
    directions: int = param(2000, "Candidate directions over the sphere", ge=50, le=100_000)
    keep: int = param(16, "Of them ray-tested (the least undercut)", ge=1, le=1000)
    proofs: int = param(2, "Free directions proved per fragment, the largest clearance kept", ge=1, le=20)
    max_tries: int = param(8, "Directions proved at most per fragment before it counts as locked", ge=1, le=100)


@node(
    "connect.assembly",
    version=1,
    inputs={"fragments": Fragments, "reference": Fragments | None},
    outputs={"fragments": Fragments, "plan": Record, "table": Table},
    params=AssemblyParams,
    libraries=("manifold3d", "open3d-cpu", "numba"),
)
def assembly(*, fragments: Fragments, params: AssemblyParams, reference: Fragments | None = None) -> dict:
    """The order the printed fragments go together in and the one direction each slides in along.

    Worked out as a disassembly (``geometry.connect.assembly_plan``): the ``base`` stays; of the
    rest, the smallest fragment that slides out of all the others along a direction proved free by
    an exact swept test (``min_gap_mm`` kept all the way until its box is clear) comes out first.
    Where every direction is locked by an undercut, the material the others sweep through the
    fragment, grown by ``clearance_mm``, is cut off it (``draft``; ``draft_from`` placed cuts the
    parts it goes onto instead), no deeper than ``max_draft_mm``, thinning no wall below
    ``min_wall_mm`` where the ``reference`` part (as io.export_print's reference; default the input)
    was thicker, and reading back clean as an STL.
    ``plan`` holds ``sequence`` (first placed first: fragment, direction_out unit (3,) in the mesh
    frame, onto, travel_mm, min_clearance_mm, status base | free | drafted | blocked, drafted_mm3,
    draft_depth_mm, drafted_parts, warning, seconds), ``assembles``, ``problems`` and ``seconds``; the table has one
    row per step (a blocked one with its one-line warning). Drafted fragments replace the input ones.
    """
    from bonegraph.geometry.connect.assembly_plan import PlanSettings, plan_assembly
    from bonegraph.geometry.connect.slide_direction import SlideSettings

    if params.clearance_mm <= params.min_gap_mm:
        raise InputDataError(
            f"connect.assembly: clearance_mm {params.clearance_mm} must be above min_gap_mm {params.min_gap_mm} "
            "(a draft must leave more room than the slide proof asks for)"
        )
    if params.min_step_mm >= params.min_gap_mm:
        raise InputDataError(
            f"connect.assembly: min_step_mm {params.min_step_mm} must be below min_gap_mm {params.min_gap_mm}"
        )
    if params.base and params.base not in fragments.names:
        raise InputDataError(
            f"connect.assembly: base {params.base!r} is not a fragment (there are {', '.join(fragments.names)}); "
            "set base to one of them or leave it empty for the largest"
        )
    started = time.perf_counter()
    slide = SlideSettings(**params.model_dump(include=set(SlideSettings.__dataclass_fields__)))
    settings = PlanSettings(slide, **params.model_dump(include={"base", "draft", "draft_from", "clearance_mm",
                                                                "max_draft_mm", "min_wall_mm"}))
    judged = {name: (m.vertices, m.faces) for name, m in reference.items()} if reference is not None else None
    plan = plan_assembly({name: (m.vertices, m.faces) for name, m in fragments.items()}, settings, judged)
    drafted = {
        name: mesh if plan.fragments[name][0] is mesh.vertices else Mesh(*plan.fragments[name])
        for name, mesh in fragments.items()
    }
    sequence = [step.record() for step in plan.steps]
    rows = [{**step, "direction_out": None if step["direction_out"] is None else
             ", ".join(f"{x:.4f}" for x in step["direction_out"]), "onto": ", ".join(step["onto"]),
             "drafted_parts": ", ".join(step["drafted_parts"])} for step in sequence]
    record = {"sequence": sequence, "assembles": plan.assembles, "problems": plan.problems,
              "seconds": time.perf_counter() - started}
    return {"fragments": Fragments.from_dict(drafted), "plan": Record(record), "table": Table(tuple(rows), "assembly")}


def plan_axes(plan: Record, names: list[str]) -> dict[frozenset, object]:
    """{frozenset((a, b)): unit direction (3,)} for every pair of planned fragments: the direction of
    the one placed later (its pins must be parallel to the way it slides in)."""
    import numpy as np

    order = {step["fragment"]: (i, step["direction_out"]) for i, step in enumerate(plan.data.get("sequence", []))}
    axes = {}
    for i, a in enumerate(names):
        for b in names[i + 1 :]:
            if a in order and b in order:
                _, direction = max(order[a], order[b], key=lambda entry: entry[0])
                if direction is not None:
                    axes[frozenset((a, b))] = np.asarray(direction, dtype=np.float64)
    return axes


@node(
    "connect.pins",
    version=4,
    inputs={"fragments": Fragments, "plan": Record | None},
    outputs={"fragments": Fragments, "pins": Fragments, "table": Table},
    params=PinParams,
    libraries=("manifold3d", "open3d-cpu", "scipy"),
)
def pins(*, fragments: Fragments, params: PinParams, plan: Record | None = None) -> dict:
    """Pin channels at the contact-zone centroid(s) of each interface, along the mean fracture normal,
    or given a connect.assembly ``plan`` along the direction its later-placed fragment slides in.

    Holes (diameter + tolerance) are cut in both fragments by exact Boolean; each pin is a
    closed cylinder ``pin_<a>-<b>_<n>``. Pins are accessories: a pin whose hole would come
    closer than ``min_wall_mm`` to the outer cortex (or break through it) at every site tried,
    and an interface with less than ``min_contact_area_mm2`` of contact, get no pin; the table
    lists them (``status`` skipped, ``reason``, the best site and its wall, a ``warning``) and
    the fragments go on. ``required`` stops the run there instead; ``enabled`` false cuts nothing.
    """
    from bonegraph.geometry.connect.pins import PinSettings, place_pins

    if not params.enabled:
        return {"fragments": fragments, "pins": Fragments.from_dict({}), "table": Table((), "pins")}
    settings = PinSettings(**params.model_dump(exclude={"enabled"}))
    axes = plan_axes(plan, fragments.names) if plan is not None else None
    result = place_pins({name: (m.vertices, m.faces) for name, m in fragments.items()}, settings, axes)
    holed = {}
    for name, mesh in fragments.items():
        vertices, faces = result.fragments[name]
        holed[name] = mesh if vertices is mesh.vertices else Mesh(vertices, faces)
    rows = [{**row, "status": "placed", "warning": ""} for row in result.rows]
    rows += [{**row, "status": "skipped", "warning": skip_warning(row)} for row in result.skipped]
    return {
        "fragments": Fragments.from_dict(holed),
        "pins": Fragments.from_dict({name: Mesh(v, f) for name, (v, f) in result.pins.items()}),
        "table": Table(tuple(rows), "pins"),
    }


def skip_warning(row: dict) -> str:
    """The console / report line for a skipped pin row of ``place_pins``: what, why, what to do."""
    if row["pin"]:
        what = f"{row['pin']} skipped"
        fix = "lower length_mm / diameter_mm or min_wall_mm to fit one, or set required true to stop instead"
    else:
        what, fix = "no pin", "lower min_contact_area_mm2 to pin it"
    return (f"{what} between {row['fragment_a']!r} and {row['fragment_b']!r}: {row['reason']}; the parts are "
            f"exported without it ({fix})")
