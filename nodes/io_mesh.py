"""Mesh input: STL (binary/ASCII), PLY, OBJ, OFF files, folders or globs into Mesh / Fragments."""

from __future__ import annotations

import re
from pathlib import PurePosixPath
from typing import Literal

import numpy as np

from bonegraph.artifacts import Fragments, InputPath, Mesh
from bonegraph.errors import InputFileError
from bonegraph.params import Params, param
from bonegraph.registry import node

UNIT_TO_MM = {"mm": 1.0, "cm": 10.0, "m": 1000.0, "inch": 25.4}
MESH_SUFFIXES = (".stl", ".ply", ".obj", ".off")


class LoadMeshParams(Params):
    units: Literal["mm", "cm", "m", "inch"] = param(
        "mm", "Length unit of the file's coordinates (scaled to mm)"
    )
    frame: Literal["LPS", "RAS"] = param(
        "LPS", "Patient frame of the file: RAS (3D Slicer default) is turned into LPS by negating x and y"
    )
    max_file_mb: float = param(1024.0, "Refuse files larger than this", unit="MB", gt=0)


class LoadFragmentsParams(LoadMeshParams):
    split_shells: bool = param(
        False, "Make each closed shell of a file its own fragment (<file>_0 is the largest, then _1...)"
    )


def read_as_mesh(path, params: LoadMeshParams) -> Mesh:
    """One file as a ``Mesh`` in LPS millimetres; a file whose every face is degenerate (a repeated
    corner, or thinner than float32 resolution: ``readback.zero_area_faces``) is refused naming it."""
    from bonegraph.geometry.mesh.readback import zero_area_faces
    from bonegraph.io.meshes import read_mesh

    found = read_mesh(path, max_bytes=int(params.max_file_mb * 2**20))
    if zero_area_faces(found.vertices, found.faces).all():
        raise InputFileError(
            path, f"all {len(found.faces)} faces are degenerate (zero area), so the file holds no surface; "
            "export it again from the segmentation (in mm) or leave the file out"
        )
    vertices = found.vertices * UNIT_TO_MM[params.units]
    if params.frame == "RAS":
        vertices = vertices * np.array([-1.0, -1.0, 1.0])  # a rotation by 180 deg: winding is kept
    return Mesh(vertices, found.faces, found.vertex_scalars, found.vertex_colors)


def fragment_name(relative: str) -> str:
    """Fragment name from a relative file name: folders joined by '_', suffix dropped."""
    stem = PurePosixPath(relative).with_suffix("").as_posix().replace("/", "_")
    return re.sub(r"\s+", "_", stem.strip())


def mesh_files(path: InputPath) -> list[tuple[str, object]]:
    """(relative name, file) of the mesh files in ``path``; other files in a folder are skipped."""
    named = list(zip(path.relative_names(), path.files, strict=True))
    if len(named) == 1:
        return named
    meshes = [(n, f) for n, f in named if f.suffix.lower() in MESH_SUFFIXES]
    if not meshes:
        raise InputFileError(path.root, f"holds no mesh file ({', '.join(MESH_SUFFIXES)})")
    return meshes


@node("io.load_mesh", version=1, inputs={"path": InputPath}, outputs={"mesh": Mesh}, params=LoadMeshParams)
def load_mesh(*, path: InputPath, params: LoadMeshParams) -> dict:
    """Read one mesh file (STL binary/ASCII, PLY, OBJ, OFF) into a Mesh in LPS millimetres."""
    files = mesh_files(path)
    if len(files) != 1:
        raise InputFileError(
            path.root, f"io.load_mesh takes one file, got {len(files)}; use io.load_fragments"
        )
    return {"mesh": read_as_mesh(files[0][1], params)}


@node(
    "io.load_fragments",
    version=1,
    inputs={"path": InputPath},
    outputs={"fragments": Fragments},
    params=LoadFragmentsParams,
)
def load_fragments(*, path: InputPath, params: LoadFragmentsParams) -> dict:
    """Read a mesh file, list, folder or glob into Fragments named after the files (or their shells)."""
    meshes: dict[str, Mesh] = {}
    for relative, file in mesh_files(path):
        mesh = read_as_mesh(file, params)
        name = fragment_name(relative)
        parts = split_shells(mesh) if params.split_shells else [mesh]
        names = [f"{name}_{i}" for i in range(len(parts))] if params.split_shells else [name]
        for part_name, part in zip(names, parts, strict=True):
            if part_name in meshes:
                raise InputFileError(file, f"fragment name {part_name!r} is used twice; rename a file")
            meshes[part_name] = part
    return {"fragments": Fragments.from_dict(meshes)}


def split_shells(mesh: Mesh) -> list[Mesh]:
    """The connected components of ``mesh``, largest first, each with its own vertices."""
    from bonegraph.geometry.mesh.cleaning import submesh
    from bonegraph.geometry.mesh.topology import connected_components

    count, labels = connected_components(mesh.faces, mesh.n_vertices)
    parts = []
    for label in range(count):
        vertices, faces, kept = submesh(mesh.vertices, mesh.faces, labels == label)
        scalars = {k: v[kept] for k, v in mesh.vertex_scalars.items()}
        colors = mesh.vertex_colors[kept] if mesh.vertex_colors is not None else None
        parts.append(Mesh(vertices, faces, scalars, colors))
    return parts
