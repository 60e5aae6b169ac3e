"""Scheduler behaviour read from manifest.json: hits, selective reruns, cut-off, failures."""

import json

import pytest

import bonegraph
from bonegraph.errors import NodeExecutionError
from conftest import chain_graph, statuses, write_graph


def run(path, tmp_path, **kwargs):
    return bonegraph.run(path, out=tmp_path / "out", cache_dir=tmp_path / "cache", **kwargs)


@pytest.mark.parametrize("executor", ["serial", "pool"])
def test_unchanged_rerun_is_all_hits(tmp_path, executor):
    path = write_graph(tmp_path, chain_graph())
    first = run(path, tmp_path, executor=executor)
    assert set(statuses(first.manifest).values()) == {"miss"}
    assert first.outputs["result"].data == {"value": 3.0}
    second = run(path, tmp_path, executor=executor)
    assert set(statuses(second.manifest).values()) == {"hit"}
    manifest = json.loads((tmp_path / "out/manifest.json").read_text())
    assert [n["key"] for n in manifest["nodes"]] == [n["key"] for n in first.manifest["nodes"]]
    assert json.loads((tmp_path / "out/result.json").read_text()) == {"value": 3.0}


def test_set_reruns_exactly_the_node_and_its_descendants(tmp_path):
    path = write_graph(tmp_path, chain_graph())
    run(path, tmp_path, executor="serial")
    changed = run(path, tmp_path, overrides={"a.amount": 2.0}, executor="serial")
    assert statuses(changed.manifest) == {"c": "hit", "a": "miss", "round": "miss", "c2": "hit", "b": "hit"}
    assert changed.outputs["result"].data == {"value": 4.0}
    assert changed.manifest["graph"]["params"]["a"]["amount"] == 2.0


def test_early_cutoff_keeps_downstream_hits(tmp_path):
    document = chain_graph()
    document["nodes"]["after"] = {
        "type": "test.add",
        "params": {"amount": 10.0},
        "inputs": {"a": "round.out"},
    }
    path = write_graph(tmp_path, document)
    run(path, tmp_path, executor="serial")
    changed = run(path, tmp_path, overrides={"a.amount": 1.2}, executor="serial")
    state = statuses(changed.manifest)
    assert state["a"] == "miss" and state["round"] == "miss"
    assert state["after"] == "hit"  # round(3.2) == round(3.0): identical bytes, downstream untouched


def test_force_reruns_node_and_descendants(tmp_path):
    path = write_graph(tmp_path, chain_graph())
    run(path, tmp_path, executor="serial")
    forced = run(path, tmp_path, force=("a",), executor="serial")
    assert statuses(forced.manifest) == {"c": "hit", "a": "miss", "round": "miss", "c2": "hit", "b": "hit"}


def test_until_runs_only_ancestors(tmp_path):
    path = write_graph(tmp_path, chain_graph())
    partial = run(path, tmp_path, until="a", executor="serial")
    assert set(statuses(partial.manifest)) == {"c", "a"}
    full = run(path, tmp_path, executor="serial")
    assert statuses(full.manifest)["a"] == "hit" and statuses(full.manifest)["round"] == "miss"


def test_failure_stops_descendants_and_lets_other_branches_finish(tmp_path):
    document = chain_graph()
    document["nodes"]["a"]["params"]["fail"] = True
    path = write_graph(tmp_path, document)
    with pytest.raises(NodeExecutionError, match="node 'a' \\(test.add\\): asked to fail") as info:
        run(path, tmp_path, executor="pool")
    manifest = json.loads((tmp_path / "out/manifest.json").read_text())
    assert statuses(manifest) == {"c": "miss", "a": "failed", "round": "skipped", "c2": "miss", "b": "miss"}
    assert info.value.exit_code == 2
    assert not (tmp_path / "out/result.json").exists()
    fixed = run(path, tmp_path, overrides={"a.fail": False}, executor="pool")
    assert statuses(fixed.manifest)["b"] == "hit"


def test_worker_crash_is_a_node_failure(tmp_path):
    document = chain_graph()
    document["nodes"]["a"]["params"]["crash"] = True
    path = write_graph(tmp_path, document)
    with pytest.raises(NodeExecutionError, match="worker process died"):
        run(path, tmp_path, executor="pool", jobs=1)


def test_corrupt_payload_is_detected_and_recomputed(tmp_path):
    path = write_graph(tmp_path, chain_graph())
    first = run(path, tmp_path, executor="serial")
    target = first.states["a"].outputs["out"]
    npz = first.cache.object_dir(target) / "meta.json"
    text = npz.read_text()
    npz.write_text(text.replace('"value": 3.0', '"value": 9.0'))
    again = run(path, tmp_path, overrides={"round.digits": 1}, executor="serial")
    state = statuses(again.manifest)
    assert state["a"] == "miss" and state["round"] == "miss"
    assert again.outputs["result"].data == {"value": 3.0}


def test_corrupt_graph_output_is_recomputed_before_writing(tmp_path):
    path = write_graph(tmp_path, chain_graph())
    first = run(path, tmp_path, executor="serial")
    folder = first.cache.object_dir(first.states["round"].outputs["out"])
    (folder / "arrays.npz").write_bytes(b"garbage")
    again = run(path, tmp_path, executor="serial")
    assert statuses(again.manifest)["round"] == "miss"
    assert json.loads((tmp_path / "out/result.json").read_text()) == {"value": 3.0}
    assert first.cache.verify() == []


def test_corrupt_graph_output_recomputed_by_another_run_is_written(tmp_path, monkeypatch):
    """The output's recomputation finds another run's fresh result under the lock: a hit, and
    the outputs are still written (they were silently skipped once, with exit code 0)."""
    from bonegraph.artifacts.data import Record
    from bonegraph.cache import Cache

    path = write_graph(tmp_path, chain_graph())
    first = run(path, tmp_path, executor="serial")
    folder = first.cache.object_dir(first.states["round"].outputs["out"])
    (folder / "arrays.npz").write_bytes(b"garbage")
    forget = Cache.forget

    def forget_while_another_run_recommits(self, key):
        forget(self, key)
        self.commit(key, "test.round", {"out": Record({"value": 3.0})}, 0.0)

    monkeypatch.setattr(Cache, "forget", forget_while_another_run_recommits)
    again = bonegraph.run(path, out=tmp_path / "again", cache_dir=tmp_path / "cache", executor="serial")
    assert statuses(again.manifest)["round"] == "hit" and again.manifest["status"] == "ok"
    assert json.loads((tmp_path / "again/result.json").read_text()) == {"value": 3.0}


def test_explain_names_the_changed_parameter(tmp_path):
    from bonegraph.cache import Cache
    from bonegraph.graph import load_graph
    from bonegraph.scheduler import Scheduler

    path = write_graph(tmp_path, chain_graph())
    run(path, tmp_path, executor="serial")
    graph = load_graph(path, {"a.amount": 5.0})
    rows = {
        r["node"]: r for r in Scheduler(graph, Cache(tmp_path / "cache"), "serial", progress=False).explain()
    }
    assert rows["c"]["status"] == "hit"
    assert rows["a"]["changed"] == ["a.params.amount"]
    assert rows["round"]["changed"] == ["upstream a"]


def test_input_file_content_enters_the_key(tmp_path):
    data = tmp_path / "data.txt"
    data.write_text("abc")
    document = {
        "bonegraph": 1,
        "inputs": {"data": {"type": "path", "default": "data.txt"}},
        "nodes": {"r": {"type": "test.read_text", "inputs": {"path": "$inputs.data"}}},
        "outputs": {"size": "r.out"},
    }
    path = write_graph(tmp_path, document)
    assert run(path, tmp_path, executor="serial").outputs["size"].data == {"value": 3.0}
    assert statuses(run(path, tmp_path, executor="serial").manifest) == {"r": "hit"}
    data.write_text("abcdef")
    assert run(path, tmp_path, executor="serial").outputs["size"].data == {"value": 6.0}
    manifest_text = (tmp_path / "out/manifest.json").read_text()
    assert str(tmp_path) not in manifest_text  # input paths (may name a patient) are not recorded


def test_until_needs_only_the_inputs_of_the_selected_nodes(tmp_path):
    (tmp_path / "data.txt").write_text("abc")
    document = {
        "bonegraph": 1,
        "inputs": {"data": {"type": "path"}, "later": {"type": "path"}},
        "nodes": {
            "r": {"type": "test.read_text", "inputs": {"path": "$inputs.data"}},
            "r2": {"type": "test.read_text", "inputs": {"path": "$inputs.later"}},
            "a": {"type": "test.add", "inputs": {"a": "r.out", "b": "r2.out"}},
        },
    }
    path = write_graph(tmp_path, document)
    partial = run(path, tmp_path, inputs={"data": str(tmp_path / "data.txt")}, until="r", executor="serial")
    assert statuses(partial.manifest) == {"r": "miss"}
    with pytest.raises(bonegraph.BonegraphError, match="graph input 'later' is required"):
        run(path, tmp_path, inputs={"data": str(tmp_path / "data.txt")}, executor="serial")


def test_manifest_errors_do_not_name_the_input_folder(tmp_path):
    folder = tmp_path / "Doe_John_1970"
    folder.mkdir()
    (folder / "data.txt").write_text("abc")
    document = {
        "bonegraph": 1,
        "inputs": {"data": {"type": "path"}},
        "nodes": {
            "r": {"type": "test.read_text", "params": {"fail": True}, "inputs": {"path": "$inputs.data"}}
        },
    }
    path = write_graph(tmp_path, document)
    with pytest.raises(NodeExecutionError, match="Doe_John_1970"):  # the user's console names the file
        run(path, tmp_path, inputs={"data": str(folder)}, executor="serial")
    assert "$inputs.data/data.txt: asked to fail" in (tmp_path / "out/manifest.json").read_text()
    assert "Doe_John" not in (tmp_path / "out/manifest.json").read_text()


def test_a_rerun_into_the_same_folder_removes_the_files_the_last_run_wrote_and_this_one_does_not(tmp_path):
    """A print folder never mixes two runs: a pin the last run placed and this one does not goes;
    the user's own files, and folders this run does not write into (an --until run), stay."""
    from bonegraph.artifacts import Files
    from bonegraph.scheduler import write_outputs

    out = tmp_path / "out"
    out.mkdir()
    first = write_outputs(out, {"print": Files({
        "fragments/a.stl": b"a", "fragments/pin_a-b_1.stl": b"pin", "preview/a.stl": b"p", "plate_2.3mf": b"2"})})
    (out / "manifest.json").write_text(json.dumps({"outputs": [*first, "../outside.txt"]}))
    (out / "fragments" / "notes.txt").write_text("mine")
    (tmp_path / "outside.txt").write_text("not ours")
    second = write_outputs(out, {"print": Files({"fragments/a.stl": b"a2", "plate.3mf": b"1"})})
    assert sorted(second) == ["fragments/a.stl", "plate.3mf"]
    assert sorted(p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()) == [
        "fragments/a.stl", "fragments/notes.txt", "manifest.json", "plate.3mf", "preview/a.stl"]
    assert (tmp_path / "outside.txt").read_text() == "not ours"
