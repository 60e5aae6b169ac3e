"""report/viewer_scene.py — the 3D viewer's scene: meshes reduced for viewing, their per-vertex
scalars, explode directions and camera presets, packed as one compressed binary buffer.

``viewer_scene(fragments, reference, overlap, pin_meshes, pin_rows, pairs, max_faces, assembly)`` returns
``(meta, packed)``. Every mesh with more than ``max_faces`` faces is reduced by quadric edge
collapse (``geometry.mesh.decimation``; the exported STL keeps full resolution), its vertices then
put on input vertices, so its scalars are carried exactly and a mesh with the same faces (before /
after a removal that keeps them) reuses the reduction (``ViewingMeshes``). ``packed`` is zlib (RFC 1950)
over little-endian arrays, each starting on a 4-byte boundary: ``position`` (n, 3) float32 mm,
``index`` (m, 3) uint32, and per vertex float32 ``gap`` (signed gap mm, NaN off the fracture
zones), ``deviation`` (mm, output only) and ``overlap`` (penetration depth mm of the input
into its neighbours, 0 outside). ``meta["meshes"][i]["arrays"][name] = [byte offset, count]``.

A fragment's explode direction is the sum, over its interfaces, of the unit normal pointing
away from the counterpart (the mean normal of its fracture zone facing that counterpart,
else the line between the two centroids); a pin moves with the mean of its two fragments.

``meta["assembly"]`` drives the assembly slider: the steps of an assembly plan
(``metrics.assembly_steps``) but the base, last placed first, each the ``meshes`` that come out
together (the fragment and its pins), its unit ``direction`` out and ``distance_mm``, its travel
plus a margin of ASSEMBLY_MARGIN × the scene's radius; empty without a plan.
"""

from __future__ import annotations

import zlib

import numpy as np
from scipy.spatial import cKDTree

from bonegraph.artifacts import Fragments, Mesh
from bonegraph.artifacts.overlap import OverlapMap
from bonegraph.geometry.mesh.decimation import decimate
from bonegraph.geometry.mesh.topology import distinct_corners
from bonegraph.report.figures import DEVIATION, GAP, pair_zones, zone_layer
from bonegraph.report.render import GREYS, view_rotation

PIN_COLOR = (0.45, 0.47, 0.52)
VIEWS = (("front", -60.0), ("back", 120.0))  # azimuths of the report's assembled pictures, 20 deg up
ELEVATION_DEG = 20.0
ASSEMBLY_MARGIN = 0.2  # of the scene's radius: how far past its travel a part is taken out, to be seen clear


class ViewingMeshes:
    """Meshes reduced to at most ``max_faces`` faces for the viewer: quadric collapse, each kept vertex
    then put on its nearest input vertex (faces that fold onto one vertex dropped), so scalars are
    carried exactly and a mesh with the same faces as one reduced before (a fragment before and after
    a removal that keeps faces) reuses that reduction on its own positions: the before / after switch
    changes only what the removal moved, and the 2 × 250k femur pair needs half the collapses
    (viewer_scene 26.7 → ~14 s at load 6; a collapse that keeps input positions took twice as long)."""

    def __init__(self, max_faces: int) -> None:
        self.max_faces = max_faces
        self.reductions: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []  # input faces, kept ids, faces

    def reduced(self, mesh: Mesh, scalars: dict[str, np.ndarray], name: str):
        """(vertices, faces, scalars) of ``mesh`` within the face budget; each (n,) scalar at the kept vertices."""
        if mesh.n_faces <= self.max_faces:
            return mesh.vertices, mesh.faces, scalars
        kept, faces = self._reduction(mesh, name)
        return mesh.vertices[kept], faces, {key: values[kept] for key, values in scalars.items()}

    def _reduction(self, mesh: Mesh, name: str) -> tuple[np.ndarray, np.ndarray]:
        for source_faces, kept, faces in self.reductions:
            if source_faces.shape == mesh.faces.shape and np.array_equal(source_faces, mesh.faces):
                return kept, faces
        vertices, faces = decimate(mesh.vertices, mesh.faces, self.max_faces, name=name)
        nearest = cKDTree(mesh.vertices).query(vertices)[1]
        corners = nearest[faces]
        kept, faces = np.unique(corners[distinct_corners(corners)], return_inverse=True)
        faces = faces.reshape(-1, 3)
        self.reductions.append((mesh.faces, kept, faces))
        return kept, faces


def overlap_depth(name: str, mesh: Mesh, overlap: OverlapMap | None) -> np.ndarray:
    """(n,) mm: how deep each input vertex lies inside another fragment (0 outside) — from the
    overlap map when it was made for this mesh, else from a negative ``gap_mm``."""
    if overlap is not None and name in overlap.fragments:
        if overlap.n_vertices[overlap.fragments.index(name)] == mesh.n_vertices:
            return overlap.depth(name)
    gap = mesh.vertex_scalars.get(GAP)
    if gap is None:
        return np.zeros(mesh.n_vertices)
    return np.where(np.isfinite(gap) & (gap < 0), -np.nan_to_num(gap), 0.0)


def explode_directions(fragments: Fragments, pairs: list[str]) -> dict[str, np.ndarray]:
    """Unit (3,) direction per fragment moving it away from its counterparts (zero if alone)."""
    centroids = {name: mesh.vertices.mean(axis=0) for name, mesh in fragments.items()}
    total = {name: np.zeros(3) for name in fragments.names}
    for pair in pairs:
        a, b = pair.split("|")
        if a not in total or b not in total:
            continue
        found = zone_layer(fragments, a, b)
        towards_b = found[1] if found is not None else centroids[b] - centroids[a]
        length = np.linalg.norm(towards_b)
        if length > 0:
            total[a] -= towards_b / length
            total[b] += towards_b / length
    return {name: v / np.linalg.norm(v) if np.linalg.norm(v) > 0 else v for name, v in total.items()}


def camera_presets(fragments: Fragments, pairs: list[str], centre: np.ndarray, radius: float) -> list[dict]:
    """Front, back and one face-on view per interface (of its first fragment's fracture zone)."""
    presets = []
    for name, azimuth in VIEWS:
        rotation = view_rotation(azimuth, ELEVATION_DEG)
        presets.append(_preset(name, centre, rotation[2], rotation[1], 4.0 * radius))
    for pair, _, b, layer, normal in pair_zones(fragments, pairs):
        target = layer.vertices[np.unique(layer.faces)].mean(axis=0)
        helper = np.array([0.0, 0.0, 1.0]) if abs(normal[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
        up = helper - normal * (helper @ normal)
        presets.append(_preset(pair, target, normal, up / np.linalg.norm(up), 2.0 * radius, hide=[b]))
    return presets


def assembly_moves(steps: list[dict], margin_mm: float) -> list[dict]:
    """The assembly slider's moves (see module doc) of the plan's ``steps``, each with its ``pins``."""
    return [
        {
            "fragment": step["fragment"],
            "meshes": [step["fragment"], *step["pins"]],
            "direction": np.round(step["direction_out"], 6).tolist(),
            "distance_mm": round(step["travel_mm"] + margin_mm, 4),
        }
        for step in reversed(steps)
        if step["direction_out"] is not None
    ]


def _preset(name: str, target, toward, up, distance: float, hide: list[str] | None = None) -> dict:
    return {
        "name": name,
        "target": np.round(target, 4).tolist(),
        "position": np.round(np.asarray(target) + distance * np.asarray(toward), 4).tolist(),
        "up": np.round(up, 6).tolist(),
        "hide": hide or [],
    }


class _Packer:
    """Arrays appended to one little-endian buffer, each 4-byte aligned, offsets recorded."""

    def __init__(self) -> None:
        self.chunks: list[bytes] = []
        self.size = 0

    def add(self, values: np.ndarray, dtype: str) -> list[int]:
        data = np.ascontiguousarray(values, dtype=dtype).ravel()
        offset = self.size
        self.chunks.append(data.tobytes())
        self.size += data.nbytes
        return [offset, int(data.size)]

    def packed(self) -> bytes:
        return zlib.compress(b"".join(self.chunks), 6)


def viewer_scene(
    fragments: Fragments,
    reference: Fragments | None,
    overlap: OverlapMap | None,
    pin_meshes: Fragments | None,
    pin_rows: list[dict],
    pairs: list[str],
    max_faces: int,
    assembly: list[dict] | None = None,
) -> tuple[dict, bytes]:
    """The scene's description and its packed arrays (see module doc); ``assembly`` the steps of an
    assembly plan with their pins (``metrics.assembly_steps``), None without a plan."""
    directions = explode_directions(fragments, pairs)
    packer, meshes, viewing = _Packer(), [], ViewingMeshes(max_faces)

    def add(name: str, kind: str, state: str, mesh: Mesh, scalars: dict, color, direction) -> None:
        v, f, s = viewing.reduced(mesh, scalars, name)
        arrays = {"position": packer.add(v, "<f4"), "index": packer.add(f, "<u4")}
        arrays.update({key: packer.add(values, "<f4") for key, values in s.items()})
        meshes.append(
            {
                "name": name,
                "kind": kind,
                "state": state,
                "color": [round(c, 4) for c in color],
                "faces_input": int(mesh.n_faces),
                "faces_shown": int(len(f)),
                "explode": np.round(direction, 6).tolist(),
                "arrays": arrays,
            }
        )

    for i, (name, mesh) in enumerate(fragments.items()):
        color = GREYS[i % len(GREYS)]
        scalars = {key: mesh.vertex_scalars[src] for key, src in (("gap", GAP), ("deviation", DEVIATION))
                   if src in mesh.vertex_scalars}
        add(name, "fragment", "after", mesh, scalars, color, directions[name])
        if reference is not None and name in reference.names:
            before = reference[name]
            scalars = {"overlap": overlap_depth(name, before, overlap)}
            if GAP in before.vertex_scalars:
                scalars["gap"] = before.vertex_scalars[GAP]
            add(name, "fragment", "before", before, scalars, color, directions[name])
    joins = {row.get("pin"): (row.get("fragment_a"), row.get("fragment_b")) for row in pin_rows}
    for name, mesh in (pin_meshes.items() if pin_meshes is not None else []):
        ends = [directions[f] for f in joins.get(name, ()) if f in directions]
        add(name, "pin", "after", mesh, {}, PIN_COLOR, np.mean(ends, axis=0) if ends else np.zeros(3))
    everything = np.concatenate([m.vertices for m in fragments.meshes])
    low, high = everything.min(axis=0), everything.max(axis=0)
    centre, radius = (low + high) / 2, float(np.linalg.norm(high - low) / 2)
    meta = {
        "meshes": meshes,
        "max_faces": int(max_faces),
        "centre": np.round(centre, 4).tolist(),
        "radius": round(radius, 4),
        "explode_mm": round(0.6 * radius, 3),
        "presets": camera_presets(fragments, pairs, centre, radius),
        "assembly": assembly_moves(assembly or [], ASSEMBLY_MARGIN * radius),
    }
    return meta, packer.packed()
