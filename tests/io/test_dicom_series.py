"""io/dicom_series.py: ordering, geometry, robustness and de-identification of the series reader."""

from __future__ import annotations

import io
import json
from pathlib import Path

import numpy as np
import pydicom
import pytest

from bonegraph.errors import InputDataError, InputFileError
from bonegraph.io.dicom_series import read_dicom_series
from bonegraph.io.dicom_writer import write_ct_series

SPACING = np.array([1.25, 0.5, 0.75])
ORIGIN = np.array([-10.0, 20.5, -300.0])
DIRECTION = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])


@pytest.fixture()
def voxels() -> np.ndarray:
    rng = np.random.default_rng(7)
    return rng.integers(-1024, 3000, size=(9, 12, 10)).astype(np.int16)


def write(folder: Path, files: dict[str, bytes]) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    for name, content in files.items():
        (folder / name).write_bytes(content)
    return sorted(folder.iterdir())


def edit(path: Path, **tags) -> None:
    ds = pydicom.dcmread(path)
    for key, value in tags.items():
        setattr(ds, key, value)
    ds.save_as(path)


def series(voxels, seed=0):
    return write_ct_series(voxels, SPACING, ORIGIN, DIRECTION, seed=seed)


def test_round_trip_is_exact(tmp_path, voxels):
    volume = read_dicom_series(write(tmp_path, series(voxels)))
    np.testing.assert_array_equal(volume.voxels, voxels)
    np.testing.assert_allclose(volume.spacing_mm, SPACING, atol=1e-9)
    np.testing.assert_allclose(volume.origin_mm, ORIGIN, atol=1e-9)
    np.testing.assert_allclose(volume.direction, DIRECTION, atol=1e-12)
    assert volume.metadata["notes"] == []


def test_order_comes_from_positions_not_names_or_instance_numbers(tmp_path, voxels):
    files = series(voxels)
    renamed = {f"img{(len(files) - i) * 7 % 11}_{i}.dcm": b for i, b in enumerate(files.values())}
    paths = write(tmp_path, renamed)
    for path in paths:
        edit(path, InstanceNumber=1)
    volume = read_dicom_series(paths[::-1])
    np.testing.assert_array_equal(volume.voxels, voxels)


def test_metadata_keeps_no_patient_data(tmp_path, voxels):
    paths = write(tmp_path, series(voxels))
    for path in paths:
        edit(path, PatientName="Doe^Jane", PatientID="123-45", PatientBirthDate="19700101",
             InstitutionName="General Hospital", PatientAddress="1 Main St", StudyDate="20240101")
    volume = read_dicom_series(paths)
    text = json.dumps(volume.to_payload()[0])
    for secret in ("Doe", "123-45", "19700101", "General", "Main St", "20240101", "PHANTOM"):
        assert secret not in text
    assert volume.metadata["Modality"] == "CT"


def test_unreadable_files_are_skipped_and_reported(tmp_path, voxels):
    paths = write(tmp_path, series(voxels))
    (tmp_path / "notes.txt").write_text("not dicom")
    (tmp_path / "broken.dcm").write_bytes(b"\0" * 200)
    volume = read_dicom_series(sorted(tmp_path.iterdir()))
    np.testing.assert_array_equal(volume.voxels, voxels)
    assert any("skipped 2 file(s)" in n for n in volume.metadata["notes"])
    assert len(paths) == len(voxels)


def test_folder_without_dicom_is_a_one_line_input_error(tmp_path):
    (tmp_path / "a.txt").write_text("hello")
    with pytest.raises(InputFileError, match="no DICOM image"):
        read_dicom_series([tmp_path / "a.txt"])


def test_missing_slice_is_refused_or_resampled_on_request(tmp_path, voxels):
    paths = write(tmp_path, series(voxels))
    paths[4].unlink()
    paths = paths[:4] + paths[5:]
    with pytest.raises(InputDataError, match="missing slice"):
        read_dicom_series(paths)
    volume = read_dicom_series(paths, spacing="resample")
    assert volume.shape == voxels.shape
    np.testing.assert_allclose(volume.voxels[4], (voxels[3].astype(np.float32) + voxels[5]) / 2, atol=1e-3)
    np.testing.assert_array_equal(volume.voxels[3], voxels[3])
    assert any("missing" in n and "resampled" in n for n in volume.metadata["notes"])


def test_non_uniform_spacing_is_refused(tmp_path, voxels):
    paths = write(tmp_path, series(voxels))
    ds = pydicom.dcmread(paths[-1])
    position = [float(x) for x in ds.ImagePositionPatient]
    edit(paths[-1], ImagePositionPatient=[position[0], position[1], position[2] + 0.3])
    with pytest.raises(InputDataError, match="non-uniform slice spacing"):
        read_dicom_series(paths)


def test_duplicate_positions(tmp_path, voxels):
    paths = write(tmp_path, series(voxels))
    copy = tmp_path / "copy.dcm"
    copy.write_bytes(paths[2].read_bytes())
    edit(copy, SOPInstanceUID=pydicom.uid.generate_uid())
    with pytest.raises(InputDataError, match="share a position"):
        read_dicom_series([*paths, copy])
    volume = read_dicom_series([*paths, copy], duplicates="keep_first")
    np.testing.assert_array_equal(volume.voxels, voxels)


def test_gantry_tilt_is_refused_or_sheared(tmp_path, voxels):
    paths = write(tmp_path, series(voxels))
    for path in paths:
        ds = pydicom.dcmread(path)
        x, y, z = (float(v) for v in ds.ImagePositionPatient)
        edit(path, ImagePositionPatient=[x, y + 0.2 * (z - ORIGIN[2]), z])  # ~11 deg
    with pytest.raises(InputDataError, match="gantry tilt of 11.3"):
        read_dicom_series(paths)
    volume = read_dicom_series(paths, tilt="resample")
    assert volume.metadata["gantry_tilt_deg"] == pytest.approx(11.31, abs=0.01)
    np.testing.assert_allclose(volume.origin_mm, ORIGIN, atol=1e-9)
    np.testing.assert_array_equal(volume.voxels[0], voxels[0])


def test_several_series_take_the_ct_with_most_slices(tmp_path, voxels):
    big = write(tmp_path / "a", series(voxels, seed=1))
    small = write(tmp_path / "b", series(voxels[:4], seed=2))
    volume = read_dicom_series(big + small)
    assert volume.shape == voxels.shape
    assert any("2 series found" in n for n in volume.metadata["notes"])
    uid = str(pydicom.dcmread(small[0]).SeriesInstanceUID)
    assert read_dicom_series(big + small, series_uid=uid).shape == (4, 12, 10)
    with pytest.raises(InputDataError, match="series_uid"):
        read_dicom_series(big, series_uid="1.2.3")


def test_no_ct_series_is_refused(tmp_path, voxels):
    paths = write(tmp_path, series(voxels))
    for path in paths:
        edit(path, Modality="MR")
    with pytest.raises(InputDataError, match="no CT series"):
        read_dicom_series(paths)


def test_blank_uids_group_by_frame_of_reference_and_folder(tmp_path, voxels):
    paths = write(tmp_path / "one", series(voxels, seed=3))
    for path in paths:
        edit(path, SeriesInstanceUID="", SOPInstanceUID="", StudyInstanceUID="")
    volume = read_dicom_series(paths)
    np.testing.assert_array_equal(volume.voxels, voxels)


def test_localizer_and_other_sizes_are_dropped(tmp_path, voxels):
    paths = write(tmp_path, series(voxels))
    scout = tmp_path / "scout.dcm"
    scout.write_bytes(paths[0].read_bytes())
    edit(scout, ImageType=["ORIGINAL", "PRIMARY", "LOCALIZER"], SOPInstanceUID=pydicom.uid.generate_uid(),
         ImageOrientationPatient=[1, 0, 0, 0, 0, -1], ImagePositionPatient=[0, 0, 50])
    other = tmp_path / "other.dcm"
    ds = pydicom.dcmread(paths[0])
    ds.Rows, ds.Columns = 4, 5
    ds.PixelData = np.zeros((4, 5), np.uint16).tobytes()
    ds.ImagePositionPatient = [float(v) for v in ds.ImagePositionPatient[:2]] + [400.0]
    buffer = io.BytesIO()
    ds.save_as(buffer)
    other.write_bytes(buffer.getvalue())
    volume = read_dicom_series([*paths, scout, other])
    np.testing.assert_array_equal(volume.voxels, voxels)
    notes = " ".join(volume.metadata["notes"])
    assert "1 localizer" in notes and "another size" in notes


@pytest.mark.shared_data
def test_visible_human_pelvis_spacing_from_positions(shared_data):
    folder = shared_data / "vhf_pelvis_ct_dicom" / "dicom"
    volume = read_dicom_series(sorted(folder.iterdir()))
    assert volume.shape == (50, 512, 512)
    np.testing.assert_allclose(volume.spacing_mm, [3.0, 1.0, 1.0])   # SliceThickness says 1 mm
    np.testing.assert_allclose(volume.origin_mm, [0.0, 0.0, 900.0])
    assert (volume.voxels.min(), volume.voxels.max()) == (-1024, 1531)
    assert int((volume.voxels > 300).sum()) == 134934
    assert "Eve" not in json.dumps(volume.metadata)


@pytest.mark.shared_data
def test_totalsegmentator_jpeg2000_blank_uids(shared_data):
    folder = shared_data / "totalsegmentator_ct_dicom_j2k" / "dicom"
    volume = read_dicom_series(sorted(folder.iterdir()))
    assert volume.shape == (20, 512, 512)
    np.testing.assert_allclose(volume.spacing_mm, [2.0, 0.9765625, 0.9765625])
    np.testing.assert_allclose(volume.origin_mm, [-249.51171875, -437.51171875, -804.5])
    assert (volume.voxels.min(), volume.voxels.max()) == (-1024, 1839)
    assert volume.metadata["TransferSyntaxUID"] == "1.2.840.10008.1.2.4.90"


def test_compressed_syntax_without_decoder_is_one_clear_line(tmp_path, voxels):
    from pydicom.encaps import encapsulate

    paths = write(tmp_path, series(voxels))
    for path in paths:
        ds = pydicom.dcmread(path)
        ds.file_meta.TransferSyntaxUID = "1.2.840.10008.1.2.4.80"      # JPEG-LS: no plugin installed
        ds.PixelData = encapsulate([b"\xff\xd8not a codestream\xff\xd9"])
        ds["PixelData"].VR = "OB"
        ds.save_as(path)
    with pytest.raises(InputFileError, match=r"cannot decode pixel data \(JPEG-LS") as error:
        read_dicom_series(paths)
    assert "\n" not in str(error.value) and "install" in str(error.value)


def test_a_slice_with_broken_pixel_data_is_skipped_then_seen_as_missing(tmp_path, voxels):
    paths = write(tmp_path, series(voxels))
    ds = pydicom.dcmread(paths[4])
    ds.PixelData = ds.PixelData[:50]
    ds.save_as(paths[4])
    with pytest.raises(InputDataError, match="missing slice"):
        read_dicom_series(paths)
    volume = read_dicom_series(paths, spacing="resample")
    assert volume.shape == voxels.shape
    assert any("could not be decoded" in n for n in volume.metadata["notes"])
