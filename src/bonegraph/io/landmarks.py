"""io/landmarks.py — read landmarks from 3D Slicer markups (``.mrk.json``, ``.fcsv``) and our JSON.

Every reader returns points in patient mm, **LPS**: a file whose coordinate system is RAS
has x and y negated. A landmark's identity is its label; ``read_landmarks`` pairs labels
across fragments and rejects duplicated, unpaired or non-finite points with one-line
``InputFileError``s naming the file.

Our JSON (``*.json``)::

    {"bonegraph_landmarks": 1, "coordinate_system": "LPS",
     "fragments": {"proximal": {"L1": [x, y, z], "L2": {"position": [x, y, z], "weight": 2.0}}}}

A per-fragment file named ``<fragment>.json`` may hold ``"points": {...}`` instead of
``"fragments"``. Slicer files are always per fragment: ``<fragment>.mrk.json``, ``<fragment>.fcsv``.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bonegraph.artifacts.landmarks import Landmarks
from bonegraph.errors import InputFileError

FORMAT_KEY = "bonegraph_landmarks"
SUFFIXES = (".mrk.json", ".fcsv", ".json")
RAS_TO_LPS = np.array([-1.0, -1.0, 1.0])


@dataclass(frozen=True)
class LandmarkSet:
    """Landmarks of one fragment as read from ``path``: labels (k,), points (k, 3) mm LPS, weights (k,)."""

    fragment: str
    labels: tuple[str, ...]
    points: np.ndarray
    weights: np.ndarray
    path: Path


def fragment_name(path: Path) -> str | None:
    """Fragment a landmark file is named after (``distal.mrk.json`` -> ``distal``), None if no match."""
    name = path.name
    for suffix in SUFFIXES:
        if name.lower().endswith(suffix) and len(name) > len(suffix):
            return name[: -len(suffix)]
    return None


def read_landmarks(files: Sequence[Path]) -> Landmarks:
    """Paired ``Landmarks`` from landmark files (one per fragment, or one of ours with all)."""
    files = [Path(f) for f in files]
    if not files:
        raise InputFileError("landmarks", "no landmark file given; pass a folder or a file")
    sets: list[LandmarkSet] = []
    for path in files:
        if fragment_name(path) is None:
            raise InputFileError(path, f"not a landmark file; expected one of {', '.join(SUFFIXES)}")
        sets.extend(read_landmark_file(path))
    seen: dict[str, Path] = {}
    for s in sets:
        if s.fragment in seen:
            raise InputFileError(s.path, f"fragment {s.fragment!r} already has landmarks in "
                                 f"{seen[s.fragment]}; keep one file per fragment")
        seen[s.fragment] = s.path
    if len(sets) < 2:
        raise InputFileError(files[0], "landmarks for at least two fragments are needed to pair them")
    landmarks = Landmarks(
        tuple(s.fragment for s in sets),
        tuple(s.labels for s in sets),
        tuple(s.points for s in sets),
        tuple(s.weights for s in sets),
    )
    for fragment, labels in landmarks.unpaired().items():
        raise InputFileError(seen[fragment], f"landmarks {list(labels)} of fragment {fragment!r} have "
                             "no partner with the same label on another fragment; rename or remove them")
    return landmarks


def read_landmark_file(path: Path) -> list[LandmarkSet]:
    """The landmark sets in one file (one, or several for our combined JSON)."""
    path = Path(path)
    lower = path.name.lower()
    if lower.endswith(".mrk.json"):
        return [read_mrk_json(path)]
    if lower.endswith(".fcsv"):
        return [read_fcsv(path)]
    if lower.endswith(".json"):
        return read_bonegraph_json(path)
    raise InputFileError(path, f"unknown landmark format; expected one of {', '.join(SUFFIXES)}")


def read_mrk_json(path: Path) -> LandmarkSet:
    """3D Slicer markups JSON: the control points of its point-list (``Fiducial``) markups."""
    document = _json(path)
    markups = document.get("markups") if isinstance(document, dict) else None
    if not isinstance(markups, list) or not markups:
        raise InputFileError(path, "no 'markups' list; save the point list from Slicer as .mrk.json")
    labels, points = [], []
    for markup in markups:
        if not isinstance(markup, dict) or markup.get("type") != "Fiducial":
            continue
        system = markup.get("coordinateSystem") or "LPS"
        units = markup.get("coordinateUnits", "mm")
        if units != "mm":
            raise InputFileError(path, f"coordinateUnits {units!r} is not supported; use mm")
        flip = _flip(path, system)
        for i, point in enumerate(markup.get("controlPoints") or []):
            label = str(point.get("label") or "").strip()
            if not label:
                raise InputFileError(path, f"control point {i + 1} has no label; name every landmark")
            if point.get("positionStatus", "defined") == "undefined" or "position" not in point:
                raise InputFileError(path, f"landmark {label!r} has no position; place it in Slicer")
            labels.append(label)
            points.append(_position(path, label, point["position"]) * flip)
    if not labels:
        raise InputFileError(path, "no point-list (Fiducial) control points in the file")
    return _landmark_set(path, labels, points, [1.0] * len(labels))


def read_fcsv(path: Path) -> LandmarkSet:
    """Legacy 3D Slicer fiducial CSV: ``# CoordinateSystem`` header, ``# columns`` with x,y,z,label."""
    text = _text(path)
    system = "RAS"  # files written before the header existed are RAS
    columns = ["id", "x", "y", "z", "ow", "ox", "oy", "oz", "vis", "sel", "lock", "label", "desc",
               "associatedNodeID"]
    rows = []
    for line in text.splitlines():
        if line.startswith("#"):
            key, _, value = line[1:].partition("=")
            key, value = key.strip().lower(), value.strip()
            if key == "coordinatesystem":
                system = {"0": "RAS", "1": "LPS", "2": "IJK"}.get(value, value)  # Slicer < 4.11 codes
            elif key == "columns":
                columns = [c.strip() for c in value.split(",")]
        elif line.strip():
            rows.append(line)
    missing = [c for c in ("x", "y", "z", "label") if c not in columns]
    if missing:
        raise InputFileError(path, f"the '# columns' header lacks {missing}; re-export from Slicer")
    flip = _flip(path, system)
    labels, points = [], []
    for values in csv.reader(io.StringIO("\n".join(rows))):
        record = dict(zip(columns, values, strict=False))
        label = record.get("label", "").strip()
        if not label:
            raise InputFileError(path, f"a row has no label ({','.join(values)[:60]}); name every landmark")
        labels.append(label)
        points.append(_position(path, label, [record.get(c) for c in ("x", "y", "z")]) * flip)
    if not labels:
        raise InputFileError(path, "no landmark rows in the file")
    return _landmark_set(path, labels, points, [1.0] * len(labels))


def read_bonegraph_json(path: Path) -> list[LandmarkSet]:
    """Our JSON: ``fragments`` {fragment: {label: xyz | {position, weight}}} or per-file ``points``."""
    document = _json(path)
    if not isinstance(document, dict) or document.get(FORMAT_KEY) != 1:
        raise InputFileError(path, f'not a bonegraph landmark file (needs "{FORMAT_KEY}": 1)')
    flip = _flip(path, document.get("coordinate_system", "LPS"))
    if "fragments" in document:
        groups = document["fragments"]
    elif "points" in document:
        groups = {fragment_name(path): document["points"]}
    else:
        raise InputFileError(path, 'needs "fragments" (all fragments) or "points" (this fragment)')
    if not isinstance(groups, dict) or not groups:
        raise InputFileError(path, '"fragments" must map fragment names to {label: [x, y, z]}')
    sets = []
    for fragment, group in groups.items():
        if not isinstance(group, dict) or not group:
            raise InputFileError(path, f"fragment {fragment!r}: expected {{label: [x, y, z]}}")
        labels, points, weights = [], [], []
        for label, value in group.items():
            position, weight = (value.get("position"), value.get("weight", 1.0)) if isinstance(
                value, dict) else (value, 1.0)
            if not isinstance(weight, (int, float)) or not math.isfinite(weight) or weight <= 0:
                raise InputFileError(path, f"landmark {label!r}: weight must be a number > 0")
            labels.append(str(label))
            points.append(_position(path, label, position) * flip)
            weights.append(float(weight))
        sets.append(_landmark_set(path, labels, points, weights, str(fragment)))
    return sets


def landmarks_json(landmarks: Landmarks) -> str:
    """Our JSON text (LPS mm, weights included) for ``landmarks``; ``read_bonegraph_json`` reads it."""
    fragments = {}
    for name in landmarks:
        labels, points, weights = landmarks.fragment(name)
        fragments[name] = {
            label: {"position": [float(v) for v in p], "weight": float(w)}
            for label, p, w in zip(labels, points, weights, strict=True)
        }
    document = {FORMAT_KEY: 1, "coordinate_system": "LPS", "fragments": fragments}
    return json.dumps(document, indent=2) + "\n"


def _landmark_set(path, labels, points, weights, fragment: str | None = None) -> LandmarkSet:
    duplicated = sorted({x for x in labels if labels.count(x) > 1})
    if duplicated:
        raise InputFileError(path, f"landmark labels {duplicated} appear more than once; "
                             "give every point of a fragment its own label")
    return LandmarkSet(fragment or fragment_name(path), tuple(labels), np.array(points).reshape(-1, 3),
                       np.array(weights, dtype=np.float64), Path(path))


def _position(path: Path, label: str, value: object) -> np.ndarray:
    try:
        xyz = np.array(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputFileError(path, f"landmark {label!r}: position {value!r} is not 3 numbers") from None
    if xyz.shape != (3,):
        raise InputFileError(path, f"landmark {label!r}: position must be 3 numbers, got {value!r}")
    if not np.isfinite(xyz).all():
        raise InputFileError(path, f"landmark {label!r}: position has NaN or infinity; re-place it")
    return xyz


def _flip(path: Path, system: object) -> np.ndarray:
    system = str(system).upper()
    if system == "LPS":
        return np.ones(3)
    if system == "RAS":
        return RAS_TO_LPS
    raise InputFileError(path, f"coordinate system {system!r} is not supported; use RAS or LPS")


def _text(path: Path) -> str:
    try:
        return Path(path).read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise InputFileError(path, "no such file; check the landmarks path") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise InputFileError(path, f"cannot read the file ({exc.__class__.__name__}); check it") from None


def _json(path: Path) -> object:
    try:
        return json.loads(_text(path))
    except json.JSONDecodeError as exc:
        raise InputFileError(path, f"invalid JSON at line {exc.lineno} column {exc.colno}") from None
