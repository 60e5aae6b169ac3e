"""Patient identity never leaves the DICOM files: a CT series full of synthetic PHI goes through
load -> threshold -> split -> marching cubes -> STL / PLY / HTML report, and no PHI value appears
in any output, manifest, console line or cache file (JSON read as text, every .npz member read).
"""

from __future__ import annotations

import io
import json
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "corpus"))
from make_corpus import run_cli  # noqa: E402

#: Synthetic identity, each value distinctive enough that a hit cannot be chance.
PHI = {
    "PatientName": "Zyxwvutsky^Quentillian",
    "PatientID": "PID-8675309-QX",
    "PatientBirthDate": "19470321",
    "PatientAddress": "17 Marmalade Crescent, Wickerby",
    "PatientTelephoneNumbers": "+44-1632-960417",
    "OtherPatientIDs": "OPID-55521-ZZ",
    "InstitutionName": "Saint Quixotica Memorial Hospital",
    "InstitutionAddress": "42 Wallabybrook Way, Sydneyvale",
    "InstitutionalDepartmentName": "Trauma Unit Glockenspiel",
    "StudyDate": "20240229",
    "SeriesDate": "20240301",
    "AcquisitionDate": "20240302",
    "ContentDate": "20240303",
    "StudyTime": "134217.123456",
    "AccessionNumber": "ACC77341122",
    "StudyID": "STUDY-99170",
    "ReferringPhysicianName": "Grzegorzewski^Hieronim",
    "PerformingPhysicianName": "Vandermolenbeek^Ottoline",
    "OperatorsName": "Fitzwilliamsby^Cordelia",
    "StudyDescription": "Knee of Zyxwvutsky after fall",
    "SeriesDescription": "Quentillian axial bone 1mm",
    "ProtocolName": "PROTO-Quentillian-knee",
    "ImageComments": "Patient Zyxwvutsky, bed 14",
    "StationName": "CT-WICKERBY-7",
    "DeviceSerialNumber": "SN-31337-4242",
}
#: Dates also searched in ISO form; names also by their parts.
DERIVED = ["1947-03-21", "2024-02-29", "Zyxwvutsky", "Quentillian", "Grzegorzewski", "Hieronim", "Quixotica"]
#: Clinical exports name folders and files after the patient: a second identity, only in paths.
PATH_PHI = ["Hollingsworthy", "Peregrina", "MRN-4455667"]
FOLDER = "Hollingsworthy_Peregrina_MRN-4455667"


def phi_series(folder: Path) -> list[str]:
    """Write a CT of two separate bone blocks, every slice tagged with ``PHI``; return its UIDs."""
    import pydicom

    from bonegraph.io.dicom_writer import write_ct_series

    voxels = np.full((20, 32, 32), -1000, dtype=np.int16)
    voxels[3:17, 4:14, 4:28] = 1300
    voxels[3:17, 18:28, 4:28] = 1300
    files = write_ct_series(
        voxels, np.array([1.0, 0.8, 0.8]), np.array([-12.0, -14.0, 30.0]), np.eye(3), seed=7
    )
    folder.mkdir(parents=True)
    uids = set()
    for name, content in files.items():
        ds = pydicom.dcmread(io.BytesIO(content))
        for keyword, value in PHI.items():
            setattr(ds, keyword, value)
        ds.add_new(0x00091010, "LO", "private Zyxwvutsky PID-8675309-QX")  # a private tag carrying PHI
        uids |= {
            str(ds.StudyInstanceUID),
            str(ds.SeriesInstanceUID),
            str(ds.SOPInstanceUID),
            str(ds.FrameOfReferenceUID),
        }
        ds.save_as(folder / f"MRN-4455667_{name}", enforce_file_format=True)
    return sorted(uids)


def pipeline_graph() -> dict:
    return {
        "bonegraph": 1,
        "name": "phi",
        "inputs": {"ct": {"type": "path"}},
        "nodes": {
            "load": {"type": "io.load_dicom", "inputs": {"path": "$inputs.ct"}},
            "bone": {
                "type": "imaging.threshold",
                "params": {"low_hu": 300},
                "inputs": {"volume": "load.volume"},
            },
            "split": {
                "type": "imaging.split_fragments",
                "params": {"min_volume_mm3": 10},
                "inputs": {"mask": "bone.mask"},
            },
            "surface": {
                "type": "surface.marching_cubes",
                "params": {"threshold_hu": 300},
                "inputs": {"labels": "split.labels", "volume": "load.volume"},
            },
            "stl": {
                "type": "io.export_stl",
                "params": {"folder": "stl"},
                "inputs": {"fragments": "surface.fragments"},
            },
            "ply": {
                "type": "io.export_ply",
                "params": {"folder": "ply"},
                "inputs": {"fragments": "surface.fragments"},
            },
            "report": {"type": "report.html", "inputs": {"fragments": "surface.fragments"}},
        },
        "outputs": {
            "volume": "load.volume",
            "dicom_report": "load.report",
            "mask": "bone.mask",
            "labels": "split.labels",
            "fragments": "split.report",
            "surfaces": "surface.report",
            "stl": "stl.files",
            "ply": "ply.files",
            "stl_report": "stl.report",
            "report": "report.files",
        },
    }


def searchable_chunks(path: Path) -> list[tuple[str, bytes]]:
    """(where, bytes) of a file, with every member of a zip (.npz, .3mf) decompressed."""
    data = path.read_bytes()
    chunks = [(str(path), data)]
    if zipfile.is_zipfile(path):
        with zipfile.ZipFile(path) as archive:
            chunks += [(f"{path}:{member}", archive.read(member)) for member in archive.namelist()]
    if path.suffix == ".json":
        chunks.append((f"{path} (decoded)", json.dumps(json.loads(data)).encode()))  # \u escapes undone
    return chunks


def leaks(chunks: list[tuple[str, bytes]], values: list[str]) -> list[str]:
    found = []
    for where, data in chunks:
        lowered = data.lower()
        for value in values:
            for form in {value, value.replace("^", " "), value.replace("^", ", ")}:
                if form.lower().encode() in lowered:
                    found.append(f"{value!r} in {where}")
    return found


@pytest.fixture(scope="module")
def phi_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("phi")
    uids = phi_series(root / FOLDER)
    graph = root / "phi.json"
    graph.write_text(json.dumps(pipeline_graph()))
    out, cache = root / "out", root / "cache"
    consoles = []
    for _ in range(2):  # a computing run and a cached rerun, both with the progress display on
        result = run_cli(
            [
                "run",
                str(graph),
                "--input",
                f"ct={root / FOLDER}",
                "--out",
                str(out),
                "--cache-dir",
                str(cache),
                "--jobs",
                "2",
            ],
            timeout=600,
        )
        assert result.returncode == 0, result.stderr
        consoles.append(result)
    explain = run_cli(["explain", str(graph), "--input", f"ct={root / FOLDER}", "--cache-dir", str(cache)])
    listing = run_cli(["cache", "ls", "--cache-dir", str(cache)])
    consoles += [explain, listing]
    return out, cache, uids, consoles


def test_the_pipeline_produced_what_is_searched(phi_run):
    out, cache, _, _ = phi_run
    assert len(list((out / "stl").glob("*.stl"))) == 2 and len(list((out / "ply").glob("*.ply"))) == 2
    assert (out / "report.html").is_file() and (out / "volume.npz").is_file()
    assert len(list((cache / "objects").rglob("arrays.npz"))) >= 10


def test_no_phi_in_outputs_manifest_or_console(phi_run):
    out, _, uids, consoles = phi_run
    chunks = [c for p in sorted(out.rglob("*")) if p.is_file() for c in searchable_chunks(p)]
    chunks += [
        (f"console {i} {stream}", getattr(r, stream).encode())
        for i, r in enumerate(consoles)
        for stream in ("stdout", "stderr")
    ]
    assert not leaks(chunks, [*PHI.values(), *DERIVED, *uids, *PATH_PHI])


def cache_chunks(cache: Path) -> list[tuple[str, bytes]]:
    return [c for p in sorted(cache.rglob("*")) if p.is_file() for c in searchable_chunks(p)]


def test_no_dicom_header_phi_in_any_cache_file(phi_run):
    _, cache, uids, _ = phi_run
    assert not leaks(cache_chunks(cache), [*PHI.values(), *DERIVED, *uids])


def test_no_phi_from_folder_and_file_names_in_any_cache_file(phi_run):
    """Input paths name the patient; the cache must not keep them (the file-digest memo included)."""
    _, cache, _, _ = phi_run
    assert not leaks(cache_chunks(cache), PATH_PHI)


def test_the_search_finds_phi_where_it_is(phi_run, tmp_path):
    """The search itself works: it finds the PHI in the DICOM files and inside a zip member."""
    dicom = next(p for p in (phi_run[0].parent / FOLDER).iterdir())
    assert leaks(searchable_chunks(dicom), [PHI["InstitutionName"]])
    archive = tmp_path / "x.npz"
    np.savez_compressed(archive, name=np.frombuffer(PHI["PatientName"].encode(), dtype=np.uint8))
    assert leaks(searchable_chunks(archive)[1:], ["Zyxwvutsky"])
