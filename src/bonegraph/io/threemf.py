"""io/threemf.py — one 3MF package (millimetres) holding every fragment as an object.

Printers and slicers prefer one build with all parts: each fragment is a ``<object>`` of
type model with its own mesh, and one ``<build>`` lists them all. The XML is formatted
in one string operation per array (no loop over vertices) and zipped with fixed
timestamps, so equal meshes give byte-identical files.
"""

from __future__ import annotations

import io
import zipfile
from collections.abc import Iterable
from xml.sax.saxutils import quoteattr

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


def _object_xml(object_id: int, name: str, vertices: np.ndarray, faces: np.ndarray) -> str:
    vertices = np.asarray(vertices, dtype=np.float64)
    faces = np.asarray(faces, dtype=np.int64)
    vertex_xml = ('<vertex x="%.6f" y="%.6f" z="%.6f"/>' * len(vertices)) % tuple(vertices.ravel().tolist())
    face_xml = ('<triangle v1="%d" v2="%d" v3="%d"/>' * len(faces)) % tuple(faces.ravel().tolist())
    return (
        f'<object id="{object_id}" name={quoteattr(name)} type="model"><mesh>'
        f"<vertices>{vertex_xml}</vertices><triangles>{face_xml}</triangles></mesh></object>"
    )


def threemf_bytes(meshes: Iterable[tuple[str, np.ndarray, np.ndarray]]) -> bytes:
    """3MF package bytes of ``(name, vertices (n, 3) mm, faces (m, 3) int)`` meshes, one build."""
    meshes = list(meshes)
    objects = "".join(_object_xml(i + 1, name, v, f) for i, (name, v, f) in enumerate(meshes))
    items = "".join(f'<item objectid="{i + 1}"/>' for i in range(len(meshes)))
    model = (
        '<?xml version="1.0" encoding="UTF-8"?>\n'
        f'<model unit="millimeter" xml:lang="en-US" xmlns="{MODEL_NS}">'
        '<metadata name="Application">bonegraph</metadata>'
        f"<resources>{objects}</resources><build>{items}</build></model>"
    )
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as package:
        parts = (("[Content_Types].xml", CONTENT_TYPES), ("_rels/.rels", RELS), ("3D/3dmodel.model", model))
        for name, text in parts:
            info = zipfile.ZipInfo(name, date_time=(1980, 1, 1, 0, 0, 0))
            info.compress_type = zipfile.ZIP_DEFLATED
            package.writestr(info, text)
    return buffer.getvalue()
