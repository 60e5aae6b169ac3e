"""geometry/removal/thin_trim.py — cut off the thin lips an overlap removal leaves.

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
   meshed by marching cubes, subtracted from the part with an exact Boolean (manifold3d);
4. measured again; a region still thin after a cut (the removal folded the surface there, so the
   signed distance sees no thin material to cut) is cut again with the part's skin on the region
   (``SKIN_MM`` deep, fading to nothing halfway to the neighbourhood's edge).

The part only loses material, so no overlap or clearance can get worse, and bone away from the
regions is untouched. At most ``MAX_ROUNDS`` rounds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bonegraph.geometry.removal.time_limit import NO_DEADLINE, Deadline

MAX_ROUNDS = 3  # trim, measure again; a cut that leaves a new lip is cut again at most this often
MAX_WINDOW_POINTS = 1_000_000  # grid points per region window (the spacing grows beyond it); fields only in a band
BAND_STEP = 4  # the band near a region is found on every 4th grid point, then refined
PAD_VOXELS = 2  # grid points outside the window edge on every side, so marching cubes closes the lip solid
SKIN_MM = 0.2  # a rebuild also cuts the part's surface this deep on the region (a fold lies in it)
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
    vertices: np.ndarray,
    faces: np.ndarray,
    reference: tuple[np.ndarray, np.ndarray],
    min_wall_mm: float,
    min_volume_mm3: float = 0.0,
    deadline: Deadline = NO_DEADLINE,
) -> Trimmed:
    """The closed part (V (n, 3) mm, F (m, 3)) with the walls thinner than ``min_wall_mm`` that its
    ``reference`` (V, F: its input) did not have cut off. The part comes back unchanged (same
    arrays, ``regions`` 0) where there are none, or where cutting them would leave it less than
    ``min_volume_mm3`` (a wall crushed, not a lip); ``deadline`` is checked before every cut."""
    from bonegraph.geometry.measure.wall_thickness import thin_regions
    from bonegraph.geometry.mesh.topology import signed_volume

    def new_thin(v: np.ndarray, f: np.ndarray) -> tuple[list, float]:
        regions = [r for r in thin_regions(v, f, min_wall_mm, reference) if r.new]
        return regions, float(sum(r.area_mm2 for r in regions))

    volume = start_volume = signed_volume(vertices, faces)
    new, area = new_thin(vertices, faces)
    best = (area, vertices, faces, 0, volume)  # the least new thin area so far, the regions cut to get there
    cuts = 0
    for number in range(MAX_ROUNDS):
        if not new:
            break
        deadline.check("the thin-wall trim")
        cut = _without_lips(vertices, faces, [r.vertices for r in new], min_wall_mm, rebuild=number > 0)
        cut_volume = signed_volume(*cut) if cut is not None else volume
        if cut is not None and abs(cut_volume - volume) < 1e-6:
            cut = None  # the lip solid missed the part: nothing cut
        if cut is None and number == 0:
            continue  # no lip to cut (a fold reads thin): the next round rebuilds
        if cut is None or cut_volume < min_volume_mm3:
            break  # nothing more to cut, or a crushed wall, not a lip
        (vertices, faces), volume = cut, cut_volume
        cuts += len(new)
        new, area = new_thin(vertices, faces)
        if area < best[0]:
            best = (area, vertices, faces, cuts, volume)
    area, vertices, faces, cuts, volume = best
    return Trimmed(vertices, faces, float(start_volume - volume), cuts, area)


def _without_lips(
    vertices: np.ndarray, faces: np.ndarray, regions: list[np.ndarray], min_wall_mm: float, rebuild: bool
):
    """(V, F) of the part without the lips of the thin ``regions`` (vertex id arrays), or None when
    no region gave a solid the Boolean accepts. ``rebuild``: the cut also takes the part's skin on
    the region (``SKIN_MM``), which clears a wall that reads thin because the removal folded its
    surface (no ball-sized lip to cut: the fold lies in the skin)."""
    import manifold3d

    from bonegraph.geometry.mesh.solid import manifold_solid, solid_arrays
    from bonegraph.geometry.removal.boolean_ops import drop_slivers
    from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

    query = SurfaceQuery(vertices, faces)
    windows = [w for ids in regions if (w := _window(vertices, faces, query, ids, min_wall_mm)) is not None]
    if rebuild:
        # also the part's skin, SKIN_MM deep on the region's faces, fading to nothing halfway to the
        # neighbourhood's edge and clear of the part beyond it (the cut crosses the surface cleanly)
        fields = [np.maximum(w.to_region, np.minimum(-w.opened_by, -(w.inside + w.skin(SKIN_MM)))) for w in windows]
    else:
        fields = [np.maximum(w.to_region, -w.opened_by) for w in windows]
    removed = [lip for field, w in zip(fields, windows, strict=True) if (lip := w.solid(field)) is not None]
    if not removed:
        return None
    part = manifold_solid(vertices, faces, "thin trim") - manifold3d.Manifold.batch_boolean(
        removed, manifold3d.OpType.Add
    )
    cut_vertices, cut_faces = solid_arrays(part)
    cut_vertices, cut_faces, _ = drop_slivers(cut_vertices, cut_faces, MIN_PIECE_MM3)
    return (cut_vertices, cut_faces) if len(cut_faces) else None


@dataclass(frozen=True)
class _Window:
    """Fields (mm) on a grid of ``spacing`` mm from ``lo`` (3,) mm around one thin region: ``inside``
    the part's signed distance (negative inside), ``opened_by`` the distance outside the part's
    opening (<= 0 inside it), ``to_region`` the distance beyond ``near_mm`` (``min_wall_mm``) from the
    region's faces."""

    lo: np.ndarray
    spacing: float
    inside: np.ndarray
    opened_by: np.ndarray
    to_region: np.ndarray
    near_mm: float

    def skin(self, depth_mm: float) -> np.ndarray:
        """``depth_mm`` on the region's faces, falling linearly through 0 at ``near_mm`` / 2 from them
        to ``-depth_mm`` at ``near_mm`` and beyond."""
        distance = self.to_region + self.near_mm
        return depth_mm * np.clip(1.0 - 2.0 * distance / self.near_mm, -1.0, 1.0)

    def solid(self, field: np.ndarray):
        """The ``manifold3d.Manifold`` where ``field`` <= 0 (marching cubes), or None (empty, or the
        surface not a closed manifold)."""
        import manifold3d
        from skimage.measure import marching_cubes

        from bonegraph.geometry.mesh.topology import signed_volume

        field = np.pad(np.minimum(field, 1.0), PAD_VOXELS, constant_values=1.0)
        if field.min() >= 0:
            return None
        vertices, faces, _, _ = marching_cubes(field, level=0.0, spacing=(self.spacing,) * 3)
        vertices = vertices + self.lo - PAD_VOXELS * self.spacing
        if signed_volume(vertices, faces) < 0:
            faces = faces[:, ::-1]
        solid = manifold3d.Manifold(
            manifold3d.Mesh64(
                vert_properties=np.ascontiguousarray(vertices, dtype=np.float64),
                tri_verts=np.ascontiguousarray(faces, dtype=np.uint64),
            )
        )
        return solid if solid.status() == manifold3d.Error.NoError and solid.volume() > 0 else None


def _band(region, axes: list[np.ndarray], reach_mm: float) -> np.ndarray:
    """(shape) bool: the points of the grid ``axes`` (3 arrays, mm) that may lie within ``reach_mm``
    of the ``region`` (a ``SurfaceQuery``), from its distance on every ``BAND_STEP``-th point."""
    coarse = [a[::BAND_STEP] for a in axes]
    spacing = float(axes[0][1] - axes[0][0]) if len(axes[0]) > 1 else 0.0
    anchors = np.stack(np.meshgrid(*coarse, indexing="ij"), axis=-1).reshape(-1, 3)
    near = (region.distance(anchors) <= reach_mm + BAND_STEP * spacing * np.sqrt(3.0)).reshape([len(c) for c in coarse])
    index = np.ix_(*[np.arange(len(a)) // BAND_STEP for a in axes])
    return near[index]


def _window(vertices: np.ndarray, faces: np.ndarray, query, ids: np.ndarray, min_wall_mm: float) -> _Window | None:
    """The fields around the thin region of vertices ``ids``: the part (its ``SurfaceQuery``) opened
    by a ball of radius ~``min_wall_mm`` / 2; None where the window is too large for a grid finer
    than ``min_wall_mm`` / 3."""
    from scipy.ndimage import distance_transform_edt

    from bonegraph.geometry.spatial.signed_distance import SurfaceQuery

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
    shape = tuple(len(a) for a in axes)
    band = _band(SurfaceQuery(vertices, region_faces), axes, near + dilate + 2 * spacing)
    points = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)[band]
    inside, to_region = np.ones(shape), np.ones(shape)  # beyond the band: outside the part and the lip
    inside[band] = query.signed_distance(points)
    to_region[band] = SurfaceQuery(vertices, region_faces).distance(points) - near
    eroded = inside < -erode
    opened_by = distance_transform_edt(~eroded, sampling=spacing) - dilate if eroded.any() else np.full(shape, np.inf)
    return _Window(lo, spacing, inside, opened_by, to_region, near)
