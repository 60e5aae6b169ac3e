"""Surface nodes: fragment label maps to closed, outward-oriented meshes in patient millimetres."""

from __future__ import annotations

from typing import Literal

from bonegraph.artifacts import Fragments, Mesh, Table
from bonegraph.artifacts.volume import LabelMap, Volume
from bonegraph.errors import InputDataError, ParamError
from bonegraph.params import Params, param
from bonegraph.registry import node


class MarchingCubesParams(Params):
    field: Literal["half_max", "mask"] = param(
        "half_max", "Surface placement: sub-voxel at the local half-maximum of the HU (needs `volume`), "
        "or mid-voxel on the label mask",
    )
    threshold_hu: float = param(
        200.0, "The bone threshold used to segment (half_max refines only edges well above it)", unit="HU"
    )
    step_size: int = param(1, "Marching cubes step in voxels (2 or more: coarser, faster meshes)", ge=1, le=8)


@node("surface.marching_cubes", version=4, inputs={"labels": LabelMap, "volume": Volume | None},
      outputs={"fragments": Fragments, "report": Table}, params=MarchingCubesParams,
      libraries=("scikit-image",))
def marching_cubes(*, labels: LabelMap, volume: Volume | None, params: MarchingCubesParams) -> dict:
    """One closed mesh per fragment label (``fragment_<label>``), vertices in LPS mm, normals outward."""
    from scipy import ndimage

    from bonegraph.imaging.marching_cubes import label_surface

    field = params.field
    if field == "half_max":
        if volume is None:
            raise ParamError("field 'half_max' needs the CT: wire `volume`, or set field to 'mask'")
        if not volume.same_grid(labels):
            raise InputDataError("the label map and the CT volume are on different grids")
    boxes = ndimage.find_objects(labels.labels)
    affine = labels.index_to_patient()
    meshes, rows = {}, []
    for label in labels.present_labels():
        vertices, faces = label_surface(
            labels.labels, int(label), boxes[label - 1], affine,
            hu=None if volume is None else volume.voxels, field=field,
            threshold_hu=params.threshold_hu, step_size=params.step_size,
        )
        name = f"fragment_{int(label)}"
        meshes[name] = Mesh(vertices, faces)
        rows.append({"fragment": name, "label": int(label), "vertices": len(vertices), "faces": len(faces)})
    if not meshes:
        raise InputDataError("the label map has no labelled voxel; nothing to mesh")
    return {"fragments": Fragments.from_dict(meshes), "report": Table(tuple(rows), "marching cubes")}
