"""js_libraries.py — where the JavaScript libraries that report.html embeds are installed.

They come from the npm registry, pinned by the project's ``package-lock.json`` and installed by
``make setup`` (``npm ci``) into ``node_modules/`` at the project root. ``BONEGRAPH_JS_LIBRARIES``
names another ``node_modules`` folder (a wheel install, a shared copy). A node declaring
``libraries=("npm:three",)`` has the installed version in its cache key, so installing the
library later recomputes a report made without it.
"""

from __future__ import annotations

import json
import os
from pathlib import Path

ENVIRONMENT = "BONEGRAPH_JS_LIBRARIES"


def node_modules() -> Path | None:
    """The ``node_modules`` folder in use: ``$BONEGRAPH_JS_LIBRARIES``, else the nearest one above
    this package (the project root of a source checkout); None when there is none."""
    named = os.environ.get(ENVIRONMENT)
    if named:
        return Path(named)
    for folder in Path(__file__).resolve().parents:
        if (folder / "node_modules").is_dir():
            return folder / "node_modules"
    return None


def library_version(name: str) -> str | None:
    """Installed version of npm package ``name`` (its package.json), None when not installed."""
    folder = node_modules()
    manifest = folder / name / "package.json" if folder else None
    if manifest is None or not manifest.is_file():
        return None
    try:
        return str(json.loads(manifest.read_text(encoding="utf-8"))["version"])
    except (OSError, ValueError, KeyError):
        return None


def library_file(name: str, relative: str) -> Path | None:
    """Path of ``relative`` inside installed npm package ``name``, None when it is not there."""
    folder = node_modules()
    path = folder / name / relative if folder else None
    return path if path is not None and path.is_file() else None
