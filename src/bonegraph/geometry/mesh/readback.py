"""geometry/mesh/readback.py — a mesh as print software reads it, checked and repaired.

STL has no vertex indices: a slicer rounds every corner to float32 and welds corners by exact
position. Distinct vertices closer than float32 resolution then become one, their faces
degenerate, and what was a closed surface may read as holes, folds or several bodies.
``as_read(V, F)`` gives that reading; ``read_problems`` lists what a slicer would repair (zero-area
facets, open or non-manifold edges and vertices, faces turned against their neighbours, a shell
inside out); ``repaired`` collapses degenerate facets onto their shortest edge, drops the
duplicate faces that leaves and orients the shells outward; where edges or vertices are still
non-manifold (two sheets welded together along an edge), ``refilled`` cuts out the faces around
them and closes the hole (PyMeshLab, flat), the smallest patch that reads clean; ``printable_shells``
does all of it and splits the result into its shells (specks below a volume dropped).
"""

from __future__ import annotations

import numpy as np

from bonegraph.geometry.mesh.hole_filling import fill_holes
from bonegraph.geometry.mesh.neighbourhood import faces_touching, grow, vertex_adjacency
from bonegraph.geometry.mesh.topology import (
    connected_components,
    distinct_corners,
    edge_topology,
    face_cross,
    graph_components,
    nonmanifold_vertices,
    orient_faces,
    signed_volumes,
)
from bonegraph.io.meshes import weld_corners

REFILL_RINGS = (1, 2, 3)  # edge rings cut out around a non-manifold spot, the fewest that read clean
MIN_PIECE_FACES = 4  # pieces this small that the cut leaves apart are dropped with it
FLOAT32_ULPS = 4  # a facet lower than this many float32 steps (at the mesh's largest coordinate) has no area
REPAIR_ROUNDS = 4


def as_read(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(vertices (k, 3) float64 of float32 values mm, faces (m, 3) int32)``: the corners of (V, F)
    rounded to float32 and welded by exact position, as a slicer reads the STL."""
    return weld_corners(np.asarray(vertices, dtype=np.float64)[np.asarray(faces, dtype=np.int64)].reshape(-1, 3))


def zero_area_faces(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(m,) bool: faces with a repeated corner or lower (twice the area over the longest edge) than
    ``FLOAT32_ULPS`` float32 steps at the largest coordinate of ``vertices`` (n, 3) mm."""
    faces = np.asarray(faces, dtype=np.int64)
    if not len(faces):
        return np.zeros(0, dtype=bool)
    tri = vertices[faces]
    longest = np.linalg.norm(tri - np.roll(tri, 1, axis=1), axis=2).max(axis=1)
    height = np.divide(np.linalg.norm(face_cross(vertices, faces), axis=1), longest,
                       out=np.zeros(len(faces)), where=longest > 0)
    step = FLOAT32_ULPS * np.spacing(np.float32(max(np.abs(vertices).max(), 1.0)))
    return ~distinct_corners(faces) | (height <= step)


def read_problems(vertices: np.ndarray, faces: np.ndarray) -> list[str]:
    """What a slicer would repair in the welded mesh (``vertices`` (n, 3) mm, ``faces`` (m, 3)):
    e.g. ``["3 zero-area facets", "12 open edges"]``; empty when every shell is closed, manifold,
    consistently oriented and outward."""
    faces = np.asarray(faces, dtype=np.int64)
    if not len(faces):
        return ["no facets"]
    topo = edge_topology(faces)
    count, labels = connected_components(faces, len(vertices))
    shell_volume = np.bincount(labels, weights=signed_volumes(vertices, faces), minlength=count)
    found = {
        "zero-area facets": int(zero_area_faces(vertices, faces).sum()),
        "open edges": topo.n_boundary_edges,
        "non-manifold edges": topo.n_nonmanifold_edges,
        "non-manifold vertices": len(nonmanifold_vertices(faces, len(vertices), topo)),
        "edges whose two facets disagree in orientation": topo.n_misoriented_edges,
        "shells inside out": int(np.count_nonzero(shell_volume < 0)),
    }
    return [f"{n} {what}" for what, n in found.items() if n]


def repaired(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, dict]:
    """``(vertices, faces int32, counts)``: zero-area facets collapsed along their shortest edge
    (its ends merged at the end that is not the facet's middle corner, the one facing its longest
    edge, so a sliver's apex moves onto the edge it lies on) until none is left, duplicate faces dropped (a
    face repeated an even number of times goes entirely: a fin with no inside), unused vertices
    removed and every shell oriented outward. ``counts``: collapsed_facets, duplicate_faces_removed."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    counts = {"collapsed_facets": 0, "duplicate_faces_removed": 0}
    for _ in range(REPAIR_ROUNDS):
        flat = zero_area_faces(vertices, faces)
        if not flat.any():
            break
        counts["collapsed_facets"] += int(flat.sum())
        tri = faces[flat]
        ends = np.stack([tri, np.roll(tri, -1, axis=1)], axis=2)  # (k, 3, 2) corner-edge ends
        length = np.linalg.norm(vertices[ends[:, :, 0]] - vertices[ends[:, :, 1]], axis=2)
        short = ends[np.arange(len(tri)), length.argmin(axis=1)]
        middle = np.zeros(len(vertices), dtype=bool)  # the corner facing the longest edge lies between the others
        middle[tri[np.arange(len(tri)), (length.argmax(axis=1) + 2) % 3]] = True
        _, group = graph_components(len(vertices), short[:, 0], short[:, 1])
        key = middle * np.int64(len(vertices)) + np.arange(len(vertices))
        first = np.full(group.max() + 1, 2 * len(vertices))
        np.minimum.at(first, group, key)
        faces = (first % len(vertices))[group][faces]
        faces = faces[distinct_corners(faces)]
        _, index, repeats = np.unique(np.sort(faces, axis=1), axis=0, return_index=True, return_counts=True)
        keep = np.zeros(len(faces), dtype=bool)
        keep[index[repeats % 2 == 1]] = True
        counts["duplicate_faces_removed"] += int(len(faces) - keep.sum())
        faces = faces[keep]
    used, compact = np.unique(faces, return_inverse=True)
    vertices, faces = vertices[used], compact.reshape(-1, 3)
    faces, _ = orient_faces(vertices, faces)
    return vertices, faces, counts


def compact(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(V, F) without the vertices no face uses (faces renumbered, int64)."""
    used, index = np.unique(faces, return_inverse=True)
    return vertices[used], index.reshape(-1, 3)


def refilled(vertices: np.ndarray, faces: np.ndarray) -> tuple[np.ndarray, np.ndarray, int]:
    """``(vertices, faces, faces cut out)``: the faces within ``REFILL_RINGS`` edge rings of every
    non-manifold edge and vertex removed (with pieces under ``MIN_PIECE_FACES`` the cut leaves apart)
    and the holes closed flat, with the fewest rings after which the part reads clean as welded;
    unchanged (0 cut) when none does, or when the part has open edges of its own."""
    topo = edge_topology(faces)
    spots = np.zeros(len(vertices), dtype=bool)
    spots[topo.nonmanifold_edges.ravel()] = True
    spots[nonmanifold_vertices(faces, len(vertices), topo)] = True
    if not spots.any() or topo.n_boundary_edges:
        return vertices, faces, 0  # nothing welded together, or a real hole: not this repair's to close
    adjacency = vertex_adjacency(faces, len(vertices))
    for rings in REFILL_RINGS:
        cut = faces_touching(faces, grow(spots, adjacency, rings))
        kept_v, kept_f = compact(vertices, faces[~cut])
        count, labels = connected_components(kept_f, len(kept_v))
        big = np.bincount(labels, minlength=count) >= MIN_PIECE_FACES
        kept_v, kept_f = compact(kept_v, kept_f[big[labels]])
        if edge_topology(kept_f).n_nonmanifold_edges:
            continue  # the cut did not reach every spot: more rings
        filled_v, filled_f, _ = fill_holes(kept_v, kept_f, refine=False, fair_iterations=0)
        filled_f, _ = orient_faces(filled_v, filled_f)
        if not read_problems(*as_read(filled_v, filled_f)):
            return filled_v, filled_f, int(cut.sum())
    return vertices, faces, 0


def printable_shells(
    name: str, vertices: np.ndarray, faces: np.ndarray, min_volume_mm3: float
) -> tuple[list[tuple[str, np.ndarray, np.ndarray]], dict]:
    """``(parts, notes)``: the part as a slicer reads it, repaired where it needs it, split into its
    shells: ``[(name, V, F), (name_2, V, F), ...]`` most faces first, shells under
    ``min_volume_mm3`` mm³ dropped. ``notes``: ``repaired`` (what was wrong before, as
    ``read_problems`` says, and the repair's counts; empty when nothing was), ``dropped_mm3`` (the
    volumes of the dropped shells) and ``problems``: one line naming ``name`` when the repair leaves
    something a slicer would fix, or no shell is left (then ``parts`` is empty)."""
    vertices, faces = as_read(vertices, faces)
    notes: dict = {"repaired": {}, "dropped_mm3": [], "problems": []}
    found = read_problems(vertices, faces)
    if found:
        vertices, faces, counts = repaired(vertices, faces)
        left = read_problems(vertices, faces)
        if left:
            vertices, faces, counts["refilled_faces"] = refilled(vertices, faces)
            vertices, faces = as_read(vertices, faces)
            left = read_problems(vertices, faces)
        notes["repaired"] = {"problems": found, **counts}
        if left:
            notes["problems"].append(
                f"{name}: print software reads its float32 STL with {', '.join(left)} even after welding, "
                f"collapsing degenerate facets and refilling the non-manifold spots (before: {', '.join(found)}); "
                "repair it upstream (mesh.clean, mesh.fill_holes)"
            )
    count, labels = connected_components(faces, len(vertices))
    volume = np.bincount(labels, weights=signed_volumes(vertices, faces), minlength=count)
    parts = []
    for shell in range(count):  # components are numbered largest first
        if volume[shell] < min_volume_mm3:
            notes["dropped_mm3"].append(round(float(volume[shell]), 4))
            continue
        used, compact = np.unique(faces[labels == shell], return_inverse=True)
        parts.append((name if not parts else f"{name}_{len(parts) + 1}", vertices[used],
                      compact.reshape(-1, 3).astype(np.int32)))
    if not parts:
        notes["problems"].append(
            f"{name}: no shell of min_volume_mm3={min_volume_mm3} mm³ is left once read as print software "
            "reads it; leave it out or lower min_volume_mm3"
        )
    return parts, notes
