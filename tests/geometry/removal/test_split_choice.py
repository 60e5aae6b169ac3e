"""Which split and method a pair keeps: a small sphere sunk into a large one, with known answers."""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.mesh.topology import signed_volume
from bonegraph.geometry.removal.clearance_projection import project_pair
from bonegraph.geometry.removal.pair_setup import RemovalPair
from bonegraph.geometry.removal.split_choice import Fallback, PairWalls, SplitRules, choose_split
from bonegraph.geometry.removal.time_limit import NO_DEADLINE
from overlap_cases import arrays

C = 0.2


def sunk_sphere():
    """A 2 mm sphere sunk 1.5 mm into a 10 mm one (its overlap a third of its volume)."""
    import manifold3d

    host = arrays(manifold3d.Manifold.sphere(10.0, 128))
    small = arrays(manifold3d.Manifold.sphere(2.0, 48).translate([10.5, 0.0, 0.0]))
    return host, small


def projected(va, fa, vb, fb, share_a, names, deadline, local=False):
    result = project_pair(RemovalPair(va, fa, vb, fb, C, share_a, 0.8 if local else 0.0), deadline=deadline)
    return result.va, fa, result.vb, fb, {"converged": result.converged}


def test_a_split_that_crushes_the_small_fragment_goes_whole_to_the_thicker_side():
    """Halving the overlap takes more than a tenth of the small sphere (min_volume_share 0.9): the
    host, the thicker side, takes the whole overlap (split 0: the small sphere keeps every vertex)."""
    host, small = sunk_sphere()
    rules = SplitRules(min_wall_mm=0.8, clearance_mm=C, min_volume_share=0.9)
    halved = projected(*host, *small, 0.5, ("host", "small"), NO_DEADLINE)
    assert signed_volume(*halved[2:4]) < 0.9 * signed_volume(*small)
    walls = PairWalls(host, small, host, small)
    assert walls.median_wall(0) > walls.median_wall(1)
    kept = choose_split(projected, walls, 0.5, ("host", "small"), NO_DEADLINE, rules)
    assert kept.split == 0.0 and kept.clean and not kept.crushed
    assert np.array_equal(kept.result[2], small[0])


def test_a_split_that_keeps_both_parts_is_kept_as_asked():
    host, small = sunk_sphere()
    rules = SplitRules(min_wall_mm=0.0, clearance_mm=C, min_volume_share=0.5)
    kept = choose_split(projected, PairWalls(host, small, host, small), 0.5, ("host", "small"), NO_DEADLINE, rules)
    assert kept.split == 0.5 and kept.clean and not kept.crushed and kept.thin_mm2 == 0.0
    assert not np.array_equal(kept.result[0], host[0]) and not np.array_equal(kept.result[2], small[0])


def test_a_fallback_replaces_a_crushing_method_only_where_it_keeps_both_parts():
    """A method that may only halve the overlap (a split of 0.5 asked for every share) crushes the
    small sphere whatever the split; the fallback (the projection proper) is kept instead."""
    host, small = sunk_sphere()
    rules = SplitRules(min_wall_mm=0.0, clearance_mm=C, min_volume_share=0.9)

    def halving(va, fa, vb, fb, share_a, names, deadline, local):
        return projected(va, fa, vb, fb, 0.5, names, deadline)

    walls = PairWalls(host, small, host, small)
    alone = choose_split(halving, walls, 0.5, ("host", "small"), NO_DEADLINE, rules)
    assert alone.crushed
    kept = choose_split(halving, walls, 0.5, ("host", "small"), NO_DEADLINE, rules, (Fallback(projected),))
    assert not kept.crushed and kept.clean and kept.split == 0.0


def test_another_split_must_leave_clearly_less_thin_area_to_move_the_whole_overlap():
    """Clean, uncrushed results: 8.6 mm² newly thin does not beat 9.1 (the shallow femur: moving the
    whole overlap for that cost deviation), 17.1 beats 22.1; an unclean one never beats a clean one."""
    from bonegraph.geometry.removal.split_choice import Judged

    rules = SplitRules(min_wall_mm=0.8, clearance_mm=C, min_volume_share=0.5)
    clean = {"overlap_volume_mm3": 0.0, "inside_vertices_a": 0, "inside_vertices_b": 0, "min_surface_gap_mm": C}
    unclean = {**clean, "overlap_volume_mm3": 0.5, "min_surface_gap_mm": 0.0}

    def judged(thin, check=clean):
        return Judged((), 0.5, thin, 0.9, check, rules)

    assert not judged(9.06).beaten_by(judged(8.64))
    assert judged(22.1).beaten_by(judged(17.07))
    assert not judged(22.1).beaten_by(judged(0.0, unclean))
    assert judged(1.0, unclean).beaten_by(judged(30.0))


def test_a_local_split_is_kept_only_without_thin_walls_and_without_taking_more_volume():
    """sunk_104375 by the Boolean: the local split left no thin wall but kept 50.8 % of the sunk
    fragment, where the best other split kept 96 % and left a lip the trim takes: not kept."""
    from bonegraph.geometry.removal.split_choice import Judged

    rules = SplitRules(min_wall_mm=0.8, clearance_mm=C, min_volume_share=0.5)
    clean = {"overlap_volume_mm3": 0.0, "inside_vertices_a": 0, "inside_vertices_b": 0, "min_surface_gap_mm": C}
    best = Judged((), 1.0, 3.3, 0.96, clean, rules)
    assert not Judged((), 0.5, 0.0, 0.508, clean, rules).replaces(best)
    assert Judged((), 0.5, 0.0, 0.955, clean, rules).replaces(best)
    assert not Judged((), 0.5, 0.1, 0.99, clean, rules).replaces(best)
