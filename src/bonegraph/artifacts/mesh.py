"""artifacts/mesh.py — ``Mesh`` (one triangle surface) and ``Fragments`` (named meshes).

Vertices are (n, 3) float64 in patient millimetres (LPS), faces (m, 3) int32 indices
into them. Optional per-vertex scalars ((n,) float64 each, e.g. ``depth_mm``) and
colours ((n, 3) uint8) travel with the mesh.
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bonegraph.artifacts.base import Artifact


@dataclass(frozen=True, eq=False)
class Mesh(Artifact, kind="mesh"):
    """A triangle mesh: ``vertices`` (n, 3) float64 mm, ``faces`` (m, 3) int32."""

    vertices: np.ndarray
    faces: np.ndarray
    vertex_scalars: Mapping[str, np.ndarray] = field(default_factory=dict)
    vertex_colors: np.ndarray | None = None

    def __post_init__(self) -> None:
        vertices = np.ascontiguousarray(self.vertices, dtype=np.float64)
        faces = np.ascontiguousarray(self.faces, dtype=np.int32)
        if vertices.ndim != 2 or vertices.shape[1] != 3:
            raise ValueError(f"vertices must be (n, 3), got {vertices.shape}")
        if faces.ndim != 2 or faces.shape[1] != 3:
            if faces.size == 0:
                faces = faces.reshape(0, 3)
            else:
                raise ValueError(f"faces must be (m, 3), got {faces.shape}")
        scalars = {}
        for name, values in dict(self.vertex_scalars).items():
            values = np.ascontiguousarray(values, dtype=np.float64)
            if values.shape != (len(vertices),):
                raise ValueError(f"vertex scalar {name!r} must be ({len(vertices)},)")
            scalars[name] = values
        colors = self.vertex_colors
        if colors is not None:
            colors = np.ascontiguousarray(colors, dtype=np.uint8)
            if colors.shape != (len(vertices), 3):
                raise ValueError(f"vertex colours must be ({len(vertices)}, 3)")
        for name, value in (("vertices", vertices), ("faces", faces)):
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        object.__setattr__(self, "vertex_scalars", scalars)
        object.__setattr__(self, "vertex_colors", colors)

    @property
    def n_vertices(self) -> int:
        return len(self.vertices)

    @property
    def n_faces(self) -> int:
        return len(self.faces)

    def replace(self, **changes: object) -> Mesh:
        """A copy with some fields changed (new vertices drop nothing else)."""
        fields = {
            "vertices": self.vertices,
            "faces": self.faces,
            "vertex_scalars": self.vertex_scalars,
            "vertex_colors": self.vertex_colors,
        }
        fields.update(changes)
        return Mesh(**fields)

    def summary(self) -> str:
        return f"mesh {self.n_faces} faces"

    def to_payload(self) -> tuple[dict, dict[str, np.ndarray]]:
        arrays = {"vertices": self.vertices, "faces": self.faces}
        for name, values in self.vertex_scalars.items():
            arrays[f"scalar:{name}"] = values
        if self.vertex_colors is not None:
            arrays["colors"] = self.vertex_colors
        return {"scalars": sorted(self.vertex_scalars)}, arrays

    @classmethod
    def from_payload(cls, meta: dict, arrays: dict[str, np.ndarray]) -> Mesh:
        return cls(
            vertices=arrays["vertices"],
            faces=arrays["faces"],
            vertex_scalars={n: arrays[f"scalar:{n}"] for n in meta["scalars"]},
            vertex_colors=arrays.get("colors"),
        )


@dataclass(frozen=True, eq=False)
class Fragments(Artifact, kind="fragments"):
    """Ordered, uniquely named meshes, one per bone fragment."""

    names: tuple[str, ...]
    meshes: tuple[Mesh, ...]

    def __post_init__(self) -> None:
        names, meshes = tuple(self.names), tuple(self.meshes)
        if len(names) != len(meshes):
            raise ValueError("Fragments needs one name per mesh")
        if len(set(names)) != len(names):
            raise ValueError(f"fragment names must be unique, got {names}")
        object.__setattr__(self, "names", names)
        object.__setattr__(self, "meshes", meshes)

    @classmethod
    def from_dict(cls, meshes: Mapping[str, Mesh]) -> Fragments:
        return cls(tuple(meshes), tuple(meshes.values()))

    def __len__(self) -> int:
        return len(self.names)

    def __getitem__(self, name: str) -> Mesh:
        try:
            return self.meshes[self.names.index(name)]
        except ValueError:
            raise KeyError(f"no fragment named {name!r}; have {list(self.names)}") from None

    def __iter__(self) -> Iterator[str]:
        return iter(self.names)

    def items(self) -> Iterator[tuple[str, Mesh]]:
        return zip(self.names, self.meshes, strict=True)

    def map(self, function) -> Fragments:
        """Apply ``function(name, mesh) -> Mesh`` to every fragment, keeping the order."""
        return Fragments(self.names, tuple(function(n, m) for n, m in self.items()))

    def summary(self) -> str:
        return f"{len(self)} fragments, {sum(m.n_faces for m in self.meshes)} faces"

    def to_payload(self) -> tuple[dict, dict[str, np.ndarray]]:
        meta: dict = {"names": list(self.names), "meshes": []}
        arrays: dict[str, np.ndarray] = {}
        for i, mesh in enumerate(self.meshes):
            mesh_meta, mesh_arrays = mesh.to_payload()
            meta["meshes"].append(mesh_meta)
            arrays.update({f"{i}/{k}": v for k, v in mesh_arrays.items()})
        return meta, arrays

    @classmethod
    def from_payload(cls, meta: dict, arrays: dict[str, np.ndarray]) -> Fragments:
        meshes = []
        for i, mesh_meta in enumerate(meta["meshes"]):
            prefix = f"{i}/"
            own = {k[len(prefix) :]: v for k, v in arrays.items() if k.startswith(prefix)}
            meshes.append(Mesh.from_payload(mesh_meta, own))
        return cls(tuple(meta["names"]), tuple(meshes))

    def export(self, out_dir: Path, name: str) -> list[Path]:
        """Graph output: ``<name>/<fragment>.stl`` (binary STL) per fragment."""
        from bonegraph.artifacts.stl import write_binary_stl

        folder = out_dir / name
        folder.mkdir(parents=True, exist_ok=True)
        paths = []
        for fragment, mesh in self.items():
            path = folder / f"{fragment}.stl"
            path.write_bytes(write_binary_stl(mesh.vertices, mesh.faces))
            paths.append(path)
        return paths
