"""report/render.py — headless pictures of fragments (matplotlib Agg), returned as PNG bytes.

Meshes are drawn with the painter's algorithm: faces are projected orthographically,
back faces culled, sorted far-to-near in one vectorised ``argsort`` and filled as one
``PolyCollection`` with Lambert shading. Big meshes are first reduced for display by
vertex clustering on a grid (vertex positions and scalars averaged per cell, collapsed
faces dropped), so a 250k-face fragment draws in well under a second.

Per-vertex scalars colour the faces (mean of the three corners); NaN corners fall back to
the mesh's base colour, so a fracture zone can be coloured on an otherwise grey bone.
"""

from __future__ import annotations

import io
from dataclasses import dataclass

import numpy as np

from bonegraph.geometry.mesh.topology import distinct_corners

DEFAULT_DISPLAY_FACES = 40_000
GAP_CMAP = "RdBu"  # signed gap: red = overlap, blue = gap
GREYS = ((0.80, 0.78, 0.72), (0.68, 0.74, 0.80), (0.78, 0.70, 0.76), (0.72, 0.80, 0.70), (0.82, 0.74, 0.64))


@dataclass(frozen=True)
class Layer:
    """One mesh to draw: ``vertices`` (n, 3) mm, ``faces`` (m, 3), optional ``scalar`` (n,) (NaN = none)."""

    vertices: np.ndarray
    faces: np.ndarray
    scalar: np.ndarray | None = None
    base_color: tuple[float, float, float] = GREYS[0]


def cluster_decimate(
    vertices: np.ndarray, faces: np.ndarray, scalar: np.ndarray | None, max_faces: int
) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    """(V', F', scalar') with about ``max_faces`` faces by grid vertex clustering (display only)."""
    if len(faces) <= max_faces:
        return vertices, faces, scalar
    tri = vertices[faces]
    area = 0.5 * np.linalg.norm(np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]), axis=1).sum()
    cell = np.sqrt(2.0 * area / max_faces)
    grid = np.floor((vertices - vertices.min(axis=0)) / cell).astype(np.int64)
    dims = grid.max(axis=0) + 1
    keys = (grid[:, 0] * dims[1] + grid[:, 1]) * dims[2] + grid[:, 2]
    _, cluster, counts = np.unique(keys, return_inverse=True, return_counts=True)
    merged = (
        np.column_stack([np.bincount(cluster, weights=vertices[:, k]) for k in range(3)]) / counts[:, None]
    )
    merged_scalar = None
    if scalar is not None:
        known = np.isfinite(scalar)
        total = np.bincount(cluster, weights=np.where(known, scalar, 0.0), minlength=len(counts))
        n_known = np.bincount(cluster, weights=known.astype(float), minlength=len(counts))
        merged_scalar = np.divide(total, n_known, out=np.full(len(counts), np.nan), where=n_known > 0)
    new_faces = cluster[faces]
    keep = distinct_corners(new_faces)
    return merged, new_faces[keep], merged_scalar


def view_rotation(azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """(3, 3) rows = screen x (right), screen y (up), toward the viewer; z is up in the scene."""
    az, el = np.radians(azimuth_deg), np.radians(elevation_deg)
    toward = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), np.sin(el)])
    right = np.cross([0.0, 0.0, 1.0], toward)
    if np.linalg.norm(right) < 1e-9:
        right = np.array([1.0, 0.0, 0.0])
    right /= np.linalg.norm(right)
    return np.vstack([right, np.cross(toward, right), toward])


def rotation_looking_along(direction: np.ndarray) -> np.ndarray:
    """(3, 3) view rotation looking along unit ``direction`` (the viewer sits at -direction)."""
    toward = -np.asarray(direction, dtype=np.float64) / np.linalg.norm(direction)
    helper = np.array([0.0, 0.0, 1.0]) if abs(toward[2]) < 0.9 else np.array([0.0, 1.0, 0.0])
    right = np.cross(helper, toward)
    right /= np.linalg.norm(right)
    return np.vstack([right, np.cross(toward, right), toward])


def projected_polygons(
    layers: list[Layer], rotation: np.ndarray, cmap, norm, max_faces: int
) -> tuple[np.ndarray, np.ndarray]:
    """Screen triangles (k, 3, 2) far-to-near and their RGBA colours (k, 4), back faces culled."""
    polygons, colors, depths = [], [], []
    budget = max(2_000, max_faces // max(1, len(layers)))
    light = np.array([0.3, 0.4, 1.0]) / np.linalg.norm([0.3, 0.4, 1.0])
    for layer in layers:
        v, f, s = cluster_decimate(layer.vertices, layer.faces, layer.scalar, budget)
        view = v @ rotation.T
        tri = view[f]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        length = np.linalg.norm(normal, axis=1)
        front = (normal[:, 2] > 0) & (length > 0)
        tri, normal, length = tri[front], normal[front], length[front]
        shade = 0.35 + 0.65 * np.clip((normal @ light) / length, 0.0, 1.0)
        rgb = np.tile(np.asarray(layer.base_color, dtype=np.float64), (len(tri), 1))
        if s is not None:
            face_s = s[f[front]].mean(axis=1)
            known = np.isfinite(face_s)
            rgb[known] = cmap(norm(face_s[known]))[:, :3]
        rgba = np.column_stack([rgb * shade[:, None], np.ones(len(tri))])
        polygons.append(tri[:, :, :2])
        colors.append(rgba)
        depths.append(tri[:, :, 2].mean(axis=1))
    order = np.argsort(np.concatenate(depths), kind="stable")
    return np.concatenate(polygons)[order], np.concatenate(colors)[order]


def figure_png(fig) -> bytes:
    """PNG bytes of a matplotlib figure (closed afterwards)."""
    import matplotlib.pyplot as plt

    buffer = io.BytesIO()
    fig.savefig(buffer, format="png", dpi=fig.dpi)
    plt.close(fig)
    return buffer.getvalue()


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def render_layers(
    layers: list[Layer],
    *,
    rotation: np.ndarray,
    title: str = "",
    scalar_label: str = "signed gap (mm)",
    limit_mm: float = 1.0,
    scalar_range: tuple[float, float] | None = None,
    cmap_name: str = GAP_CMAP,
    size_px: tuple[int, int] = (640, 520),
    max_faces: int = DEFAULT_DISPLAY_FACES,
    extent: tuple[np.ndarray, np.ndarray] | None = None,
) -> bytes:
    """PNG of ``layers`` seen through ``rotation`` (3, 3); scalars mapped over ±``limit_mm``.

    ``scalar_range`` (low, high) replaces the symmetric ±``limit_mm`` range (e.g. 0..max);
    ``extent`` (low (2,), high (2,) mm on screen) fixes the frame, so two pictures share a scale.
    """
    plt = _pyplot()
    from matplotlib.collections import PolyCollection
    from matplotlib.colors import Normalize

    cmap = plt.get_cmap(cmap_name)
    norm = Normalize(*(scalar_range or (-limit_mm, limit_mm)))
    polygons, colors = projected_polygons(layers, rotation, cmap, norm, max_faces)
    fig = plt.figure(figsize=(size_px[0] / 100, size_px[1] / 100), dpi=100)
    ax = fig.add_axes((0.02, 0.02, 0.80, 0.90))
    collection = PolyCollection(polygons, facecolors=colors, edgecolors="none", antialiased=False)
    ax.add_collection(collection, autolim=False)
    if extent is None and len(polygons):
        extent = polygons.reshape(-1, 2).min(axis=0), polygons.reshape(-1, 2).max(axis=0)
    if extent is not None:
        lo, hi = extent
        pad = 0.03 * (hi - lo).max()
        ax.set_xlim(lo[0] - pad, hi[0] + pad)
        ax.set_ylim(lo[1] - pad, hi[1] + pad)
    ax.set_aspect("equal")
    ax.set_axis_off()
    if title:
        fig.suptitle(title, fontsize=11)
    if any(layer.scalar is not None for layer in layers):
        bar = fig.add_axes((0.86, 0.15, 0.03, 0.65))
        fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=cmap), cax=bar, label=scalar_label)
    return figure_png(fig)


def render_histogram(
    series: dict[str, np.ndarray],
    *,
    xlabel: str,
    title: str = "",
    bins: int = 60,
    size_px: tuple[int, int] = (640, 320),
    zero_line: bool = True,
) -> bytes:
    """PNG histogram of one or more value sets {label: (k,) values} (NaN ignored)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(size_px[0] / 100, size_px[1] / 100), dpi=100)
    finite = {k: v[np.isfinite(v)] for k, v in series.items()}
    everything = np.concatenate([v for v in finite.values()] + [np.zeros(1)])
    edges = np.histogram_bin_edges(everything, bins=bins)
    for label, values in finite.items():
        ax.hist(values, bins=edges, histtype="stepfilled", alpha=0.55, label=label)
    if zero_line:
        ax.axvline(0.0, color="k", linewidth=0.8)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("vertices")
    if title:
        ax.set_title(title, fontsize=11)
    if len(series) > 1:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return figure_png(fig)


def render_counts(
    edges: np.ndarray,
    counts: dict[str, np.ndarray],
    *,
    xlabel: str,
    title: str = "",
    size_px: tuple[int, int] = (640, 320),
) -> bytes:
    """PNG of pre-binned histograms {label: (b,) counts} over shared ``edges`` (b+1,)."""
    plt = _pyplot()
    fig, ax = plt.subplots(figsize=(size_px[0] / 100, size_px[1] / 100), dpi=100)
    for label, values in counts.items():
        ax.stairs(values, edges, fill=True, alpha=0.5, label=label)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("vertices")
    if title:
        ax.set_title(title, fontsize=11)
    if len(counts) > 1:
        ax.legend(fontsize=8)
    fig.tight_layout()
    return figure_png(fig)
