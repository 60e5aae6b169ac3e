"""Test helper: fragments in their assembled pose with a known way (or no way) to put them together.

Closed manifold3d solids in mm, refined to ~1 mm edges so rays and contacts see the surfaces;
the print clearance between touching parts is ``GAP`` (0.2 mm). Each returns {name: (V, F)}.
- ``plane_cut``: a cylinder (r 8, h 40, axis z) cut by the plane z = 0: the upper part leaves along +z;
- ``hooked``: a plate on a block with a hook (a stem and a foot 4 x 11.6 x 2 mm) reaching under a
  lip of the block: the foot (92.8 mm³) is what locks the plate in;
- ``cup``: a cup holding a small slab at its bottom and a large plug above it: the slab is trapped
  until the plug is out, so it goes in first;
- ``dovetail``: a plate whose dovetail tenon sits in a groove of the block closed at both ends.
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
