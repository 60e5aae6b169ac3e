import json
from pathlib import Path

import jsonschema
import pytest

from bonegraph.errors import GraphError
from bonegraph.graph import load_graph
from conftest import chain_graph, write_graph

PROJECT = Path(__file__).resolve().parents[2]


def test_valid_graph_resolves_defaults(tmp_path):
    graph = load_graph(write_graph(tmp_path, chain_graph()))
    assert graph.order().index("c") < graph.order().index("a") < graph.order().index("round")
    assert graph.resolved_params()["round"] == {"digits": 0}


def test_every_problem_is_reported_at_once(tmp_path):
    document = {
        "bonegraph": 1,
        "nodes": {
            "c": {"type": "test.cnst"},
            "a": {"type": "test.add", "params": {"amount": "x", "bogus": 1}, "inputs": {"a": "c.out"}},
            "r": {
                "type": "test.round",
                "params": {"digits": 99},
                "inputs": {"a": "nowhere.out", "zz": "a.out"},
            },
            "r2": {"type": "test.round"},
            "s": {"type": "test.add", "inputs": {"a": "r2.nope"}},
            "t": {"type": "test.read_text", "inputs": {"path": "s.out"}},
        },
        "outputs": {"x": "$inputs.foo"},
    }
    with pytest.raises(GraphError) as info:
        load_graph(write_graph(tmp_path, document))
    text = str(info.value)
    expected = [
        "$.nodes.c.type: unknown node type 'test.cnst'; did you mean test.const",
        "$.nodes.a.params.amount",
        "$.nodes.a.params.bogus: unknown parameter",
        "$.nodes.r.params.digits: Input should be less than or equal to 10",
        "$.nodes.r.inputs.a: 'nowhere.out' refers to no node 'nowhere'",
        "$.nodes.r.inputs.zz: test.round has no input port 'zz'",
        "$.nodes.r2.inputs.a: required input port is not connected",
        "$.nodes.s.inputs.a: node 'r2' (test.round) has no output 'nope'",
        "$.nodes.t.inputs.path: 's.out' gives record but test.read_text.path takes input_path",
        "$.outputs.x: graph outputs must come from a node port",
    ]
    for fragment in expected:
        assert fragment in text, fragment


def test_cycle_is_printed(tmp_path):
    document = {
        "bonegraph": 1,
        "nodes": {
            "a": {"type": "test.round", "inputs": {"a": "b.out"}},
            "b": {"type": "test.round", "inputs": {"a": "a.out"}},
        },
    }
    with pytest.raises(GraphError, match=r"cycle (a -> b -> a|b -> a -> b)"):
        load_graph(write_graph(tmp_path, document))


def test_malformed_json_gives_line_and_column(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text('{"bonegraph": 1,\n  "nodes": {,}\n}')
    with pytest.raises(GraphError, match=r"bad.json: invalid JSON at line 2, column 13"):
        load_graph(path)


def test_extends_merges_params_and_removes_nodes(tmp_path):
    write_graph(tmp_path, chain_graph(), "base.json")
    child = {
        "bonegraph": 1,
        "extends": "base.json",
        "name": "variant",
        "nodes": {"a": {"params": {"amount": 3.0}}, "b": None, "c2": None},
        "outputs": {"other": None},
    }
    graph = load_graph(write_graph(tmp_path, child, "child.json"))
    assert graph.name == "variant"
    assert set(graph.nodes) == {"c", "a", "round"}
    assert graph.nodes["a"].params.amount == 3.0
    assert graph.nodes["a"].inputs == {"a": "c.out"}


def test_extends_loop_and_depth(tmp_path):
    write_graph(tmp_path, {"bonegraph": 1, "extends": "b.json"}, "a.json")
    write_graph(tmp_path, {"bonegraph": 1, "extends": "a.json"}, "b.json")
    with pytest.raises(GraphError, match=r"'extends' loop: a.json -> b.json -> a.json"):
        load_graph(tmp_path / "a.json")
    for i in range(20):
        write_graph(tmp_path, {"bonegraph": 1, "extends": f"d{i + 1}.json"}, f"d{i}.json")
    with pytest.raises(GraphError, match="deeper than 16"):
        load_graph(tmp_path / "d0.json")


def test_overrides_are_validated(tmp_path):
    path = write_graph(tmp_path, chain_graph())
    assert load_graph(path, {"a.amount": 4}).nodes["a"].params.amount == 4.0
    with pytest.raises(GraphError, match="no node 'zz'"):
        load_graph(path, {"zz.amount": 1})
    with pytest.raises(
        GraphError, match=r"\$\.nodes\.round\.params\.digits: Input should be a valid integer"
    ):
        load_graph(path, {"round.digits": "two"})


def test_shipped_graphs_match_the_schema_and_validate():
    schema = json.loads((PROJECT / "src/bonegraph/schema/graph.schema.json").read_text())
    graphs = sorted(
        p for p in (PROJECT / "graphs").rglob("*.json") if not any(s.startswith(".") for s in p.parts)
    )
    assert graphs
    for path in graphs:
        jsonschema.validate(json.loads(path.read_text()), schema)
        load_graph(path)


def test_schema_top_level_keys_match_the_parser():
    from bonegraph.graph import INPUT_KEYS, NODE_KEYS, TOP_LEVEL_KEYS

    schema = json.loads((PROJECT / "src/bonegraph/schema/graph.schema.json").read_text())
    assert set(schema["properties"]) == TOP_LEVEL_KEYS
    node_schema = schema["properties"]["nodes"]["additionalProperties"]["anyOf"][1]
    assert set(node_schema["properties"]) == NODE_KEYS
    input_schema = schema["properties"]["inputs"]["additionalProperties"]["anyOf"][1]
    assert set(input_schema["properties"]) == INPUT_KEYS


def test_extends_can_unwire_an_optional_input_and_reset_a_param(tmp_path):
    document = chain_graph()
    document["nodes"]["a"]["inputs"]["b"] = "c2.out"
    write_graph(tmp_path, document, "base.json")
    child = {
        "bonegraph": 1,
        "extends": "base.json",
        "nodes": {"a": {"inputs": {"b": None}, "params": {"amount": None}}},
    }
    graph = load_graph(write_graph(tmp_path, child, "child.json"))
    assert graph.nodes["a"].inputs == {"a": "c.out"}
    assert graph.nodes["a"].params.amount == 0.0  # back to the declared default
