"""imaging/phantom.py: determinism, HU classes, ground-truth poses, volumes and landmark pairs."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage

from bonegraph.imaging.phantom import FLARE, draw_fracture, render_phantom


@pytest.fixture(scope="module")
def phantom():
    return render_phantom(seed=5, n_fragments=3)


def test_same_seed_same_phantom_other_seed_other_phantom(phantom):
    again = render_phantom(seed=5, n_fragments=3)
    np.testing.assert_array_equal(again.voxels, phantom.voxels)
    other = render_phantom(seed=6, n_fragments=3)
    assert other.voxels.shape != phantom.voxels.shape or not np.array_equal(other.voxels, phantom.voxels)


def test_hu_classes(phantom):
    labels, hu = phantom.labels, phantom.voxels.astype(np.float64)
    deep = ndimage.binary_erosion(labels > 0, iterations=8)
    cortex = (labels > 0) & ~ndimage.binary_erosion(labels > 0, iterations=2)
    cortex &= ndimage.binary_erosion(labels > 0, iterations=1)
    assert 1200 <= np.median(hu[cortex]) <= 1800
    assert 150 <= np.median(hu[deep]) <= 400
    assert (hu[deep] < 100).mean() > 0.005                          # marrow pores exist
    far = ndimage.distance_transform_edt(labels == 0) > 8
    assert np.median(hu[far & (hu > -500)]) == pytest.approx(40, abs=5)    # soft tissue
    assert np.median(hu[far & (hu < -500)]) == pytest.approx(-1000, abs=5)  # air
    assert phantom.voxels.dtype == np.int16


@pytest.mark.parametrize("n", [2, 4])
def test_fragments_volumes_and_separation(n):
    ph = render_phantom(seed=11, n_fragments=n, gap_mm=3.0)
    counts = np.bincount(ph.labels.ravel(), minlength=n + 1)[1:] * float(np.prod(ph.spacing_mm))
    assert len(ph.poses) == n and np.count_nonzero(counts) == n
    for k in range(1, n + 1):
        assert counts[k - 1] == pytest.approx(ph.volumes_mm3[f"fragment_{k}"], rel=0.01)
    assert max(ph.volumes_mm3, key=ph.volumes_mm3.get) == "fragment_1"
    np.testing.assert_array_equal(ph.poses["fragment_1"], np.eye(4))
    for k in range(2, n + 1):
        pose = ph.poses[f"fragment_{k}"]
        assert not np.allclose(pose, np.eye(4))
        np.testing.assert_allclose(pose[:3, :3] @ pose[:3, :3].T, np.eye(3), atol=1e-12)
    # neighbours never touch: every fragment is > 2 mm from every other
    for k in range(1, n + 1):
        distance = ndimage.distance_transform_edt(ph.labels != k, sampling=ph.spacing_mm)
        others = (ph.labels > 0) & (ph.labels != k)
        assert distance[others].min() > 2.0


def test_landmark_pairs_are_one_anatomical_point(phantom):
    pairs: dict[str, list] = {}
    for name, points in phantom.landmarks.items():
        inverse = np.linalg.inv(phantom.poses[name])
        for label, p in points.items():
            pairs.setdefault(label, []).append(inverse[:3, :3] @ np.asarray(p) + inverse[:3, 3])
    assert len(pairs) == 4 * 2
    for seen in pairs.values():
        assert len(seen) == 2
        np.testing.assert_allclose(seen[0], seen[1], atol=1e-9)
    # points on fragment_k are its displaced positions: they lie on fragment k's voxels
    index_of = np.linalg.inv(np.c_[np.r_[phantom.direction * phantom.spacing_mm, [[0, 0, 0]]],
                                   [*phantom.origin_mm, 1]])
    for name, points in phantom.landmarks.items():
        xyz = np.array(list(points.values()))
        idx = np.rint(xyz @ index_of[:3, :3].T + index_of[:3, 3]).astype(int)
        window = [phantom.labels[tuple(i + d)] for i in idx for d in np.ndindex(3, 3, 3)]
        assert int(name.split("_")[1]) in window


def test_landmark_noise():
    clean = render_phantom(seed=2, n_fragments=2, landmark_noise_mm=0.0)
    noisy = render_phantom(seed=2, n_fragments=2, landmark_noise_mm=0.5)
    a = np.array([p for f in clean.landmarks.values() for p in f.values()])
    b = np.array([p for f in noisy.landmarks.values() for p in f.values()])
    assert 0.1 < np.std(a - b) < 1.0


def test_shape_too_small_is_refused():
    with pytest.raises(ValueError, match="enlarge shape"):
        render_phantom(seed=0, shape=(60, 40, 40))


def test_cuts_stay_inside_the_bone_length():
    model = draw_fracture(3, 4, 60.0, 11.0, 2.5, 3.0)
    assert np.all(np.diff(model.cut_levels) > 8.0)
    assert np.abs(model.cut_levels).max() < 30.0 - 11.0 * (1 + FLARE) * 0.5
