"""imaging/phantom.py — a seeded synthetic CT of a fractured long-bone segment, with ground truth.

Anatomy (in the *anatomical* frame, patient LPS mm, bone axis along +z (S), centred on
the grid centre): a capsule-shaped bone of length ``length_mm`` and radius ``radius_mm``
(flaring by 15 % towards the ends like a metaphysis), a cortical shell ``cortical_mm``
thick (1200–1800 HU, varying along the bone), a cancellous interior (trabecular texture
150–400 HU) with marrow-filled pores (~20 HU, < 2 mm wide), soft tissue (40 HU) in a
cylinder around it and air (−1000 HU) outside. Partial volume: every interface is a
one-voxel linear ramp of the signed distance (box-filtered occupancy).

Fracture: ``n_fragments − 1`` rough cut surfaces ``z = c_j + h_j(x, y)`` across the
bone (an oblique plane plus three random waves, ±~1.5 mm). The longest piece, a middle one
(so with 2 or 3 fragments every other fragment borders it), is ``fragment_1`` and stays in
place; every other piece k is displaced by a rigid pose ``T_k`` (4×4, mm): relative to its
neighbour towards ``fragment_1`` it is rotated by 3–8° about the centre of their common cut
and pulled away along the axis by ``gap_mm`` plus the tilt and roughness, so neighbours
never touch. The CT of fragment k at patient point x is the anatomy at ``inverse(T_k) @ x``.
Gaussian noise ``noise_hu``.

Ground truth: per fragment ``T_k``, its volume (sum of occupancy × voxel volume, mm³), the
label map (voxel centre inside the fragment), and landmark pairs on each cut: the same
anatomical point p seen on both sides, at ``T_a p`` and ``T_b p`` (+ optional noise).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

SOFT_TISSUE_HU = 40.0
AIR_HU = -1000.0
MARROW_HU = 20.0
CORTICAL_HU = (1200.0, 1800.0)
CANCELLOUS_HU = (150.0, 400.0)
ROUGHNESS_MM = 1.5
FLARE = 0.15                 # radius grows by 15 % towards the ends
CHUNK_SLICES = 24


@dataclass(frozen=True)
class FractureModel:
    """Everything random about one phantom, drawn once from the seed."""

    length_mm: float
    radius_mm: float
    cortical_mm: float
    cut_levels: np.ndarray       # (n-1,) mm along the axis, ascending
    cut_slopes: np.ndarray       # (n-1, 2) dz/dx, dz/dy of the oblique plane
    wave_vectors: np.ndarray     # (n-1, 3, 2) rad/mm
    wave_phases: np.ndarray      # (n-1, 3) rad
    wave_amplitudes: np.ndarray  # (n-1, 3) mm
    texture_vectors: np.ndarray  # (8, 3) rad/mm, trabecular texture waves
    texture_phases: np.ndarray   # (8,) rad
    poses: np.ndarray            # (n, 4, 4) displacement of each piece, in axial order
    fixed: int                   # axial index of the piece that stays (fragment_1)

    @property
    def n_pieces(self) -> int:
        return len(self.poses)


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    axis = axis / np.linalg.norm(axis)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + np.sin(angle) * k + (1 - np.cos(angle)) * k @ k


def _rigid(rotation: np.ndarray, pivot: np.ndarray, shift: np.ndarray) -> np.ndarray:
    """4×4 of x ↦ R (x − pivot) + pivot + shift."""
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = pivot - rotation @ pivot + shift
    return out


def draw_fracture(seed: int, n_fragments: int, length_mm: float, radius_mm: float,
                  cortical_mm: float, gap_mm: float) -> FractureModel:
    """The random fracture of one phantom (deterministic in ``seed``)."""
    rng = np.random.default_rng(seed)
    n = n_fragments
    fixed = (n - 1) // 2 + int(rng.integers(2)) * (1 - n % 2)   # a middle piece: most pairs involve it
    weights = rng.uniform(0.7, 1.0, n)
    weights[fixed] = 1.6
    bounds = np.cumsum(weights / weights.sum())[:-1]
    usable = length_mm - 2 * radius_mm * 0.6
    cut_levels = -usable / 2 + bounds * usable
    max_tilt = 0.35 if n == 2 else 0.18
    slope_angle = rng.uniform(0, 2 * np.pi, n - 1)
    slope = rng.uniform(0.05, max_tilt, n - 1)
    cut_slopes = np.stack([np.cos(slope_angle), np.sin(slope_angle)], axis=1) * slope[:, None]
    wave_dirs = rng.uniform(0, 2 * np.pi, (n - 1, 3))
    wavelengths = rng.uniform(5.0, 11.0, (n - 1, 3))
    wave_vectors = (np.stack([np.cos(wave_dirs), np.sin(wave_dirs)], axis=-1)
                    * (2 * np.pi / wavelengths)[..., None])
    wave_phases = rng.uniform(0, 2 * np.pi, (n - 1, 3))
    wave_amplitudes = rng.uniform(0.25, 0.5, (n - 1, 3)) * ROUGHNESS_MM
    texture_dirs = rng.normal(size=(8, 3))
    texture_dirs /= np.linalg.norm(texture_dirs, axis=1, keepdims=True)
    texture_vectors = texture_dirs * (2 * np.pi / rng.uniform(1.2, 2.2, 8))[:, None]
    texture_phases = rng.uniform(0, 2 * np.pi, 8)

    rim = radius_mm * (1 + FLARE)
    poses = np.repeat(np.eye(4)[None], n, axis=0)
    for side in (-1, 1):
        a = fixed + side
        while 0 <= a < n:
            cut = min(a, a - side)                     # the cut between piece a and its inner neighbour
            angle = np.radians(rng.uniform(3.0, 8.0))
            axis = np.array([*rng.normal(size=2), 0.0])
            lateral = rng.uniform(-1.5, 1.5, 2)
            clearance = (rim * np.sin(angle) + 2 * wave_amplitudes[cut].sum()
                         + np.linalg.norm(cut_slopes[cut]) * np.linalg.norm(lateral))
            shift = np.array([*lateral, side * (gap_mm + clearance)])
            pivot = np.array([0.0, 0.0, cut_levels[cut]])
            poses[a] = poses[a - side] @ _rigid(_rotation(axis, angle), pivot, shift)
            a += side
    return FractureModel(length_mm, radius_mm, cortical_mm, cut_levels, cut_slopes, wave_vectors,
                         wave_phases, wave_amplitudes, texture_vectors, texture_phases, poses, fixed)


def cut_height(model: FractureModel, j: int, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Cut j at points ``xy`` (..., 2) mm: (height z (...,), gradient (..., 2))."""
    arg = xy @ model.wave_vectors[j].T + model.wave_phases[j]          # (..., 3)
    height = model.cut_levels[j] + xy @ model.cut_slopes[j] + np.sin(arg) @ model.wave_amplitudes[j]
    gradient = model.cut_slopes[j] + (np.cos(arg) * model.wave_amplitudes[j]) @ model.wave_vectors[j]
    return height, gradient


def _ramp(distance: np.ndarray, voxel_mm: float) -> np.ndarray:
    """Occupancy of {distance < 0} in a voxel of size ``voxel_mm`` (linear partial volume)."""
    return np.clip(0.5 - distance / voxel_mm, 0.0, 1.0)


def piece_fields(model: FractureModel, a: int, p: np.ndarray, voxel_mm: float
                 ) -> tuple[np.ndarray, np.ndarray]:
    """Piece ``a`` at anatomical points ``p`` (m, 3) mm: (occupancy (m,), bone HU (m,))."""
    half = model.length_mm / 2 - model.radius_mm * (1 + FLARE)
    z = p[:, 2]
    axis_z = np.clip(z, -half, half)
    flare = model.radius_mm * (1 + FLARE * (axis_z / half) ** 2)
    d_outer = np.sqrt(p[:, 0] ** 2 + p[:, 1] ** 2 + (z - axis_z) ** 2) - flare
    d_piece = d_outer
    for j, sign in ((a - 1, -1.0), (a, 1.0)):   # below cut a-1 is outside, above cut a is outside
        if 0 <= j < model.n_pieces - 1:
            height, gradient = cut_height(model, j, p[:, :2])
            d_cut = sign * (z - height) / np.sqrt(1 + (gradient**2).sum(axis=1))
            d_piece = np.maximum(d_piece, d_cut)
    occupancy = _ramp(d_piece, voxel_mm)
    texture = np.cos(p @ model.texture_vectors.T + model.texture_phases).sum(axis=1) / np.sqrt(8 / 2)
    lo, hi = CANCELLOUS_HU
    cancellous = np.clip(290.0 + 70.0 * texture, lo, hi)
    interior = np.where(texture < -1.8, MARROW_HU, cancellous)
    cortical = CORTICAL_HU[0] + (CORTICAL_HU[1] - CORTICAL_HU[0]) * (0.5 + 0.5 * np.cos(z / 9.0))
    inner = _ramp(d_outer + model.cortical_mm, voxel_mm)
    return occupancy, inner * interior + (1 - inner) * cortical


@dataclass(frozen=True)
class Phantom:
    """A rendered phantom: CT, grid, ground-truth labels (1 = fixed), poses, volumes, landmarks."""

    voxels: np.ndarray          # (n0, n1, n2) int16 HU
    spacing_mm: np.ndarray      # (3,)
    origin_mm: np.ndarray       # (3,)
    direction: np.ndarray       # (3, 3) columns = LPS directions of the array axes
    labels: np.ndarray          # (n0, n1, n2) int32, fragment number or 0
    poses: dict                 # fragment name -> (4, 4) displacement
    volumes_mm3: dict           # fragment name -> float
    order: tuple                # fragment names in axial order (inferior to superior)
    landmarks: dict             # fragment name -> {label: (3,) mm}
    model: FractureModel


def _piece_box(model: FractureModel, a: int, rim: float, voxel_mm: float, origin: np.ndarray,
               direction: np.ndarray, spacing: np.ndarray, shape: tuple[int, ...]
               ) -> tuple[np.ndarray, np.ndarray]:
    """(lo (3,), hi (3,)) voxel index box holding displaced piece ``a`` (its cuts ± their relief)."""
    def margin(j: int) -> float:
        return float(np.linalg.norm(model.cut_slopes[j]) * rim * np.sqrt(2) + model.wave_amplitudes[j].sum()
                     + 2 * voxel_mm)

    n = model.n_pieces
    z_lo = -model.length_mm / 2 - voxel_mm if a == 0 else model.cut_levels[a - 1] - margin(a - 1)
    z_hi = model.length_mm / 2 + voxel_mm if a == n - 1 else model.cut_levels[a] + margin(a)
    corners = np.array([[x, y, z] for x in (-rim, rim) for y in (-rim, rim) for z in (z_lo, z_hi)])
    pose = model.poses[a]
    index = np.linalg.solve(direction * spacing, (corners @ pose[:3, :3].T + pose[:3, 3] - origin).T).T
    lo = np.clip(np.floor(index.min(axis=0)).astype(int), 0, shape)
    hi = np.clip(np.ceil(index.max(axis=0)).astype(int) + 1, 0, shape)
    return lo, hi


def _patient_points(origin: np.ndarray, direction: np.ndarray, spacing: np.ndarray,
                    index_ranges: list[np.ndarray]) -> np.ndarray:
    """(m, 3) LPS mm of the voxel centres of a box given by three index arrays."""
    grids = np.meshgrid(*index_ranges, indexing="ij")
    idx = np.stack([g.ravel() for g in grids], axis=1) * spacing
    return origin + idx @ direction.T


def render_phantom(
    *,
    seed: int = 0,
    n_fragments: int = 3,
    shape: tuple[int, int, int] | None = None,
    spacing_mm: tuple[float, float, float] = (0.5, 0.5, 0.5),
    length_mm: float = 60.0,
    radius_mm: float = 11.0,
    cortical_mm: float = 2.5,
    body_radius_mm: float = 24.0,
    gap_mm: float = 3.0,
    noise_hu: float = 20.0,
    landmarks_per_cut: int = 4,
    landmark_noise_mm: float = 0.0,
) -> Phantom:
    """Render the phantom on a grid with axes (S, P, L) centred on the displaced bone (in-plane on x = y = 0).

    ``shape`` None sizes the grid to the displaced bone and the soft-tissue cylinder plus
    2 mm. Raises ``ValueError`` if the displaced fragments do not fit in a given ``shape``.
    """
    spacing = np.asarray(spacing_mm, dtype=np.float64)
    direction = np.array([[0.0, 0.0, 1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
    model = draw_fracture(seed, n_fragments, length_mm, radius_mm, cortical_mm, gap_mm)
    voxel_mm = float(spacing.mean())

    # corners of every displaced piece's box, LPS mm
    rim = radius_mm * (1 + FLARE) + 2 * voxel_mm
    corners = np.array([[x, y, z] for x in (-rim, rim) for y in (-rim, rim)
                        for z in (-length_mm / 2 - voxel_mm, length_mm / 2 + voxel_mm)])
    moved = np.concatenate([corners @ T[:3, :3].T + T[:3, 3] for T in model.poses])
    if shape is None:
        half = np.abs(moved @ direction).max(axis=0) + 2.0
        half[1:] = np.maximum(half[1:], body_radius_mm + 2.0)
        shape = tuple(int(n) for n in 2 * np.ceil(half / spacing) + 1)
    shape = tuple(int(s) for s in shape)
    centre = np.round((moved.min(axis=0) + moved.max(axis=0)) / 2 / spacing.min()) * spacing.min()
    centre[:2] = 0.0                                   # the body cylinder stays centred in-plane
    origin = centre - direction @ ((np.array(shape) - 1) / 2 * spacing)
    index = np.linalg.solve(direction * spacing, (moved - origin).T).T
    lo = np.floor(index.min(axis=0)).astype(int)
    hi = np.ceil(index.max(axis=0)).astype(int) + 1
    if (lo < 0).any() or (hi > np.array(shape)).any():
        raise ValueError(f"the displaced bone needs voxels {lo.tolist()}..{hi.tolist()} but the grid is "
                         f"{list(shape)}; enlarge shape or shrink length_mm/radius_mm")

    rng = np.random.default_rng([seed, 1])
    voxels = np.empty(shape, dtype=np.int16)
    labels = np.zeros(shape, dtype=np.int32)
    occupancy_sum = np.zeros(model.n_pieces)
    inverse = [np.linalg.inv(T) for T in model.poses]
    plane = _patient_points(origin, direction, spacing,
                            [np.zeros(1), np.arange(shape[1]), np.arange(shape[2])])
    radial = np.hypot(plane[:, 0], plane[:, 1]).reshape(shape[1:])
    body = _ramp(radial - body_radius_mm, voxel_mm)
    background = (body * SOFT_TISSUE_HU + (1 - body) * AIR_HU).astype(np.float32)
    boxes = [_piece_box(model, a, rim, voxel_mm, origin, direction, spacing, shape)
             for a in range(model.n_pieces)]
    for start in range(0, shape[0], CHUNK_SLICES):
        stop = min(start + CHUNK_SLICES, shape[0])
        hu = np.broadcast_to(background, (stop - start, *shape[1:])).copy()
        b0, b1 = max(start, lo[0]), min(stop, hi[0])
        if b0 < b1:
            box = (b1 - b0, hi[1] - lo[1], hi[2] - lo[2])
            total, mixed = np.zeros(box), np.zeros(box)
            best, owner = np.full(box, 0.5), np.zeros(box, dtype=np.int32)
            for a, (p_lo, p_hi) in enumerate(boxes):
                r0, r1 = max(b0, p_lo[0]), min(b1, p_hi[0])
                if r0 >= r1:
                    continue
                ranges = [np.arange(r0, r1), np.arange(p_lo[1], p_hi[1]), np.arange(p_lo[2], p_hi[2])]
                x = _patient_points(origin, direction, spacing, ranges)
                occ, bone = piece_fields(model, a, x @ inverse[a][:3, :3].T + inverse[a][:3, 3], voxel_mm)
                sub = tuple(len(r) for r in ranges)
                occ, bone = occ.reshape(sub), bone.reshape(sub)
                at = (slice(r0 - b0, r1 - b0), slice(p_lo[1] - lo[1], p_hi[1] - lo[1]),
                      slice(p_lo[2] - lo[2], p_hi[2] - lo[2]))
                total[at] += occ
                mixed[at] += occ * bone
                occupancy_sum[a] += occ.sum()
                owner[at] = np.where(occ > best[at], a + 1, owner[at])
                best[at] = np.maximum(best[at], occ)
            local = hu[b0 - start:b1 - start, lo[1]:hi[1], lo[2]:hi[2]]
            local[...] = mixed + (1 - np.minimum(total, 1.0)) * local
            labels[b0:b1, lo[1]:hi[1], lo[2]:hi[2]] = owner
        hu += rng.standard_normal(hu.shape, dtype=np.float32) * np.float32(noise_hu)
        voxels[start:stop] = np.clip(np.rint(hu), -1024, 3071).astype(np.int16)

    volumes = occupancy_sum * float(np.prod(spacing))
    others = sorted((a for a in range(model.n_pieces) if a != model.fixed), key=lambda a: -volumes[a])
    rank = [model.fixed, *others]                      # rank[i] = axial index of fragment_{i+1}
    number = np.zeros(model.n_pieces + 1, dtype=np.int32)
    number[np.array(rank) + 1] = np.arange(1, model.n_pieces + 1)
    labels = number[labels]
    name = {a: f"fragment_{i + 1}" for i, a in enumerate(rank)}
    landmarks = _landmarks(model, name, landmarks_per_cut, landmark_noise_mm, seed)
    return Phantom(
        voxels=voxels, spacing_mm=spacing, origin_mm=origin, direction=direction, labels=labels,
        poses={name[a]: model.poses[a] for a in rank},
        volumes_mm3={name[a]: float(volumes[a]) for a in rank},
        order=tuple(name[a] for a in range(model.n_pieces)),
        landmarks=landmarks, model=model,
    )


def _landmarks(model: FractureModel, name: dict, per_cut: int, noise_mm: float, seed: int) -> dict:
    """Pairs on every cut: label ``<lower>~<upper>:<i>`` on both pieces (mm, LPS)."""
    rng = np.random.default_rng([seed, 2])
    out: dict[str, dict] = {name[a]: {} for a in range(model.n_pieces)}
    inner = model.radius_mm - model.cortical_mm
    for j in range(model.n_pieces - 1):
        angles = (np.arange(per_cut) + rng.uniform(0, 1, per_cut)) * 2 * np.pi / per_cut
        radii = rng.uniform(0.3, 0.9, per_cut) * inner
        xy = np.stack([np.cos(angles), np.sin(angles)], axis=1) * radii[:, None]
        height, _ = cut_height(model, j, xy)
        anatomical = np.column_stack([xy, height])
        for a in (j, j + 1):
            T = model.poses[a]
            seen = anatomical @ T[:3, :3].T + T[:3, 3] + rng.normal(0, 1, anatomical.shape) * noise_mm
            for i, point in enumerate(seen):
                out[name[a]][f"{name[j]}~{name[j + 1]}:{i + 1}"] = tuple(float(c) for c in point)
    return out


def truth_occupancy(phantom: Phantom, name: str, margin: int = 3) -> tuple[np.ndarray, tuple[slice, ...]]:
    """Exact partial-volume occupancy of fragment ``name`` in its label box grown by ``margin``.

    Returns (occupancy (b0, b1, b2) float64 in [0, 1], index box); the 0.5 iso-surface of it is
    the true fragment surface (to sub-voxel accuracy, no noise).
    """
    from bonegraph.imaging.crop import box_around

    number = int(name.rsplit("_", 1)[1])
    box = box_around(phantom.labels == number, phantom.spacing_mm, margin * float(phantom.spacing_mm.max()))
    a = phantom.order.index(name)
    x = _patient_points(phantom.origin_mm, phantom.direction, phantom.spacing_mm,
                        [np.arange(s.start, s.stop) for s in box])
    inverse = np.linalg.inv(phantom.model.poses[a])
    occupancy, _ = piece_fields(phantom.model, a, x @ inverse[:3, :3].T + inverse[:3, 3],
                                float(phantom.spacing_mm.mean()))
    return occupancy.reshape([s.stop - s.start for s in box]), box
