"""Test helper: overlapping fragment pairs with known geometry, shared by the overlap tests.

Cases (closed manifold3d solids, mm), each returning ``(va, fa, vb, fb)``:
- ``sphere_pair``: two spheres of radius 8 whose centres are ``16 − push`` apart;
- ``cut_cylinder_pair``: a cylinder (r 8, h 40) cut by a rough wavy surface into two parts, the
  upper one pushed ``push`` mm down into the lower one (a 0.5 mm lens over the whole fracture);
- ``helical_pair``: the same cylinder cut by a helicoid (pitch 30 mm, one turn, with the
  vertical wall of a spiral fracture), the upper part twisted about the axis so the helical
  faces overlap by ``twist_mm`` along the axis: the twisted case the reference method fails on;
- ``knife_edge_pair``: a thin wedge (half angle ``half_angle_deg``, edges 0.5 mm) whose knife
  edge reaches ``push`` mm into a 6 mm cube: surface offsets fall short at such edges.
"""

from __future__ import annotations

import numpy as np


def arrays(solid) -> tuple[np.ndarray, np.ndarray]:
    mesh = solid.to_mesh64()
    return np.asarray(mesh.vert_properties)[:, :3].copy(), np.asarray(mesh.tri_verts).astype(np.int32)


def sphere_pair(push: float = 0.5, segments: int = 96):
    """(va, fa, vb, fb): spheres of radius 8 mm overlapping by ``push`` mm along x."""
    import manifold3d

    sphere = manifold3d.Manifold.sphere(8.0, segments)
    va, fa = arrays(sphere)
    vb, fb = arrays(sphere.translate([16.0 - push, 0.0, 0.0]))
    return va, fa, vb, fb


def _cut_cylinder(height_fn, edge: float):
    """Lower and upper part of a cylinder (r 8, h 40, axis z) cut by ``z = height_fn(x, y)``."""
    import manifold3d

    cylinder = manifold3d.Manifold.cylinder(40.0, 8.0, -1.0, 96, True).refine_to_length(edge)
    cutter = manifold3d.Manifold.cube([24.0, 24.0, 30.0], True).translate([0.0, 0.0, -15.0]).refine_to_length(edge)

    def warp(points: np.ndarray) -> np.ndarray:
        out = np.array(points)
        top = out[:, 2] > -1e-9
        out[top, 2] = height_fn(out[top, 0], out[top, 1])
        return out

    cutter = cutter.warp_batch(warp)
    return cylinder ^ cutter, cylinder - cutter


def cut_cylinder_pair(push: float = 0.5, edge: float = 0.7):
    """(va, fa, vb, fb): lower part, upper part pushed ``push`` mm into it along the axis."""

    def rough(x, y):
        return 0.8 * np.sin(x / 2.5) * np.cos(y / 3.0) + 0.3 * np.sin((x + 2 * y) / 1.3)

    lower, upper = _cut_cylinder(rough, edge)
    va, fa = arrays(lower)
    vb, fb = arrays(upper.translate([0.0, 0.0, -push]))
    return va, fa, vb, fb


def helical_pair(twist_mm: float = 0.5, pitch: float = 30.0, edge: float = 0.7):
    """(va, fa, vb, fb): helicoid cut, upper part turned so its helical faces sink ``twist_mm``."""

    def helix(x, y):
        return pitch * np.arctan2(y, x) / (2.0 * np.pi)

    lower, upper = _cut_cylinder(helix, edge)
    va, fa = arrays(lower)
    vb, fb = arrays(upper.rotate([0.0, 0.0, np.degrees(2.0 * np.pi * twist_mm / pitch)]))
    return va, fa, vb, fb


def knife_edge_pair(half_angle_deg: float = 5.0, push: float = 1.0):
    """(va, fa, vb, fb): the wedge (A) with its edge ``push`` mm inside the cube (B)."""
    import manifold3d

    spread = 6.0 * np.tan(np.radians(half_angle_deg))
    outline = manifold3d.CrossSection([[[0.0, 0.0], [-6.0, spread], [-6.0, -spread]]])
    wedge = manifold3d.Manifold.extrude(outline, 4.0).translate([push, 0.0, -2.0])
    cube = manifold3d.Manifold.cube([6.0, 6.0, 6.0]).translate([0.0, -3.0, -3.0])
    return (*arrays(wedge.refine_to_length(0.5)), *arrays(cube.refine_to_length(0.5)))
