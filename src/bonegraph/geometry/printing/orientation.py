"""geometry/printing/orientation.py — the face a part rests on when printed, as one rotation.

The rule: a part may rest on any face of its convex hull (hull triangles in one plane, within
``MERGE_COSINE``, merged). Resting on a hull face with outward unit normal ``d`` turns ``d`` to
straight down (−z). Each candidate is scored by

    overhang_mm2 + fracture_weight × fracture_down_mm2

where ``overhang_mm2`` is the area of the faces above the bed whose normal lies within
``overhang_deg`` (45°) of straight down (a slicer supports them) and ``fracture_down_mm2`` the
area of fracture faces whose normal lies that near straight down, on the bed or above it (either
way their shape is lost to the first layer or to support scars). Scores within ``tie`` (a
thousandth of the part's area) tie; the tie goes to the largest bed contact (faces whose corners
all lie within ``CONTACT_MM`` of the bed), then to the lowest centre of mass.

Only the ``MAX_CANDIDATES`` largest hull faces are scored: a part rests stably on a large one.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial import ConvexHull

from bonegraph.geometry.mesh.topology import face_cross, signed_volumes

MERGE_COSINE = 0.9995  # hull triangles whose normals are within ~1.8° share one resting plane
MAX_CANDIDATES = 64
CONTACT_MM = 0.05  # a face this near the bed lies on it (a fraction of a first layer)
FRACTURE_WEIGHT = 3.0  # a mm² of fracture surface facing down costs as much as 3 mm² of support
CHUNK = 8  # candidates scored at once: (m, 8) float64 arrays per face


def resting_candidates(vertices: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(normals (k, 3) unit outward, areas (k,) mm²)`` of the merged convex-hull faces of
    ``vertices`` (n, 3) mm, largest first, at most ``MAX_CANDIDATES``."""
    hull = ConvexHull(np.asarray(vertices, dtype=np.float64))
    tri = hull.points[hull.simplices]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1)
    normals = hull.equations[:, :3]
    order = np.argsort(-area, kind="stable")
    normals, area = normals[order], area[order]
    # each hull triangle joins the largest triangle whose normal is within MERGE_COSINE of its own
    alike = normals @ normals[: min(len(normals), 4 * MAX_CANDIDATES)].T >= MERGE_COSINE
    leader = np.where(alike.any(axis=1), alike.argmax(axis=1), np.arange(len(normals)))
    merged = np.bincount(leader, weights=area, minlength=len(normals))
    keep = np.flatnonzero(merged > 0)
    keep = keep[np.argsort(-merged[keep], kind="stable")][:MAX_CANDIDATES]
    return normals[keep], merged[keep]


def down_to_minus_z(direction: np.ndarray) -> np.ndarray:
    """(3, 3) rotation taking the unit ``direction`` (3,) to (0, 0, −1) (Rodrigues' formula)."""
    d = np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
    target = np.array([0.0, 0.0, -1.0])
    axis = np.cross(d, target)
    sine, cosine = np.linalg.norm(axis), float(d @ target)
    if sine < 1e-12:
        return np.eye(3) if cosine > 0 else np.diag([1.0, -1.0, -1.0])
    k = axis / sine
    cross = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + sine * cross + (1 - cosine) * cross @ cross


def mass_centre(vertices: np.ndarray, faces: np.ndarray) -> np.ndarray:
    """(3,) mm centre of mass of the closed mesh (``vertices`` (n, 3) float64 mm, ``faces`` (m, 3)),
    tetrahedra from the bounding-box centre as ``signed_volumes`` takes them; the vertex mean when
    it encloses no volume."""
    volumes = signed_volumes(vertices, faces)
    if volumes.sum() == 0:
        return vertices.mean(axis=0)
    box_centre = 0.5 * (vertices.min(axis=0) + vertices.max(axis=0))
    return box_centre + volumes @ (vertices[faces] - box_centre).sum(axis=1) / (4 * volumes.sum())


def candidate_scores(
    vertices: np.ndarray,
    faces: np.ndarray,
    downs: np.ndarray,
    fracture: np.ndarray | None = None,
    overhang_deg: float = 45.0,
    fracture_weight: float = FRACTURE_WEIGHT,
) -> dict[str, np.ndarray]:
    """Per candidate down direction ``downs`` (k, 3) unit: ``score``, ``overhang_mm2``,
    ``fracture_down_mm2``, ``contact_mm2`` and ``com_height_mm`` (each (k,)) of the mesh
    (``vertices`` (n, 3) mm, ``faces`` (m, 3)) resting on the plane normal to that direction;
    ``fracture`` (m,) bool marks fracture faces (None: none)."""
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    cross = face_cross(vertices, faces)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    unit = np.divide(cross, 2 * area[:, None], out=np.zeros_like(cross), where=area[:, None] > 0)
    fracture_area = area * (fracture if fracture is not None else np.zeros(len(faces), dtype=bool))
    centre = mass_centre(vertices, faces)
    steep = np.cos(np.radians(overhang_deg))
    out = {key: [] for key in ("overhang_mm2", "fracture_down_mm2", "contact_mm2", "com_height_mm")}
    for start in range(0, len(downs), CHUNK):
        d = downs[start : start + CHUNK]
        depth = vertices @ d.T  # (n, c) how far down each vertex lies
        bed = depth.max(axis=0)
        highest = bed - np.minimum(np.minimum(depth[faces[:, 0]], depth[faces[:, 1]]), depth[faces[:, 2]])
        down = unit @ d.T > steep
        on_bed = highest <= CONTACT_MM
        out["overhang_mm2"].append(area @ (down & ~on_bed))
        out["fracture_down_mm2"].append(fracture_area @ down)
        out["contact_mm2"].append(area @ on_bed)
        out["com_height_mm"].append(bed - centre @ d.T)
    numbers = {key: np.concatenate(values) for key, values in out.items()}
    numbers["score"] = numbers["overhang_mm2"] + fracture_weight * numbers["fracture_down_mm2"]
    return numbers


def best_candidate(numbers: dict[str, np.ndarray], total_area_mm2: float) -> int:
    """Index of the candidate the rule picks from ``candidate_scores`` numbers: lowest score, then
    largest bed contact, then lowest centre of mass (ties within a thousandth of ``total_area_mm2``)."""
    tie = 1e-3 * total_area_mm2
    ok = numbers["score"] <= numbers["score"].min() + tie
    ok &= numbers["contact_mm2"] >= numbers["contact_mm2"][ok].max() - tie
    return int(np.flatnonzero(ok)[np.argmin(numbers["com_height_mm"][ok])])


def print_orientation(
    vertices: np.ndarray,
    faces: np.ndarray,
    fracture: np.ndarray | None = None,
    overhang_deg: float = 45.0,
    fracture_weight: float = FRACTURE_WEIGHT,
) -> tuple[np.ndarray, dict]:
    """``(rotation (3, 3), numbers)``: the rotation that sets the mesh (``vertices`` (n, 3) mm,
    ``faces`` (m, 3)) on its chosen resting face (module doc), and that candidate's overhang_mm2,
    fracture_down_mm2, contact_mm2 and com_height_mm."""
    downs, _ = resting_candidates(vertices)
    numbers = candidate_scores(vertices, faces, downs, fracture, overhang_deg, fracture_weight)
    total = float(0.5 * np.linalg.norm(face_cross(np.asarray(vertices, float), np.asarray(faces)), axis=1).sum())
    best = best_candidate(numbers, total)
    chosen = {key: round(float(values[best]), 3) for key, values in numbers.items() if key != "score"}
    return down_to_minus_z(downs[best]), chosen
