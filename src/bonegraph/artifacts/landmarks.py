"""artifacts/landmarks.py — ``Landmarks``: named points per fragment, paired by label.

Each fragment has its own labelled points ((k, 3) float64, patient mm, LPS) and a
weight per point ((k,) float64, > 0, default 1). A *pair* is the same label on two
fragments: ``L3`` clicked on the proximal and ``L3`` on the distal fragment are the
two sides of one correspondence.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass

import numpy as np

from bonegraph.artifacts.base import Artifact
from bonegraph.errors import InputDataError


@dataclass(frozen=True, eq=False)
class Landmarks(Artifact, kind="landmarks"):
    """Per fragment: ``labels`` (k,), ``points`` (k, 3) float64 mm LPS, ``weights`` (k,) float64."""

    names: tuple[str, ...]
    labels: tuple[tuple[str, ...], ...]
    points: tuple[np.ndarray, ...]
    weights: tuple[np.ndarray, ...]

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        labels = tuple(tuple(str(x) for x in group) for group in self.labels)
        if not (len(names) == len(labels) == len(self.points) == len(self.weights)):
            raise ValueError("Landmarks needs labels, points and weights for every fragment")
        if len(set(names)) != len(names):
            raise ValueError(f"landmark fragment names must be unique, got {names}")
        points, weights = [], []
        for name, group, xyz, w in zip(names, labels, self.points, self.weights, strict=True):
            xyz = np.array(xyz, dtype=np.float64).reshape(-1, 3) if np.size(xyz) else np.zeros((0, 3))
            w = np.array(w, dtype=np.float64).reshape(-1)
            if len(xyz) != len(group) or len(w) != len(group):
                raise ValueError(f"fragment {name!r}: {len(group)} labels need as many points and weights")
            duplicated = sorted({x for x in group if group.count(x) > 1})
            if duplicated:
                raise InputDataError(f"fragment {name!r}: landmark labels {duplicated} appear twice; "
                                     "give every point of a fragment its own label")
            bad = [group[i] for i in np.flatnonzero(~np.isfinite(xyz).all(axis=1))]
            if bad:
                raise InputDataError(f"fragment {name!r}: landmarks {bad} have NaN or infinite "
                                     "coordinates; re-place them")
            bad = [group[i] for i in np.flatnonzero(~(np.isfinite(w) & (w > 0)))]
            if bad:
                raise InputDataError(f"fragment {name!r}: landmarks {bad} need a finite weight > 0")
            xyz.setflags(write=False)
            w.setflags(write=False)
            points.append(xyz)
            weights.append(w)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "labels", labels)
        object.__setattr__(self, "points", tuple(points))
        object.__setattr__(self, "weights", tuple(weights))

    @classmethod
    def from_dict(
        cls,
        points: Mapping[str, Mapping[str, Sequence[float]]],
        weights: Mapping[str, Mapping[str, float]] | None = None,
    ) -> Landmarks:
        """``{"fragment_2": {"L1": (x, y, z), ...}, ...}`` (mm, LPS); optional weights alike."""
        weights = weights or {}
        names, labels, xyz, w = [], [], [], []
        for name, group in points.items():
            names.append(name)
            labels.append(tuple(group))
            xyz.append(np.array([tuple(p) for p in group.values()], dtype=np.float64).reshape(-1, 3))
            own = weights.get(name, {})
            w.append(np.array([own.get(label, 1.0) for label in group], dtype=np.float64))
        return cls(tuple(names), tuple(labels), tuple(xyz), tuple(w))

    def to_dict(self) -> dict[str, dict[str, tuple[float, float, float]]]:
        """Inverse of ``from_dict`` (points only)."""
        return {
            name: {label: tuple(map(float, p)) for label, p in zip(group, xyz, strict=True)}
            for name, group, xyz in zip(self.names, self.labels, self.points, strict=True)
        }

    def __len__(self) -> int:
        return len(self.names)

    def __iter__(self) -> Iterator[str]:
        return iter(self.names)

    def __contains__(self, name: object) -> bool:
        return name in self.names

    def fragment(self, name: str) -> tuple[tuple[str, ...], np.ndarray, np.ndarray]:
        """(labels (k,), points (k, 3) float64 mm, weights (k,) float64) of one fragment."""
        try:
            i = self.names.index(name)
        except ValueError:
            raise InputDataError(f"no landmarks for fragment {name!r}; have {list(self.names)}") from None
        return self.labels[i], self.points[i], self.weights[i]

    def pairs(self, moving: str, fixed: str) -> tuple[tuple[str, ...], np.ndarray, np.ndarray, np.ndarray]:
        """Labels shared by ``moving`` and ``fixed`` (in ``moving``'s order) and their points.

        Returns (labels (k,), moving_pts (k, 3), fixed_pts (k, 3), weights (k,)); a pair's
        weight is the product of its two points' weights.
        """
        m_labels, m_pts, m_w = self.fragment(moving)
        f_labels, f_pts, f_w = self.fragment(fixed)
        f_index = {label: i for i, label in enumerate(f_labels)}
        mi = np.array([i for i, label in enumerate(m_labels) if label in f_index], dtype=np.intp)
        fi = np.array([f_index[m_labels[i]] for i in mi], dtype=np.intp)
        labels = tuple(m_labels[i] for i in mi)
        return labels, m_pts[mi], f_pts[fi], m_w[mi] * f_w[fi]

    def unpaired(self) -> dict[str, tuple[str, ...]]:
        """Per fragment, the labels that no other fragment has (empty entries omitted)."""
        out = {}
        for name, group in zip(self.names, self.labels, strict=True):
            others = {x for n, g in zip(self.names, self.labels, strict=True) if n != name for x in g}
            lonely = tuple(x for x in group if x not in others)
            if lonely:
                out[name] = lonely
        return out

    def summary(self) -> str:
        return f"landmarks {sum(len(g) for g in self.labels)} points on {len(self)} fragments"

    def to_payload(self) -> tuple[dict, dict[str, np.ndarray]]:
        meta = {"names": list(self.names), "labels": [list(g) for g in self.labels]}
        arrays: dict[str, np.ndarray] = {}
        for i in range(len(self.names)):
            arrays[f"{i}/points"] = self.points[i]
            arrays[f"{i}/weights"] = self.weights[i]
        return meta, arrays

    @classmethod
    def from_payload(cls, meta: dict, arrays: dict[str, np.ndarray]) -> Landmarks:
        n = len(meta["names"])
        return cls(
            tuple(meta["names"]),
            tuple(tuple(g) for g in meta["labels"]),
            tuple(arrays[f"{i}/points"] for i in range(n)),
            tuple(arrays[f"{i}/weights"] for i in range(n)),
        )
