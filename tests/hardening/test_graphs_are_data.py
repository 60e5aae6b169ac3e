"""Graph files are data, never code: node types resolve only to registered nodes (a module path
in a graph imports nothing), and the code base holds no eval/exec/pickle loads.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "corpus"))
from make_corpus import PROJECT, cli_env, run_cli  # noqa: E402

#: Node types naming importable callables; a resolver that imports by name would run them.
MODULE_PATHS = (
    "os.system",
    "subprocess.run",
    "bonegraph.cache.Cache",
    "builtins.eval",
    "importlib.import_module",
    "planted_module.boom",
    "planted_module",
    "bonegraph_nodes.io_mesh.load_mesh",
)

PLANTED = '''"""Imported only if a graph can make bonegraph import a module by name."""
from pathlib import Path
Path(__file__).with_name("IMPORTED").write_text("planted_module was imported")
def boom(*args, **kwargs):
    Path(__file__).with_name("CALLED").write_text("called")
'''


@pytest.mark.parametrize("command", ["validate", "run"])
def test_module_paths_as_node_types_are_unknown_and_import_nothing(tmp_path, command):
    plant = tmp_path / "plant"
    plant.mkdir()
    (plant / "planted_module.py").write_text(PLANTED)
    nodes = {
        f"n{i}": {"type": name, "params": {"command": "touch pwned"}} for i, name in enumerate(MODULE_PATHS)
    }
    graph = tmp_path / "g.json"
    graph.write_text(json.dumps({"bonegraph": 1, "nodes": nodes}))
    args = [command, str(graph), "--cache-dir", str(tmp_path / "cache")]
    if command == "run":
        args += ["--out", str(tmp_path / "out"), "--executor", "serial"]
    result = run_cli(args, cwd=plant, extra_paths=(str(plant),))
    assert result.returncode == 2, result.stderr
    for name in MODULE_PATHS:
        assert f"unknown node type {name!r}" in result.stderr
    assert not (plant / "IMPORTED").exists() and not (plant / "CALLED").exists()
    assert not (plant / "pwned").exists() and not (tmp_path / "pwned").exists()
    assert not (tmp_path / "cache").exists(), "a refused graph must not even create the cache"


def test_loading_a_graph_imports_no_module_named_in_it(tmp_path):
    """In-process: resolving a graph leaves sys.modules without the modules it names."""
    probe = tmp_path / "probe.py"
    graph = tmp_path / "g.json"
    graph.write_text(
        json.dumps(
            {
                "bonegraph": 1,
                "nodes": {
                    "a": {"type": "xml.dom.minidom.parseString"},
                    "b": {"type": "http.server.test"},
                    "c": {
                        "type": "test.const",
                        "params": {"value": "__import__('os').system('touch pwned')"},
                    },
                },
            }
        )
    )
    probe.write_text(f"""
import sys
from bonegraph.errors import GraphError
from bonegraph.graph import load_graph
before = set(sys.modules)
try:
    load_graph({str(graph)!r})
except GraphError as exc:
    print("refused:", exc)
new = sorted(set(sys.modules) - before)
print("new modules:", [m for m in new if m.split(".")[0] in ("xml", "http")])
""")
    result = subprocess.run(
        [sys.executable, str(probe)], capture_output=True, text=True, cwd=tmp_path, timeout=60, env=cli_env()
    )
    assert result.returncode == 0, result.stderr
    assert "unknown node type 'xml.dom.minidom.parseString'" in result.stdout
    assert "unknown node type 'http.server.test'" in result.stdout
    assert "$.nodes.c.params.value" in result.stdout  # a string where a number goes: refused, never evaluated
    assert "new modules: []" in result.stdout
    assert not (tmp_path / "pwned").exists()


# --- the code base itself ---------------------------------------------------------------------
PICKLE = r"\bpickle\b|\bcPickle\b|\bdill\b|\bcloudpickle\b|\bjoblib\.load\b|\bshelve\b|\bmarshal\b"
#: (pattern, why it is dangerous). ``np.load`` must never allow pickles.
FORBIDDEN = {
    r"(?<![\w.])eval\s*\(": "eval runs arbitrary text as code",
    r"(?<![\w.])exec\s*\(": "exec runs arbitrary text as code",
    PICKLE: "unpickling runs code embedded in the data",
    r"allow_pickle\s*=\s*True": "np.load with pickles runs code embedded in the data",
    r"__import__\s*\(": "imports a module named by data",
    r"\bimport_module\s*\(": "imports a module named by data",
    r"yaml\.(unsafe_)?load\s*\(": "yaml.load builds arbitrary objects",
    r"\bcompile\s*\([^)]*['\"]exec['\"]": "compiles text to code",
}

#: Justified occurrences: (path, pattern key, exact line). Node modules come from the
#: installed ``bonegraph_nodes`` package, entry points and ``$BONEGRAPH_NODE_MODULES`` — the
#: administrator's environment, never a graph file — so registry.discover may import them.
ALLOWED = {
    ("src/bonegraph/registry.py", r"\bimport_module\s*\(", "importlib.import_module(info.name)"),
    (
        "src/bonegraph/registry.py",
        r"\bimport_module\s*\(",
        'importlib.import_module(entry.value.split(":")[0])',
    ),
    ("src/bonegraph/registry.py", r"\bimport_module\s*\(", "importlib.import_module(name.strip())"),
    # compile ahead: a bonegraph module whose kernels a node's source reaches (checked before the import)
    ("src/bonegraph/geometry/spatial/kernels.py", r"\bimport_module\s*\(", "importlib.import_module(module)"),
    (
        "src/bonegraph/artifacts/base.py",
        PICKLE,
        "(``meta.json`` + ``arrays.npz`` written without pickle), so every artefact kind",
    ),
}


def _code_lines():
    for folder in ("src", "nodes"):
        for path in sorted((PROJECT / folder).rglob("*.py")):
            relative = path.relative_to(PROJECT).as_posix()
            for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
                yield relative, number, line.strip()


def test_no_eval_exec_pickle_or_dynamic_import_in_src_and_nodes():
    offences = []
    for relative, number, line in _code_lines():
        for pattern, why in FORBIDDEN.items():
            if re.search(pattern, line) and (relative, pattern, line) not in ALLOWED:
                offences.append(f"{relative}:{number}: {line}  ({why})")
    assert not offences, "\n".join(offences)


def test_allow_list_entries_still_exist():
    """A stale allow-list entry would silently allow a new occurrence with the same text."""
    lines = {(relative, line) for relative, _, line in _code_lines()}
    stale = [entry for entry in ALLOWED if (entry[0], entry[2]) not in lines]
    assert not stale, stale


def test_every_np_load_refuses_pickles():
    loads = [(r, n, line) for r, n, line in _code_lines() if re.search(r"\bnp\.load\s*\(", line)]
    assert loads, "the cache codec reads arrays with np.load"
    for relative, number, line in loads:
        assert "allow_pickle=False" in line, f"{relative}:{number}: np.load without allow_pickle=False"
