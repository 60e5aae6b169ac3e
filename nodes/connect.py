"""Connector nodes: cylindrical pins across the fracture interfaces, holes cut in both fragments."""

from __future__ import annotations

from bonegraph.artifacts import Fragments, Mesh, Table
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


@node(
    "connect.pins",
    version=3,
    inputs={"fragments": Fragments},
    outputs={"fragments": Fragments, "pins": Fragments, "table": Table},
    params=PinParams,
    libraries=("manifold3d", "open3d-cpu", "scipy"),
)
def pins(*, fragments: Fragments, params: PinParams) -> dict:
    """Pin channels at the contact-zone centroid(s) of each interface, along the mean fracture normal.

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
    result = place_pins({name: (m.vertices, m.faces) for name, m in fragments.items()}, settings)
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
