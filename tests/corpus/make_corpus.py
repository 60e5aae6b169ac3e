"""make_corpus.py — generate malformed and hostile inputs for every bonegraph entry point.

``make_corpus(folder) -> list[Case]`` writes the inputs and the small graphs that feed them
to the real nodes, and returns one ``Case`` per input: the CLI arguments, the exit code
(2 = the user's input is wrong) and a substring of the one-line error the CLI must print.
``baseline_cases(folder)`` are good runs of the same graphs (used to prime a cache that the
bad cases must leave intact).

Run as a script to write the corpus into a folder (default ``tests/corpus/generated``,
git-ignored) and list it::

    .venv/bin/python tests/corpus/make_corpus.py [FOLDER]

Nothing large is committed: the biggest input, 2 million copies of one triangle (a 95 MB
binary STL; 10 million would be 480 MB and would only slow the 2-core machine without
proving more), and a 100 MB graph file are written in well under a second with numpy.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

PROJECT = Path(__file__).resolve().parents[2]
TOY_NODES = PROJECT / "tests" / "framework"
BONEGRAPH = [sys.executable, "-m", "bonegraph.cli"]
DUPLICATE_FACES = 2_000_000
NAN_COORDINATES = "coordinates contain NaN or infinity"
NOT_FINITE = "NaN or infinity is not a valid parameter value"


@dataclass(frozen=True)
class Case:
    """One hostile input: run ``bonegraph *args`` and expect ``exit_code`` and ``message``.

    ``nodes`` are the real node types the case goes through (the case is meaningless
    without them); ``prepare_out`` plants things (links) in the out dir before the run;
    a run still going after ``timeout_s`` is a hang.
    """

    name: str
    group: str
    args: tuple[str, ...]
    exit_code: int
    message: str
    nodes: tuple[str, ...] = ()
    prepare_out: Callable[[Path], None] | None = field(default=None, compare=False)
    timeout_s: float = 60.0


def run_args(graph: Path, *options: str, **inputs: object) -> tuple[str, ...]:
    """``run GRAPH *options --input name=value ...`` (the inputs in the order given)."""
    given = [part for name, value in inputs.items() for part in ("--input", f"{name}={value}")]
    return ("run", str(graph), *given, *options)


def refused(name: str, args: tuple[str, ...], message: str, nodes: tuple[str, ...] = (), **options) -> Case:
    """A case the CLI must refuse: exit code 2 and ``message``; its group is ``name`` up to the slash."""
    return Case(name, name.split("/")[0], args, 2, message, nodes, **options)


def cli_env(extra_paths: tuple[str, ...] = ()) -> dict[str, str]:
    """Environment for CLI subprocesses: the toy test nodes importable, no inherited cache."""
    env = dict(os.environ)
    env["BONEGRAPH_NODE_MODULES"] = "toy_nodes"
    env["PYTHONPATH"] = os.pathsep.join(
        filter(None, [*extra_paths, str(TOY_NODES), env.get("PYTHONPATH", "")])
    )
    env.pop("BONEGRAPH_CACHE", None)
    return env


def run_cli(
    args: list[str] | tuple[str, ...],
    timeout: float = 120,
    cwd: Path | None = None,
    extra_paths: tuple[str, ...] = (),
) -> subprocess.CompletedProcess:
    """``bonegraph *args`` in a subprocess; raises ``subprocess.TimeoutExpired`` on a hang."""
    return subprocess.run(
        [*BONEGRAPH, *args],
        capture_output=True,
        text=True,
        timeout=timeout,
        env=cli_env(extra_paths),
        cwd=cwd,
    )


def run_case(case: Case, out: Path, cache: Path) -> subprocess.CompletedProcess:
    """Run ``case`` with the out dir ``out`` (its parent must exist) and ``cache`` (``run``: serial executor).

    Raises ``subprocess.TimeoutExpired`` after ``case.timeout_s``.
    """
    quiet = ["--quiet", "--executor", "serial"] if case.args[0] == "run" else []
    return run_cli(
        [*case.args, "--out", str(out), "--cache-dir", str(cache), *quiet],
        timeout=case.timeout_s,
        cwd=out.parent,
    )


# --- writers -------------------------------------------------------------------------------
# one graph input ``data`` read by test.read_text: the graph-input and batch cases run it
READER_GRAPH = {
    "bonegraph": 1,
    "inputs": {"data": {"type": "path"}},
    "nodes": {"r": {"type": "test.read_text", "inputs": {"path": "$inputs.data"}}},
    "outputs": {"size": "r.out"},
}


def _write_json(path: Path, document: object) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(document, indent=1))
    return path


def _graph(folder: Path, name: str, nodes: dict, outputs: dict, inputs: tuple[str, ...] = ()) -> Path:
    return _write_json(
        folder / "graphs" / f"{name}.json",
        {
            "bonegraph": 1,
            "name": name,
            "inputs": {i: {"type": "path"} for i in inputs},
            "nodes": nodes,
            "outputs": outputs,
        },
    )


def tetrahedron() -> tuple[np.ndarray, np.ndarray]:
    """A closed, outward-oriented tetrahedron: (4, 3) float64 mm, (4, 3) int32."""
    vertices = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0], [0, 0, 10]], dtype=np.float64)
    faces = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]], dtype=np.int32)
    return vertices, faces


def icosphere_stl(radius_mm: float = 10.0, subdivisions: int = 2) -> bytes:
    """Binary STL of a closed sphere (watertight, volume well above the cleaning thresholds)."""
    import trimesh

    from bonegraph.artifacts.stl import write_binary_stl

    sphere = trimesh.creation.icosphere(subdivisions=subdivisions, radius=radius_mm)
    return write_binary_stl(sphere.vertices, sphere.faces)


def _stl_records(triangles: np.ndarray) -> np.ndarray:
    from bonegraph.artifacts.stl import STL_RECORD

    records = np.zeros(len(triangles), dtype=STL_RECORD)
    records["v"] = triangles
    return records


def _binary_stl(
    triangles: np.ndarray, count: int | None = None, header: bytes = b"bonegraph corpus"
) -> bytes:
    count = len(triangles) if count is None else count
    return header[:80].ljust(80, b" ") + np.uint32(count).tobytes() + _stl_records(triangles).tobytes()


def _ascii_stl(triangles: np.ndarray) -> bytes:
    lines = ["solid corpus"]
    for tri in triangles:
        lines += ["facet normal 0 0 0", " outer loop"]
        lines += [f"  vertex {x!r} {y!r} {z!r}" for x, y, z in tri.tolist()]
        lines += [" endloop", "endfacet"]
    return ("\n".join(lines + ["endsolid corpus"]) + "\n").encode()


def write_duplicate_face_stl(path: Path, count: int = DUPLICATE_FACES) -> Path:
    """Binary STL of ``count`` copies of one triangle, written with one numpy ``tofile``."""
    from bonegraph.artifacts.stl import STL_RECORD

    records = np.zeros(count, dtype=STL_RECORD)
    records["v"] = np.array([[0, 0, 0], [10, 0, 0], [0, 10, 0]], dtype=np.float32)
    with open(path, "wb") as handle:
        handle.write(b"duplicates".ljust(80, b" ") + np.uint32(count).tobytes())
        records.tofile(handle)
    return path


def _ply_ascii(
    vertices: np.ndarray, faces: list[list[int]], n_vertex: int | None = None, n_face: int | None = None
) -> bytes:
    header = [
        "ply",
        "format ascii 1.0",
        f"element vertex {len(vertices) if n_vertex is None else n_vertex}",
        "property float x",
        "property float y",
        "property float z",
        f"element face {len(faces) if n_face is None else n_face}",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    body = [" ".join(map(repr, v)) for v in vertices.tolist()] + [
        " ".join(map(str, [len(f), *f])) for f in faces
    ]
    return ("\n".join(header + body) + "\n").encode()


def _ply_binary(vertices: np.ndarray, faces: np.ndarray, n_face: int | None = None) -> bytes:
    header = [
        "ply",
        "format binary_little_endian 1.0",
        f"element vertex {len(vertices)}",
        "property float x",
        "property float y",
        "property float z",
        f"element face {len(faces) if n_face is None else n_face}",
        "property list uchar int vertex_indices",
        "end_header",
    ]
    face_dtype = np.dtype([("n", "u1"), ("i", "<i4", 3)])
    records = np.zeros(len(faces), dtype=face_dtype)
    records["n"], records["i"] = 3, faces
    return ("\n".join(header) + "\n").encode() + vertices.astype("<f4").tobytes() + records.tobytes()


def _obj(vertices: np.ndarray, faces: list[list[int]]) -> bytes:
    lines = [f"v {x!r} {y!r} {z!r}" for x, y, z in vertices.tolist()]
    lines += ["f " + " ".join(map(str, f)) for f in faces]
    return ("\n".join(lines) + "\n").encode()


# --- mesh cases --------------------------------------------------------------------------------
def _mesh_cases(folder: Path) -> list[Case]:
    data = folder / "mesh"
    data.mkdir(parents=True, exist_ok=True)
    vertices, faces = tetrahedron()
    triangles = vertices[faces].astype(np.float32)
    nan_triangles = triangles.copy()
    nan_triangles[1, 2, 0] = np.nan
    inf_triangles = triangles.copy()
    inf_triangles[0, 0, 1] = np.inf
    rng = np.random.default_rng(10)
    files: dict[str, tuple[bytes, str]] = {
        "zero_byte.stl": (b"", "the file is empty"),
        "short_header.stl": (b"solid x\n", "the STL holds 0 triangles"),
        "tiny_garbage.stl": (b"\x00\x01\x02garbage", "not an STL file"),
        "truncated_binary.stl": (
            _binary_stl(triangles)[:-70],
            "truncated binary STL: header says 4 triangles, 2 present",
        ),
        "count_overflow.stl": (
            _binary_stl(triangles, count=2**32 - 1),
            "truncated binary STL: header says 4294967295 triangles, 4 present",
        ),
        "zero_count.stl": (_binary_stl(triangles[:0]), "the STL holds 0 triangles"),
        "nan_binary.stl": (_binary_stl(nan_triangles), NAN_COORDINATES),
        "inf_binary.stl": (_binary_stl(inf_triangles), NAN_COORDINATES),
        "random_garbage.stl": (rng.integers(0, 256, 3000, dtype=np.uint8).tobytes(), "truncated binary STL"),
        "nan_ascii.stl": (_ascii_stl(nan_triangles.astype(np.float64)), NAN_COORDINATES),
        "ascii_two_vertices.stl": (
            b"solid t\nfacet normal 0 0 1\nouter loop\nvertex 0 0 0\nvertex 1 0 0\n"
            b"endloop\nendfacet\nendsolid t\n",
            "ASCII STL vertex lines must hold 3 numbers and come 3 per facet",
        ),
        "ascii_words.stl": (
            _ascii_stl(triangles.astype(np.float64)).replace(b"vertex 0.0", b"vertex zero", 1),
            "ASCII STL vertex holds non-numeric text b'zero'",
        ),
        "ply_vertex_count_high.ply": (_ply_ascii(vertices, faces.tolist(), n_vertex=40), "truncated PLY"),
        "ply_face_count_high.ply": (_ply_binary(vertices, faces, n_face=400), "truncated PLY"),
        "ply_index_out_of_range.ply": (
            _ply_ascii(vertices, [[0, 1, 2], [0, 1, 99]]),
            "faces index vertices 0..99 but only 4 exist",
        ),
        "ply_negative_index.ply": (
            _ply_binary(vertices, np.array([[0, 1, 2], [0, -5, 3]])),
            "faces index vertices -5..3 but only 4 exist",
        ),
        "ply_no_end_header.ply": (b"ply\nformat ascii 1.0\nelement vertex 3\n", "not a PLY file"),
        "ply_unknown_format.ply": (
            b"ply\nformat cobol 1.0\nelement vertex 0\nend_header\n",
            "unknown PLY format",
        ),
        "obj_index_out_of_range.obj": (
            _obj(vertices, [[1, 2, 3], [1, 2, 9]]),
            "faces index vertices 0..8 but only 4 exist",
        ),
        "obj_negative_out_of_range.obj": (
            _obj(vertices, [[1, 2, 3], [-1, -2, -7]]),
            "faces index vertices -3..3 but only 4 exist",
        ),
        "obj_zero_index.obj": (_obj(vertices, [[0, 1, 2]]), "faces index vertices -1..1 but only 4 exist"),
        "obj_two_vertex_face.obj": (_obj(vertices, [[1, 2]]), "an OBJ face has fewer than 3 vertices"),
        "obj_no_vertices.obj": (b"# nothing\nf 1 2 3\n", "no 'v' vertex records"),
        "obj_text_index.obj": (
            _obj(vertices, [[1, 2, 3]]).replace(b"f 1 2 3", b"f 1 two 3"),
            "OBJ 'f' records hold non-integer indices",
        ),
        "off_truncated.off": (b"OFF\n4 4 0\n0 0 0\n1 0 0\n", "truncated OFF"),
        "wrong_suffix.3ds": (b"MM\x00\x00", "unsupported mesh format"),
    }
    cases = []
    graph = _graph(
        folder,
        "load_fragments",
        {"load": {"type": "io.load_fragments", "inputs": {"path": "$inputs.mesh"}}},
        {"fragments": "load.fragments"},
        inputs=("mesh",),
    )
    for file_name, (content, message) in files.items():
        path = data / file_name
        path.write_bytes(content)
        cases.append(
            refused(f"mesh/{file_name}", run_args(graph, mesh=path), f"{file_name}: {message}", ("io.load_fragments",))
        )

    sparse = data / "sparse_1100mb.stl"
    with open(sparse, "wb") as handle:
        handle.truncate(1100 * 2**20)  # no disk blocks: proves the size limit comes before reading
    cases.append(
        refused(
            "mesh/sparse_1100mb.stl",
            run_args(graph, mesh=sparse),
            "over the 1024 MB limit",
            ("io.load_fragments",),
        )
    )

    mixed = data / "one_bad_in_folder"
    mixed.mkdir(exist_ok=True)
    (mixed / "good.stl").write_bytes(icosphere_stl())
    (mixed / "bad.stl").write_bytes(_binary_stl(nan_triangles))
    cases.append(
        refused(
            "mesh/one_bad_in_folder",
            run_args(graph, mesh=mixed),
            f"bad.stl: {NAN_COORDINATES}",
            ("io.load_fragments",),
        )
    )
    no_mesh = data / "no_mesh_in_folder"
    no_mesh.mkdir(exist_ok=True)
    (no_mesh / "notes.txt").write_text("not a mesh")
    (no_mesh / "scan.pdf").write_bytes(b"%PDF-1.4")
    cases.append(
        refused("mesh/no_mesh_in_folder", run_args(graph, mesh=no_mesh), "holds no mesh file", ("io.load_fragments",))
    )
    hidden_only = data / "hidden_only"
    hidden_only.mkdir(exist_ok=True)
    (hidden_only / ".DS_Store").write_bytes(b"\x00")
    cases.append(refused("mesh/empty_folder", run_args(graph, mesh=hidden_only), "the folder holds no file"))
    cases.append(
        refused("mesh/missing_file", run_args(graph, mesh=data / 'absent.stl'), "absent.stl: no such file or folder")
    )

    single = _graph(
        folder,
        "load_mesh",
        {"load": {"type": "io.load_mesh", "inputs": {"path": "$inputs.mesh"}}},
        {"mesh": "load.mesh"},
        inputs=("mesh",),
    )
    cases.append(
        refused(
            "mesh/load_mesh_folder_of_two",
            run_args(single, mesh=mixed),
            "io.load_mesh takes one file, got 2",
            ("io.load_mesh",),
        )
    )

    duplicates = write_duplicate_face_stl(data / "duplicate_faces_2m.stl")
    cleaned = _graph(
        folder,
        "clean_duplicates",
        {
            "load": {"type": "io.load_fragments", "inputs": {"path": "$inputs.mesh"}},
            "clean": {"type": "mesh.clean", "inputs": {"fragments": "load.fragments"}},
        },
        {"fragments": "clean.fragments"},
        inputs=("mesh",),
    )
    cases.append(
        refused(
            "mesh/duplicate_faces_2m.stl",
            run_args(cleaned, mesh=duplicates),
            "every fragment is below min_faces=20 / min_volume_mm3=1.0 (duplicate_faces_2m)",
            ("io.load_fragments", "mesh.clean"),
        )
    )
    line = np.array([[0, 0, 0], [1, 0, 0], [2, 0, 0]], dtype=np.float32)
    sliver = np.array([[0, 0, 0], [10, 0, 0], [5, 1e-6, 0]], dtype=np.float32)  # 1 µm high: below float32 at 10 mm
    degenerate = {
        "all_faces_degenerate.stl": np.stack([line + [3 * k, 0, 0] for k in range(4)]),  # no area anywhere
        "all_faces_slivers.stl": np.stack([sliver + [0, 0, k] for k in range(4)]),
    }
    for file_name, triangles in degenerate.items():
        (data / file_name).write_bytes(_binary_stl(triangles))
        cases.append(
            refused(
                f"mesh/{file_name}",
                run_args(cleaned, mesh=data / file_name),
                f"{file_name}: all 4 faces are degenerate (zero area), so the file holds no surface; export it again",
                ("io.load_fragments", "mesh.clean"),
            )
        )

    export = _graph(
        folder,
        "export_stl",
        {
            "load": {"type": "io.load_fragments", "inputs": {"path": "$inputs.mesh"}},
            "stl": {
                "type": "io.export_stl",
                "params": {"folder": "stl"},
                "inputs": {"fragments": "load.fragments"},
            },
        },
        {"stl": "stl.files"},
        inputs=("mesh",),
    )
    good = data / "good_sphere.stl"
    good.write_bytes(icosphere_stl())
    escape = folder / "outside"
    escape.mkdir(exist_ok=True)

    def link_folder_outside(out: Path) -> None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "linked").symlink_to(escape, target_is_directory=True)

    # a folder name the baseline did not use, so the export node computes before the write is refused
    cases.append(
        refused(
            "outputs/export_folder_is_link_outside",
            run_args(export, "--set", "stl.folder=linked", mesh=good),
            "link leading outside the out dir",
            ("io.load_fragments", "io.export_stl"),
            prepare_out=link_folder_outside,
        )
    )
    for label, folder_param in (("dotdot", "../../escaped"), ("inner_dotdot", "stl/../../escaped")):
        cases.append(
            refused(
                f"outputs/export_folder_{label}",
                run_args(export, "--set", f"stl.folder={folder_param}", mesh=good),
                f"$.nodes.stl.params.folder: Value error, output path {folder_param!r} must not contain '..'",
                ("io.load_fragments", "io.export_stl"),
            )
        )
    return cases


# --- DICOM cases -------------------------------------------------------------------------------
def _ct_series(seed: int = 0, n: int = 6, spacing: float = 1.0) -> dict[str, bytes]:
    from bonegraph.io.dicom_writer import write_ct_series

    voxels = np.full((n, 16, 16), -1000, dtype=np.int16)
    voxels[:, 4:12, 4:12] = 1200
    return write_ct_series(voxels, np.array([spacing, 0.5, 0.5]), np.zeros(3), np.eye(3), seed=seed)


def _edit(content: bytes, edit: Callable) -> bytes:
    import io

    import pydicom

    ds = pydicom.dcmread(io.BytesIO(content))
    edit(ds)
    buffer = io.BytesIO()
    ds.save_as(buffer, enforce_file_format=False)
    return buffer.getvalue()


def _series_folder(root: Path, name: str, files: dict[str, bytes]) -> Path:
    path = root / name
    path.mkdir(parents=True, exist_ok=True)
    for file_name, content in files.items():
        (path / file_name).write_bytes(content)
    return path


def _set_position(x: float, y: float = 0.0) -> Callable:
    """Edit moving a slice to (x, y, 0) mm: x is the slice normal of ``_ct_series``."""

    def edit(ds) -> None:
        ds.ImagePositionPatient = [x, y, 0.0]

    return edit


def _blank_uids(ds) -> None:
    ds.SeriesInstanceUID = ""
    ds.FrameOfReferenceUID = ""


def _localizer(ds) -> None:
    ds.ImageType = ["ORIGINAL", "PRIMARY", "LOCALIZER"]


def _mr(ds) -> None:
    ds.Modality = "MR"


def _compressed(ds) -> None:
    from pydicom.encaps import encapsulate

    ds.file_meta.TransferSyntaxUID = "1.2.840.10008.1.2.4.100"  # MPEG2 Main Profile: no decoder exists
    ds.PixelData = encapsulate([b"\x00\x00\x01\xb3" + b"\x00" * 60])
    ds["PixelData"].VR = "OB"


def _no_spacing(ds) -> None:
    del ds.PixelSpacing


def _multiframe(ds) -> None:
    ds.NumberOfFrames = 2


def _text_report() -> bytes:
    import io

    from pydicom.dataset import Dataset, FileMetaDataset
    from pydicom.uid import ExplicitVRLittleEndian, generate_uid

    meta = FileMetaDataset()
    meta.MediaStorageSOPClassUID = "1.2.840.10008.5.1.4.1.1.88.11"  # Basic Text SR
    meta.MediaStorageSOPInstanceUID = generate_uid(entropy_srcs=["corpus-sr"])
    meta.TransferSyntaxUID = ExplicitVRLittleEndian
    ds = Dataset()
    ds.file_meta = meta
    ds.SOPClassUID = meta.MediaStorageSOPClassUID
    ds.SOPInstanceUID = meta.MediaStorageSOPInstanceUID
    ds.Modality = "SR"
    ds.SeriesInstanceUID = generate_uid(entropy_srcs=["corpus-sr-series"])
    buffer = io.BytesIO()
    ds.save_as(buffer, enforce_file_format=True)
    return buffer.getvalue()


def _dicom_cases(folder: Path) -> list[Case]:
    root = folder / "dicom"
    series = _ct_series()
    names = sorted(series)
    graph = _graph(
        folder,
        "load_dicom",
        {"load": {"type": "io.load_dicom", "inputs": {"path": "$inputs.ct"}}},
        {"volume": "load.volume"},
        inputs=("ct",),
    )
    folders: dict[str, tuple[Path, str]] = {}

    def add(name: str, files: dict[str, bytes], message: str) -> None:
        folders[name] = (_series_folder(root, name, files), message)

    add("missing_slice", {n: c for n, c in series.items() if n != names[3]}, "missing slice")
    other = _ct_series(seed=1)
    add(
        "two_series_blank_uids",
        {
            **{f"a_{n}": _edit(c, _blank_uids) for n, c in series.items()},
            **{f"b_{n}": _edit(c, _blank_uids) for n, c in other.items()},
        },
        "share a position",
    )
    add("scout_only", {"scout.dcm": _edit(series[names[0]], _localizer)}, "only localizer/scout images")
    add(
        "inconsistent_spacing",
        {
            n: _edit(c, _set_position([0.0, 1.0, 2.0, 3.3, 4.3, 5.3][i]))
            for i, (n, c) in enumerate(sorted(series.items()))
        },
        "non-uniform slice spacing",
    )
    add(
        "gantry_tilt",
        {n: _edit(c, _set_position(float(i), 0.2 * i)) for i, (n, c) in enumerate(sorted(series.items()))},
        "gantry tilt",
    )
    add("non_image_dicom", {"report.dcm": _text_report()}, "no DICOM image among 1 file(s)")
    add(
        "fake_dicom",
        {
            "slice_0000.dcm": b"\x00" * 128 + b"DICM" + b"\xff" * 300,
            "slice_0001.dcm": b"this is a text file named like a DICOM slice\n",
        },
        "no DICOM image among 2 file(s)",
    )
    add("zero_byte_dicom", {"slice_0000.dcm": b""}, "no DICOM image among 1 file(s)")
    add(
        "compressed_no_decoder",
        {n: _edit(c, _compressed) for n, c in series.items()},
        "cannot decode pixel data",
    )
    # one damaged slice is skipped (and reported), so it shows as a gap; all damaged: the file is named
    add("truncated_pixel_data", {**series, names[2]: series[names[2]][:-50]}, "1 missing slice gap(s)")
    add(
        "all_pixel_data_truncated",
        {n: c[:-50] for n, c in series.items()},
        ".dcm: pixel data cannot be decoded",
    )
    add("single_slice", {names[0]: series[names[0]]}, "single slice")
    add("not_ct", {n: _edit(c, _mr) for n, c in series.items()}, "no CT series")
    add("no_geometry", {n: _edit(c, _no_spacing) for n, c in series.items()}, "no image geometry")
    add("multiframe", {n: _edit(c, _multiframe) for n, c in series.items()}, "multi-frame image")
    cases = [
        refused(f"dicom/{name}", run_args(graph, ct=path), message, ("io.load_dicom",))
        for name, (path, message) in folders.items()
    ]
    two = _series_folder(
        root,
        "two_series",
        {**{f"a_{n}": c for n, c in series.items()}, **{f"b_{n}": c for n, c in other.items()}},
    )
    cases.append(
        refused(
            "dicom/two_series_unknown_uid",
            run_args(graph, "--set", "load.series_uid=1.2.3.4.5", ct=two),
            "is not among the 2 series found",
            ("io.load_dicom",),
        )
    )
    return cases


# --- volume cases (NIfTI / NRRD) ----------------------------------------------------------------
def _nifti(path: Path, voxels: np.ndarray) -> Path:
    import nibabel

    nibabel.save(nibabel.Nifti1Image(voxels, np.diag([0.8, 0.8, 1.0, 1.0])), str(path))
    return path


def _nrrd(path: Path, voxels: np.ndarray, replace: tuple[bytes, bytes] = (b"", b"")) -> Path:
    import nrrd

    nrrd.write(str(path), voxels, {"space": "left-posterior-superior", "space directions": np.eye(3)})
    if replace[0]:
        path.write_bytes(path.read_bytes().replace(*replace))
    return path


def _volume_cases(folder: Path) -> list[Case]:
    root = folder / "volume"
    root.mkdir(parents=True, exist_ok=True)
    ct = np.full((8, 9, 10), -1000, dtype=np.int16)
    ct[2:6, 3:7, 3:8] = 1200
    nan_ct, inf_ct = ct.astype(np.float32), ct.astype(np.float32)
    nan_ct[4, 4, 4], inf_ct[4, 4, 4] = np.nan, np.inf
    truncated = _nifti(root / "truncated.nii", ct)
    truncated.write_bytes(truncated.read_bytes()[:-300])
    (root / "zero_byte.nii").write_bytes(b"")
    (root / "not_gzip.nii.gz").write_bytes(b"not a gzip stream")
    (root / "garbage.nrrd").write_bytes(b"\x00\x01garbage")
    (root / "scan.mha").write_bytes(b"ObjectType = Image\n")
    two = root / "two_volumes"
    two.mkdir(exist_ok=True)
    _nifti(two / "a.nii", ct)
    _nifti(two / "b.nii", ct)
    volumes = {
        "zero_byte.nii": (root / "zero_byte.nii", "cannot read the nifti file (Empty file"),
        "not_gzip.nii.gz": (root / "not_gzip.nii.gz", "cannot read the nifti file"),
        "truncated.nii": (truncated, "cannot read the nifti file (Expected"),
        "four_d.nii": (
            _nifti(root / "four_d.nii", np.zeros((8, 9, 10, 2), np.int16)),
            "expected a 3D volume",
        ),
        "nan_voxels.nii": (_nifti(root / "nan_voxels.nii", nan_ct), "nan_voxels.nii: "),
        "inf_voxels.nii": (_nifti(root / "inf_voxels.nii", inf_ct), "inf_voxels.nii: "),
        "sizes_too_large.nrrd": (
            _nrrd(root / "sizes_too_large.nrrd", ct, (b"sizes: 8 9 10", b"sizes: 80 90 100")),
            "cannot read the nrrd file",
        ),
        "nan_direction.nrrd": (
            _nrrd(root / "nan_direction.nrrd", ct, (b"(1,0,0)", b"(nan,0,0)")),
            "degenerate",
        ),
        "unknown_space.nrrd": (
            _nrrd(root / "unknown_space.nrrd", ct, (b"left-posterior-superior", b"martian")),
            "NRRD space 'martian' is not supported",
        ),
        "garbage.nrrd": (root / "garbage.nrrd", "cannot read the nrrd file"),
        "scan.mha": (root / "scan.mha", "unknown volume format"),
        "two_volumes": (two, "names 2 files; give exactly one volume file"),
    }
    load = _graph(
        folder,
        "load_volume",
        {"load": {"type": "io.load_volume", "inputs": {"path": "$inputs.image"}}},
        {"volume": "load.volume"},
        inputs=("image",),
    )
    labels = _graph(
        folder,
        "load_label_map",
        {"load": {"type": "io.load_label_map", "inputs": {"path": "$inputs.image"}}},
        {"labels": "load.labels"},
        inputs=("image",),
    )
    cases = [
        refused(f"volume/{name}", run_args(load, image=path), message, ("io.load_volume",))
        for name, (path, message) in volumes.items()
    ]
    label_maps = {
        "negative_labels.nii": (np.where(ct > 0, -3, 0).astype(np.int16), "non-negative integer labels"),
        "fractional_labels.nii": (np.where(ct > 0, 1.5, 0).astype(np.float32), "non-integer values"),
    }
    cases += [
        refused(f"volume/{name}", run_args(labels, image=_nifti(root / name, data)), message, ("io.load_label_map",))
        for name, (data, message) in label_maps.items()
    ]
    return cases


# --- landmark cases ----------------------------------------------------------------------------
def _landmark_cases(folder: Path) -> list[Case]:
    root = folder / "landmarks"
    graph = _graph(
        folder,
        "load_landmarks",
        {"load": {"type": "io.load_landmarks", "inputs": {"path": "$inputs.landmarks"}}},
        {"landmarks": "load.landmarks"},
        inputs=("landmarks",),
    )

    def ours(fragments: dict) -> str:
        return json.dumps({"bonegraph_landmarks": 1, "coordinate_system": "LPS", "fragments": fragments})

    three = {"L1": [0, 0, 0], "L2": [10, 0, 0], "L3": [0, 10, 0]}
    fcsv_head = (
        "# Markups fiducial file version = 5.6\n# CoordinateSystem = LPS\n"
        "# columns = id,x,y,z,ow,ox,oy,oz,vis,sel,lock,label,desc,associatedNodeID\n"
    )
    texts: dict[str, tuple[dict[str, str], str]] = {
        "unpaired_labels": (
            {"all.json": ours({"proximal": three, "distal": {**three, "L9": [1, 2, 3]}})},
            "'L9'] of fragment 'distal' have no partner",
        ),
        "nan_json": (
            {"all.json": ours({"proximal": three}).replace("[0, 10, 0]", "[NaN, 10, 0]")},
            "position has NaN or infinity",
        ),
        "nan_fcsv": (
            {
                "proximal.fcsv": fcsv_head + "1,nan,0,0,0,0,0,1,1,1,0,L1,,\n2,1,0,0,0,0,0,1,1,1,0,L2,,\n",
                "distal.fcsv": fcsv_head + "1,0,0,0,0,0,0,1,1,1,0,L1,,\n2,1,0,0,0,0,0,1,1,1,0,L2,,\n",
            },
            "position has NaN or infinity",
        ),
        "nan_mrk_json": (
            {
                "proximal.mrk.json": json.dumps(
                    {
                        "markups": [
                            {
                                "type": "Fiducial",
                                "controlPoints": [{"label": "L1", "position": [float("inf"), 0, 0]}],
                            }
                        ]
                    }
                ),
                "distal.mrk.json": json.dumps(
                    {
                        "markups": [
                            {"type": "Fiducial", "controlPoints": [{"label": "L1", "position": [0, 0, 0]}]}
                        ]
                    }
                ),
            },
            "position has NaN or infinity",
        ),
        "one_fragment": ({"all.json": ours({"proximal": three})}, "at least two fragments"),
        "duplicate_label": (
            {
                "proximal.fcsv": fcsv_head + "1,0,0,0,0,0,0,1,1,1,0,L1,,\n2,1,0,0,0,0,0,1,1,1,0,L1,,\n",
                "distal.fcsv": fcsv_head + "1,0,0,0,0,0,0,1,1,1,0,L1,,\n",
            },
            "appear more than once",
        ),
        "negative_weight": (
            {
                "all.json": ours(
                    {"proximal": {"L1": {"position": [0, 0, 0], "weight": -1}}, "distal": {"L1": [0, 0, 0]}}
                )
            },
            "weight must be a number > 0",
        ),
        "two_coordinates": (
            {"all.json": ours({"proximal": {"L1": [0, 0]}, "distal": {"L1": [0, 0, 0]}})},
            "position must be 3 numbers",
        ),
        "invalid_json": ({"all.json": '{"bonegraph_landmarks": 1, "fragments": {'}, "invalid JSON at line 1"),
        "not_landmarks": ({"notes.txt": "L1 0 0 0\n"}, "not a landmark file"),
    }
    cases = []
    for name, (files, message) in texts.items():
        path = root / name
        path.mkdir(parents=True, exist_ok=True)
        for file_name, text in files.items():
            (path / file_name).write_text(text)
        cases.append(refused(f"landmarks/{name}", run_args(graph, landmarks=path), message, ("io.load_landmarks",)))
    return cases


# --- graph cases -------------------------------------------------------------------------------
def chain_document(c_params: object = None, **extra: object) -> dict:
    """c -> a (toy nodes): the smallest graph that computes something; ``c_params`` replaces c's params."""
    return {
        "bonegraph": 1,
        "name": "chain",
        "nodes": {
            "c": {"type": "test.const", "params": {"value": 2.0} if c_params is None else c_params},
            "a": {"type": "test.add", "params": {"amount": 1.0}, "inputs": {"a": "c.out"}},
        },
        "outputs": {"result": "a.out"},
        **extra,
    }


def _graph_cases(folder: Path) -> list[Case]:
    root = folder / "graph"
    root.mkdir(parents=True, exist_ok=True)
    good = _write_json(root / "chain.json", chain_document())
    documents: dict[str, tuple[object, str]] = {
        "cycle": (
            {
                "bonegraph": 1,
                "nodes": {
                    "a": {"type": "test.add", "inputs": {"a": "b.out"}},
                    "b": {"type": "test.add", "inputs": {"a": "a.out"}},
                },
            },
            "cycle a -> b -> a",
        ),
        "self_loop": (
            {"bonegraph": 1, "nodes": {"a": {"type": "test.add", "inputs": {"a": "a.out"}}}},
            "cycle a -> a",
        ),
        "unknown_node": (
            {"bonegraph": 1, "nodes": {"x": {"type": "mesh.teleport"}}},
            "unknown node type 'mesh.teleport'",
        ),
        "param_wrong_type": (
            chain_document({"value": [1, 2]}),
            "$.nodes.c.params.value",
        ),
        "param_out_of_range": (
            {
                "bonegraph": 1,
                "nodes": {
                    "c": {"type": "test.const"},
                    "r": {"type": "test.round", "params": {"digits": 99}, "inputs": {"a": "c.out"}},
                },
            },
            "$.nodes.r.params.digits",
        ),
        "unknown_param": (
            chain_document({"valu": 1}),
            "$.nodes.c.params.valu",
        ),
        "params_as_list": (
            chain_document([1]),
            "params are always named",
        ),
        "wire_wrong_type": (
            {
                "bonegraph": 1,
                "inputs": {"data": {"type": "path"}},
                "nodes": {
                    "c": {"type": "test.const"},
                    "r": {"type": "test.read_text", "inputs": {"path": "c.out"}},
                },
            },
            "gives record but test.read_text.path takes input_path",
        ),
        "wire_unknown_port": (
            {
                "bonegraph": 1,
                "nodes": {
                    "c": {"type": "test.const"},
                    "a": {"type": "test.add", "inputs": {"a": "c.nothing"}},
                },
            },
            "has no output 'nothing'",
        ),
        "missing_required_port": (
            {"bonegraph": 1, "nodes": {"a": {"type": "test.add"}}},
            "required input port is not connected",
        ),
        "node_is_string": ({"bonegraph": 1, "nodes": {"a": "test.const"}}, "must be an object"),
        "node_id_with_dot": ({"bonegraph": 1, "nodes": {"a.b": {"type": "test.const"}}}, "no dots"),
        "format_version_2": (chain_document(bonegraph=2), "format version must be 1"),
        "no_nodes": ({"bonegraph": 1, "nodes": {}}, "must be a non-empty object"),
        "top_level_array": ([{"bonegraph": 1}], "must hold a JSON object"),
        "unknown_top_level_key": (chain_document(code="import os"), "$.code: unknown top-level key"),
        "output_dotdot": (chain_document(outputs={"../../escaped": "a.out"}), "output names are letters"),
        "output_absolute": (chain_document(outputs={"/tmp/escaped": "a.out"}), "output names are letters"),
        "output_from_input": (
            {**chain_document(outputs={"raw": "$inputs.data"}), "inputs": {"data": {"type": "path"}}},
            "must come from a node port",
        ),
        "extends_not_string": (chain_document(extends=["base.json"]), "extends: must be a file name"),
        "extends_missing": (chain_document(extends="no_such_base.json"), "no such graph file"),
        "nan_literal_param": (chain_document({"value": float("nan")}), NOT_FINITE),
        "input_type_unknown": (
            {**chain_document(), "inputs": {"data": {"type": "url"}}},
            "$.inputs.data.type",
        ),
    }
    files = {name: _write_json(root / f"{name}.json", document) for name, (document, _) in documents.items()}
    messages = {name: message for name, (_, message) in documents.items()}

    (root / "truncated.json").write_text(json.dumps(chain_document())[:-7])
    messages["truncated"], files["truncated"] = "invalid JSON at line 1", root / "truncated.json"
    (root / "binary.json").write_bytes(b"\xff\xfe\x00garbage\x80")
    messages["binary"], files["binary"] = "cannot read graph file", root / "binary.json"
    (root / "deep_nesting.json").write_text(
        '{"bonegraph": 1, "nodes": ' + "[" * 200_000 + "]" * 200_000 + "}"
    )
    messages["deep_nesting"], files["deep_nesting"] = "nested too deeply", root / "deep_nesting.json"

    loop = root / "loop"
    _write_json(loop / "a.json", {"bonegraph": 1, "extends": "b.json"})
    _write_json(loop / "b.json", {"bonegraph": 1, "extends": "c.json"})
    _write_json(loop / "c.json", {"bonegraph": 1, "extends": "a.json"})
    messages["extends_loop"], files["extends_loop"] = (
        "'extends' loop: a.json -> b.json -> c.json -> a.json",
        loop / "a.json",
    )
    _write_json(loop / "self.json", {**chain_document(), "extends": "self.json"})
    messages["extends_self"], files["extends_self"] = (
        "'extends' loop: self.json -> self.json",
        loop / "self.json",
    )

    deep = root / "deep_extends"
    _write_json(deep / "level_500.json", chain_document())
    for level in range(500):
        _write_json(deep / f"level_{level}.json", {"bonegraph": 1, "extends": f"level_{level + 1}.json"})
    messages["extends_500_deep"], files["extends_500_deep"] = (
        "'extends' chain deeper than 16",
        deep / "level_0.json",
    )

    big = root / "huge_100mb.json"
    filler = "x" * (1 << 20)
    with open(big, "w") as handle:
        handle.write('{"bonegraph": 1, "name": "huge", "description": "')
        for _ in range(100):
            handle.write(filler)
        handle.write('", "nodes": {"c": {"type": "test.const"}}}')
    messages["huge_100mb"], files["huge_100mb"] = "over the 10 MB limit", big

    fifo = root / "fifo.json"  # a named pipe nobody writes: reading it blocks forever
    if not fifo.exists():
        os.mkfifo(fifo)
    messages["graph_is_fifo"], files["graph_is_fifo"] = "fifo.json", fifo
    via = _write_json(root / "extends_fifo.json", {**chain_document(), "extends": "fifo.json"})
    messages["extends_fifo"], files["extends_fifo"] = "fifo.json", via

    cases = [
        refused(f"graph/{name}", run_args(path), messages[name], timeout_s=20 if 'fifo' in name else 60)
        for name, path in files.items()
    ]
    cases += [
        refused("graph/set_unknown_node", run_args(good, "--set", "zz.value=1"), "no node 'zz'"),
        refused("graph/set_malformed", run_args(good, "--set", "novalue"), "expected node.param=value"),
        refused("graph/set_wrong_type", run_args(good, "--set", "c.value=abc"), "$.nodes.c.params.value"),
        refused("graph/set_nan", run_args(good, "--set", "c.value=NaN"), NOT_FINITE),
        refused("graph/set_overflow", run_args(good, "--set", "c.value=1e999"), NOT_FINITE),
        refused("graph/input_undeclared", run_args(good, ghost=good), "the graph declares no such input"),
        refused("graph/input_malformed", run_args(good, "--input", "nothing"), "expected name=value"),
        refused("graph/missing_graph_file", run_args(root / 'absent.json'), "no such graph file"),
        refused("graph/until_unknown", run_args(good, "--until", "zz"), "--until zz: no such node"),
        refused("graph/force_unknown", run_args(good, "--force", "zz"), "--force zz: no such node"),
    ]
    reader = _write_json(root / "reader.json", READER_GRAPH)
    cases += [
        refused("graph/input_required", run_args(reader), "graph input 'data' is required"),
        refused(
            "graph/input_glob_matches_nothing",
            run_args(reader, data=f"{root}/*.nothing"),
            "the pattern matches no file",
        ),
    ]
    outside = folder / "outside"
    outside.mkdir(exist_ok=True)

    def link_result_outside(out: Path) -> None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "result.json").symlink_to(outside / "result.json")

    cases.append(
        refused(
            "outputs/result_is_link_outside",
            run_args(good),
            "link leading outside the out dir",
            prepare_out=link_result_outside,
        )
    )
    return cases


def _batch_cases(folder: Path) -> list[Case]:
    """Cases CSVs for ``bonegraph batch`` (one graph input, ``data``)."""
    root = folder / "batch"
    root.mkdir(parents=True, exist_ok=True)
    (root / "d.txt").write_text("data")
    graph = _write_json(root / "reader.json", READER_GRAPH)
    sheets: dict[str, tuple[bytes, str]] = {
        "empty.csv": (b"", "needs a header with a 'case' column"),
        "no_case_column.csv": (b"name,data\na,d.txt\n", "needs a header with a 'case' column"),
        "unknown_column.csv": (b"case,data,ct\na,d.txt,d.txt\n", "column 'ct' is not a graph input"),
        "case_name_traversal.csv": (b"case,data\n../../escaped,d.txt\n", "case name '../../escaped' must be"),
        "case_name_absolute.csv": (b"case,data\n/tmp/escaped,d.txt\n", "case name '/tmp/escaped' must be"),
        "duplicate_case.csv": (b"case,data\na,d.txt\na,d.txt\n", "case names must be unique"),
        "extra_field_in_a_row.csv": (b"case,data\na,d.txt\nb,d.txt,surplus\n", "extra_field_in_a_row.csv"),
        "not_utf8.csv": (b"case,data\n\xff\xfe,d.txt\n", "not_utf8.csv"),
    }
    cases = []
    for name, (content, message) in sheets.items():
        (root / name).write_bytes(content)
        cases.append(refused(f"batch/{name}", ("batch", str(graph), "--cases", str(root / name)), message))
    cases.append(
        refused(
            "batch/glob_matches_nothing",
            ("batch", str(graph), "--cases", f"{root}/*.none"),
            "the pattern matches nothing",
        )
    )
    cases.append(
        refused(
            "batch/missing_csv",
            ("batch", str(graph), "--cases", str(root / 'absent.csv')),
            "absent.csv: no such file",
        )
    )
    return cases


def baseline_cases(folder: Path) -> list[Case]:
    """Good runs of the corpus graphs (exit 0): prime the cache the bad cases must not disturb."""
    folder = Path(folder)
    cases = [
        Case(
            "baseline/chain",
            "graph",
            ("run", str(_write_json(folder / "graph" / "chain.json", chain_document()))),
            0,
            "",
        )
    ]
    good = folder / "mesh" / "good_sphere.stl"
    if good.is_file():
        cases.append(
            Case(
                "baseline/mesh",
                "mesh",
                ("run", str(folder / "graphs" / "export_stl.json"), "--input", f"mesh={good}"),
                0,
                "",
                ("io.load_fragments", "io.export_stl"),
            )
        )
    return cases


def make_corpus(folder: str | Path) -> list[Case]:
    """Write every hostile input under ``folder`` and return the cases (see module doc)."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    cases = (
        _graph_cases(folder)
        + _landmark_cases(folder)
        + _mesh_cases(folder)
        + _dicom_cases(folder)
        + _volume_cases(folder)
        + _batch_cases(folder)
    )
    names = [c.name for c in cases]
    assert len(names) == len(set(names)), "case names must be unique"
    return cases


def main(argv: list[str]) -> int:
    folder = Path(argv[1]) if len(argv) > 1 else PROJECT / "tests" / "corpus" / "generated"
    cases = make_corpus(folder)
    for case in cases:
        needs = ",".join(case.nodes) or "-"
        print(f"{case.name:<45} exit {case.exit_code}  {case.message[:60]!r}  needs {needs}")
    print(f"{len(cases)} cases in {folder}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
