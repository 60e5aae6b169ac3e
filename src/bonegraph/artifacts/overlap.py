"""artifacts/overlap.py — ``OverlapMap``: where fragments overlap, per fragment pair.

Structure (everything in mm, face / vertex ids index the fragment's own ``Mesh`` arrays):

- ``fragments`` (tuple of names), ``n_vertices`` and ``n_faces`` (per fragment, to check that an
  overlap map belongs to the meshes at hand);
- ``pairs``: one ``OverlapPair`` per fragment pair whose boxes meet, with names ``a`` < ``b`` in
  fragment order, ``stats`` (JSON: counts, ``overlap_volume_mm3``, ``max_depth_mm``; no
  timings, so equal inputs give equal maps and content hashes) and ``arrays``:

  ===========================  ==========  =====================================================
  key                          shape       meaning
  ===========================  ==========  =====================================================
  ``pairs``                    (k, 2) i32  intersecting face pairs (face of a, face of b), sorted
  ``segments``                 (k, 2, 3)   intersection segment per pair (NaN when coplanar)
  ``coplanar``                 (k,) bool   the pair overlaps in its common plane
  ``region/<stat>``            (r,)        per overlap region: ``area_a_mm2``, ``area_b_mm2``,
                                           ``max_depth_mm``, ``mean_depth_mm``, ``volume_mm3``,
                                           ``faces_a``, ``faces_b``, ``vertices_a``, ``vertices_b``
  ``<s>/intersecting``         (q,) i32    faces of side s (``a`` or ``b``) crossing the other
  ``<s>/penetrating``          (p,) i32    vertices of s inside the other fragment
  ``<s>/depth_mm``             (p,) f64    their depth (distance to the other surface)
  ``<s>/region_faces``         (f,) i32    faces of s intersecting or inside the other ...
  ``<s>/region_of_face``       (f,) i32    ... and the region (0..r-1) each belongs to
  ``<s>/zone_faces``           (z,) i32    faces of s with a fracture-zone label other than 0 ...
  ``<s>/zone_labels``          (z,) u8     ... and the label (``fracture_zone.ZONE_*``: 1
                                           fracture surface, 2 intersecting boundary layer, 3
                                           one-ring extension layer)
  ``<s>/boundary_edges``       (e, 2) i32  vertex pairs on the border of s's region faces
  ``<s>/boundary_loop``        (e,) i32    loop id of each border edge
  ``<s>/loop_region``          (L,) i32    region of each loop
  ===========================  ==========  =====================================================

Use ``overlap.pair(a, b)`` for one pair, ``overlap.side(name, other)`` for one fragment's arrays
in a pair (keys without the ``<s>/`` prefix), ``overlap.zone(name)`` / ``overlap.depth(name)``
for per-fragment labels / depths merged over all pairs.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from bonegraph.artifacts.base import Artifact

# merge order of zone labels over pairs: boundary > extension > fracture > fragment
_ZONE_RANK = np.array([0, 1, 3, 2], dtype=np.uint8)
_RANK_ZONE = np.argsort(_ZONE_RANK).astype(np.uint8)


@dataclass(frozen=True, eq=False)
class OverlapPair:
    """The overlap of fragments ``a`` and ``b``: JSON ``stats`` and named ``arrays`` (see module)."""

    a: str
    b: str
    stats: dict
    arrays: Mapping[str, np.ndarray] = field(default_factory=dict)

    @property
    def n_regions(self) -> int:
        return len(self.arrays["region/volume_mm3"])


@dataclass(frozen=True, eq=False)
class OverlapMap(Artifact, kind="overlap_map"):
    """Per fragment pair: intersecting faces, penetrating vertices with depth, regions, zones."""

    fragments: tuple[str, ...]
    n_vertices: tuple[int, ...]
    n_faces: tuple[int, ...]
    pairs: tuple[OverlapPair, ...]

    def pair(self, a: str, b: str) -> OverlapPair:
        """The pair of fragments ``a`` and ``b`` (either order); KeyError if their boxes missed."""
        for item in self.pairs:
            if {item.a, item.b} == {a, b}:
                return item
        raise KeyError(f"no overlap pair {a!r}|{b!r}; pairs: {[f'{p.a}|{p.b}' for p in self.pairs]}")

    def side(self, name: str, other: str) -> dict[str, np.ndarray]:
        """Arrays of fragment ``name`` in its pair with ``other`` (keys without the side prefix)."""
        item = self.pair(name, other)
        prefix = "a/" if item.a == name else "b/"
        return {k[2:]: v for k, v in item.arrays.items() if k.startswith(prefix)}

    def _size(self, name: str) -> tuple[int, int]:
        index = self.fragments.index(name)
        return self.n_vertices[index], self.n_faces[index]

    def zone(self, name: str) -> np.ndarray:
        """(m,) uint8 fracture-zone label per face of ``name``, the strongest over its pairs."""
        rank = np.zeros(self._size(name)[1], dtype=np.uint8)
        for item in self.pairs:
            if name in (item.a, item.b):
                side = self.side(name, item.b if item.a == name else item.a)
                faces = side["zone_faces"]
                rank[faces] = np.maximum(rank[faces], _ZONE_RANK[side["zone_labels"]])
        return _RANK_ZONE[rank]

    def depth(self, name: str) -> np.ndarray:
        """(n,) float64 mm deepest penetration of each vertex of ``name`` into any other fragment."""
        depth = np.zeros(self._size(name)[0])
        for item in self.pairs:
            if name in (item.a, item.b):
                side = self.side(name, item.b if item.a == name else item.a)
                np.maximum.at(depth, side["penetrating"], side["depth_mm"])
        return depth

    def summary(self) -> str:
        regions = sum(p.n_regions for p in self.pairs)
        return f"overlap map {len(self.pairs)} pairs, {regions} regions"

    def to_payload(self) -> tuple[dict, dict[str, np.ndarray]]:
        meta = {
            "fragments": list(self.fragments),
            "n_vertices": list(self.n_vertices),
            "n_faces": list(self.n_faces),
            "pairs": [{"a": p.a, "b": p.b, "stats": p.stats, "arrays": sorted(p.arrays)} for p in self.pairs],
        }
        arrays = {f"{i}/{k}": v for i, p in enumerate(self.pairs) for k, v in p.arrays.items()}
        return meta, arrays

    @classmethod
    def from_payload(cls, meta: dict, arrays: dict[str, np.ndarray]) -> OverlapMap:
        pairs = tuple(
            OverlapPair(p["a"], p["b"], p["stats"], {k: arrays[f"{i}/{k}"] for k in p["arrays"]})
            for i, p in enumerate(meta["pairs"])
        )
        return cls(tuple(meta["fragments"]), tuple(meta["n_vertices"]), tuple(meta["n_faces"]), pairs)
