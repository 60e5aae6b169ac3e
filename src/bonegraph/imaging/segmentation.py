"""imaging/segmentation.py — bone masks and HU classes from a CT volume.

Default bone window: ``low_hu = 200``. Soft tissue, muscle and unenhanced blood lie below
~100 HU, contrast-enhanced vessels mostly below ~200–300 HU, while cortical bone is
> 1000 HU and adult cancellous bone ~150–400 HU; 200 HU keeps cortex and most of the
trabecular bone and the interior left out is restored by ``fill_internal``. It also works on
crops whose background was set to 0 HU (not −1000), unlike "body" thresholds.
"""

from __future__ import annotations

import numpy as np

DEFAULT_BONE_HU = 200.0


def threshold(voxels: np.ndarray, low_hu: float = DEFAULT_BONE_HU, high_hu: float | None = None
              ) -> np.ndarray:
    """(n0, n1, n2) bool mask of ``low_hu <= HU`` (and ``HU <= high_hu`` when given)."""
    mask = voxels >= low_hu
    if high_hu is not None:
        mask &= voxels <= high_hu
    return mask


def histogram(voxels: np.ndarray, mask: np.ndarray | None = None, bin_hu: float = 4.0
              ) -> tuple[np.ndarray, np.ndarray]:
    """(counts (k,), bin centres (k,) HU) of the voxels (inside ``mask``), bins ``bin_hu`` wide."""
    values = voxels[mask] if mask is not None else voxels.ravel()
    lo = float(values.min())
    index = np.floor((values - lo) / bin_hu).astype(np.int64)
    counts = np.bincount(index.ravel())
    return counts, lo + (np.arange(len(counts)) + 0.5) * bin_hu


def otsu_thresholds(voxels: np.ndarray, classes: int = 2, mask: np.ndarray | None = None,
                    hu_range: tuple[float, float] = (-1024.0, 3071.0)) -> np.ndarray:
    """(classes − 1,) HU thresholds maximising between-class variance (multi-Otsu).

    Computed on a histogram of the voxels inside ``mask`` clipped to ``hu_range``.
    """
    from skimage.filters import threshold_multiotsu, threshold_otsu

    clipped = np.clip(voxels if mask is None else voxels[mask], *hu_range)
    counts, centres = histogram(clipped)
    if np.count_nonzero(counts) < classes:
        raise ValueError(f"the volume has fewer than {classes} distinct HU levels for Otsu")
    if classes == 2:
        return np.array([threshold_otsu(hist=(counts, centres))], dtype=np.float64)
    return np.asarray(threshold_multiotsu(classes=classes, hist=(counts, centres)), dtype=np.float64)


def multi_region(voxels: np.ndarray, thresholds_hu: np.ndarray) -> np.ndarray:
    """(n0, n1, n2) uint8 class per voxel: 0 below ``thresholds_hu[0]``, k from ``thresholds_hu[k-1]``."""
    thresholds_hu = np.sort(np.asarray(thresholds_hu, dtype=np.float64))
    return np.digitize(voxels, thresholds_hu).astype(np.uint8)
