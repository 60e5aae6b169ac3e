"""report/viewer.py — the interactive 3D viewer section of report.html, self-contained.

``viewer_section(meta, packed, limit_mm, deviation_top_mm)`` returns the ``<section id="viewer">``:
three.js and its OrbitControls (from the npm package ``three`` that ``make setup`` installs,
see ``bonegraph.js_libraries``) and the scene of ``viewer_scene`` are embedded zlib-compressed
and base64-encoded; ``viewer.js`` (beside this module) inflates them in the browser
(``DecompressionStream``), loads three.js from a ``blob:`` URL and draws. The page makes no
request but ``data:`` and ``blob:`` ones. The colour scales are the pictures' own colour maps,
sampled at 256 steps: signed gap over ±``limit_mm``, deviation |mm| over 0..``deviation_top_mm``.

``ViewerUnavailable`` says in one line why there is no viewer (the library is not installed).
"""

from __future__ import annotations

import base64
import html
import json
import zlib
from importlib.resources import files

import numpy as np

from bonegraph import js_libraries
from bonegraph.report.figures import DEVIATION_CMAP
from bonegraph.report.render import GAP_CMAP

ASSET_FILES = ("viewer.js",)
THREE = "three"
THREE_FILES = {"three": "build/three.module.min.js", "controls": "examples/jsm/controls/OrbitControls.js"}
OVERLAP_COLOR = (1.0, 0.69, 0.0)  # the input's overlap regions, before removal
LUT_STEPS = 256
STYLE = """
#viewer .viewer{display:flex;flex-wrap:wrap;gap:1em;align-items:flex-start}
#viewer .viewer-canvas{width:760px;height:560px;border:1px solid #ccc;background:#fff;touch-action:none}
#viewer .viewer-canvas canvas{display:block}
#viewer .viewer-panel{font-size:.9em;width:300px}
#viewer fieldset{border:1px solid #ddd;margin:0 0 .5em;padding:.3em .6em}
#viewer label{display:block}
#viewer .swatch{display:inline-block;width:.9em;height:.9em;border:1px solid #888;vertical-align:middle;
margin-right:.3em}
#viewer .legend canvas{width:256px;height:14px;border:1px solid #888;display:block}
#viewer .legend-ticks{display:flex;justify-content:space-between;width:258px;font-size:.85em}
#viewer button{margin:.1em}
#viewer .viewer-status{color:#b00020}
#viewer .measure-readout{font-weight:600}
"""


class ViewerUnavailable(RuntimeError):
    """The viewer cannot be embedded; the message is one line saying what to install."""


def _packed_text(data: bytes) -> str:
    return base64.b64encode(zlib.compress(data, 9)).decode("ascii")


def library_sources() -> dict[str, bytes]:
    """The three.js module and OrbitControls sources, as installed from the npm registry."""
    sources = {}
    for key, relative in THREE_FILES.items():
        path = js_libraries.library_file(THREE, relative)
        if path is None:
            raise ViewerUnavailable(
                f"report.html: the 3D viewer needs the npm package '{THREE}' ({relative} not found under "
                f"{js_libraries.node_modules() or 'any node_modules folder'}): run `make setup` (npm ci) or set "
                f"${js_libraries.ENVIRONMENT}; the report is written without the viewer"
            )
        sources[key] = path.read_bytes()
    return sources


def colour_table(cmap_name: str) -> list[list[int]]:
    """(256, 3) sRGB bytes of matplotlib colour map ``cmap_name`` at its 256 steps."""
    from matplotlib import colormaps

    rgba = colormaps[cmap_name].resampled(LUT_STEPS)(np.arange(LUT_STEPS))
    return np.round(rgba[:, :3] * 255).astype(int).tolist()


def _script(kind: str, element_id: str, text: str) -> str:
    return f'<script type="{kind}" id="{element_id}">{text}</script>'


def decimation_note(meta: dict) -> str:
    """One sentence: how many faces the view shows of how many, per state."""
    shown = sum(m["faces_shown"] for m in meta["meshes"])
    total = sum(m["faces_input"] for m in meta["meshes"])
    if shown == total:
        return f"The view shows every face ({total:,} in all): nothing was decimated."
    reduced = [m for m in meta["meshes"] if m["faces_shown"] < m["faces_input"]]
    return (
        f"Decimated for viewing (quadric edge collapse to at most {meta['max_faces']:,} faces per mesh): "
        f"{shown:,} faces shown of {total:,} ({100.0 * shown / total:.1f} %); "
        f"{len(reduced)} of {len(meta['meshes'])} meshes reduced. The exported STL files keep full resolution."
    )


def viewer_section(meta: dict, packed: bytes, limit_mm: float, deviation_top_mm: float) -> str:
    """The viewer's ``<section>`` (see module doc); ViewerUnavailable without three.js."""
    sources = library_sources()
    scene = {
        **meta,
        "scales": {
            "gap": {"low": -limit_mm, "high": limit_mm, "colors": colour_table(GAP_CMAP)},
            "deviation": {"low": 0.0, "high": round(deviation_top_mm, 4), "colors": colour_table(DEVIATION_CMAP)},
        },
        "overlap_color": list(OVERLAP_COLOR),
        "library": f"three.js r{js_libraries.library_version(THREE)} (MIT)",
    }
    scene_json = json.dumps(scene, separators=(",", ":")).replace("</", "<\\/")
    script = (files("bonegraph.report") / "viewer.js").read_text(encoding="utf-8")
    return "\n".join(
        [
            f'<section id="viewer" data-state="loading"><style>{STYLE}</style><h2>3D view</h2>',
            f"<p>{html.escape(decimation_note(meta))} Drag to turn, right-drag or shift-drag to pan, wheel or "
            "pinch to zoom. The before / after switch shows the input fragments with their overlap regions, "
            "then the output.</p>",
            '<p class="viewer-status" role="status"></p>',
            '<div class="viewer"><div class="viewer-canvas"></div><div class="viewer-panel"></div></div>',
            _script("application/octet-stream", "viewer-three", _packed_text(sources["three"])),
            _script("application/octet-stream", "viewer-controls", _packed_text(sources["controls"])),
            _script("application/json", "viewer-scene", scene_json),
            _script("application/octet-stream", "viewer-meshes", base64.b64encode(packed).decode("ascii")),
            f"<script>{script}</script>",
            "</section>",
        ]
    )
