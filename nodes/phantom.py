"""Phantom node: a seeded synthetic CT of a fractured long bone, as DICOM, with ground truth."""

from __future__ import annotations

from bonegraph.artifacts import Files, Record
from bonegraph.artifacts.landmarks import Landmarks
from bonegraph.artifacts.volume import LabelMap, Volume
from bonegraph.errors import ParamError
from bonegraph.params import Params, param
from bonegraph.registry import node


class FracturedBoneParams(Params):
    seed: int = param(0, "Random seed: same seed, same phantom (and DICOM UIDs)", ge=0)
    n_fragments: int = param(3, "Number of fragments", ge=2, le=4)
    spacing_mm: float = param(0.5, "Isotropic voxel size", unit="mm", ge=0.1, le=2.0)
    shape: tuple[int, int, int] | None = param(
        None, "Grid (slices, rows, columns); None: just large enough for the displaced bone"
    )
    length_mm: float = param(60.0, "Length of the bone segment", unit="mm", ge=20, le=400)
    radius_mm: float = param(11.0, "Outer radius of the shaft (ends flare by 15 %)", unit="mm", ge=4, le=40)
    cortical_mm: float = param(2.5, "Cortical shell thickness", unit="mm", ge=0.5, le=8)
    gap_mm: float = param(3.0, "Least clearance between neighbouring fragments", unit="mm", ge=0.5, le=20)
    noise_hu: float = param(20.0, "Standard deviation of the Gaussian image noise", unit="HU", ge=0, le=200)
    landmarks_per_cut: int = param(4, "Landmark pairs on each fracture surface", ge=3, le=50)
    landmark_noise_mm: float = param(0.0, "Gaussian noise added to each landmark coordinate", unit="mm", ge=0)


@node("phantom.fractured_bone", version=1, inputs={},
      outputs={"dicom": Files, "volume": Volume, "truth": Record, "labels": LabelMap, "landmarks": Landmarks},
      params=FracturedBoneParams, libraries=("pydicom",))
def fractured_bone(*, params: FracturedBoneParams) -> dict:
    """Synthetic CT of a long bone broken into 2-4 displaced fragments, written as a DICOM series.

    Default (0.5 mm voxels, 60 mm bone, ~3 M voxels) keeps the whole demo well under 3 minutes on
    2 cores while fragments still have ~20-40k faces and a 2.5 mm (5-voxel) cortex. ``truth``
    holds, per fragment, the 4x4 displacement T_k from its anatomical position (fragment_1 stays:
    identity) and its volume; reducing fragment_k onto fragment_1 must give inverse(T_k).
    """
    from bonegraph.imaging.phantom import render_phantom
    from bonegraph.io.dicom_writer import write_ct_series

    spacing = (params.spacing_mm,) * 3
    try:
        ph = render_phantom(
            seed=params.seed, n_fragments=params.n_fragments, shape=params.shape, spacing_mm=spacing,
            length_mm=params.length_mm, radius_mm=params.radius_mm, cortical_mm=params.cortical_mm,
            gap_mm=params.gap_mm, noise_hu=params.noise_hu, landmarks_per_cut=params.landmarks_per_cut,
            landmark_noise_mm=params.landmark_noise_mm,
        )
    except ValueError as exc:
        raise ParamError(f"shape: {exc}") from None
    files = write_ct_series(ph.voxels, ph.spacing_mm, ph.origin_mm, ph.direction, seed=params.seed)
    metadata = {"Modality": "CT", "Manufacturer": "bonegraph", "n_slices": int(ph.voxels.shape[0]),
                "notes": [f"synthetic phantom seed {params.seed}"]}
    volume = Volume(ph.voxels, ph.spacing_mm, ph.origin_mm, ph.direction, metadata)
    names = {int(name.rsplit("_", 1)[1]): name for name in ph.poses}
    order = list(ph.order)
    truth = {
        "fixed": "fragment_1",
        "fragments": {
            name: {"displacement": ph.poses[name].tolist(), "volume_mm3": ph.volumes_mm3[name],
                   "axial_index": order.index(name)}
            for name in sorted(ph.poses)
        },
        "neighbours": [[order[a], order[a + 1]] for a in range(len(order) - 1)],
        "landmark_convention": "label '<a>~<b>:<i>' marks one anatomical point p of the fracture between "
                               "a and b, seen on a at T_a p and on b at T_b p (+ noise)",
        "spacing_mm": list(spacing),
        "shape": list(ph.voxels.shape),
        "seed": params.seed,
        "landmark_noise_mm": params.landmark_noise_mm,
    }
    return {
        "dicom": Files({f"phantom_ct/{k}": v for k, v in files.items()}),
        "volume": volume,
        "truth": Record(truth),
        "labels": LabelMap.on_grid_of(volume, ph.labels, names),
        "landmarks": Landmarks.from_dict(ph.landmarks),
    }
