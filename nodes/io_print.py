"""Print export: binary STL per part, the assembly and the print plates as 3MF, metrics.json,
print-readiness and read-back checks, optional slicing, the assembly plan."""

from __future__ import annotations

import json
from pathlib import PurePosixPath
from typing import Literal

from pydantic import field_validator

from bonegraph.artifacts import Files, Fragments, Record, Table
from bonegraph.errors import InputDataError
from bonegraph.params import Params, param
from bonegraph.registry import node


class ExportPrintParams(Params):
    min_wall_mm: float = param(
        0.8, "Thinnest printable wall (ray thickness, lower median over each vertex's one-ring)", unit="mm", ge=0
    )
    min_thin_area_mm2: float = param(
        1.0, "Thin walls covering less surface than this are not reported", unit="mm2", ge=0
    )
    min_volume_mm3: float = param(1.0, "Smallest printable part", unit="mm3", ge=0)
    on_problem: Literal["error", "warn"] = param(
        "error",
        "A part that is not print-ready (open, too small, walls made thin by processing, or a pair the removal "
        "left overlapping or nearer than its clearance) stops the run (error) or is listed in metrics.json "
        "(warn); walls already thin in the reference never stop it",
    )
    bed_mm: tuple[float, float] = param(
        (250.0, 210.0), "Print bed (x, y) the plates are laid out on; parts that do not fit go to plate_2.3mf, ...",
        unit="mm",
    )
    spacing_mm: float = param(
        5.0, "Least distance between the footprint boxes of two parts on a plate", unit="mm", ge=0
    )
    slice: Literal["auto", "off"] = param(
        "auto",
        "auto: slice each plate with prusa-slicer when it is on PATH and put its print time and filament in "
        "metrics.json (print_job); off: do not slice",
    )

    @field_validator("bed_mm")
    @classmethod
    def _positive_bed(cls, bed: tuple[float, float]) -> tuple[float, float]:
        if min(bed) <= 0:
            raise ValueError(f"bed_mm {list(bed)} must be two positive lengths (x, y) in mm")
        return bed


CLEARANCE_SLACK_MM = 0.01  # a pair this much nearer than its clearance still assembles (print tolerance)


def _apart_less_than_asked(row: dict) -> bool:
    """Whether a removal report's row (``pair_check`` columns and ``clearance_mm``) says the pair
    overlaps (>= 0.001 mm³) or lies nearer than its clearance by more than ``CLEARANCE_SLACK_MM``;
    a row without those columns counts as its ``passed`` says."""
    if "overlap_volume_mm3" not in row or "clearance_mm" not in row:
        return True
    return row["overlap_volume_mm3"] >= 1e-3 or row["min_surface_gap_mm"] < row["clearance_mm"] - CLEARANCE_SLACK_MM


def plate_files(parts: list[tuple[str, object, tuple]], plate, placements) -> dict[str, bytes]:
    """``plate.3mf``, ``plate_2.3mf``, ... : each plate's parts ``(name, mesh, colour)`` placed."""
    from bonegraph.io.threemf import threemf_bytes

    files = {}
    for p in range(int(plate.max()) + 1):
        on = [i for i in range(len(parts)) if plate[i] == p]
        files["plate.3mf" if p == 0 else f"plate_{p + 1}.3mf"] = threemf_bytes(
            [(parts[i][0], parts[i][1].vertices, parts[i][1].faces) for i in on],
            colors=[parts[i][2] for i in on],
            placements=[placements[i] for i in on],
        )
    return files


def read_back_problems(files: dict[str, bytes]) -> list[str]:
    """What a slicer would find wrong in the written STL and 3MF ``files``: each STL welded by
    float32 position and each 3MF object must be one closed, manifold, outward body with no
    zero-area facet."""
    from bonegraph.artifacts.stl import binary_stl_corners
    from bonegraph.geometry.mesh.readback import read_problems
    from bonegraph.geometry.mesh.topology import connected_components
    from bonegraph.io.meshes import weld_corners
    from bonegraph.io.threemf import threemf_meshes

    found = []
    for path, data in files.items():
        if path.endswith(".stl"):
            meshes = [(path, *weld_corners(binary_stl_corners(data)))]
        elif path.endswith(".3mf"):
            meshes = [(f"{path}: {name}", v, f) for name, v, f, _ in threemf_meshes(data)]
        else:
            continue
        for where, vertices, faces in meshes:
            problems = read_problems(vertices, faces)
            shells = connected_components(faces, len(vertices))[0]
            if shells > 1:
                problems.append(f"{shells} shells")
            if problems:
                found.append(f"{where} reads back with {', '.join(problems)}")
    return found


def print_job(plates: dict[str, bytes], names: dict[str, list[str]], setting: str, bed_mm) -> dict:
    """metrics.json's ``print_job``: ``bed_mm``, per plate its file and parts, and with ``setting``
    auto and prusa-slicer on PATH its estimates (``io.slicer``) or the slicer's error line;
    ``slicer`` names the program, or says how to get the estimates."""
    from bonegraph.executables import program_version
    from bonegraph.io.slicer import INSTALL_HINT, PROGRAM, slice_plate, slicer_available

    sliced = setting == "auto" and slicer_available()
    job = {"bed_mm": list(bed_mm),
           "plates": [{"file": f, "parts": names[f], **(slice_plate(data, bed_mm) if sliced else {})}
                      for f, data in plates.items()]}
    if setting == "off":
        job["slicer"] = "not sliced (slice='off'): slice='auto' gets print time and filament from prusa-slicer"
    else:
        job["slicer"] = f"{PROGRAM} {program_version(PROGRAM)}" if sliced else INSTALL_HINT
    return job


@node(
    "io.export_print",
    version=6,
    inputs={
        "fragments": Fragments,
        "pins": Fragments | None,
        "gap": Record | None,
        "gap_before": Record | None,
        "deviation": Record | None,
        "pin_table": Table | None,
        "reference": Fragments | None,
        "removal": Table | None,
        "assembly": Record | None,
    },
    outputs={"files": Files, "print_job": Record},
    params=ExportPrintParams,
    libraries=("open3d-cpu", "bin:prusa-slicer"),
)
def export_print(
    *,
    fragments: Fragments,
    pins: Fragments | None,
    gap: Record | None,
    gap_before: Record | None,
    deviation: Record | None,
    pin_table: Table | None,
    reference: Fragments | None,
    params: ExportPrintParams,
    removal: Table | None = None,
    assembly: Record | None = None,
) -> dict:
    """fragments/<name>.stl (pins beside), assembly.3mf (assembled), plate.3mf (print plates), metrics.json.

    Every part is first read as print software reads its STL (float32 corners welded by position,
    ``geometry.mesh.readback``): zero-area facets are collapsed and the duplicate faces this leaves
    removed; a part that still is not one closed, manifold, outward body is a print problem; a part
    that reads as several shells is exported as ``<name>``, ``<name>_2``, ... and its shells under
    ``min_volume_mm3`` are dropped with a note (``print_readback.<name>``: repaired, dropped_mm3).
    The written STL and 3MF bytes are read back the same way and must pass.

    ``plate.3mf`` (``plate_2.3mf``, ... when a bed of ``bed_mm`` is full) holds every part turned to
    its print orientation (``geometry.printing.orientation``: the convex-hull face with least
    overhang and fracture surface facing down; the fracture zone is a fragment's faces within 1 mm
    of another fragment as assembled) and laid out ``spacing_mm`` apart; objects are named as in
    the report and coloured as in its 3D view. With ``slice`` auto and prusa-slicer on PATH every
    plate is sliced: ``print_job.plates[i]`` has file, parts, estimated_time_s, filament_mm,
    filament_cm3, filament_g (or the slicer's error line); without it ``print_job.slicer`` says how
    to install it. The ``print_job`` output is that record (metrics.json's ``print_job``), for
    report.html's Print job section. Given ``assembly`` (``{"sequence": [{"fragment", "direction_out",
    "onto", ...}]}``), assembly.json and ``metrics["assembly"]`` hold its plan with each step's ``pins``.

    metrics.json keys are documented in bonegraph.report.metrics (fragments.<name>.faces /
    watertight / volume_mm3, pairs.<a>|<b>.overlap_volume_before_mm3 ..., deviation.<name>.max_mm /
    rms_mm) plus ``print.<part>`` with the readiness numbers (``thin_regions``: centroid_mm, area_mm2,
    min_mm, new, pin_hole_rim), ``print_problems`` and ``print_notes`` (thin walls the ``reference``
    already had, matched by part name, and the thin lips of pin holes; a part without a reference
    counts every thin wall as new), and ``dropped``: the specks the ``removal`` (an
    ``overlap.remove.*`` report) left out (fragment, volume_mm3, inside_share, warning). A pair that
    report says is not clean and that still overlaps or lies nearer than its clearance by more than
    ``CLEARANCE_SLACK_MM`` is a print problem: parts that do not assemble.
    """
    from bonegraph_nodes.io_export import unique_file_names

    from bonegraph.artifacts import Mesh
    from bonegraph.artifacts.stl import write_binary_stl
    from bonegraph.geometry.mesh.readback import printable_shells
    from bonegraph.geometry.printing.fracture_faces import fracture_faces
    from bonegraph.geometry.printing.plates import plate_placements
    from bonegraph.io.threemf import threemf_bytes
    from bonegraph.report.metrics import collect_metrics
    from bonegraph.report.print_check import print_readiness
    from bonegraph.report.render import GREYS
    from bonegraph.report.viewer_scene import PIN_COLOR

    parts = list(fragments.items()) + (list(pins.items()) if pins is not None else [])
    clash = sorted(set(fragments.names) & set(pins.names if pins is not None else ()))
    if clash:
        raise InputDataError(f"io.export_print: pins and fragments share the names {clash}; rename one side")
    readiness, problems, notes, readback = {}, [], [], {}
    pin_surfaces = [(pin.vertices, pin.faces) for _, pin in pins.items()] if pins is not None else []
    colours = {name: GREYS[i % len(GREYS)] for i, name in enumerate(fragments.names)}  # as report.viewer_scene
    exported = []  # (name, mesh, colour, is a fragment)
    for name, mesh in parts:
        before = reference[name] if reference is not None and name in reference.names else None
        numbers, found, noted = print_readiness(
            name,
            mesh.vertices,
            mesh.faces,
            params.min_wall_mm,
            params.min_volume_mm3,
            (before.vertices, before.faces) if before is not None else None,
            params.min_thin_area_mm2,
            pin_surfaces if name in fragments.names else [],
        )
        readiness[name] = numbers
        problems += found
        notes += noted
        shells, read = printable_shells(name, mesh.vertices, mesh.faces, params.min_volume_mm3)
        problems += read["problems"]
        notes += [f"{name}: a shell of {v} mm³ that reads as a separate body is dropped (< min_volume_mm3 "
                  f"{params.min_volume_mm3})" for v in read["dropped_mm3"]]
        readback[name] = {"repaired": read["repaired"], "dropped_mm3": read["dropped_mm3"],
                          "parts": [shell for shell, _, _ in shells]}
        exported += [(shell, Mesh(v, f), colours.get(name, PIN_COLOR), name in fragments.names)
                     for shell, v, f in shells]
    problems += [
        f"{row['pair']}: the removal left this pair {row['warning'].split(';')[0]}"
        for row in (removal.rows if removal is not None else ())
        if "pair" in row and not row.get("passed", True) and _apart_less_than_asked(row)
    ]
    if problems and params.on_problem == "error":
        raise InputDataError(
            "io.export_print: not print-ready: "
            + "; ".join(problems)
            + " (or set on_problem='warn' to export anyway)"
        )
    paths = unique_file_names(Fragments.from_dict({n: m for n, m, _, _ in exported}), "fragments", ".stl")
    stems = {name: PurePosixPath(path).stem for name, path in paths.items()}
    metrics = collect_metrics(
        fragments,
        reference=reference,
        gap=gap.data if gap else None,
        gap_before=gap_before.data if gap_before else None,
        deviation=deviation.data if deviation else None,
        pins=list(pin_table.rows) if pin_table else None,
        assembly=assembly.data if assembly else None,
    )
    metrics["print"] = {stems.get(name, name): numbers for name, numbers in readiness.items()}
    metrics["print_problems"] = problems
    metrics["print_notes"] = notes
    metrics["print_readback"] = readback
    metrics["dropped"] = [
        {"fragment": row["dropped"], **{k: row[k] for k in ("volume_mm3", "inside_share", "warning")}}
        for row in (removal.rows if removal is not None else ())
        if "dropped" in row
    ]
    files = {paths[name]: write_binary_stl(mesh.vertices, mesh.faces) for name, mesh, _, _ in exported}
    named = [(stems[name], mesh, colour) for name, mesh, colour, _ in exported]
    files["assembly.3mf"] = threemf_bytes([(n, m.vertices, m.faces) for n, m, _ in named],
                                          colors=[c for _, _, c in named])
    zones = iter(fracture_faces([(m.vertices, m.faces) for _, m, _, is_fragment in exported if is_fragment]))
    try:
        plate, placements, orientation = plate_placements(
            [(m.vertices, m.faces) for _, m, _, _ in exported],
            [next(zones) if is_fragment else None for _, _, _, is_fragment in exported],
            params.bed_mm,
            params.spacing_mm,
        )
    except ValueError as error:  # "box i of [w, d] mm is larger than the bed ..."
        index = int(str(error).split()[1])
        raise InputDataError(
            f"io.export_print: part {named[index][0]} {str(error).split(' ', 2)[2]}; set bed_mm to a larger bed "
            "or cut the part"
        ) from None
    plates = plate_files(named, plate, placements)
    files.update(plates)
    read_back = read_back_problems(files)
    if read_back and params.on_problem == "error":
        raise InputDataError(f"io.export_print: the written files do not read back clean: {'; '.join(read_back)}"
                             " (or set on_problem='warn' to export anyway)")
    metrics["print_problems"] += read_back
    plate_names = list(plates)
    metrics["print_job"] = print_job(
        plates, {f: [named[i][0] for i in range(len(named)) if plate[i] == p] for p, f in enumerate(plate_names)},
        params.slice, params.bed_mm,
    )
    metrics["print_job"]["parts"] = {
        named[i][0]: {"plate": plate_names[plate[i]], **orientation[i]} for i in range(len(named))
    }
    if metrics["assembly"] is not None:
        plan = Record(metrics["assembly"]).data
        files["assembly.json"] = (json.dumps(plan, indent=2, sort_keys=True) + "\n").encode()
    files["metrics.json"] = (json.dumps(Record(metrics).data, indent=2, sort_keys=True) + "\n").encode()
    return {"files": Files(files), "print_job": Record(metrics["print_job"])}
