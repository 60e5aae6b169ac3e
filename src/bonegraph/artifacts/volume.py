"""artifacts/volume.py — ``Volume`` (a CT in HU) and ``LabelMap`` (integer labels on its grid).

Grid convention, shared by both kinds: the voxel array is indexed ``[i0, i1, i2]`` (for a
DICOM series: slice, row, column); ``spacing_mm`` (3,) is the distance between voxel centres
along those three array axes; ``direction`` (3, 3) holds in its *columns* the unit patient
(LPS) directions of the three array axes; ``origin_mm`` (3,) is the LPS position of the
centre of voxel ``[0, 0, 0]``. Hence ``patient = origin + direction @ (index * spacing)``.
The direction may be left-handed (det −1), as for an axial DICOM stack ordered (z, y, x).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from bonegraph.artifacts.base import Artifact
from bonegraph.artifacts.data import _plain


def _grid(spacing_mm, origin_mm, direction) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    spacing = np.array(spacing_mm, dtype=np.float64).reshape(3)
    origin = np.array(origin_mm, dtype=np.float64).reshape(3)
    direction = np.array(direction, dtype=np.float64).reshape(3, 3)
    if not (np.isfinite(spacing).all() and (spacing > 0).all()):
        raise ValueError(f"spacing_mm must be three finite values > 0, got {spacing}")
    if not np.isfinite(origin).all():
        raise ValueError(f"origin_mm must be finite, got {origin}")
    if not np.allclose(direction.T @ direction, np.eye(3), atol=1e-4):
        raise ValueError("direction must be orthonormal (columns = unit LPS axis directions)")
    for value in (spacing, origin, direction):
        value.setflags(write=False)
    return spacing, origin, direction


class GridMixin:
    """Index ↔ patient (LPS mm) mapping shared by ``Volume`` and ``LabelMap``."""

    spacing_mm: np.ndarray
    origin_mm: np.ndarray
    direction: np.ndarray

    @property
    def shape(self) -> tuple[int, int, int]:
        return tuple(self._array().shape)

    @property
    def voxel_volume_mm3(self) -> float:
        return float(np.prod(self.spacing_mm))

    def index_to_patient(self) -> np.ndarray:
        """(4, 4) float64 affine mapping homogeneous voxel indices to LPS mm."""
        affine = np.eye(4)
        affine[:3, :3] = self.direction * self.spacing_mm[None, :]
        affine[:3, 3] = self.origin_mm
        return affine

    def same_grid(self, other: GridMixin) -> bool:
        return (
            self.shape == other.shape
            and np.allclose(self.spacing_mm, other.spacing_mm, atol=1e-6)
            and np.allclose(self.origin_mm, other.origin_mm, atol=1e-4)
            and np.allclose(self.direction, other.direction, atol=1e-6)
        )

    def grid_meta(self) -> dict:
        return {
            "spacing_mm": self.spacing_mm.tolist(),
            "origin_mm": self.origin_mm.tolist(),
            "direction": self.direction.tolist(),
        }

    def _array(self) -> np.ndarray:
        raise NotImplementedError


@dataclass(frozen=True, eq=False)
class Volume(GridMixin, Artifact, kind="volume"):
    """A CT volume: ``voxels`` (n0, n1, n2) HU (int16 or float32) on an LPS grid.

    ``metadata`` is de-identified series information (geometry and acquisition
    technique only, see ``io.dicom_series.KEPT_TAGS``) plus loader notes.
    """

    voxels: np.ndarray
    spacing_mm: np.ndarray
    origin_mm: np.ndarray
    direction: np.ndarray = field(default_factory=lambda: np.eye(3))
    metadata: Mapping = field(default_factory=dict)

    def __post_init__(self) -> None:
        voxels = np.asarray(self.voxels)
        if voxels.ndim != 3 or min(voxels.shape) < 1:
            raise ValueError(f"voxels must be a non-empty 3D array, got shape {voxels.shape}")
        if voxels.dtype not in (np.int16, np.float32):
            voxels = voxels.astype(np.float32 if voxels.dtype.kind == "f" else np.int16)
        voxels = np.ascontiguousarray(voxels)
        voxels.setflags(write=False)
        spacing, origin, direction = _grid(self.spacing_mm, self.origin_mm, self.direction)
        object.__setattr__(self, "voxels", voxels)
        object.__setattr__(self, "spacing_mm", spacing)
        object.__setattr__(self, "origin_mm", origin)
        object.__setattr__(self, "direction", direction)
        object.__setattr__(self, "metadata", _plain(dict(self.metadata), "volume.metadata"))

    def _array(self) -> np.ndarray:
        return self.voxels

    def summary(self) -> str:
        s = self.spacing_mm
        return f"volume {'x'.join(map(str, self.shape))} @ {s[0]:.3g}x{s[1]:.3g}x{s[2]:.3g} mm"

    def to_payload(self) -> tuple[dict, dict[str, np.ndarray]]:
        return {**self.grid_meta(), "metadata": self.metadata}, {"voxels": self.voxels}

    @classmethod
    def from_payload(cls, meta: dict, arrays: dict[str, np.ndarray]) -> Volume:
        return cls(arrays["voxels"], meta["spacing_mm"], meta["origin_mm"], meta["direction"],
                   meta["metadata"])


@dataclass(frozen=True, eq=False)
class LabelMap(GridMixin, Artifact, kind="label_map"):
    """Integer labels (n0, n1, n2) on a Volume grid; 0 = background.

    Stored as uint8 (masks, given as bool or uint8), uint16 or int32 (anything else), so a
    512×512×300 bone mask costs 79 MB, not 315 MB.

    ``names`` maps a label value to its name (e.g. ``{1: "fragment_1"}``); labels without
    an entry are called ``label_<value>``.
    """

    labels: np.ndarray
    spacing_mm: np.ndarray
    origin_mm: np.ndarray
    direction: np.ndarray = field(default_factory=lambda: np.eye(3))
    names: Mapping[int, str] = field(default_factory=dict)

    def __post_init__(self) -> None:
        labels = np.asarray(self.labels)
        if labels.ndim != 3 or min(labels.shape) < 1:
            raise ValueError(f"labels must be a non-empty 3D array, got shape {labels.shape}")
        if labels.dtype.kind not in "iub":
            raise ValueError(f"labels must be integers, got {labels.dtype}")
        if labels.dtype == np.bool_:
            labels = labels.view(np.uint8)
        if labels.dtype not in (np.uint8, np.uint16, np.int32):
            labels = labels.astype(np.int32)
        labels = np.ascontiguousarray(labels)
        labels.setflags(write=False)
        spacing, origin, direction = _grid(self.spacing_mm, self.origin_mm, self.direction)
        object.__setattr__(self, "labels", labels)
        object.__setattr__(self, "spacing_mm", spacing)
        object.__setattr__(self, "origin_mm", origin)
        object.__setattr__(self, "direction", direction)
        object.__setattr__(self, "names", {int(k): str(v) for k, v in dict(self.names).items()})

    @classmethod
    def on_grid_of(cls, grid: GridMixin, labels: np.ndarray, names: Mapping[int, str] | None = None
                   ) -> LabelMap:
        """Labels on the same grid as ``grid`` (a Volume or LabelMap)."""
        if tuple(np.shape(labels)) != grid.shape:
            raise ValueError(f"labels shape {np.shape(labels)} differs from the grid {grid.shape}")
        return cls(labels, grid.spacing_mm, grid.origin_mm, grid.direction, names or {})

    def _array(self) -> np.ndarray:
        return self.labels

    def present_labels(self) -> np.ndarray:
        """(k,) int32 sorted non-zero labels that occur."""
        from scipy import ndimage

        if self.labels.dtype == np.int32 and self.labels.min() < 0:
            values = np.unique(self.labels)
            return values[values != 0]
        boxes = ndimage.find_objects(self.labels)
        return np.array([k + 1 for k, box in enumerate(boxes) if box is not None], dtype=np.int32)

    def name_of(self, label: int) -> str:
        return self.names.get(int(label), f"label_{int(label)}")

    def summary(self) -> str:
        return f"label map {'x'.join(map(str, self.shape))}, {len(self.present_labels())} labels"

    def to_payload(self) -> tuple[dict, dict[str, np.ndarray]]:
        names = {str(k): v for k, v in sorted(self.names.items())}
        return {**self.grid_meta(), "names": names}, {"labels": self.labels}

    @classmethod
    def from_payload(cls, meta: dict, arrays: dict[str, np.ndarray]) -> LabelMap:
        names = {int(k): v for k, v in meta["names"].items()}
        return cls(arrays["labels"], meta["spacing_mm"], meta["origin_mm"], meta["direction"], names)
