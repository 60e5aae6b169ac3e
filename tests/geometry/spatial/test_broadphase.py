"""Cell-grid broadphase: exactly the overlapping face-box pairs, each once."""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.spatial.broadphase import candidate_pairs


def soup(rng, count, centre, spread, size):
    """Random triangle soup: (3 count, 3) vertices, (count, 3) faces."""
    corners = centre + rng.uniform(-spread, spread, (count, 1, 3)) + rng.uniform(-size, size, (count, 3, 3))
    return corners.reshape(-1, 3), np.arange(3 * count, dtype=np.int32).reshape(-1, 3)


def brute_pairs(va, fa, vb, fb, margin):
    ta, tb = va[fa], vb[fb]
    lo_a, hi_a = ta.min(axis=1) - margin / 2, ta.max(axis=1) + margin / 2
    lo_b, hi_b = tb.min(axis=1) - margin / 2, tb.max(axis=1) + margin / 2
    overlap = np.all((lo_a[:, None] <= hi_b[None]) & (lo_b[None] <= hi_a[:, None]), axis=2)
    return set(zip(*np.nonzero(overlap), strict=True))


def test_pairs_are_exactly_the_overlapping_boxes_once():
    rng = np.random.default_rng(1)
    va, fa = soup(rng, 900, np.zeros(3), 5.0, 0.6)
    vb, fb = soup(rng, 800, np.array([3.0, 1.0, 0.0]), 5.0, 0.9)
    for margin in (0.0, 0.3):
        found = candidate_pairs(va, fa, vb, fb, margin_mm=margin)
        as_set = set(map(tuple, found.pairs.tolist()))
        assert len(as_set) == len(found.pairs)  # no duplicates
        assert as_set == brute_pairs(va, fa, vb, fb, margin)
        assert found.faces_in_box_a < len(fa) and found.faces_in_box_b < len(fb)


def test_coarse_grid_cap_keeps_pairs_exact():
    rng = np.random.default_rng(2)
    va, fa = soup(rng, 300, np.zeros(3), 50.0, 0.2)
    vb, fb = soup(rng, 300, np.zeros(3), 50.0, 0.2)
    found = candidate_pairs(va, fa, vb, fb, cell_factor=0.01)
    assert int(np.prod(found.grid)) <= 1 << 24
    assert set(map(tuple, found.pairs.tolist())) == brute_pairs(va, fa, vb, fb, 0.0)


def test_disjoint_meshes_give_no_pairs():
    rng = np.random.default_rng(3)
    va, fa = soup(rng, 50, np.zeros(3), 1.0, 0.2)
    vb, fb = soup(rng, 50, np.array([10.0, 0.0, 0.0]), 1.0, 0.2)
    found = candidate_pairs(va, fa, vb, fb)
    assert found.pairs.shape == (0, 2)
    assert found.faces_in_box_a == 0
