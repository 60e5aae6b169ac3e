"""Faults: kill -9 at seeded random moments of a real run, a full disk under the cache and the out
dir, and single flipped bytes in cached payloads. Nothing corrupt is ever trusted, and a rerun
gives the same bytes as a run that was never interrupted.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import random
import signal
import struct
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "corpus"))
from make_corpus import BONEGRAPH, cli_env, icosphere_stl, run_cli, tetrahedron  # noqa: E402

from bonegraph.artifacts import Fragments, Mesh
from bonegraph.cache import Cache, CorruptEntry

pytestmark = pytest.mark.slow

KILLS = 20
SEED = 20261213


def pipeline_graph() -> dict:
    """Hash a big scan folder, compute in two nodes, load meshes, export STL files."""
    return {
        "bonegraph": 1,
        "name": "faults",
        "inputs": {"scan": {"type": "path"}, "mesh": {"type": "path"}},
        "nodes": {
            "size": {"type": "test.read_text", "inputs": {"path": "$inputs.scan"}},
            "slow": {
                "type": "test.add",
                "params": {"amount": 1.0, "sleep_s": 0.4},
                "inputs": {"a": "size.out"},
            },
            "load": {"type": "io.load_fragments", "inputs": {"path": "$inputs.mesh"}},
            "stl": {
                "type": "io.export_stl",
                "params": {"folder": "stl"},
                "inputs": {"fragments": "load.fragments"},
            },
        },
        "outputs": {"size": "slow.out", "stl": "stl.files", "stl_report": "stl.report"},
    }


@pytest.fixture(scope="module")
def pipeline(tmp_path_factory) -> tuple[Path, list[str]]:
    """(graph file, CLI input arguments): 300 MB of sparse scan files and 8 sphere meshes."""
    root = tmp_path_factory.mktemp("pipeline")
    scan, mesh = root / "scan", root / "mesh"
    scan.mkdir()
    mesh.mkdir()
    for i in range(3):
        with open(scan / f"part{i}.raw", "wb") as handle:
            handle.truncate(100 * 2**20)  # sparse: hashing reads 100 MB, the disk stores nothing
            handle.write(bytes([i]))
    for i in range(8):
        (mesh / f"fragment_{i}.stl").write_bytes(icosphere_stl(radius_mm=5.0 + i, subdivisions=5))
    graph = root / "faults.json"
    graph.write_text(json.dumps(pipeline_graph()))
    return graph, ["--input", f"scan={scan}", "--input", f"mesh={mesh}"]


def run_args(graph: Path, inputs: list[str], out: Path, cache: Path, executor: str) -> list[str]:
    return [
        "run",
        str(graph),
        *inputs,
        "--out",
        str(out),
        "--cache-dir",
        str(cache),
        "--quiet",
        "--executor",
        executor,
        "--jobs",
        "2",
    ]


def output_files(out: Path) -> dict[str, bytes]:
    """Every visible file under the out dir except the manifest, by relative path."""
    files = {p.relative_to(out).as_posix(): p for p in sorted(out.rglob("*")) if p.is_file()}
    return {
        name: p.read_bytes()
        for name, p in files.items()
        if name != "manifest.json" and not any(part.startswith(".") for part in name.split("/"))
    }


def hidden_debris(out: Path) -> list[str]:
    return sorted(p.relative_to(out).as_posix() for p in out.rglob(".*"))


def bytes_read(pid: int) -> int:
    """Bytes the process has read so far (``rchar`` of /proc/PID/io), 0 once it is gone."""
    try:
        text = Path(f"/proc/{pid}/io").read_text()
    except OSError:
        return 0
    return int(next(line.split()[1] for line in text.splitlines() if line.startswith("rchar:")))


def key_count(cache: Path) -> int:
    return len(list((cache / "keys").rglob("*.json"))) if (cache / "keys").is_dir() else 0


def staging(folder: Path, prefix: str) -> bool:
    """Whether ``folder`` holds an entry named ``prefix...`` (write probes excluded)."""
    return folder.is_dir() and any(
        p.name.startswith(prefix) and not p.name.startswith(".probe") for p in folder.iterdir()
    )


def kill_moment(phase: str, rng: random.Random, proc: subprocess.Popen, cache: Path, out: Path):
    """A condition that is true at a random moment of ``phase`` of the run ``proc``."""
    if phase == "hashing":  # the CLI reads the 300 MB scan folder before any node runs
        threshold = rng.uniform(30, 280) * 2**20
        return lambda: bytes_read(proc.pid) > threshold
    if phase == "node":  # after hashing, while 0, 1 or 2 nodes are done, a random time later
        done, pause = rng.randrange(3), rng.uniform(0.0, 0.3)
        mark: list[float] = []

        def in_node() -> bool:
            if not mark and (cache / "memo" / "files.json").exists() and key_count(cache) >= done:
                mark.append(time.monotonic())
            return bool(mark) and time.monotonic() - mark[0] >= pause

        return in_node
    if phase == "commit":  # a payload is being staged under cache/tmp
        return lambda: staging(cache / "tmp", "")
    pause = rng.uniform(0.0, 0.02)  # export: the out dir's staging folder exists
    seen: list[float] = []

    def exporting() -> bool:
        if not seen and staging(out, ".bonegraph-staging-"):
            seen.append(time.monotonic())
        return bool(seen) and time.monotonic() - seen[0] >= pause

    return exporting


def kill_when(proc: subprocess.Popen, condition, timeout: float = 120) -> bool:
    """SIGKILL the run's whole process group once ``condition()``; False if it finished first."""
    deadline = time.monotonic() + timeout
    while proc.poll() is None and time.monotonic() < deadline:
        if condition():
            with contextlib.suppress(ProcessLookupError):
                os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=60)
            return True
        time.sleep(0.001)
    proc.wait(timeout=60)
    return False


def test_kill_9_at_random_moments_then_verify_and_rerun(pipeline, tmp_path):
    graph, inputs = pipeline
    reference_out = tmp_path / "reference"
    reference = run_cli(
        run_args(graph, inputs, reference_out, tmp_path / "reference-cache", "pool"), timeout=300
    )
    assert reference.returncode == 0, reference.stderr
    expected = output_files(reference_out)
    assert len([name for name in expected if name.startswith("stl/")]) == 8

    rng = random.Random(SEED)
    phases = ["hashing", "node", "commit", "export"] * (KILLS // 4)
    rng.shuffle(phases)
    landed = []
    for i, phase in enumerate(phases):
        cache, out = tmp_path / f"cache{i}", tmp_path / f"out{i}"
        executor = rng.choice(["pool", "serial"])
        proc = subprocess.Popen(
            [*BONEGRAPH, *run_args(graph, inputs, out, cache, executor)],
            env=cli_env(),
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
            start_new_session=True,
        )
        if kill_when(proc, kill_moment(phase, rng, proc, cache, out)):
            landed.append(phase)
        where = f"kill {i} ({phase}, {executor})"
        if cache.exists():
            assert Cache(cache).verify() == [], where
        rerun = run_cli(run_args(graph, inputs, out, cache, "serial"), timeout=300)
        assert rerun.returncode == 0, f"{where}: {rerun.stderr}"
        assert output_files(out) == expected, f"{where}: outputs differ from the uninterrupted run"
    verify = run_cli(["cache", "verify", "--cache-dir", str(tmp_path / "cache0")])
    assert verify.returncode == 0 and "clean" in verify.stdout, verify.stdout + verify.stderr
    counts = {p: landed.count(p) for p in ("hashing", "node", "commit", "export")}
    print("kills that landed in each phase:", counts)
    assert all(counts.values()), f"every phase was hit at least once: {counts}"


def test_rerun_after_a_kill_during_export_leaves_no_staging_debris(pipeline, tmp_path):
    graph, inputs = pipeline
    cache, out = tmp_path / "cache", tmp_path / "out"
    proc = subprocess.Popen(
        [*BONEGRAPH, *run_args(graph, inputs, out, cache, "serial")],
        env=cli_env(),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    assert kill_when(proc, lambda: staging(out, ".bonegraph-staging-")), "the run ended before its export"
    rerun = run_cli(run_args(graph, inputs, out, cache, "serial"))
    assert rerun.returncode == 0, rerun.stderr
    assert hidden_debris(out) == [], "the killed run's half-written staging folder is still in the out dir"


# --- full disk ----------------------------------------------------------------------------
@pytest.fixture
def tiny_disk(tmp_path):
    """A 2 MB tmpfs (needs root / CAP_SYS_ADMIN), unmounted afterwards."""
    mount_point = tmp_path / "tiny"
    mount_point.mkdir()
    done = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=2m", "tmpfs", str(mount_point)], capture_output=True, text=True
    )
    if done.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {done.stderr.strip()}")
    yield mount_point
    subprocess.run(["umount", "-l", str(mount_point)], check=False)


@pytest.fixture(scope="module")
def big_sphere(tmp_path_factory) -> tuple[Path, Path]:
    """(graph loading + exporting one mesh, the 16 MB sphere STL it reads)."""
    root = tmp_path_factory.mktemp("sphere")
    sphere = root / "sphere.stl"
    sphere.write_bytes(icosphere_stl(radius_mm=20.0, subdivisions=7))
    graph = root / "export.json"
    graph.write_text(
        json.dumps(
            {
                "bonegraph": 1,
                "name": "export",
                "inputs": {"mesh": {"type": "path"}},
                "nodes": {
                    "load": {"type": "io.load_fragments", "inputs": {"path": "$inputs.mesh"}},
                    "stl": {"type": "io.export_stl", "inputs": {"fragments": "load.fragments"}},
                },
                "outputs": {"stl": "stl.files"},
            }
        )
    )
    return graph, sphere


def test_full_disk_under_the_cache_is_a_clear_error_and_leaves_nothing_corrupt(
    tiny_disk, big_sphere, tmp_path
):
    graph, sphere = big_sphere
    cache = tiny_disk / "cache"
    out = tmp_path / "out"
    result = run_cli(
        [
            "run",
            str(graph),
            "--input",
            f"mesh={sphere}",
            "--out",
            str(out),
            "--cache-dir",
            str(cache),
            "--quiet",
            "--executor",
            "serial",
        ]
    )
    assert result.returncode == 1, result.stderr
    errors = [line for line in result.stderr.splitlines() if line.startswith("bonegraph: error")]
    assert len(errors) == 1 and "Traceback" not in result.stderr, result.stderr
    assert "disk is full" in errors[0] and "node 'load'" in errors[0], errors[0]
    assert list((cache / "keys").rglob("*")) == [], "no key record for a result that was not stored"
    assert not any((cache / "tmp").iterdir()), "the failed commit's staging files were removed"
    assert Cache(cache).verify() == []
    assert {p.name for p in out.iterdir()} == {"manifest.json"}
    assert os.statvfs(tiny_disk).f_bfree * os.statvfs(tiny_disk).f_frsize > 1.5 * 2**20, (
        "space was given back"
    )


def test_full_disk_under_the_out_dir_is_a_clear_error_and_writes_nothing(tiny_disk, big_sphere, tmp_path):
    graph, sphere = big_sphere
    out = tiny_disk / "out"
    result = run_cli(
        [
            "run",
            str(graph),
            "--input",
            f"mesh={sphere}",
            "--out",
            str(out),
            "--cache-dir",
            str(tmp_path / "cache"),
            "--quiet",
            "--executor",
            "serial",
        ]
    )
    assert result.returncode == 2, result.stderr
    errors = [line for line in result.stderr.splitlines() if line.startswith("bonegraph: error")]
    assert len(errors) == 1 and "Traceback" not in result.stderr, result.stderr
    assert "cannot write outputs" in errors[0] and "No space left" in errors[0], errors[0]
    assert [p.name for p in out.iterdir() if p.name != "manifest.json"] == [], "no partial output"


# --- flipped bytes --------------------------------------------------------------------------
def small_fragments() -> Fragments:
    """Two tetrahedra: a payload with four arrays."""
    vertices, faces = tetrahedron()
    return Fragments.from_dict({"a": Mesh(vertices, faces), "b": Mesh(vertices + 20.0, faces)})


def member_data_ranges(npz: bytes) -> list[range]:
    """Byte ranges of the stored member data (the arrays) inside an .npz (zip) file."""
    ranges = []
    with zipfile.ZipFile(io.BytesIO(npz)) as archive:
        for info in archive.infolist():
            name_length, extra_length = struct.unpack_from("<HH", npz, info.header_offset + 26)
            start = info.header_offset + 30 + name_length + extra_length
            ranges.append(range(start, start + info.compress_size))
    return ranges


def test_every_single_flipped_byte_is_detected_or_harmless(tmp_path):
    """Flip each byte of arrays.npz and meta.json in turn: the cache never returns a wrong artefact,
    and never fails with anything but ``CorruptEntry`` (which evicts the entry so it is recomputed)."""
    artifact = small_fragments()
    cache = Cache(tmp_path / "cache")
    cache.ensure_writable()
    digest = cache.put(artifact)
    folder = cache.object_dir(digest)
    expected_meta, expected_arrays = artifact.to_payload()
    originals = {name: (folder / name).read_bytes() for name in ("arrays.npz", "meta.json")}
    escaped, accepted = [], {}
    for name, original in originals.items():
        accepted[name] = []
        for position in range(len(original)):
            folder.mkdir(parents=True, exist_ok=True)  # restore the object the previous flip evicted
            for other, content in originals.items():
                (folder / other).write_bytes(content)
            damaged = bytearray(original)
            damaged[position] ^= 0x5A
            (folder / name).write_bytes(bytes(damaged))
            try:
                read = cache.get(digest)
            except CorruptEntry:
                assert not folder.exists(), "a corrupt object is evicted"
                continue
            except Exception as exc:  # noqa: BLE001 — any other escape is the finding
                escaped.append(f"{name} byte {position}: {type(exc).__name__}: {exc}")
                continue
            meta, arrays = read.to_payload()
            assert meta == expected_meta and arrays.keys() == expected_arrays.keys()
            assert all(
                np.array_equal(arrays[k], expected_arrays[k]) and arrays[k].dtype == expected_arrays[k].dtype
                for k in arrays
            ), f"{name} byte {position}: a changed payload was returned"
            accepted[name].append(position)
    assert not escaped, f"{len(escaped)} flips escaped as other errors, e.g. " + "; ".join(escaped[:3])
    assert accepted["meta.json"] == [], "every byte of meta.json is payload"
    data = member_data_ranges(originals["arrays.npz"])
    assert not [p for p in accepted["arrays.npz"] if any(p in r for r in data)], (
        "a flipped array byte went unseen"
    )


def flip_array_byte(npz: bytearray) -> None:
    """One bit in the middle of the first stored array."""
    data = member_data_ranges(bytes(npz))[0]
    npz[data.start + len(data) // 2] ^= 0x01


def flip_zip_version(npz: bytearray) -> None:
    """The 'version needed to extract' field of the zip central directory."""
    npz[bytes(npz).rfind(b"PK\x01\x02") + 6] ^= 0x5A


@pytest.mark.parametrize(
    "flip",
    [flip_array_byte, flip_zip_version],
    ids=["array-data", "zip-directory"],
)
def test_flipped_payload_byte_is_reported_by_verify_and_healed_by_a_run(pipeline, tmp_path, flip):
    graph, inputs = pipeline
    cache, out = tmp_path / "cache", tmp_path / "out"
    args = run_args(graph, inputs, out, cache, "serial")
    first = run_cli(args)
    assert first.returncode == 0, first.stderr
    expected = output_files(out)
    manifest = json.loads((out / "manifest.json").read_text())
    target = next(n for n in manifest["nodes"] if n["id"] == "load")["outputs"]["fragments"]
    npz = Cache(cache).object_dir(target) / "arrays.npz"

    def damage() -> None:
        data = bytearray(npz.read_bytes())
        flip(data)
        npz.write_bytes(bytes(data))

    def statuses() -> dict[str, str]:
        return {n["id"]: n["status"] for n in json.loads((out / "manifest.json").read_text())["nodes"]}

    damage()
    verify = run_cli(["cache", "verify", "--cache-dir", str(cache)])
    assert "Traceback" not in verify.stderr, verify.stderr
    assert verify.returncode == 1 and f"corrupt object {target[:12]} evicted" in verify.stdout, verify.stdout
    rerun = run_cli(args)
    assert rerun.returncode == 0 and statuses()["load"] == "miss", rerun.stderr
    assert output_files(out) == expected

    damage()  # now without verify: the node reading it finds the damage and has it recomputed
    forced = run_cli([*args, "--force", "stl"])
    assert forced.returncode == 0, forced.stderr
    assert statuses()["load"] == "miss" and statuses()["size"] == "hit"
    assert output_files(out) == expected
    clean = run_cli(["cache", "verify", "--cache-dir", str(cache)])
    assert clean.returncode == 0 and "clean" in clean.stdout, clean.stdout + clean.stderr
