"""io/dicom_series.py — read one CT series from DICOM files into a HU ``Volume``.

Real exports break naive readers, so: files are grouped by SeriesInstanceUID, or by
FrameOfReferenceUID and folder when the UIDs are blank; the default series is the CT
series with most slices (and the choice is noted); slices are ordered by their
ImagePositionPatient projected on the slice normal (never by file name or InstanceNumber);
spacing comes from those positions (not SliceThickness); RescaleSlope/Intercept are
applied per slice. Problems are detected and reported in one line each: unreadable files
(skipped), localizers / other sizes or orientations (dropped), duplicated positions,
missing slices (gap > 1.5× median), non-uniform spacing, gantry tilt, non-CT modality,
compressed pixel data without a decoder. Missing slices, uneven spacing and tilt are only
resampled when asked. Only geometry and technique tags are kept (``KEPT_TAGS``): no names,
IDs, dates, addresses, institutions or UIDs.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np

from bonegraph.artifacts.volume import Volume
from bonegraph.errors import InputDataError, InputFileError

#: Technical tags copied into ``Volume.metadata``; nothing else of the header is kept.
KEPT_TAGS = (
    "Modality", "Manufacturer", "ManufacturerModelName", "KVP", "ConvolutionKernel",
    "SliceThickness", "PatientPosition", "Rows", "Columns", "BitsStored", "PixelRepresentation",
)
GAP_FACTOR = 1.5            # a gap above 1.5× the median spacing is a missing slice
SPACING_TOLERANCE = 0.01    # relative deviation from the median gap still called uniform
TILT_TOLERANCE_DEG = 0.1
DUPLICATE_TOLERANCE_MM = 1e-3
DEFER_BYTES = 4096          # header pass: larger elements (pixel data) are read when decoded


@dataclass
class SliceHeader:
    """What ordering and grouping need from one file (no patient data)."""

    path: Path
    group: str
    modality: str
    localizer: bool
    shape: tuple[int, int]
    orientation: np.ndarray   # (6,) row cosine then column cosine, LPS
    position: np.ndarray      # (3,) LPS mm of the first pixel's centre
    pixel_spacing: tuple[float, float]  # (between rows, between columns) mm
    technique: dict = field(default_factory=dict)
    dataset: object = None    # the parsed file, pixel data deferred (read on decoding)


@dataclass
class SeriesReport:
    """Problems found while reading, one short line each, safe to log (no identifiers)."""

    notes: list[str] = field(default_factory=list)

    def add(self, line: str) -> None:
        self.notes.append(line)


def _blank(value: object) -> bool:
    return value is None or str(value).strip() == ""


def _read_header(path: Path) -> SliceHeader | str:
    """SliceHeader of ``path`` or a reason why it cannot be a slice of a volume."""
    import pydicom
    from pydicom.errors import InvalidDicomError

    try:
        ds = pydicom.dcmread(path, defer_size=DEFER_BYTES)
    except (InvalidDicomError, OSError, ValueError, EOFError, TypeError, KeyError):
        return "not a readable DICOM file"
    if "PixelData" not in ds and "Rows" not in ds:
        return "no image (DICOMDIR, report or structured data)"
    try:
        orientation = np.array(ds.ImageOrientationPatient, dtype=np.float64).reshape(6)
        position = np.array(ds.ImagePositionPatient, dtype=np.float64).reshape(3)
        spacing = tuple(float(x) for x in ds.PixelSpacing)[:2]
        shape = (int(ds.Rows), int(ds.Columns))
    except (AttributeError, ValueError, TypeError):
        return "no image geometry (ImagePositionPatient / ImageOrientationPatient / PixelSpacing)"
    if int(ds.get("NumberOfFrames", 1) or 1) > 1:
        return "multi-frame image (enhanced CT is not supported; export as single-frame slices)"
    series = ds.get("SeriesInstanceUID")
    if _blank(series):
        frame = ds.get("FrameOfReferenceUID")
        series = f"frame:{'' if _blank(frame) else frame}|folder:{path.parent}"
    image_type = [str(x).upper() for x in (ds.get("ImageType") or [])]
    technique = {tag: ds.get(tag) for tag in KEPT_TAGS if not _blank(ds.get(tag))}
    technique["TransferSyntaxUID"] = str(ds.file_meta.get("TransferSyntaxUID", ""))
    return SliceHeader(
        path=path,
        group=str(series),
        modality=str(ds.get("Modality", "")).upper(),
        localizer="LOCALIZER" in image_type,
        shape=shape,
        orientation=orientation,
        position=position,
        pixel_spacing=spacing,
        technique=technique,
        dataset=ds,
    )


def _choose_series(headers: list[SliceHeader], series_uid: str, report: SeriesReport) -> list[SliceHeader]:
    groups: dict[str, list[SliceHeader]] = {}
    for h in headers:
        groups.setdefault(h.group, []).append(h)
    if series_uid:
        if series_uid not in groups:
            raise InputDataError(f"series_uid {series_uid!r} is not among the {len(groups)} series found; "
                                 "leave it empty to take the CT series with most slices")
        chosen = groups[series_uid]
    else:
        ct = {k: g for k, g in groups.items() if any(h.modality == "CT" for h in g)}
        if not ct:
            found = sorted({h.modality or "?" for h in headers})
            raise InputDataError(f"no CT series among the DICOM files (modalities {found}); "
                                 "give series_uid to read a non-CT series")
        chosen = max(ct.values(), key=lambda g: (sum(not h.localizer for h in g), g[0].group))
    if len(groups) > 1:
        sizes = sorted((len(g) for g in groups.values()), reverse=True)
        report.add(f"{len(groups)} series found (slices {sizes}); read the "
                   f"{'requested' if series_uid else 'CT series with most slices'} ({len(chosen)} files)")
    modality = chosen[0].modality
    if modality != "CT":
        report.add(f"modality {modality or 'unknown'} is not CT: values are not Hounsfield units")
    return chosen


def _drop_odd_slices(chosen: list[SliceHeader], report: SeriesReport) -> list[SliceHeader]:
    """Keep the majority (size, orientation, pixel spacing); drop localizers and the rest."""
    def key(h: SliceHeader) -> tuple:
        return (h.shape, tuple(np.round(h.orientation, 3)), tuple(np.round(h.pixel_spacing, 4)))

    axial = [h for h in chosen if not h.localizer]
    if len(axial) < len(chosen):
        report.add(f"dropped {len(chosen) - len(axial)} localizer/scout image(s)")
    if not axial:
        raise InputDataError("the series holds only localizer/scout images; choose another series_uid")
    keys = [key(h) for h in axial]
    majority = max(set(keys), key=keys.count)
    kept = [h for h, k in zip(axial, keys, strict=True) if k == majority]
    if len(kept) < len(axial):
        report.add(f"dropped {len(axial) - len(kept)} slice(s) of another size, orientation or pixel "
                   f"spacing than the {len(kept)} {majority[0][0]}x{majority[0][1]} slices")
    return kept


def _decode(header: SliceHeader) -> tuple[np.ndarray, float, float]:
    """((rows, columns) stored pixel values, RescaleSlope, RescaleIntercept) of one slice."""
    ds, path = header.dataset, header.path
    try:
        pixels = ds.pixel_array
    except (RuntimeError, NotImplementedError) as exc:
        syntax = ds.file_meta.get("TransferSyntaxUID")
        name = getattr(syntax, "name", str(syntax))
        raise InputFileError(path, f"cannot decode pixel data ({name}): {str(exc).splitlines()[0][:120]}; "
                             "install pylibjpeg-openjpeg, pylibjpeg-libjpeg or python-gdcm") from None
    slope = float(ds.get("RescaleSlope", 1) or 1)
    intercept = float(ds.get("RescaleIntercept", 0) or 0)
    return pixels, slope, intercept


def _decode_all(chosen: list[SliceHeader], report: SeriesReport) -> tuple[np.ndarray, bool, np.ndarray]:
    """(stack (k, rows, cols) float32 of the decodable slices, all rescales integral, (n,) bool decoded).

    A slice whose pixel data fails to decode is skipped and reported (the gap check then sees
    it as missing); if none decodes, the first error is raised (e.g. no decoder installed).
    """
    stack = np.empty((len(chosen), *chosen[0].shape), dtype=np.float32)
    decoded = np.zeros(len(chosen), dtype=bool)
    integral, first_error = True, None
    for k, header in enumerate(chosen):
        try:
            pixels, slope, intercept = _decode(header)
            np.multiply(pixels, np.float32(slope), out=stack[k], casting="unsafe")
            stack[k] += np.float32(intercept)
        except (InputFileError, ValueError, OSError, EOFError) as exc:
            first_error = first_error or exc
            continue
        decoded[k] = True
        integral &= float(slope).is_integer() and float(intercept).is_integer()
    if not decoded.any():
        if isinstance(first_error, InputFileError):
            raise first_error
        raise InputFileError(chosen[0].path, f"pixel data cannot be decoded ({first_error})")
    if decoded.all():
        return stack, integral, decoded
    report.add(f"skipped {int((~decoded).sum())} slice(s) whose pixel data could not be decoded")
    return stack[decoded], integral, decoded


def _check_gaps(positions: np.ndarray, spacing: Literal["refuse", "resample"], report: SeriesReport
                ) -> tuple[float, bool]:
    """(median gap mm, whether to resample) of sorted positions; refuse gaps unless resampling."""
    gaps = np.diff(positions)
    median = float(np.median(gaps))
    missing = np.flatnonzero(gaps > GAP_FACTOR * median)
    uneven = np.abs(gaps - median) > SPACING_TOLERANCE * median
    problems = []
    if len(missing):
        problems.append(f"{len(missing)} missing slice gap(s) (largest {gaps.max():.3g} mm vs median "
                        f"{median:.3g} mm, after slice {missing[0]})")
    elif uneven.any():
        problems.append(f"non-uniform slice spacing ({gaps.min():.4g}..{gaps.max():.4g} mm)")
    if problems and spacing == "refuse":
        raise InputDataError("; ".join(problems) + "; set spacing='resample' to interpolate linearly "
                             "onto the median spacing, or fix the export")
    for line in problems:
        report.add(line + f"; resampled linearly to {median:.4g} mm")
    return median, bool(problems)


def _resample_slices(stack: np.ndarray, positions: np.ndarray, step: float) -> np.ndarray:
    """(n, r, c) slices at ``positions`` (sorted mm) → uniform positions with ``step``."""
    n = int(np.floor((positions[-1] - positions[0]) / step + 1e-6)) + 1
    target = positions[0] + step * np.arange(n)
    upper = np.clip(np.searchsorted(positions, target, side="right"), 1, len(positions) - 1)
    lower = upper - 1
    weight = ((target - positions[lower]) / (positions[upper] - positions[lower]))[:, None, None]
    return stack[lower] * (1 - weight) + stack[upper] * weight


def _untilt(stack: np.ndarray, offsets: np.ndarray) -> np.ndarray:
    """Shift every slice in-plane by ``offsets`` (n, 2) pixels (rows, cols), linear, edge value."""
    from scipy import ndimage

    out = np.empty_like(stack)
    for k in range(len(stack)):
        out[k] = ndimage.shift(stack[k], -offsets[k], order=1, mode="nearest")
    return out


def read_dicom_series(
    files: Sequence[Path | str],
    *,
    series_uid: str = "",
    spacing: Literal["refuse", "resample"] = "refuse",
    tilt: Literal["refuse", "resample"] = "refuse",
    duplicates: Literal["refuse", "keep_first"] = "refuse",
) -> Volume:
    """One CT series of ``files`` as a ``Volume`` (axes: slice, row, column; HU; LPS mm).

    ``metadata["notes"]`` lists what was detected (skipped files, series choice, resampling).
    """
    report = SeriesReport()
    headers, skipped = [], {}
    for path in map(Path, files):
        header = _read_header(path)
        if isinstance(header, str):
            skipped[header] = skipped.get(header, 0) + 1
        else:
            headers.append(header)
    for reason, count in sorted(skipped.items()):
        report.add(f"skipped {count} file(s): {reason}")
    if not headers:
        where = Path(files[0]).parent if files else "input"
        raise InputFileError(where, f"no DICOM image among {len(files)} file(s)"
                             + (f" ({'; '.join(report.notes)})" if report.notes else "")
                             + "; point --input at the series folder")
    chosen = _drop_odd_slices(_choose_series(headers, series_uid, report), report)
    if len(chosen) < 2:
        raise InputDataError("the series has a single slice; a volume needs at least 2")

    first = chosen[0]
    row_cos, col_cos = first.orientation[:3], first.orientation[3:]
    normal = np.cross(row_cos, col_cos)
    normal /= np.linalg.norm(normal)
    positions3 = np.array([h.position for h in chosen])
    along = positions3 @ normal
    order = np.argsort(along, kind="stable")
    chosen = [chosen[i] for i in order]
    positions3, along = positions3[order], along[order]

    same = np.flatnonzero(np.diff(along) < DUPLICATE_TOLERANCE_MM)
    if len(same):
        if duplicates == "refuse":
            raise InputDataError(f"{len(same)} slice(s) share a position with another (at "
                                 f"{along[same[0]]:.3f} mm along the normal): two series with blank UIDs in "
                                 "one folder? give series_uid "
                                 "or set duplicates='keep_first'")
        keep = np.ones(len(chosen), bool)
        keep[same + 1] = False
        chosen = [h for h, k in zip(chosen, keep, strict=True) if k]
        positions3, along = positions3[keep], along[keep]
        report.add(f"dropped {len(same)} slice(s) duplicating another position")
        if len(chosen) < 2:
            raise InputDataError("after dropping duplicates a single slice is left")

    stack, integral, decoded = _decode_all(chosen, report)
    chosen = [h for h, ok in zip(chosen, decoded, strict=True) if ok]
    positions3, along = positions3[decoded], along[decoded]
    if len(chosen) < 2:
        raise InputDataError("fewer than 2 slices could be decoded")

    # gantry tilt: slice origins drift in-plane as the stack advances
    drift = positions3 - positions3[0] - np.outer(along - along[0], normal)
    per_mm = np.linalg.lstsq((along - along[0])[:, None], drift, rcond=None)[0][0]
    tilt_deg = float(np.degrees(np.arctan(np.linalg.norm(per_mm))))
    if tilt_deg > TILT_TOLERANCE_DEG and tilt == "refuse":
        raise InputDataError(f"gantry tilt of {tilt_deg:.2f} deg (slice origins shift in-plane); "
                             "set tilt='resample' to shear the slices onto an orthogonal grid")
    step, resample = _check_gaps(along, spacing, report)

    if tilt_deg > TILT_TOLERANCE_DEG:
        ps_row, ps_col = first.pixel_spacing
        offsets = np.stack([drift @ col_cos / ps_row, drift @ row_cos / ps_col], axis=1)
        stack = _untilt(stack, offsets)
        report.add(f"gantry tilt {tilt_deg:.2f} deg removed by shearing slices in-plane")
        positions3 = positions3[0] + np.outer(along - along[0], normal)
    if resample:
        stack = _resample_slices(stack, along, step)
        integral = False
    voxels = _as_hu_array(stack, integral)

    direction = np.stack([normal, col_cos, row_cos], axis=1)
    metadata = {k: _json_value(v) for k, v in first.technique.items()}
    metadata.update({
        "series_key": hashlib.sha256(first.group.encode()).hexdigest()[:12],
        "n_slices": int(len(voxels)),
        "gantry_tilt_deg": round(tilt_deg, 4),
        "notes": report.notes,
    })
    spacing_mm = (step, first.pixel_spacing[0], first.pixel_spacing[1])
    return Volume(voxels, spacing_mm, positions3[0], direction, metadata)


def _as_hu_array(stack: np.ndarray, integral: bool) -> np.ndarray:
    """int16 when every value is an integer in range, else float32."""
    if integral and stack.min() >= -32768 and stack.max() <= 32767:
        return stack.astype(np.int16)
    return stack.astype(np.float32)


def _json_value(value: object) -> object:
    """Plain JSON value of a pydicom element value (DS/IS numbers, MultiValue lists)."""
    from pydicom.multival import MultiValue

    if isinstance(value, (list, tuple, MultiValue)):
        return [_json_value(v) for v in value]
    for kind in (int, float):
        if isinstance(value, kind):
            return kind(value)
    return str(value)
