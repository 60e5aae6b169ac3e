"""Test helper: fragments in their assembled pose with a known way (or no way) to put them together.

Closed manifold3d solids in mm, refined to ~1 mm edges so rays and contacts see the surfaces;
the print clearance between touching parts is ``GAP`` (0.2 mm). Each returns {name: (V, F)}.
- ``plane_cut``: a cylinder (r 8, h 40, axis z) cut by the plane z = 0: the upper part leaves along +z;
- ``hooked``: a plate on a block with a hook (a stem and a foot 4 x 11.6 x 2 mm) reaching under a
  lip of the block: the foot (92.8 mm³) is what locks the plate in, or the lip above it
  (``lip_over_foot_mm3``);
- ``cup``: a cup holding a small slab at its bottom and a large plug above it: the slab is trapped
  until the plug is out, so it goes in first;
- ``dovetail``: a plate whose dovetail tenon sits in a groove of the block closed at both ends;
- ``corner``: a block resting on the floor and against the wall of an L-shaped base: its contacts
  face down and sideways, so one slide direction between them serves both (and all its pins).

``slides_out_freely`` is the independent check: manifold3d intersections along the path.
"""

from __future__ import annotations

import numpy as np

GAP = 0.2
EDGE = 1.0
FOOT_MM3 = 4.0 * 11.6 * 2.0


def arrays(solid) -> tuple[np.ndarray, np.ndarray]:
    mesh = solid.refine_to_length(EDGE).to_mesh64()
    return np.asarray(mesh.vert_properties)[:, :3].copy(), np.asarray(mesh.tri_verts).astype(np.int32)


def box(lo, hi):
    import manifold3d

    lo, hi = np.asarray(lo, float), np.asarray(hi, float)
    return manifold3d.Manifold.cube(tuple(hi - lo)).translate(tuple(lo))


def grown(lo, hi, by=GAP):
    return box(np.asarray(lo, float) - by, np.asarray(hi, float) + by)


def plane_cut():
    import manifold3d

    cylinder = manifold3d.Manifold.cylinder(40.0, 8.0, 8.0, 64, True)
    lower = cylinder ^ box([-10, -10, -30], [10, 10, 0])
    upper = cylinder ^ box([-10, -10, GAP], [10, 10, 30])
    return {"lower": arrays(lower), "upper": arrays(upper)}


def lip_over_foot_mm3(clearance_mm: float) -> float:
    """mm³ of the block's lip (x from the stem's cavity at 14.2, z 7.2-10) that the foot, grown by
    ``clearance_mm`` (< GAP), sweeps through going up."""
    return (18.0 + clearance_mm - 14.2) * (11.6 + 2 * clearance_mm) * (10.0 - 7.0 - GAP)


def hooked():
    stem, foot = ([10, 4.2, 5], [14, 15.8, 10.2]), ([14, 4.2, 5], [18, 15.8, 7])
    block = box([0, 0, 0], [30, 20, 10]) - grown(*stem) - grown(*foot)
    plate = box([0, 0, 10 + GAP], [30, 20, 15]) + box(*stem) + box(*foot)
    return {"block": arrays(block), "plate": arrays(plate)}


def cup():
    cup_solid = box([0, 0, 0], [30, 30, 30]) - box([5, 5, 5], [25, 25, 31])
    slab = box([5 + GAP, 5 + GAP, 5 + GAP], [25 - GAP, 25 - GAP, 10])
    plug = box([5 + GAP, 5 + GAP, 10 + GAP], [25 - GAP, 25 - GAP, 30])
    return {"cup": arrays(cup_solid), "slab": arrays(slab), "plug": arrays(plug)}


def _tenon(by: float):
    import manifold3d

    corners = [[x, y, z] for (x, z) in ((10 - by, 4 - by), (20 + by, 4 - by), (12 - by, 10.2), (18 + by, 10.2))
               for y in (5 - by, 15 + by)]
    return manifold3d.Manifold.hull_points(corners)


def dovetail():
    block = box([0, 0, 0], [30, 20, 10]) - _tenon(GAP)
    plate = box([0, 0, 10 + GAP], [30, 20, 15]) + _tenon(0.0)
    return {"block": arrays(block), "plate": arrays(plate)}


def corner():
    base = box([0, 0, 0], [30, 20, 10]) + box([0, 0, 10], [8, 20, 30])
    block = box([8 + GAP, 0, 10 + GAP], [28, 20, 25])
    return {"base": arrays(base), "block": arrays(block)}


def solid(mesh):
    import manifold3d

    vertices, faces = mesh
    return manifold3d.Manifold(manifold3d.Mesh(vert_properties=vertices.astype(np.float32),
                                               tri_verts=faces.astype(np.uint32)))


def slides_out_freely(moving, fixed: list, direction: np.ndarray, step_mm: float = 0.1) -> bool:
    """Whether ``moving`` (V, F) slides along ``direction`` until clear of ``fixed`` [(V, F)] without
    any intersection above 0.001 mm³ (manifold3d, independent of the planner's kernels)."""
    start = float((moving[0] @ direction).min())
    clear = max(float((v @ direction).max()) for v, _ in fixed) - start
    body, others = solid(moving), [solid(mesh) for mesh in fixed]
    for t in np.arange(step_mm, clear + step_mm, step_mm):
        moved = body.translate(tuple(float(x) for x in t * direction))
        if max((moved ^ other).volume() for other in others) > 1e-3:
            return False
    return True


def exported_plan_problems(out) -> list[str]:
    """What keeps the exported parts of a print folder ``out`` (OUT/assembly.json and
    OUT/fragments/<name>.stl, read back by trimesh as a slicer welds them) from coming apart along
    the plan: each fragment, last placed first, slid along its ``direction_out`` out of the ones
    placed before it (``slides_out_freely``)."""
    import json
    from pathlib import Path

    import trimesh

    out = Path(out)
    sequence = json.loads((out / "assembly.json").read_text())["sequence"]
    meshes = {}
    for step in sequence:
        mesh = trimesh.load(out / "fragments" / f"{step['fragment']}.stl", process=True)
        meshes[step["fragment"]] = (np.asarray(mesh.vertices, dtype=np.float64), np.asarray(mesh.faces))
    problems = []
    for i, step in enumerate(sequence[1:], 1):
        earlier = [meshes[s["fragment"]] for s in sequence[:i]]
        if not slides_out_freely(meshes[step["fragment"]], earlier, np.asarray(step["direction_out"])):
            problems.append(f"{step['fragment']} meets a part placed before it along its direction_out")
    return problems
