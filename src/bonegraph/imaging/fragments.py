"""imaging/fragments.py — split a bone mask into fragment labels (1 = largest).

Connected components (face connectivity by default) with a minimum volume in mm³; a
distance-transform watershed for fragments that touch by a voxel or two; or labels taken
from a label map (e.g. a manual or network segmentation), keeping their numbers.
"""

from __future__ import annotations

import numpy as np

from bonegraph.imaging.crop import box_around


def label_voxel_counts(labels: np.ndarray) -> dict[int, int]:
    """{label: voxel count} of the non-zero labels, each counted inside its bounding box only."""
    from scipy import ndimage

    boxes = ndimage.find_objects(labels)
    return {k + 1: int(np.count_nonzero(labels[box] == k + 1))
            for k, box in enumerate(boxes) if box is not None}


def _by_volume(labels: np.ndarray, voxel_mm3: float, min_volume_mm3: float) -> np.ndarray:
    """Renumber labels 1..k by decreasing volume, dropping those under ``min_volume_mm3``."""
    counts = np.bincount(labels.ravel())
    counts[0] = 0
    keep = np.flatnonzero((counts > 0) & (counts * voxel_mm3 >= min_volume_mm3))
    keep = keep[np.argsort(-counts[keep], kind="stable")]
    lookup = np.zeros(len(counts), dtype=np.int32)
    lookup[keep] = np.arange(1, len(keep) + 1, dtype=np.int32)
    return lookup[labels]


def connected_fragments(mask: np.ndarray, spacing_mm: np.ndarray, min_volume_mm3: float = 50.0,
                        connectivity: int = 1) -> np.ndarray:
    """(n0, n1, n2) int32 labels of the connected components of ``mask``, largest = 1.

    ``connectivity`` 1 = voxels sharing a face, 2 = an edge, 3 = a corner.
    """
    from scipy import ndimage

    out = np.zeros(mask.shape, dtype=np.int32)
    if not mask.any():
        return out
    box = box_around(mask, spacing_mm, 0.0)
    structure = ndimage.generate_binary_structure(3, connectivity)
    labels, _ = ndimage.label(mask[box], structure=structure)
    out[box] = _by_volume(labels, float(np.prod(spacing_mm)), min_volume_mm3)
    return out


def watershed_fragments(mask: np.ndarray, spacing_mm: np.ndarray, min_volume_mm3: float = 50.0,
                        neck_mm: float = 1.0) -> np.ndarray:
    """Labels like ``connected_fragments``, also cutting necks thinner than 2 × ``neck_mm``.

    Seeds are the components of the mask eroded by ``neck_mm`` (distance transform, mm);
    a watershed on the negated distance grows them back to the whole mask.
    """
    from scipy import ndimage
    from skimage.segmentation import watershed

    out = np.zeros(mask.shape, dtype=np.int32)
    if not mask.any():
        return out
    box = box_around(mask, spacing_mm, 0.0)
    local = np.pad(mask[box], 1)
    distance = ndimage.distance_transform_edt(local, sampling=spacing_mm)
    seeds, _ = ndimage.label(distance > neck_mm)
    seeds = _by_volume(seeds, float(np.prod(spacing_mm)), 0.0)
    grown = watershed(-distance, seeds, mask=local)
    out[box] = _by_volume(grown[1:-1, 1:-1, 1:-1], float(np.prod(spacing_mm)), min_volume_mm3)
    return out


def fragments_from_labels(labels: np.ndarray, spacing_mm: np.ndarray, min_volume_mm3: float = 0.0,
                          mask: np.ndarray | None = None) -> np.ndarray:
    """Labels of a label map (restricted to ``mask``), keeping their numbers; small ones dropped."""
    labels = np.where(mask, labels, 0) if mask is not None else np.asarray(labels)
    labels = labels.astype(np.int32)
    if labels.min() < 0:
        raise ValueError("label values must be >= 0")
    voxel_mm3 = float(np.prod(spacing_mm))
    small = [k for k, n in label_voxel_counts(labels).items() if n * voxel_mm3 < min_volume_mm3]
    if small:
        labels = np.where(np.isin(labels, small), 0, labels)
    return labels
