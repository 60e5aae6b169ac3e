"""Mesh output: binary STL per fragment, PLY with colours/scalars, one 3MF build with all fragments.

Each export returns ``Files`` (written by the scheduler under the run's --out folder) and a
``Table`` saying, per fragment, whether it is watertight; a fragment that is not is still
exported, with a warning in that table, never silently.
"""

from __future__ import annotations

import re

from pydantic import field_validator

from bonegraph.artifacts import Files, Fragments, Table
from bonegraph.artifacts.data import safe_relative_path
from bonegraph.params import Params, param
from bonegraph.registry import node


class ExportParams(Params):
    folder: str = param("", "Sub-folder of the output folder for the files (empty: top level)")

    @field_validator("folder")
    @classmethod
    def _relative_folder(cls, folder: str) -> str:
        if folder.strip("/"):
            safe_relative_path(folder.strip("/"))  # raises ValueError for '..', drives, absolute paths
        return folder


class Export3MFParams(Params):
    filename: str = param("fragments.3mf", "Name of the 3MF file")


def safe_file_name(name: str) -> str:
    """A fragment name as a portable file name: letters, digits, '.', '_' and '-' only."""
    cleaned = re.sub(r"[^A-Za-z0-9._-]+", "_", name).strip("._")
    return cleaned or "fragment"


def _relative(folder: str, file_name: str) -> str:
    return f"{folder.strip('/')}/{file_name}" if folder.strip("/") else file_name


def export_report(fragments: Fragments, files: dict[str, str]) -> Table:
    """One row per fragment: file, faces, watertight, and a warning when it is not."""
    from bonegraph.geometry.mesh.topology import edge_topology

    rows = []
    for name, mesh in fragments.items():
        topo = edge_topology(mesh.faces)
        watertight = mesh.n_faces > 0 and topo.n_boundary_edges == 0 and topo.n_nonmanifold_edges == 0
        warning = (
            ""
            if watertight
            else (
                f"NOT watertight ({topo.n_boundary_edges} boundary, "
                f"{topo.n_nonmanifold_edges} non-manifold edges): slicers may fail; "
                "run mesh.clean and mesh.fill_holes"
            )
        )
        rows.append(
            {
                "fragment": name,
                "file": files[name],
                "faces": mesh.n_faces,
                "watertight": watertight,
                "warning": warning,
            }
        )
    return Table(tuple(rows), "export")


def unique_file_names(fragments: Fragments, folder: str, suffix: str) -> dict[str, str]:
    """Fragment name -> relative output path, sanitised and made unique."""
    out: dict[str, str] = {}
    used: set[str] = set()
    for name in fragments.names:
        base = safe_file_name(name)
        candidate, k = base, 1
        while candidate.lower() in used:
            candidate, k = f"{base}_{k}", k + 1
        used.add(candidate.lower())
        out[name] = _relative(folder, candidate + suffix)
    return out


@node(
    "io.export_stl",
    version=1,
    inputs={"fragments": Fragments},
    outputs={"files": Files, "report": Table},
    params=ExportParams,
)
def export_stl(*, fragments: Fragments, params: ExportParams) -> dict:
    """One binary STL per fragment (file names sanitised), with a watertightness report."""
    from bonegraph.artifacts.stl import write_binary_stl

    names = unique_file_names(fragments, params.folder, ".stl")
    files = {
        names[n]: write_binary_stl(m.vertices, m.faces, n.encode("utf-8", "replace"))
        for n, m in fragments.items()
    }
    return {"files": Files(files), "report": export_report(fragments, names)}


@node(
    "io.export_ply",
    version=1,
    inputs={"fragments": Fragments},
    outputs={"files": Files, "report": Table},
    params=ExportParams,
)
def export_ply(*, fragments: Fragments, params: ExportParams) -> dict:
    """One binary PLY per fragment with vertex colours and scalars, with a watertightness report."""
    from bonegraph.io.meshes import ply_bytes

    names = unique_file_names(fragments, params.folder, ".ply")
    files = {
        names[n]: ply_bytes(m.vertices, m.faces, m.vertex_scalars, m.vertex_colors)
        for n, m in fragments.items()
    }
    return {"files": Files(files), "report": export_report(fragments, names)}


@node(
    "io.export_3mf",
    version=2,
    inputs={"fragments": Fragments},
    outputs={"files": Files, "report": Table},
    params=Export3MFParams,
)
def export_3mf(*, fragments: Fragments, params: Export3MFParams) -> dict:
    """One 3MF file (mm) with every fragment as an object of a single build, with a watertightness report."""
    from bonegraph.io.threemf import threemf_bytes

    filename = params.filename if params.filename.lower().endswith(".3mf") else params.filename + ".3mf"
    content = threemf_bytes((n, m.vertices, m.faces) for n, m in fragments.items())
    return {
        "files": Files({filename: content}),
        "report": export_report(fragments, dict.fromkeys(fragments.names, filename)),
    }
