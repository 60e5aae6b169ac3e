"""io/threemf.py — one 3MF package (millimetres) holding every fragment as an object.

Printers and slicers prefer one build with all parts: each fragment is a ``<object>`` of
type model with its own mesh, and one ``<build>`` lists them all, each ``<item>`` with an optional
placement (a rigid transform: the print plate turns and moves the parts there, the meshes stay
those of the STLs). Optional colours become one ``<basematerials>`` group (``displaycolor``),
each object pointing at its own (``pid``/``pindex``). Coordinates are the float32 values every
reader stores, written with 9 significant digits so they read back exactly. The XML is
formatted in one string operation per array (no loop over vertices) and zipped with fixed
timestamps, so equal meshes give byte-identical files. ``threemf_meshes`` reads such a package
back (the way the export checks its own files).
"""

from __future__ import annotations

import io
import re
import zipfile
from collections.abc import Iterable, Sequence
from xml.sax.saxutils import escape, unescape

import numpy as np

CONTENT_TYPES = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Types xmlns="http://schemas.openxmlformats.org/package/2006/content-types">'
    '<Default Extension="rels" ContentType="application/vnd.openxmlformats-package.relationships+xml"/>'
    '<Default Extension="model" ContentType="application/vnd.ms-package.3dmanufacturing-3dmodel+xml"/>'
    "</Types>"
)
RELS = (
    '<?xml version="1.0" encoding="UTF-8"?>\n'
    '<Relationships xmlns="http://schemas.openxmlformats.org/package/2006/relationships">'
    '<Relationship Target="/3D/3dmodel.model" Id="rel0" '
    'Type="http://schemas.microsoft.com/3dmanufacturing/2013/01/3dmodel"/>'
    "</Relationships>"
)
MODEL_NS = "http://schemas.microsoft.com/3dmanufacturing/core/2015/02"


def _attribute(text: str) -> str:
    """``text`` escaped for a double-quoted XML attribute."""
    return escape(text, {'"': "&quot;"})


def _object_xml(object_id: int, name: str, vertices: np.ndarray, faces: np.ndarray, material: str) -> str:
    vertices = np.asarray(vertices, dtype=np.float32).astype(np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    vertex_xml = ('<vertex x="%.9g" y="%.9g" z="%.9g"/>' * len(vertices)) % tuple(vertices.ravel().tolist())
    face_xml = ('<triangle v1="%d" v2="%d" v3="%d"/>' * len(faces)) % tuple(faces.ravel().tolist())
    return (
        f'<object id="{object_id}" name="{_attribute(name)}" type="model"{material}><mesh>'
        f"<vertices>{vertex_xml}</vertices><triangles>{face_xml}</triangles></mesh></object>"
    )


def _item_xml(object_id: int, placement: np.ndarray | None) -> str:
    """A build item; ``placement`` (4, 4) maps column vectors, 3MF's transform rows are its
    rotation transposed then its translation."""
    if placement is None:
        return f'<item objectid="{object_id}"/>'
    placement = np.asarray(placement, dtype=np.float64)
    values = np.concatenate([placement[:3, :3].T.ravel(), placement[:3, 3]]) + 0.0
    return f'<item objectid="{object_id}" transform="{" ".join(f"{x:.9g}" for x in values)}"/>'


def _materials_xml(names: list[str], colors: Sequence[tuple[float, float, float]]) -> str:
    """One ``<basematerials id="1">`` with a base per part: its name and #RRGGBB from ``colors`` (0..1)."""
    hexes = [
        "#" + "".join(f"{int(round(255 * min(max(c, 0.0), 1.0))):02X}" for c in color) for color in colors
    ]
    bases = "".join(f'<base name="{_attribute(n)}" displaycolor="{h}"/>' for n, h in zip(names, hexes, strict=True))
    return f'<basematerials id="1">{bases}</basematerials>'


def threemf_bytes(
    meshes: Iterable[tuple[str, np.ndarray, np.ndarray]],
    colors: Sequence[tuple[float, float, float]] | None = None,
    placements: Sequence[np.ndarray] | None = None,
) -> bytes:
    """3MF package bytes of ``(name, vertices (n, 3) mm, faces (m, 3) int)`` meshes, one build;
    ``colors`` one (r, g, b) in 0..1 per mesh, ``placements`` one (4, 4) rigid transform per mesh."""
    meshes = list(meshes)
    names = [name for name, _, _ in meshes]
    first = 2 if colors is not None else 1  # id 1 is the material group when there is one
    materials = _materials_xml(names, colors) if colors is not None else ""
    objects = "".join(
        _object_xml(first + i, name, v, f, f' pid="1" pindex="{i}"' if colors is not None else "")
        for i, (name, v, f) in enumerate(meshes)
    )
    items = "".join(
        _item_xml(first + i, placements[i] if placements is not None else None) for i in range(len(meshes))
    )
    model = (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<model unit="millimeter" xml:lang="en-US" xmlns="{MODEL_NS}">'
        '<metadata name="Application">bonegraph</metadata>'
        f"<resources>{materials}{objects}</resources><build>{items}</build></model>"
    )
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as package:
        parts = (("[Content_Types].xml", CONTENT_TYPES), ("_rels/.rels", RELS), ("3D/3dmodel.model", model))
        for name, text in parts:
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            package.writestr(info, text)
    return buffer.getvalue()


OBJECT = re.compile(
    r'<object id="(\d+)" name="([^"]*)"[^>]*><mesh><vertices>(.*?)</vertices><triangles>(.*?)</triangles>'
)
ITEM = re.compile(r'<item objectid="(\d+)"(?: transform="([^"]*)")?/>')
NUMBER = re.compile(rb'"([^"]*)"')


def threemf_meshes(package: bytes) -> list[tuple[str, np.ndarray, np.ndarray, np.ndarray]]:
    """``(name, vertices (n, 3) float64 of float32 values mm, faces (m, 3) int64, placement (4, 4))``
    per build item of a package ``threemf_bytes`` wrote, in build order."""
    with zipfile.ZipFile(io.BytesIO(package)) as archive:
        model = archive.read("3D/3dmodel.model").decode("utf-8")
    objects = {}
    for object_id, name, vertex_xml, face_xml in OBJECT.findall(model):
        vertices = np.array(NUMBER.findall(vertex_xml.encode()), dtype=np.float64).astype(np.float32)
        faces = np.array(NUMBER.findall(face_xml.encode()), dtype=np.int64).reshape(-1, 3)
        objects[object_id] = (unescape(name, {"&quot;": '"'}), vertices.reshape(-1, 3).astype(np.float64), faces)
    out = []
    for object_id, transform in ITEM.findall(model):
        placement = np.eye(4)
        if transform:
            values = np.array(transform.split(), dtype=np.float64)
            placement[:3, :3], placement[:3, 3] = values[:9].reshape(3, 3).T, values[9:]
        out.append((*objects[object_id], placement))
    return out
