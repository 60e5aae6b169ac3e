"""Every hostile input of tests/corpus through the real CLI: the documented one-line error and
exit code, no traceback, no hang, nothing written to the out dir but the manifest, and a cache
that keeps every earlier entry byte for byte and gains only the results of nodes that succeeded.
"""

from __future__ import annotations

import atexit
import functools
import hashlib
import json
import shutil
import subprocess
import sys
import tempfile
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "corpus"))
from make_corpus import Case, baseline_cases, make_corpus, run_case, run_cli  # noqa: E402

CORPUS_DIR = Path(tempfile.mkdtemp(prefix="bonegraph-corpus-"))
atexit.register(shutil.rmtree, CORPUS_DIR, True)
INPUTS = CORPUS_DIR / "inputs"
CASES = make_corpus(INPUTS)


@functools.cache
def available_nodes() -> frozenset[str]:
    """Node types the CLI's catalogue lists (in the same environment the cases run in)."""
    listing = run_cli(["nodes", "--json"])
    assert listing.returncode == 0, listing.stderr
    return frozenset(json.loads(listing.stdout))


def cache_snapshot(root: Path) -> dict[str, str]:
    """sha256 of every file under keys/ and objects/, by path relative to the cache root."""
    snapshot = {}
    for sub in ("keys", "objects"):
        for file in sorted((root / sub).rglob("*")):
            if file.is_file():
                snapshot[file.relative_to(root).as_posix()] = hashlib.sha256(file.read_bytes()).hexdigest()
    return snapshot


def expected_new_entries(manifest: dict | None) -> tuple[set[str], set[str]]:
    """(key files, object folders) that the nodes computed before the failure may add."""
    keys, objects = set(), set()
    for entry in (manifest or {}).get("nodes", []):
        if entry["status"] == "miss":
            keys.add(f"keys/{entry['key'][:2]}/{entry['key']}.json")
            objects |= {f"objects/{h[:2]}/{h}" for h in entry["outputs"].values()}
    return keys, objects


@dataclass
class Outcome:
    """What running one case did: the process, out dir, and its cache before and after."""

    result: subprocess.CompletedProcess | None
    out: Path
    cache: Path
    planted: dict[str, Path]
    before: dict[str, str]
    after: dict[str, str]
    missing_nodes: frozenset[str]
    timed_out: bool = False


@pytest.fixture(scope="module")
def primed_cache(tmp_path_factory) -> Path:
    """A cache holding good runs of the corpus graphs."""
    cache = tmp_path_factory.mktemp("cache") / "store"
    for case in baseline_cases(INPUTS):
        result = run_case(case, tmp_path_factory.mktemp("baseline") / "out", cache)
        assert result.returncode == 0, f"{case.name}: {result.stderr}"
    return cache


@pytest.fixture(scope="module")
def outcomes(primed_cache, tmp_path_factory) -> dict[str, Outcome]:
    """Every case run once, two at a time, each on its own copy of the primed cache."""

    def one(case: Case) -> Outcome:
        folder = tmp_path_factory.mktemp("case")
        out, cache = folder / "out", folder / "cache"
        shutil.copytree(primed_cache, cache, symlinks=True)
        missing = frozenset(case.nodes) - available_nodes()
        if case.prepare_out is not None:
            case.prepare_out(out)
        planted = {p.name: p.resolve() for p in out.iterdir()} if out.is_dir() else {}
        before = cache_snapshot(cache)
        result, timed_out = None, False
        if not missing:
            try:
                result = run_case(case, out, cache)
            except subprocess.TimeoutExpired:
                timed_out = True
        return Outcome(result, out, cache, planted, before, cache_snapshot(cache), missing, timed_out)

    outside = INPUTS / "outside"
    listing = sorted(p.name for p in outside.iterdir())
    with ThreadPoolExecutor(max_workers=2) as pool:
        done = dict(zip((c.name for c in CASES), pool.map(one, CASES), strict=True))
    assert sorted(p.name for p in outside.iterdir()) == listing, (
        "a run wrote through a link out of its out dir"
    )
    return done


def test_corpus_is_large_and_spans_every_entry_point():
    groups = {case.group for case in CASES}
    assert len(CASES) >= 40
    assert groups == {"graph", "outputs", "landmarks", "mesh", "dicom", "volume", "batch"}


#: Cases showing a framework bug not fixed yet (strict: the fix turns them into failures to remove).
KNOWN_BUGS: dict[str, str] = {}  # case name -> cause, for bugs found and not yet fixed


@pytest.mark.parametrize(
    "case",
    [
        pytest.param(c, marks=pytest.mark.xfail(strict=True, reason=KNOWN_BUGS[c.name]))
        if c.name in KNOWN_BUGS
        else c
        for c in CASES
    ],
    ids=[case.name for case in CASES],
)
def test_hostile_input_fails_cleanly(case, outcomes):
    outcome = outcomes[case.name]
    assert not outcome.missing_nodes, (
        f"node types {sorted(outcome.missing_nodes)} are not in the catalogue yet"
    )
    assert not outcome.timed_out, f"no answer within {case.timeout_s} s: the CLI hangs"
    result = outcome.result
    stderr = result.stderr
    assert result.returncode == case.exit_code, stderr
    assert "Traceback" not in stderr + result.stdout
    error_lines = [line for line in stderr.splitlines() if line.startswith("bonegraph: error")]
    assert len(error_lines) == 1, stderr
    assert case.message in stderr, stderr
    assert len(stderr) < 4000, "the error must be short, not a dump of the input"

    manifest = None
    out = outcome.out
    if out.is_dir():
        left = {p.name for p in out.iterdir()} - set(outcome.planted)
        assert left <= {"manifest.json"}, f"partial output: {sorted(left)}"
        if "manifest.json" in left:
            manifest = json.loads((out / "manifest.json").read_text())
            assert manifest["status"] != "ok"
        assert {p.name: p.resolve() for p in out.iterdir() if p.name in outcome.planted} == outcome.planted

    before, after = outcome.before, outcome.after
    assert {k: v for k, v in after.items() if k in before} == before, "an existing cache entry changed"
    assert set(before) <= set(after), "an existing cache entry was removed"
    new_keys, new_objects = expected_new_entries(manifest)
    added = set(after) - set(before)
    if any(p.startswith("keys/") for p in added):
        assert manifest is not None, (
            "nodes were computed and cached, but no manifest records them or the error"
        )
    assert {p for p in added if p.startswith("keys/")} == new_keys - set(before)
    objects_before = {p.rsplit("/", 1)[0] for p in before if p.startswith("objects/")}
    assert {p.rsplit("/", 1)[0] for p in added if p.startswith("objects/")} == new_objects - objects_before
    assert not any((outcome.cache / "tmp").glob("*")), "staging debris left in the cache"


def test_good_run_after_a_bad_one_is_all_cache_hits(outcomes, tmp_path):
    """On the cache a failed case used, the good run of the same graph still hits every node."""
    for baseline in baseline_cases(INPUTS):
        used = next(
            o
            for c, o in ((c, outcomes[c.name]) for c in CASES)
            if c.args[1] == baseline.args[1] and o.result is not None and o.result.returncode != 0
        )
        out = tmp_path / baseline.name.replace("/", "_")
        result = run_case(baseline, out, used.cache)
        assert result.returncode == 0, result.stderr
        assert {n["status"] for n in json.loads((out / "manifest.json").read_text())["nodes"]} == {"hit"}
