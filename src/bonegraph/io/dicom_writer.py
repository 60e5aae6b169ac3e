"""io/dicom_writer.py — write a HU volume as a real single-frame CT DICOM series.

CT Image Storage, Explicit VR Little Endian, one file per slice along array axis 0, with
ImagePositionPatient / ImageOrientationPatient / PixelSpacing from the grid, stored values
``HU + 1024`` (uint16, 12 bits) and RescaleIntercept −1024 so HU in [−1024, 3071] round-trip
exactly. UIDs are derived from ``seed`` so the same phantom gives the same files.
"""

from __future__ import annotations

import io

import numpy as np

HU_MIN, HU_MAX = -1024, 3071


def _ds_list(values: np.ndarray) -> list:
    from pydicom.valuerep import DSfloat

    return [DSfloat(float(v), auto_format=True) for v in values]


def write_ct_series(
    voxels: np.ndarray,
    spacing_mm: np.ndarray,
    origin_mm: np.ndarray,
    direction: np.ndarray,
    *,
    seed: int = 0,
    description: str = "bonegraph synthetic CT",
) -> dict[str, bytes]:
    """Files ``{"slice_0000.dcm": bytes, ...}`` of ``voxels`` (n, rows, cols) int HU.

    ``direction`` columns are the LPS directions of (slice, row, column) axes, as in
    ``Volume``. Raises ``ValueError`` for HU outside [−1024, 3071] or non-integer values.
    """
    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import PYDICOM_IMPLEMENTATION_UID, CTImageStorage, ExplicitVRLittleEndian, generate_uid

    voxels = np.asarray(voxels)
    if voxels.dtype.kind not in "iu" or voxels.min() < HU_MIN or voxels.max() > HU_MAX:
        raise ValueError(f"voxels must be integer HU in [{HU_MIN}, {HU_MAX}]")
    spacing = np.asarray(spacing_mm, dtype=np.float64)
    origin = np.asarray(origin_mm, dtype=np.float64)
    direction = np.asarray(direction, dtype=np.float64)
    normal, col_cos, row_cos = direction[:, 0], direction[:, 1], direction[:, 2]

    def uid(*parts: object) -> str:
        return generate_uid(entropy_srcs=["bonegraph-phantom", str(seed), *map(str, parts)])

    study, series, frame = uid("study"), uid("series"), uid("frame")
    stored = (voxels.astype(np.int32) - HU_MIN).astype(np.uint16)
    files = {}
    for k in range(len(voxels)):
        meta = FileMetaDataset()
        meta.MediaStorageSOPClassUID = CTImageStorage
        meta.MediaStorageSOPInstanceUID = uid("instance", k)
        meta.TransferSyntaxUID = ExplicitVRLittleEndian
        meta.ImplementationClassUID = PYDICOM_IMPLEMENTATION_UID
        ds = Dataset()
        ds.file_meta = meta
        ds.SOPClassUID = CTImageStorage
        ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
        ds.StudyInstanceUID, ds.SeriesInstanceUID, ds.FrameOfReferenceUID = study, series, frame
        ds.Modality = "CT"
        ds.ImageType = ["DERIVED", "SECONDARY", "AXIAL"]
        ds.Manufacturer = "bonegraph"
        ds.SeriesDescription = description
        ds.PatientName = "Phantom^Bone"
        ds.PatientID = f"PHANTOM-{seed}"
        ds.PatientPosition = "HFS"
        ds.SeriesNumber, ds.InstanceNumber = 1, k + 1
        ds.ImagePositionPatient = _ds_list(origin + normal * spacing[0] * k)
        ds.ImageOrientationPatient = _ds_list(np.concatenate([row_cos, col_cos]))
        ds.PixelSpacing = _ds_list(spacing[1:])
        ds.SliceThickness = _ds_list(spacing[:1])[0]
        ds.SamplesPerPixel = 1
        ds.PhotometricInterpretation = "MONOCHROME2"
        ds.Rows, ds.Columns = int(voxels.shape[1]), int(voxels.shape[2])
        ds.BitsAllocated, ds.BitsStored, ds.HighBit, ds.PixelRepresentation = 16, 12, 11, 0
        ds.RescaleIntercept, ds.RescaleSlope, ds.RescaleType = HU_MIN, 1, "HU"
        ds.PixelData = np.ascontiguousarray(stored[k]).tobytes()
        buffer = io.BytesIO()
        ds.save_as(buffer, enforce_file_format=True)
        files[f"slice_{k:04d}.dcm"] = buffer.getvalue()
    return files
