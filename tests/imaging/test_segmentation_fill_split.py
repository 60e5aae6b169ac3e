"""imaging/segmentation.py, fill_internal.py, fragments.py, crop.py on small shapes with known answers."""

from __future__ import annotations

import numpy as np
import pytest

from bonegraph.imaging.crop import box_around, box_from_mm, shifted_origin
from bonegraph.imaging.fill_internal import closing, fill_internal
from bonegraph.imaging.fragments import connected_fragments, fragments_from_labels, watershed_fragments
from bonegraph.imaging.segmentation import multi_region, otsu_thresholds, threshold

SPACING = np.array([0.5, 0.5, 0.5])


def ball(shape, centre, radius_vox):
    grid = np.indices(shape).transpose(1, 2, 3, 0)
    return np.linalg.norm(grid - np.asarray(centre), axis=-1) <= radius_vox


def test_threshold_window():
    hu = np.array([[[-1000, 199, 200, 1500, 3000]]], dtype=np.int16)
    assert threshold(hu).tolist() == [[[False, False, True, True, True]]]
    assert threshold(hu, 200, 2000).tolist() == [[[False, False, True, True, False]]]


def test_otsu_separates_three_tissue_classes():
    rng = np.random.default_rng(0)
    hu = np.concatenate([rng.normal(-1000, 20, 5000), rng.normal(40, 20, 5000), rng.normal(1400, 60, 2000)])
    bounds = otsu_thresholds(hu.reshape(1, 1, -1).astype(np.int16), classes=3)
    assert -960 < bounds[0] < -40 and 100 < bounds[1] < 1200
    single = otsu_thresholds(hu[5000:].reshape(1, 1, -1), classes=2)
    assert 100 < single[0] < 1300
    classes = multi_region(hu.reshape(1, 1, -1), bounds)
    assert np.bincount(classes.ravel()).tolist() == pytest.approx([5000, 5000, 2000], abs=5)


def test_fill_internal_closes_a_porous_shell_into_a_solid_ball():
    outer = ball((40, 40, 40), (20, 20, 20), 15)
    shell = outer & ~ball((40, 40, 40), (20, 20, 20), 11)
    pores = np.zeros_like(shell)
    pores[20, 24, 6:10] = True            # a 1-voxel channel through the cortex into the cavity
    pores[6:8, 19:21, 19:21] = True       # a 1 mm pit in the surface
    mask = shell & ~pores
    filled = fill_internal(mask, SPACING, closing_mm=1.0)
    assert filled[ball((40, 40, 40), (20, 20, 20), 14)].all()   # cavity, channel and pit are filled
    assert (outer & ~filled).sum() <= 2                         # up to the pores' outermost voxels
    extra = filled & ~outer                                 # closing may round off staircase notches
    assert extra.sum() < 0.01 * outer.sum()
    assert not (extra & ~ball((40, 40, 40), (20, 20, 20), 16)).any()
    assert not fill_internal(mask, SPACING, closing_mm=0.0)[20, 20, 20]   # channel open: no fill


def test_closing_merges_only_gaps_below_twice_the_radius():
    a = np.zeros((10, 10, 30), bool)
    a[2:8, 2:8, 2:10] = True
    near, far = a.copy(), a.copy()
    near[2:8, 2:8, 13:20] = True          # gap of 3 voxels = 1.5 mm
    far[2:8, 2:8, 15:22] = True           # gap of 5 voxels = 2.5 mm
    assert closing(near, SPACING, 1.0)[5, 5, 11]
    assert not closing(far, SPACING, 1.0)[5, 5, 12]


def test_connected_fragments_by_volume_and_minimum():
    mask = np.zeros((20, 20, 20), bool)
    mask[1:5, 1:5, 1:5] = True            # 64 voxels = 8 mm3
    mask[8:18, 8:18, 8:18] = True         # 1000 voxels
    mask[1, 18, 18] = True                # a speck
    labels = connected_fragments(mask, SPACING, min_volume_mm3=1.0)
    assert labels[10, 10, 10] == 1 and labels[2, 2, 2] == 2 and labels[1, 18, 18] == 0
    assert labels.max() == 2


def test_corner_contact_separates_under_face_connectivity():
    mask = np.zeros((6, 6, 6), bool)
    mask[0:3, 0:3, 0:3] = True
    mask[3:6, 3:6, 3:6] = True
    assert connected_fragments(mask, SPACING, 0.0, connectivity=1).max() == 2
    assert connected_fragments(mask, SPACING, 0.0, connectivity=3).max() == 1


def test_watershed_cuts_a_thin_neck():
    shape = (30, 30, 60)
    mask = ball(shape, (15, 15, 15), 10) | ball(shape, (15, 15, 44), 8)
    mask[14:16, 14:16, 20:40] = True      # 1 mm neck
    assert connected_fragments(mask, SPACING, 0.0).max() == 1
    labels = watershed_fragments(mask, SPACING, min_volume_mm3=10.0, neck_mm=1.0)
    assert labels.max() == 2
    assert labels[15, 15, 15] == 1 and labels[15, 15, 44] == 2
    assert np.array_equal(labels > 0, mask)


def test_labels_keep_their_numbers_and_drop_small_ones():
    labels = np.zeros((10, 10, 10), np.uint8)
    labels[:5] = 1
    labels[5:, :5] = 3                    # label 2 skipped upstream
    labels[9, 9, 9] = 4
    out = fragments_from_labels(labels, SPACING, min_volume_mm3=1.0)
    assert sorted(np.unique(out)) == [0, 1, 3]


def test_crop_boxes():
    mask = np.zeros((10, 20, 30), bool)
    mask[3:5, 6:9, 10:20] = True
    box = box_around(mask, np.array([1.0, 1.0, 1.0]), 2.0)
    assert box == (slice(1, 7), slice(4, 11), slice(8, 22))
    affine = np.eye(4)
    affine[:3, 3] = [100.0, 0.0, 0.0]
    assert box_from_mm(mask.shape, affine, np.array([101.0, 2.0, 3.0]), np.array([103.5, 5.0, 40.0])) == (
        slice(1, 4), slice(2, 6), slice(3, 30))
    origin = shifted_origin(np.zeros(3), np.eye(3), np.array([2.0, 1.0, 0.5]), box)
    np.testing.assert_allclose(origin, [2.0, 4.0, 4.0])
    with pytest.raises(ValueError, match="does not overlap"):
        box_from_mm(mask.shape, affine, np.array([0.0, 0, 0]), np.array([1.0, 1, 1]))


@pytest.mark.parametrize("radius_mm", [0.6, 1.0, 1.6])
def test_structuring_element_and_distance_transform_closings_agree(radius_mm, monkeypatch):
    from bonegraph.imaging import fill_internal as module

    rng = np.random.default_rng(1)
    mask = ndimage_blobs(rng)
    spacing = np.array([0.8, 0.5, 0.4])
    small = closing(mask, spacing, radius_mm)
    monkeypatch.setattr(module, "SMALL_BALL_VOXELS", 0)
    assert np.array_equal(small, closing(mask, spacing, radius_mm))


def ndimage_blobs(rng) -> np.ndarray:
    from scipy import ndimage

    noise = ndimage.gaussian_filter(rng.normal(size=(30, 40, 40)), 2.0)
    return noise > 0.02
