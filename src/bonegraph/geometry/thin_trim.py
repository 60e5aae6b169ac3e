"""geometry/thin_trim.py — cut off the thin lips an overlap removal leaves.

Where a removal leaves a wall thinner than ``min_wall_mm`` that the part's input did not have (a
lip of one fragment that wrapped over the other's cortex, a feather edge where the new fracture
face meets the outer surface at a shallow angle), a print breaks it off or cannot build it.
``trim_new_thin`` cuts such lips away:

1. the new thin regions (``wall_thickness.thin_regions`` against the input);
2. in a voxel window around each region (spacing ``min_wall_mm`` / 4), the part's exact signed
   distance (Open3D); the part opened by a ball of radius about ``min_wall_mm`` / 2 (erosion by
   the signed distance, dilation by the Euclidean distance transform): what no such ball fits
   into is thinner than ``min_wall_mm``;
3. the lip solid: what the opening takes away within ``min_wall_mm`` of the region's faces,
   meshed by marching cubes, subtracted from the part with an exact Boolean (manifold3d).

The part only loses material, so no overlap or clearance can get worse, and bone away from the
regions is untouched. Repeated (``MAX_ROUNDS``) while a cut leaves a new thin region.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

MAX_ROUNDS = 3  # trim, measure again; a cut that leaves a new lip is cut again at most this often
MAX_WINDOW_POINTS = 1_500_000  # grid points per region window (the spacing grows beyond it)
PAD_VOXELS = 2  # grid points outside the window edge on every side, so marching cubes closes the lip solid
MIN_PIECE_MM3 = 0.5  # pieces a cut separates from the part and smaller than this are dropped


@dataclass(frozen=True)
class Trimmed:
    """A part after ``trim_new_thin``: ``vertices`` (n, 3) mm, ``faces`` (m, 3) int32, the volume
    cut off (mm³), how many thin regions were cut and the new thin area (mm²) left after the last round."""

    vertices: np.ndarray
    faces: np.ndarray
    volume_mm3: float
    regions: int
    left_mm2: float


def trim_new_thin(
    vertices: np.ndarray, faces: np.ndarray, reference: tuple[np.ndarray, np.ndarray], min_wall_mm: float
) -> Trimmed:
    """The closed part (V (n, 3) mm, F (m, 3)) with the walls thinner than ``min_wall_mm`` that its
    ``reference`` (V, F: its input) did not have cut off (the part unchanged, same arrays, where
    there are none)."""
    from bonegraph.geometry.topology import signed_volume
    from bonegraph.geometry.wall_thickness import thin_regions

    start_volume = signed_volume(vertices, faces)
    regions_cut, left = 0, 0.0
    for _ in range(MAX_ROUNDS):
        new = [r for r in thin_regions(vertices, faces, min_wall_mm, reference) if r.new]
        left = float(sum(r.area_mm2 for r in new))
        if not new:
            break
        cut = _without_lips(vertices, faces, [r.vertices for r in new], min_wall_mm)
        if cut is None:
            break
        vertices, faces = cut
        regions_cut += len(new)
    else:
        left = float(sum(r.area_mm2 for r in thin_regions(vertices, faces, min_wall_mm, reference) if r.new))
    return Trimmed(vertices, faces, float(start_volume - signed_volume(vertices, faces)), regions_cut, left)


def _without_lips(vertices: np.ndarray, faces: np.ndarray, regions: list[np.ndarray], min_wall_mm: float):
    """(V, F) of the part minus the lip solids of the thin ``regions`` (vertex id arrays), or None
    when no region gave a lip solid the Boolean accepts."""
    from bonegraph.geometry.boolean_ops import drop_slivers, manifold_solid, solid_arrays
    from bonegraph.geometry.signed_distance import SurfaceQuery

    query = SurfaceQuery(vertices, faces)
    lips = [lip for ids in regions if (lip := _lip_solid(vertices, faces, query, ids, min_wall_mm)) is not None]
    if not lips:
        return None
    part = manifold_solid(vertices, faces, "thin trim")
    for lip in lips:
        part = part - lip
    cut_vertices, cut_faces = solid_arrays(part)
    cut_vertices, cut_faces, _ = drop_slivers(cut_vertices, cut_faces, MIN_PIECE_MM3)
    return (cut_vertices, cut_faces) if len(cut_faces) else None


def _lip_solid(vertices: np.ndarray, faces: np.ndarray, query, ids: np.ndarray, min_wall_mm: float):
    """The ``manifold3d.Manifold`` of what a ball opening of radius ~``min_wall_mm`` / 2 takes from
    the part within ``min_wall_mm`` of the faces around the vertices ``ids``, or None (the window
    too large for a fine grid, or the marching-cubes surface not a closed manifold)."""
    import manifold3d
    from scipy.ndimage import distance_transform_edt
    from skimage.measure import marching_cubes

    from bonegraph.geometry.signed_distance import SurfaceQuery
    from bonegraph.geometry.topology import signed_volume

    spacing = min_wall_mm / 4.0
    erode = min_wall_mm / 2.0 + spacing / 2.0  # a wall thinner than 2 × this holds no eroded point
    dilate = erode + spacing  # grown back a little further: flat surfaces are not cut by grid error
    near = min_wall_mm  # the lip: within this of the region's faces
    region_faces = np.asarray(faces)[np.isin(faces, ids).any(axis=1)]
    points = np.asarray(vertices)[ids]
    pad = near + dilate + 2 * spacing
    lo, hi = points.min(axis=0) - pad, points.max(axis=0) + pad
    spacing = max(spacing, float(np.prod(hi - lo) / MAX_WINDOW_POINTS) ** (1.0 / 3.0))
    if spacing > min_wall_mm / 3.0:
        return None
    axes = [np.arange(a, b + spacing, spacing) for a, b in zip(lo, hi, strict=True)]
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    shape = grid.shape[:3]
    flat = grid.reshape(-1, 3)
    eroded = (query.signed_distance(flat) < -erode).reshape(shape)
    if eroded.any():
        opened_by = distance_transform_edt(~eroded, sampling=spacing) - dilate  # <= 0 inside the opened part
    else:
        opened_by = np.full(shape, np.inf)
    to_region = SurfaceQuery(vertices, region_faces).distance(flat).reshape(shape) - near
    field = np.maximum(to_region, -opened_by)  # <= 0: near the region and outside the opened part
    field = np.pad(np.minimum(field, 1.0), PAD_VOXELS, constant_values=1.0)
    if field.min() >= 0:
        return None
    mc_vertices, mc_faces, _, _ = marching_cubes(field, level=0.0, spacing=(spacing,) * 3)
    mc_vertices = mc_vertices + lo - PAD_VOXELS * spacing
    if signed_volume(mc_vertices, mc_faces) < 0:
        mc_faces = mc_faces[:, ::-1]
    lip = manifold3d.Manifold(
        manifold3d.Mesh64(
            vert_properties=np.ascontiguousarray(mc_vertices, dtype=np.float64),
            tri_verts=np.ascontiguousarray(mc_faces, dtype=np.uint64),
        )
    )
    if lip.status() != manifold3d.Error.NoError or lip.volume() <= 0:
        return None
    return lip
