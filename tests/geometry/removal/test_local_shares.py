"""Local shares: a 0.9 mm plate pressed 0.17 mm into a block keeps its wall; the block gives up the overlap."""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.measure.wall_thickness import thin_regions
from bonegraph.geometry.removal.clearance_projection import project_pair
from bonegraph.geometry.removal.local_shares import local_shares
from bonegraph.geometry.removal.overlap_check import pair_check, passes_check
from bonegraph.geometry.removal.pair_setup import RemovalPair, pair_setup
from bonegraph.geometry.removal.split_choice import PairWalls, SplitRules, choose_split
from bonegraph.geometry.removal.time_limit import NO_DEADLINE
from overlap_cases import arrays

C, WALL = 0.2, 0.8


def plate_and_block():
    """A 0.9 mm plate (12 × 12 mm) and a 6 mm block pressed 0.17 mm into its face, both at 0.3 mm edges."""
    import manifold3d

    plate = manifold3d.Manifold.cube([0.9, 12.0, 12.0]).refine_to_length(0.3)
    block = manifold3d.Manifold.cube([6.0, 6.0, 6.0]).translate([0.9 - 0.17, 3.0, 3.0]).refine_to_length(0.3)
    return arrays(plate), arrays(block)


def new_thin_mm2(after: np.ndarray, mesh: tuple) -> float:
    return sum(r.area_mm2 for r in thin_regions(after, mesh[1], WALL, mesh) if r.new)


def test_the_plate_gives_up_nothing_where_its_wall_has_no_room_and_the_block_the_whole_overlap():
    plate, block = plate_and_block()
    setup = pair_setup(*plate, *block, C)
    share_plate, share_block = local_shares(setup, 0.5, WALL, C)
    assert np.all(share_plate[setup.region_a] == 0.0)  # 0.9 - 0.8 - SAFETY_MM leaves no room
    assert np.all(share_block[setup.region_b] == 1.0)
    even = project_pair(RemovalPair(*plate, *block, C, 0.5))
    local = project_pair(RemovalPair(*plate, *block, C, 0.5, WALL))
    assert new_thin_mm2(even.va, plate) > 50.0  # the even split shaves 0.185 mm off the 0.9 mm plate
    assert new_thin_mm2(local.va, plate) == 0.0 and np.array_equal(local.va, plate[0])
    assert local.converged and passes_check(pair_check(local.va, plate[1], local.vb, block[1], C), C)
    assert new_thin_mm2(local.vb, block) == 0.0


def test_a_split_of_zero_or_one_is_not_made_local():
    """A split of 0 or 1 names the fragment that keeps its shape: the walls do not change it."""
    plate, block = plate_and_block()
    held = project_pair(RemovalPair(*plate, *block, C, 1.0, WALL))
    assert np.array_equal(held.vb, block[0])


def facing_steps(b_thick_to: float = 10.0):
    """Two stepped slabs pressed 0.17 mm into each other, face to face (0.4 mm edges): A is 0.9 mm
    thick where B is 6 mm (y < 7) and 6.9 mm where B is 0.9 mm (y > ``b_thick_to``)."""
    import manifold3d

    def box(lo, hi):
        return manifold3d.Manifold.cube(list(np.subtract(hi, lo))).translate(list(lo))

    a = box([0, 0, 0], [0.9, 16, 8]) + box([-6, 7, 0], [0.9, 16, 8])
    b = box([0.73, 1.5, 1.5], [1.63, 14.5, 6.5]) + box([0.73, 1.5, 1.5], [6.73, b_thick_to, 6.5])
    return arrays(a.refine_to_length(0.4)), arrays(b.refine_to_length(0.4))


def projected(va, fa, vb, fb, share_a, names, deadline, local):
    """A pair method: the clearance projection, split locally off walls below ``WALL`` when ``local``."""
    result = project_pair(RemovalPair(va, fa, vb, fb, C, share_a, WALL if local else 0.0), deadline=deadline)
    return result.va, fa, result.vb, fb, {}


def test_choose_split_keeps_the_local_split_where_every_other_split_leaves_thin_walls():
    """The thin steps 3 mm apart: the even split and the whole overlap on the thicker side (A) each
    shave a 0.9 mm step; the local split gives each side's overlap to the other where its own step
    is thin, and leaves no thin wall."""
    a, b = facing_steps()
    thin = {}

    def measured(va, fa, vb, fb, share_a, names, deadline, local):
        result = projected(va, fa, vb, fb, share_a, names, deadline, local)
        thin[(share_a, local)] = new_thin_mm2(result[0], a) + new_thin_mm2(result[2], b)
        return result

    rules = SplitRules(min_wall_mm=WALL, clearance_mm=C, min_volume_share=0.5)
    kept = choose_split(measured, PairWalls(a, b, a, b), 0.5, ("a", "b"), NO_DEADLINE, rules, local_split=True)
    assert set(thin) == {(0.5, False), (1.0, False), (0.5, True)}
    assert thin[(0.5, False)] > 0 and thin[(1.0, False)] > 0 and thin[(0.5, True)] == 0
    assert kept.local and kept.split == 0.5 and kept.good()


def test_a_local_split_that_still_leaves_thin_walls_is_not_kept():
    """The thin steps 0.5 mm apart: within a wall's radius of both neither side has the room, and
    the local split too leaves thin walls there; the best of the others is kept."""
    a, b = facing_steps(b_thick_to=7.5)
    rules = SplitRules(min_wall_mm=WALL, clearance_mm=C, min_volume_share=0.5)
    kept = choose_split(projected, PairWalls(a, b, a, b), 0.5, ("a", "b"), NO_DEADLINE, rules, local_split=True)
    local = projected(*a, *b, 0.5, ("a", "b"), NO_DEADLINE, True)
    assert new_thin_mm2(local[0], a) + new_thin_mm2(local[2], b) > 0
    assert not kept.local and kept.thin_mm2 > 0
