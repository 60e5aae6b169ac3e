"""Volume input: DICOM CT series (folder, file list or files in memory), NIfTI / NRRD volumes, label maps."""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Literal

from bonegraph.artifacts import Files, InputPath, Table
from bonegraph.artifacts.volume import LabelMap, Volume
from bonegraph.errors import InputFileError
from bonegraph.params import NoParams, Params, param
from bonegraph.registry import node


class LoadDicomParams(Params):
    series_uid: str = param(
        "", "SeriesInstanceUID to read (empty: the CT series with most slices; the choice is reported)"
    )
    spacing: Literal["refuse", "resample"] = param(
        "refuse", "Missing slices or uneven spacing: refuse, or resample linearly onto the median spacing"
    )
    tilt: Literal["refuse", "resample"] = param(
        "refuse", "Gantry tilt: refuse, or shear the slices in-plane onto an orthogonal grid"
    )
    duplicates: Literal["refuse", "keep_first"] = param(
        "refuse", "Slices at the same position: refuse, or keep the first of each position"
    )


@node(
    "io.load_dicom",
    version=1,
    inputs={"path": InputPath | Files},
    outputs={"volume": Volume, "report": Table},
    params=LoadDicomParams,
    libraries=("pydicom", "pylibjpeg", "pylibjpeg-openjpeg"),
)
def load_dicom(*, path: InputPath | Files, params: LoadDicomParams) -> dict:
    """One CT series from a DICOM folder (recursive), file list, or DICOM files in memory, as HU."""
    from bonegraph.io.dicom_series import read_dicom_series

    options = {"series_uid": params.series_uid, "spacing": params.spacing, "tilt": params.tilt,
               "duplicates": params.duplicates}
    if isinstance(path, Files):
        with tempfile.TemporaryDirectory(prefix="bonegraph-dicom-") as folder:
            for relative, content in path.files.items():
                target = Path(folder, relative)
                target.parent.mkdir(parents=True, exist_ok=True)
                target.write_bytes(content)
            volume = read_dicom_series(sorted(Path(folder).rglob("*")), **options)
    else:
        volume = read_dicom_series(list(path.files), **options)
    rows = [{"note": note} for note in volume.metadata.get("notes", [])]
    rows.insert(0, {"note": f"{volume.summary()}, HU {volume.voxels.min()}..{volume.voxels.max()}"})
    return {"volume": volume, "report": Table(tuple(rows), "dicom series")}


def _single_file(path: InputPath) -> Path:
    if len(path.files) != 1:
        raise InputFileError(path.root, f"names {len(path.files)} files; give exactly one volume file")
    return path.files[0]


@node("io.load_volume", version=1, inputs={"path": InputPath}, outputs={"volume": Volume},
      params=NoParams, libraries=("nibabel", "pynrrd"))
def load_volume(*, path: InputPath, params: NoParams) -> dict:
    """A CT volume in HU from NIfTI (.nii/.nii.gz) or NRRD (.nrrd/.nhdr); affine turned into LPS."""
    import numpy as np

    from bonegraph.io.volumes import read_volume_file, volume_format

    file = _single_file(path)
    array, spacing, origin, direction = read_volume_file(file)
    if array.dtype.kind not in "iuf":
        raise InputFileError(file, f"voxel type {array.dtype} is not numeric")
    if array.dtype.kind == "f" and not np.isfinite(array).all():
        raise InputFileError(file, "holds NaN or infinite voxels; re-export the volume with finite HU")
    fits_int16 = array.dtype.kind in "iu" and array.min() >= -32768 and array.max() <= 32767
    voxels = array.astype("int16" if fits_int16 else "float32")
    metadata = {"file_format": volume_format(file)}
    return {"volume": Volume(voxels, spacing, origin, direction, metadata)}


@node("io.load_label_map", version=1, inputs={"path": InputPath}, outputs={"labels": LabelMap},
      params=NoParams, libraries=("nibabel", "pynrrd"))
def load_label_map(*, path: InputPath, params: NoParams) -> dict:
    """An integer label map (fragments, bones) from NIfTI or NRRD; label numbers are kept."""
    import numpy as np

    from bonegraph.io.volumes import read_volume_file

    file = _single_file(path)
    array, spacing, origin, direction = read_volume_file(file)
    if array.dtype.kind == "f":
        if not np.array_equal(array, np.round(array)):
            raise InputFileError(file, "holds non-integer values; a label map needs integer labels")
        array = array.astype(np.int32)
    if array.dtype.kind not in "iub" or array.min() < 0:
        raise InputFileError(file, "a label map needs non-negative integer labels")
    return {"labels": LabelMap(array.astype(np.int32), spacing, origin, direction)}
