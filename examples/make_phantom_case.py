"""Write a synthetic fractured-bone case as a user would bring it: a CT DICOM folder plus one
3D Slicer landmark file (``<fragment>.mrk.json``) per fragment.

    .venv/bin/python examples/make_phantom_case.py out/cases/case_a --seed 3 --fragments 2 --spacing 1.0

writes ``out/cases/case_a/ct/slice_0000.dcm ...`` (HU) and
``out/cases/case_a/landmarks/fragment_<k>.mrk.json``, ready for
``bonegraph run graphs/ct_to_print.json --input ct=.../ct --input landmarks=.../landmarks``.

Fragments are named as the graph names them (its threshold / fill / split steps are run on
the phantom CT here: ``fragment_1`` = largest component), so the landmark files match the
fragments ``--until preview`` exports. Landmark labels pair the
same anatomical point on both sides of a fracture (``fragment_1~fragment_2:3``), with
Gaussian noise like hand-picked points.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from bonegraph.imaging.fill_internal import fill_internal
from bonegraph.imaging.fragments import connected_fragments
from bonegraph.imaging.phantom import Phantom, render_phantom
from bonegraph.imaging.segmentation import threshold
from bonegraph.io.dicom_writer import write_ct_series

SLICER_SCHEMA = (
    "https://raw.githubusercontent.com/slicer/slicer/master/Modules/Loadable/Markups/Resources/"
    "Schema/markups-schema-v1.0.3.json#"
)
SLICER_DISPLAY = {
    "visibility": True, "opacity": 1.0, "color": [0.4, 1.0, 1.0],
    "selectedColor": [1.0, 0.5000076295109483, 0.5000076295109483], "activeColor": [0.4, 1.0, 0.0],
    "propertiesLabelVisibility": False, "pointLabelsVisibility": True, "textScale": 3.0,
    "glyphType": "Sphere3D", "glyphScale": 3.0, "glyphSize": 5.0, "useGlyphScale": True,
    "sliceProjection": False, "sliceProjectionUseFiducialColor": True,
    "sliceProjectionOutlinedBehindSlicePlane": False, "sliceProjectionColor": [1.0, 1.0, 1.0],
    "sliceProjectionOpacity": 0.6, "lineThickness": 0.2, "lineColorFadingStart": 1.0,
    "lineColorFadingEnd": 10.0, "lineColorFadingSaturation": 1.0, "lineColorFadingHueOffset": 0.0,
    "handlesInteractive": False, "translationHandleVisibility": True, "rotationHandleVisibility": True,
    "scaleHandleVisibility": False, "interactionHandleScale": 3.0, "snapMode": "toVisibleSurface",
}
SLICER_ORIENTATION = [-1.0, -0.0, -0.0, -0.0, -1.0, -0.0, 0.0, 0.0, 1.0]


def slicer_markups(points: dict[str, tuple[float, float, float]]) -> dict:
    """A 3D Slicer point list (``.mrk.json``, LPS mm) of ``{label: (x, y, z)}``, as Slicer saves it."""
    control_points = [
        {"id": str(i), "label": label, "description": "", "associatedNodeID": "",
         "position": [round(float(c), 4) for c in xyz], "orientation": SLICER_ORIENTATION,
         "selected": True, "locked": False, "visibility": True, "positionStatus": "defined"}
        for i, (label, xyz) in enumerate(sorted(points.items()), start=1)
    ]
    return {"@schema": SLICER_SCHEMA, "markups": [{
        "type": "Fiducial", "coordinateSystem": "LPS", "coordinateUnits": "mm", "locked": False,
        "fixedNumberOfControlPoints": False, "labelFormat": "%N-%d",
        "lastUsedControlPointNumber": len(control_points), "controlPoints": control_points,
        "measurements": [], "display": SLICER_DISPLAY,
    }]}


def graph_names(phantom: Phantom, low_hu: float = 200.0, closing_mm: float = 1.0,
                min_volume_mm3: float = 50.0) -> dict[str, str]:
    """Phantom fragment name -> the name ct_to_print gives it.

    The graph's own segment / fill / split steps (demo.json settings) run on the phantom CT,
    and each phantom fragment takes the number of the component that holds most of its voxels.
    """
    spacing = phantom.spacing_mm
    bone = fill_internal(threshold(phantom.voxels, low_hu), spacing, closing_mm)
    parts = connected_fragments(bone, spacing, min_volume_mm3)
    names = {}
    for name in phantom.poses:
        number = int(name.rsplit("_", 1)[1])
        counts = np.bincount(parts[phantom.labels == number])
        counts[0] = 0
        names[name] = f"fragment_{int(np.argmax(counts))}"
    return names


def rename_label(label: str, names: dict[str, str]) -> str:
    """``fragment_a~fragment_b:i`` with both fragment names mapped (order kept sorted)."""
    pair, _, index = label.partition(":")
    a, b = sorted(names[part] for part in pair.split("~"))
    return f"{a}~{b}:{index}"


def write_case(out: Path, seed: int, fragments: int, spacing_mm: float, length_mm: float,
               landmark_noise_mm: float, landmarks_per_cut: int) -> dict[str, Path]:
    """Write ``out/ct`` (DICOM) and ``out/landmarks`` (Slicer files); returns both folders."""
    phantom = render_phantom(seed=seed, n_fragments=fragments, spacing_mm=(spacing_mm,) * 3,
                             length_mm=length_mm, landmarks_per_cut=landmarks_per_cut,
                             landmark_noise_mm=landmark_noise_mm)
    folders = {"ct": out / "ct", "landmarks": out / "landmarks"}
    for folder in folders.values():
        folder.mkdir(parents=True, exist_ok=True)
    series = write_ct_series(phantom.voxels, phantom.spacing_mm, phantom.origin_mm, phantom.direction,
                             seed=seed)
    for name, content in series.items():
        (folders["ct"] / name).write_bytes(content)
    names = graph_names(phantom)
    for fragment, points in phantom.landmarks.items():
        renamed = {rename_label(label, names): xyz for label, xyz in points.items()}
        text = json.dumps(slicer_markups(renamed), indent=4) + "\n"
        (folders["landmarks"] / f"{names[fragment]}.mrk.json").write_text(text)
    return folders


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path, help="case folder to write (ct/ and landmarks/ inside)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--fragments", type=int, default=2, choices=(2, 3, 4))
    parser.add_argument("--spacing", type=float, default=1.0, help="isotropic voxel size, mm")
    parser.add_argument("--length", type=float, default=40.0, help="bone length, mm")
    parser.add_argument("--landmark-noise", type=float, default=0.5, help="mm, per coordinate")
    parser.add_argument("--landmarks-per-cut", type=int, default=6)
    args = parser.parse_args()
    folders = write_case(args.out, args.seed, args.fragments, args.spacing, args.length,
                         args.landmark_noise, args.landmarks_per_cut)
    slices = len(list(folders["ct"].glob("*.dcm")))
    print(f"{folders['ct']}: {slices} DICOM slices; {folders['landmarks']}: "
          f"{', '.join(sorted(p.name for p in folders['landmarks'].iterdir()))}")


if __name__ == "__main__":
    main()
