"""Imaging nodes: bone threshold, HU classes (Otsu), interior filling, fragment split, crop."""

from __future__ import annotations

from typing import Literal

from bonegraph.artifacts import Table
from bonegraph.artifacts.volume import LabelMap, Volume
from bonegraph.errors import InputDataError, ParamError
from bonegraph.params import Params, param
from bonegraph.registry import node


class ThresholdParams(Params):
    low_hu: float = param(
        200.0, "Bone if HU >= this (200: above soft tissue and blood, below cancellous bone)", unit="HU"
    )
    high_hu: float | None = param(
        None, "Also require HU <= this (None: no upper limit, keeps metal)", unit="HU"
    )


@node("imaging.threshold", version=1, inputs={"volume": Volume}, outputs={"mask": LabelMap},
      params=ThresholdParams)
def threshold(*, volume: Volume, params: ThresholdParams) -> dict:
    """Bone mask (label 1) of the voxels inside an HU window."""
    from bonegraph.imaging.segmentation import threshold as window

    if params.high_hu is not None and params.high_hu <= params.low_hu:
        raise ParamError(f"high_hu {params.high_hu} must be above low_hu {params.low_hu}")
    mask = window(volume.voxels, params.low_hu, params.high_hu)
    if not mask.any():
        raise InputDataError(f"no voxel reaches {params.low_hu} HU (max {volume.voxels.max()}); "
                             "lower low_hu or check that the volume is in HU")
    return {"mask": LabelMap.on_grid_of(volume, mask, {1: "bone"})}


class MultiRegionParams(Params):
    method: Literal["thresholds", "otsu"] = param(
        "thresholds", "Class boundaries: the given thresholds_hu, or multi-Otsu on the HU histogram"
    )
    thresholds_hu: tuple[float, ...] = param(
        (-400.0, 200.0, 700.0), "Ascending class boundaries (air | soft tissue | cancellous | cortical)",
        unit="HU",
    )
    classes: int = param(3, "Number of classes for Otsu", ge=2, le=5)
    bone_from_class: int = param(2, "Classes >= this form the bone mask", ge=1)


@node("imaging.segment.multi_region", version=1, inputs={"volume": Volume},
      outputs={"labels": LabelMap, "mask": LabelMap, "report": Table},
      params=MultiRegionParams, libraries=("scikit-image",))
def multi_region(*, volume: Volume, params: MultiRegionParams) -> dict:
    """Voxels classed by HU (class 0 below the first boundary, k above boundary k); bone = high classes."""
    import numpy as np

    from bonegraph.imaging.segmentation import multi_region as classify
    from bonegraph.imaging.segmentation import otsu_thresholds

    if params.method == "otsu":
        bounds = otsu_thresholds(volume.voxels, params.classes)
    else:
        bounds = np.asarray(params.thresholds_hu, dtype=np.float64)
        if len(bounds) == 0 or np.any(np.diff(bounds) <= 0):
            raise ParamError("thresholds_hu must be a non-empty ascending list")
    if params.bone_from_class > len(bounds):
        raise ParamError(f"bone_from_class {params.bone_from_class} exceeds the {len(bounds) + 1} classes")
    classes = classify(volume.voxels, bounds)
    mask = classes >= params.bone_from_class
    counts = np.bincount(classes.ravel(), minlength=len(bounds) + 1)
    rows = tuple({"class": k, "from_hu": float(bounds[k - 1]) if k else None,
                  "to_hu": float(bounds[k]) if k < len(bounds) else None,
                  "volume_mm3": float(counts[k] * volume.voxel_volume_mm3)} for k in range(len(bounds) + 1))
    return {"labels": LabelMap.on_grid_of(volume, classes),
            "mask": LabelMap.on_grid_of(volume, mask, {1: "bone"}),
            "report": Table(rows, "HU classes")}


class FillParams(Params):
    closing_mm: float = param(
        1.0, "Closing ball radius: bridges pores/cortical gaps below 2x this; fragments closer merge",
        unit="mm", ge=0, le=20,
    )


@node("imaging.fill_internal", version=1, inputs={"mask": LabelMap}, outputs={"mask": LabelMap},
      params=FillParams)
def fill_internal(*, mask: LabelMap, params: FillParams) -> dict:
    """Close the cortical shell and fill marrow / cancellous cavities, so no internal surface is made."""
    from bonegraph.imaging.fill_internal import fill_internal as fill

    filled = fill(mask.labels > 0, mask.spacing_mm, params.closing_mm)
    return {"mask": LabelMap.on_grid_of(mask, filled, {1: "bone"})}


class SplitParams(Params):
    method: Literal["components", "watershed", "labels"] = param(
        "components", "Connected components, watershed on the distance map (cuts thin necks), "
        "or the fragment numbers of the `labels` input"
    )
    min_volume_mm3: float = param(50.0, "Drop pieces smaller than this", unit="mm3", ge=0)
    connectivity: Literal[1, 2, 3] = param(
        1, "Components: voxels joined by a face (1), edge (2) or corner (3)"
    )
    neck_mm: float = param(1.0, "Watershed: necks thinner than 2x this separate fragments", unit="mm", gt=0)


@node("imaging.split_fragments", version=1, inputs={"mask": LabelMap, "labels": LabelMap | None},
      outputs={"labels": LabelMap, "report": Table}, params=SplitParams, libraries=("scikit-image",))
def split_fragments(*, mask: LabelMap, labels: LabelMap | None, params: SplitParams) -> dict:
    """Fragment labels (1 = largest for components/watershed) named ``fragment_<label>``, with volumes."""
    from bonegraph.imaging import fragments

    inside = mask.labels > 0
    if params.method == "labels":
        if labels is None:
            raise ParamError("method 'labels' needs the `labels` input wired to a fragment label map")
        if not labels.same_grid(mask):
            raise InputDataError("the fragment label map and the mask are on different grids; "
                                 "load them from the same case")
        out = fragments.fragments_from_labels(labels.labels, mask.spacing_mm, params.min_volume_mm3, inside)
    elif params.method == "watershed":
        out = fragments.watershed_fragments(inside, mask.spacing_mm, params.min_volume_mm3, params.neck_mm)
    else:
        out = fragments.connected_fragments(inside, mask.spacing_mm, params.min_volume_mm3,
                                            params.connectivity)
    counts = fragments.label_voxel_counts(out)
    present = sorted(counts)
    if not present:
        raise InputDataError(f"no fragment of at least {params.min_volume_mm3} mm3; lower min_volume_mm3 "
                             "or check the segmentation")
    rows = tuple({"fragment": f"fragment_{k}", "label": k, "voxels": int(counts[k]),
                  "volume_mm3": float(counts[k] * mask.voxel_volume_mm3)} for k in present)
    names = {k: f"fragment_{k}" for k in present}
    return {"labels": LabelMap.on_grid_of(mask, out, names), "report": Table(rows, "fragments")}


class CropParams(Params):
    lo_mm: tuple[float, float, float] | None = param(None, "Box corner (LPS); None: around the roi labels",
                                                     unit="mm")
    hi_mm: tuple[float, float, float] | None = param(None, "Opposite box corner (LPS)", unit="mm")
    label: int = param(0, "Around the roi: this label (0: every non-zero label)", ge=0)
    margin_mm: float = param(5.0, "Around the roi: grow its bounding box by this", unit="mm", ge=0)


@node("imaging.crop", version=1, inputs={"image": Volume | LabelMap, "roi": LabelMap | None},
      outputs={"image": Volume | LabelMap}, params=CropParams)
def crop(*, image: Volume | LabelMap, roi: LabelMap | None, params: CropParams) -> dict:
    """Crop a volume or label map to a box in mm, or to the bounding box of a label (+ margin)."""
    from dataclasses import replace

    from bonegraph.imaging.crop import box_around, box_from_mm, shifted_origin

    if params.lo_mm is not None and params.hi_mm is not None:
        try:
            box = box_from_mm(image.shape, image.index_to_patient(), params.lo_mm, params.hi_mm)
        except ValueError as exc:
            raise ParamError(f"lo_mm/hi_mm: {exc}; give a box inside the volume") from None
    elif params.lo_mm is not None or params.hi_mm is not None:
        raise ParamError("give both lo_mm and hi_mm, or neither (crop around the roi)")
    else:
        source = roi if roi is not None else image
        if not isinstance(source, LabelMap):
            raise ParamError("without lo_mm/hi_mm, wire a label map to `roi` (or crop a label map)")
        if not source.same_grid(image):
            raise InputDataError("the roi label map is on another grid than the image")
        chosen = source.labels == params.label if params.label else source.labels > 0
        if not chosen.any():
            raise InputDataError(f"the roi has no voxel with label {params.label or 'non-zero'}")
        box = box_around(chosen, image.spacing_mm, params.margin_mm)
    origin = shifted_origin(image.origin_mm, image.direction, image.spacing_mm, box)
    field = "voxels" if isinstance(image, Volume) else "labels"
    return {"image": replace(image, **{field: getattr(image, field)[box], "origin_mm": origin})}
