"""artifacts/transform.py — ``Transforms``: one 4×4 rigid transform per fragment name.

Each matrix is (4, 4) float64, mm, LPS, and moves the fragment from where it was scanned
to where it belongs (``p' = T[:3, :3] @ p + T[:3, 3]``). A fragment without an entry stays
where it is (identity). The names are in *reduction order* when a reduction node made them:
the reference first, then each fragment after the one it was placed against.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass

import numpy as np

from bonegraph.artifacts.base import Artifact
from bonegraph.geometry.reduce.rigid_transform import checked_matrix


@dataclass(frozen=True, eq=False)
class Transforms(Artifact, kind="transforms"):
    """Ordered fragment names and their (4, 4) float64 rigid matrices (mm, LPS)."""

    names: tuple[str, ...]
    matrices: tuple[np.ndarray, ...]

    def __post_init__(self) -> None:
        names = tuple(str(n) for n in self.names)
        if len(names) != len(self.matrices):
            raise ValueError("Transforms needs one matrix per fragment name")
        if len(set(names)) != len(names):
            raise ValueError(f"transform names must be unique, got {names}")
        matrices = []
        for name, matrix in zip(names, self.matrices, strict=True):
            matrix = checked_matrix(matrix, f"transform of fragment {name!r}")
            matrix.setflags(write=False)
            matrices.append(matrix)
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "matrices", tuple(matrices))

    @classmethod
    def from_dict(cls, matrices: Mapping[str, np.ndarray]) -> Transforms:
        return cls(tuple(matrices), tuple(matrices.values()))

    def __len__(self) -> int:
        return len(self.names)

    def __iter__(self) -> Iterator[str]:
        return iter(self.names)

    def __getitem__(self, name: str) -> np.ndarray:
        """The fragment's matrix; identity when it has none (it does not move)."""
        if name in self.names:
            return self.matrices[self.names.index(name)]
        return np.eye(4)

    def items(self) -> Iterator[tuple[str, np.ndarray]]:
        return zip(self.names, self.matrices, strict=True)

    def summary(self) -> str:
        return f"transforms for {len(self)} fragments"

    def to_payload(self) -> tuple[dict, dict[str, np.ndarray]]:
        arrays = {"matrices": np.stack(self.matrices) if self.matrices else np.zeros((0, 4, 4))}
        return {"names": list(self.names)}, arrays

    @classmethod
    def from_payload(cls, meta: dict, arrays: dict[str, np.ndarray]) -> Transforms:
        return cls(tuple(meta["names"]), tuple(arrays["matrices"]))
