"""geometry/reduce/template_fit.py — a fragment's intact cortex registered onto a template of the whole bone.

The samples are the fragment's faces *off* its fracture surface (``fracture_surface``), less
``MARGIN_RINGS`` vertex rings of cortex around it (the crest of a fracture is where a fragment's
outline leaves the intact shape), thinned to one face per ``voxel_mm`` voxel. Registration is
``surface_match.match_surfaces`` as for two fracture surfaces (FPFH + seeded RANSAC, contact ICP,
score, ambiguity), with one twist: match_surfaces mates surfaces that *face* each other, while a
cortex lies *on* the template, facing the same way. So the cortex samples carry their normals
reversed (the cortex turned inside out mates with the template), and no probes (being inside
the template's solid is where a fragment belongs). The score is then the share of the cortex
area within ``contact_mm`` of the template, facing its way; two distinct poses scoring alike
(a symmetric fragment: a shaft piece turned about its axis) flag the fit ambiguous.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from bonegraph.geometry.mesh.neighbourhood import grow, vertex_adjacency
from bonegraph.geometry.mesh.topology import face_areas
from bonegraph.geometry.reduce.contact_icp import ContactSamples, ContactTarget
from bonegraph.geometry.reduce.icp import face_samples
from bonegraph.geometry.reduce.surface_match import MatchOptions, SurfaceMatch, match_surfaces
from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

MARGIN_RINGS = 2  # cortex rings around the fracture surface left out of the fit


def one_per_voxel(points: np.ndarray, voxel_mm: float) -> np.ndarray:
    """(k,) int: the index of the first of ``points`` (n, 3) mm in each ``voxel_mm`` voxel, ascending."""
    keys = np.floor(np.asarray(points) / voxel_mm).astype(np.int64)
    return np.sort(np.unique(keys, axis=0, return_index=True)[1])


def cortex_samples(vertices: np.ndarray, faces: np.ndarray, fracture: np.ndarray, voxel_mm: float) -> ContactSamples:
    """The intact-cortex samples of (``vertices`` (n, 3) mm, ``faces`` (m, 3)) off the ``fracture`` (m,)
    bool faces, thinned to ``voxel_mm``, normals reversed, no probes (see the module doc)."""
    faces = np.asarray(faces, dtype=np.int64)
    near = np.zeros(len(vertices), dtype=bool)
    near[faces[fracture].ravel()] = True
    near = grow(near, vertex_adjacency(faces, len(vertices)), MARGIN_RINGS)
    points, normals, valid = face_samples(vertices, faces)
    keep = np.flatnonzero(valid & ~near[faces].any(axis=1))
    keep = keep[one_per_voxel(points[keep], voxel_mm)]
    return ContactSamples(points[keep], -normals[keep], face_areas(vertices, faces[keep]), np.zeros((0, 3)))


@dataclass(frozen=True)
class Template:
    """The whole bone to fit onto: its face samples (``points`` (k, 3) mm, ``normals`` (k, 3)),
    ``area_mm2`` and the ``target`` queries (the same surface for contact and solid)."""

    points: np.ndarray
    normals: np.ndarray
    area_mm2: float
    target: ContactTarget


def template_of(vertices: np.ndarray, faces: np.ndarray) -> Template:
    """The ``Template`` of the closed, outward-oriented (``vertices`` (n, 3) mm, ``faces`` (m, 3))."""
    points, normals, valid = face_samples(vertices, faces)
    query = SurfaceQuery(vertices, faces)
    return Template(points[valid], normals[valid], float(face_areas(vertices, faces).sum()),
                    ContactTarget(query, query))


def fit_to_template(samples: ContactSamples, template: Template, options: MatchOptions) -> SurfaceMatch:
    """Pose (4, 4) of a fragment's ``samples`` (``cortex_samples``) onto the ``template``, with its score
    and, when ambiguous, the reason in the template's terms."""
    match = match_surfaces(samples, (template.points, template.normals), template.area_mm2, template.target, options)
    if not match.ambiguous:
        return match
    if match.score < options.min_score:
        reason = (f"its intact cortex fits the mirrored template poorly: {match.score:.0%} of it within "
                  f"{options.contact_mm} mm (min {options.min_score:.0%})")
    else:
        reason = (f"two poses more than {options.distinct_mm} mm apart fit the mirrored template about as well "
                  f"(scores {match.score:.2f} and {match.second_score:.2f}): a symmetric fragment")
    return replace(match, reason=reason)
