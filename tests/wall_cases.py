"""Test helper: closed solids with walls of known thickness (manifold3d, mm), for the wall checks.

- ``cube_with_fin``: a 10 mm cube with a plate of ``fin_mm`` thickness standing 8 mm out of its
  +x face at mid-height, 8 mm wide (the thin wall: two 8 × 8 mm faces ``fin_mm`` apart, 128 mm²);
- ``plate_in_block``: a 10 × 10 × ``plate_mm`` plate sunk ``sunk_mm`` into the top of a
  20 × 20 × 6 mm block (a small fragment deep in its host).
Every solid is refined to edges of at most ``edge`` mm, so a wall has vertices inside it.
"""

from __future__ import annotations

import numpy as np

from overlap_cases import arrays


def cube_with_fin(fin_mm: float, edge: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """(V, F) of the cube [0, 10]³ united with the plate x ∈ [9, 18], y ∈ [1, 9], z centred on 5."""
    import manifold3d

    cube = manifold3d.Manifold.cube([10.0, 10.0, 10.0])
    fin = manifold3d.Manifold.cube([9.0, 8.0, fin_mm]).translate([9.0, 1.0, 5.0 - fin_mm / 2])
    return arrays((cube + fin).refine_to_length(edge))


def plate_in_block(plate_mm: float = 2.0, sunk_mm: float = 1.5, edge: float = 0.5):
    """(vb, fb, vp, fp): the block [-5, 15]² × [-6, 0] and the plate [0, 10]² × [−sunk, plate − sunk]."""
    import manifold3d

    block = manifold3d.Manifold.cube([20.0, 20.0, 6.0]).translate([-5.0, -5.0, -6.0])
    plate = manifold3d.Manifold.cube([10.0, 10.0, plate_mm]).translate([0.0, 0.0, -sunk_mm])
    return (*arrays(block.refine_to_length(edge)), *arrays(plate.refine_to_length(edge)))


def cube_with_slanted_hole(edge: float = 0.4):
    """(cube, drilled, pin) (V, F) each: the cube [0, 10]³, the same with a 2.2 mm hole entering its
    top face at 60° from the vertical (the hole's lip on the downhill side is a knife edge), and a
    2 mm pin in the hole."""
    import manifold3d

    cube = manifold3d.Manifold.cube([10.0, 10.0, 10.0])

    def rod(diameter: float):
        return manifold3d.Manifold.cylinder(8.0, diameter / 2, diameter / 2, 48).rotate([0.0, 60.0, 0.0]).translate(
            [5.0, 5.0, 6.0]
        )

    return arrays(cube.refine_to_length(edge)), arrays((cube - rod(2.2)).refine_to_length(edge)), arrays(rod(2.0))
