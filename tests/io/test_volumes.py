"""io/volumes.py: NIfTI and NRRD affines onto the LPS grid; the real FracSegNet crops."""

from __future__ import annotations

import nibabel
import nrrd
import numpy as np
import pytest

from bonegraph.errors import InputFileError
from bonegraph.io.volumes import read_volume_file


def ras_affine() -> np.ndarray:
    affine = np.eye(4)
    affine[:3, :3] = np.diag([0.7, 0.8, 1.5])
    affine[:3, 3] = [-50.0, 20.0, 100.0]
    return affine


def test_nifti_ras_affine_becomes_lps(tmp_path):
    data = np.arange(4 * 5 * 6, dtype=np.int16).reshape(4, 5, 6)
    nibabel.save(nibabel.Nifti1Image(data, ras_affine()), tmp_path / "ct.nii.gz")
    array, spacing, origin, direction = read_volume_file(tmp_path / "ct.nii.gz")
    np.testing.assert_array_equal(array, data)
    np.testing.assert_allclose(spacing, [0.7, 0.8, 1.5])
    np.testing.assert_allclose(origin, [50.0, -20.0, 100.0])
    np.testing.assert_allclose(direction, np.diag([-1.0, -1.0, 1.0]))


def test_nrrd_in_ras_and_lps_space(tmp_path):
    data = np.random.default_rng(0).integers(0, 5, (3, 4, 5)).astype(np.uint8)
    header = {"space": "right-anterior-superior", "space directions": np.diag([0.5, 0.6, 2.0]),
              "space origin": np.array([1.0, 2.0, 3.0])}
    nrrd.write(str(tmp_path / "a.nrrd"), data, header)
    array, spacing, origin, direction = read_volume_file(tmp_path / "a.nrrd")
    np.testing.assert_array_equal(array, data)
    np.testing.assert_allclose(spacing, [0.5, 0.6, 2.0])
    np.testing.assert_allclose(origin, [-1.0, -2.0, 3.0])
    np.testing.assert_allclose(direction, np.diag([-1.0, -1.0, 1.0]))
    header["space"] = "left-posterior-superior"
    nrrd.write(str(tmp_path / "b.nrrd"), data, header)
    np.testing.assert_allclose(read_volume_file(tmp_path / "b.nrrd")[2], [1.0, 2.0, 3.0])


def test_sheared_and_unknown_files_are_refused(tmp_path):
    affine = ras_affine()
    affine[0, 1] = 0.3
    nibabel.save(nibabel.Nifti1Image(np.zeros((3, 3, 3), np.int16), affine), tmp_path / "s.nii")
    with pytest.raises(InputFileError, match="sheared"):
        read_volume_file(tmp_path / "s.nii")
    (tmp_path / "x.mha").write_text("ObjectType = Image")
    with pytest.raises(InputFileError, match="unknown volume format"):
        read_volume_file(tmp_path / "x.mha")
    (tmp_path / "bad.nii.gz").write_bytes(b"not gzip")
    with pytest.raises(InputFileError, match="cannot read"):
        read_volume_file(tmp_path / "bad.nii.gz")


@pytest.mark.shared_data
def test_fracsegnet_crop_and_labels(shared_data):
    folder = shared_data / "fracsegnet_pelvic_fracture_ct" / "002"
    ct, spacing, origin, direction = read_volume_file(folder / "002_LI.nii.gz")
    labels, l_spacing, l_origin, _ = read_volume_file(folder / "002_LI_mask.nii.gz")
    assert ct.shape == labels.shape == (512, 363, 339)
    np.testing.assert_allclose(spacing, [0.748, 0.748, 0.8], atol=1e-3)
    np.testing.assert_allclose(direction, np.diag([-1.0, -1.0, 1.0]), atol=1e-6)   # RAS file
    np.testing.assert_allclose(l_origin, origin)
    assert (ct.min(), ct.max()) == (-80, 1484)
    assert sorted(np.unique(labels)) == [0, 1, 2, 3]
    volumes_cm3 = np.bincount(labels.ravel())[1:] * np.prod(spacing) / 1000
    np.testing.assert_allclose(volumes_cm3, [183.4, 23.8, 54.8], atol=0.1)
