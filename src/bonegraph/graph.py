"""graph.py — the JSON graph model: parse, ``extends``, overrides, validate, to networkx.

A graph file::

    {"bonegraph": 1, "name": "...", "description": "...", "extends": "base.json",
     "inputs":  {"ct": {"type": "path", "default": "data/ct", "description": "..."}},
     "nodes":   {"seg": {"type": "imaging.threshold", "params": {"threshold_hu": 200},
                         "inputs": {"volume": "load.volume"}}},
     "outputs": {"stl": "export.files"}}

Wires are ``"node_id.port"`` or ``"$inputs.name"``. In a graph that ``extends``
another, ``nodes`` entries are merged into the base's (``params`` and ``inputs`` key
by key, ``type`` replaced, ``null`` removes a node, a param back to its default or
an optional input wire). Validation collects every
problem with its JSON location before raising one ``GraphError``.
"""

from __future__ import annotations

import json
import re
import stat
from dataclasses import dataclass, field
from pathlib import Path

import networkx as nx

from bonegraph.errors import GraphError, ParamError
from bonegraph.params import Params, validate_params
from bonegraph.registry import NodeSpec, get_node, unknown_type_hint

FORMAT_VERSION = 1
MAX_EXTENDS_DEPTH = 16
MAX_GRAPH_BYTES = 10 * 1024 * 1024
TOP_LEVEL_KEYS = {"bonegraph", "name", "description", "extends", "inputs", "nodes", "outputs"}
NODE_KEYS = {"type", "params", "inputs", "description"}
INPUT_KEYS = {"type", "default", "description"}
INPUT_TYPES = {"path"}
ID_PATTERN = re.compile(r"^[A-Za-z_][A-Za-z0-9_\-]*$")


@dataclass(frozen=True)
class NodeDecl:
    """One node instance of a graph, with its validated parameters."""

    id: str
    type: str
    spec: NodeSpec
    params: Params
    inputs: dict[str, str]


@dataclass
class Graph:
    """A validated graph: node instances, graph inputs, outputs, and the DAG."""

    name: str
    description: str
    source: Path | None
    inputs: dict[str, dict]
    nodes: dict[str, NodeDecl]
    outputs: dict[str, str]
    document: dict = field(repr=False)
    dag: nx.DiGraph = field(repr=False, default_factory=nx.DiGraph)

    def order(self) -> list[str]:
        """Node ids in a deterministic topological order."""
        return list(nx.lexicographical_topological_sort(self.dag))

    def resolved_params(self) -> dict[str, dict]:
        """Every node's parameters with defaults filled in (for the manifest)."""
        return {nid: decl.params.model_dump(mode="json") for nid, decl in self.nodes.items()}


def _no_duplicate_keys(pairs: list[tuple[str, object]]) -> dict:
    """JSON object hook: a key given twice (e.g. a copy-pasted node id) is an error, not a silent overwrite."""
    seen: dict[str, object] = {}
    for key, value in pairs:
        if key in seen:
            raise ValueError(f"duplicate key {key!r} in one object; each id may appear once")
        seen[key] = value
    return seen


def _parse_json(text: str, source: str) -> dict:
    try:
        document = json.loads(text, object_pairs_hook=_no_duplicate_keys)
    except json.JSONDecodeError as exc:
        raise GraphError(
            f"invalid JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}", source
        ) from None
    except RecursionError:
        raise GraphError("JSON nested too deeply", source) from None
    except ValueError as exc:  # raised by the duplicate-key hook
        raise GraphError(str(exc), source) from None
    if not isinstance(document, dict):
        raise GraphError("a graph file must hold a JSON object", source)
    return document


def read_graph_document(path: Path) -> dict:
    """The JSON object of a graph file, with ``extends`` resolved (not yet validated)."""
    return _resolve_extends(Path(path), [])


def _read_file(path: Path) -> dict:
    limit_mb = MAX_GRAPH_BYTES // 1024 // 1024
    try:
        info = path.stat()
    except OSError:
        raise GraphError("no such graph file; check the path", str(path)) from None
    if not stat.S_ISREG(info.st_mode):
        raise GraphError("not a regular file (a folder, pipe or device); give a graph JSON file", str(path))
    if info.st_size > MAX_GRAPH_BYTES:
        raise GraphError(
            f"graph file is {info.st_size // 1024 // 1024} MB, over the {limit_mb} MB limit", str(path)
        )
    try:
        with open(path, "rb") as handle:
            data = handle.read(MAX_GRAPH_BYTES + 1)  # the file may grow after the size check
        if len(data) > MAX_GRAPH_BYTES:
            raise GraphError(f"graph file is over the {limit_mb} MB limit", str(path))
        text = data.decode("utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise GraphError(f"cannot read graph file: {exc}", str(path)) from None
    return _parse_json(text, str(path))


def _resolve_extends(path: Path, chain: list[Path]) -> dict:
    path = path.resolve()
    if path in chain:
        loop = " -> ".join(p.name for p in [*chain, path])
        raise GraphError(f"'extends' loop: {loop}", str(chain[0]))
    if len(chain) >= MAX_EXTENDS_DEPTH:
        raise GraphError(f"'extends' chain deeper than {MAX_EXTENDS_DEPTH} files", str(chain[0]))
    document = _read_file(path)
    base_name = document.get("extends")
    if base_name is None:
        return document
    if not isinstance(base_name, str):
        raise GraphError("extends: must be a file name (string)", str(path))
    base = _resolve_extends(path.parent / base_name, [*chain, path])
    return merge_documents(base, document)


def merge_documents(base: dict, child: dict) -> dict:
    """``child`` applied on top of ``base`` (see module docstring for the rules)."""
    merged = {k: v for k, v in base.items() if k != "extends"}
    for key, value in child.items():
        if key == "extends":
            continue
        if key == "nodes" and isinstance(value, dict) and isinstance(base.get("nodes"), dict):
            nodes = dict(base["nodes"])
            for node_id, decl in value.items():
                if decl is None:
                    nodes.pop(node_id, None)
                elif isinstance(decl, dict) and isinstance(nodes.get(node_id), dict):
                    nodes[node_id] = _merge_node(nodes[node_id], decl)
                else:
                    nodes[node_id] = decl
            merged["nodes"] = nodes
        elif key in ("inputs", "outputs") and isinstance(value, dict) and isinstance(base.get(key), dict):
            combined = {**base[key], **value}
            merged[key] = {k: v for k, v in combined.items() if v is not None}
        else:
            merged[key] = value
    return merged


def _merge_node(base: dict, child: dict) -> dict:
    node = dict(base)
    for key, value in child.items():
        if key in ("params", "inputs") and isinstance(value, dict) and isinstance(base.get(key), dict):
            merged = {**base[key], **value}
            node[key] = {k: v for k, v in merged.items() if v is not None}  # null unwires / resets
        else:
            node[key] = value
    if "type" in child and child["type"] != base.get("type") and "params" not in child:
        node["params"] = base.get("params", {})
    return node


def parse_override(text: str) -> tuple[str, str, object]:
    """``node.param=value`` -> (node, param, value); value is JSON if it parses, else a string."""
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise GraphError(f"--set {text!r}: expected node.param=value")
    target, raw = text.split("=", 1)
    node_id, name = target.split(".", 1)
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return node_id, name, value


def apply_overrides(document: dict, overrides: dict[str, object]) -> dict:
    """Set ``{"node.param": value}`` overrides on a document (unknown node -> GraphError)."""
    document = json.loads(json.dumps(document))
    nodes = document.get("nodes") if isinstance(document.get("nodes"), dict) else {}
    problems = []
    for target, value in overrides.items():
        node_id, _, name = target.partition(".")
        if node_id not in nodes or not isinstance(nodes[node_id], dict):
            problems.append(f"--set {target}: no node {node_id!r} in the graph")
            continue
        nodes[node_id].setdefault("params", {})[name] = value
    if problems:
        raise GraphError(problems)
    return document


def load_graph(path: str | Path, overrides: dict[str, object] | None = None) -> Graph:
    """Read, resolve ``extends``, apply ``overrides`` and validate a graph file."""
    path = Path(path)
    document = read_graph_document(path)
    if overrides:
        document = apply_overrides(document, overrides)
    return build_graph(document, path)


def build_graph(document: dict, source: Path | None = None) -> Graph:
    """Validate a resolved document; raise ``GraphError`` listing every problem."""
    problems: list[str] = []
    where = str(source) if source else None
    for key in document:
        if key not in TOP_LEVEL_KEYS:
            problems.append(f"$.{key}: unknown top-level key (known: {', '.join(sorted(TOP_LEVEL_KEYS))})")
    version = document.get("bonegraph")
    if version != FORMAT_VERSION:
        problems.append(f"$.bonegraph: format version must be {FORMAT_VERSION}, got {version!r}")
    inputs = _check_inputs(document.get("inputs", {}), problems)
    raw_nodes = document.get("nodes")
    if not isinstance(raw_nodes, dict) or not raw_nodes:
        problems.append("$.nodes: must be a non-empty object of node_id -> node")
        raise GraphError(problems, where)
    nodes: dict[str, NodeDecl] = {}
    dag = nx.DiGraph()
    for node_id, raw in raw_nodes.items():
        decl = _check_node(node_id, raw, problems)
        if decl is not None:
            nodes[node_id] = decl
            dag.add_node(node_id)
    for node_id in nodes:
        _check_wires(node_id, nodes, inputs, dag, problems)
    outputs = document.get("outputs", {})
    if not isinstance(outputs, dict):
        problems.append("$.outputs: must be an object of name -> 'node.port'")
        outputs = {}
    for name, wire in outputs.items():
        if not ID_PATTERN.match(name):
            problems.append(f"$.outputs.{name}: output names are letters, digits, '_' and '-'")
        _check_reference(f"$.outputs.{name}", wire, nodes, inputs, problems, allow_inputs=False)
    if not nx.is_directed_acyclic_graph(dag):
        cycle = nx.find_cycle(dag)
        path = " -> ".join([edge[0] for edge in cycle] + [cycle[0][0]])
        problems.append(f"$.nodes: cycle {path}")
    if problems:
        raise GraphError(problems, where)
    return Graph(
        name=str(document.get("name") or (source.stem if source else "graph")),
        description=str(document.get("description", "")),
        source=source,
        inputs=inputs,
        nodes=nodes,
        outputs=dict(outputs),
        document=document,
        dag=dag,
    )


def _check_inputs(raw: object, problems: list[str]) -> dict[str, dict]:
    if not isinstance(raw, dict):
        problems.append("$.inputs: must be an object of name -> {type, default, description}")
        return {}
    inputs = {}
    for name, decl in raw.items():
        loc = f"$.inputs.{name}"
        if not isinstance(decl, dict):
            problems.append(f"{loc}: must be an object with a 'type'")
            continue
        for key in decl:
            if key not in INPUT_KEYS:
                problems.append(f"{loc}.{key}: unknown key (known: {', '.join(sorted(INPUT_KEYS))})")
        if decl.get("type", "path") not in INPUT_TYPES:
            problems.append(f"{loc}.type: must be one of {sorted(INPUT_TYPES)}")
        default = decl.get("default")
        if default is not None and not isinstance(default, str):
            problems.append(f"{loc}.default: a path default must be a string")
        inputs[name] = {"type": "path", "default": default, "description": str(decl.get("description", ""))}
    return inputs


def _check_node(node_id: str, raw: object, problems: list[str]) -> NodeDecl | None:
    loc = f"$.nodes.{node_id}"
    if not ID_PATTERN.match(node_id):
        problems.append(f"{loc}: node ids are letters, digits, '_' and '-' (no dots)")
        return None
    if not isinstance(raw, dict):
        problems.append(f"{loc}: must be an object with 'type', 'params', 'inputs'")
        return None
    for key in raw:
        if key not in NODE_KEYS:
            problems.append(f"{loc}.{key}: unknown key (known: {', '.join(sorted(NODE_KEYS))})")
    type_name = raw.get("type")
    if not isinstance(type_name, str):
        problems.append(f"{loc}.type: missing node type")
        return None
    spec = get_node(type_name)
    if spec is None:
        problems.append(f"{loc}.type: {unknown_type_hint(type_name)}")
        return None
    params_raw = raw.get("params", {})
    if not isinstance(params_raw, dict):
        problems.append(f"{loc}.params: must be an object of name -> value (params are always named)")
        params_raw = {}
    params = None  # on a parameter problem the wires are still checked, then the graph is refused
    try:
        params = validate_params(spec.params, params_raw, f"{loc}.params")
    except ParamError as exc:
        problems.extend(str(exc).split("; "))
    wires = raw.get("inputs", {})
    if not isinstance(wires, dict):
        problems.append(f"{loc}.inputs: must be an object of port -> 'node.port' or '$inputs.name'")
        wires = {}
    return NodeDecl(node_id, type_name, spec, params, dict(wires))


def _check_reference(
    loc: str,
    wire: object,
    nodes: dict[str, NodeDecl],
    inputs: dict[str, dict],
    problems: list[str],
    allow_inputs: bool = True,
) -> tuple[str, str] | None:
    """(source node id or '$inputs', port/name) of a valid wire, else None (problem added)."""
    if not isinstance(wire, str) or "." not in wire:
        problems.append(f"{loc}: {wire!r} is not a reference ('node_id.port' or '$inputs.name')")
        return None
    head, _, tail = wire.partition(".")
    if head == "$inputs":
        if not allow_inputs:
            problems.append(f"{loc}: graph outputs must come from a node port, not {wire!r}")
        elif tail not in inputs:
            problems.append(f"{loc}: no graph input {tail!r} (declared: {', '.join(inputs) or 'none'})")
        else:
            return head, tail
        return None
    if head not in nodes:
        problems.append(f"{loc}: {wire!r} refers to no node {head!r}")
        return None
    if tail not in nodes[head].spec.outputs:
        known = ", ".join(nodes[head].spec.outputs)
        problems.append(
            f"{loc}: node {head!r} ({nodes[head].type}) has no output {tail!r} (outputs: {known})"
        )
        return None
    return head, tail


def _check_wires(
    node_id: str, nodes: dict[str, NodeDecl], inputs: dict[str, dict], dag: nx.DiGraph, problems: list[str]
) -> None:
    decl = nodes[node_id]
    loc = f"$.nodes.{node_id}.inputs"
    for port_name, wire in decl.inputs.items():
        port = decl.spec.inputs.get(port_name)
        if port is None:
            known = ", ".join(decl.spec.inputs) or "none"
            problems.append(
                f"{loc}.{port_name}: {decl.type} has no input port {port_name!r} (ports: {known})"
            )
            continue
        source = _check_reference(f"{loc}.{port_name}", wire, nodes, inputs, problems)
        if source is None:
            continue
        head, tail = source
        if head == "$inputs":
            from bonegraph.artifacts.paths import InputPath

            produced: tuple = (InputPath,)
        else:
            produced = nodes[head].spec.outputs[tail].types
            dag.add_edge(head, node_id)
        if not port.accepts(produced):
            kinds = " | ".join(k.kind for k in produced)
            problems.append(
                f"{loc}.{port_name}: {wire!r} gives {kinds} but {decl.type}.{port_name} takes {port.type_names}"
            )
    for port_name, port in decl.spec.inputs.items():
        if port_name not in decl.inputs and not port.optional:
            problems.append(f"{loc}.{port_name}: required input port is not connected ({port.type_names})")
