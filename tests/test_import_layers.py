"""The import graph of src/bonegraph and nodes/ (read with ``ast``, nothing imported): no circle
anywhere, and the geometry steps import only the layers below them, never a sibling step."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PROJECT = Path(__file__).resolve().parents[1]
PACKAGES = {"bonegraph": PROJECT / "src" / "bonegraph", "bonegraph_nodes": PROJECT / "nodes"}
# geometry/'s sub-packages from the bottom up: a step imports the layers before it, never its own level
# (removal sits above measure: its methods and their node check and trim the walls they leave)
GEOMETRY_LAYERS = (("spatial",), ("mesh",), ("reduce", "overlap", "measure"), ("removal",), ("connect", "printing"))


def package_modules(packages: dict[str, Path]) -> dict[str, Path]:
    """Dotted module name -> source file, for every .py file below each package folder."""
    modules = {}
    for name, root in packages.items():
        for path in sorted(root.rglob("*.py")):
            parts = [name, *path.relative_to(root).with_suffix("").parts]
            if parts[-1] == "__init__":
                parts.pop()
            modules[".".join(parts)] = path
    return modules


def import_graph(packages: dict[str, Path]) -> dict[str, set[str]]:
    """Module -> the in-package modules it imports, at module level or inside a function
    (a function-level import closes a circle as surely, only later)."""
    modules = package_modules(packages)

    def known(name: str) -> str | None:
        while name and name not in modules:
            name = name.rpartition(".")[0]
        return name or None

    graph = {}
    for module, path in modules.items():
        package = module if path.name == "__init__.py" else module.rpartition(".")[0]
        targets = set()
        for item in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            if isinstance(item, ast.Import):
                targets.update(known(alias.name) for alias in item.names)
            elif isinstance(item, ast.ImportFrom):
                base = item.module or ""
                if item.level:
                    parent = package.rsplit(".", item.level - 1)[0]
                    base = f"{parent}.{base}" if base else parent
                for alias in item.names:  # ``from pkg import module`` names a module, else a member
                    targets.add(known(f"{base}.{alias.name}") if f"{base}.{alias.name}" in modules else known(base))
        graph[module] = targets - {None, module}
    return graph


def find_cycle(graph: dict[str, set[str]]) -> list[str]:
    """One import circle ``[a, b, ..., a]``, or ``[]`` when there is none (depth-first search)."""
    state: dict[str, int] = {}  # 1: on the current path, 2: done
    path: list[str] = []

    def visit(module: str) -> list[str]:
        state[module] = 1
        path.append(module)
        for target in sorted(graph.get(module, ())):
            if state.get(target) == 1:
                return path[path.index(target) :] + [target]
            if target not in state and (cycle := visit(target)):
                return cycle
        state[module] = 2
        path.pop()
        return []

    for module in sorted(graph):
        if module not in state and (cycle := visit(module)):
            return cycle
    return []


def layer_violations(graph: dict[str, set[str]]) -> list[str]:
    """``a -> b`` for every geometry module importing a sibling step or a layer above its own."""
    level = {step: rank for rank, steps in enumerate(GEOMETRY_LAYERS) for step in steps}

    def step(module: str) -> str | None:
        parts = module.split(".")
        return parts[2] if len(parts) > 3 and parts[:2] == ["bonegraph", "geometry"] else None

    return sorted(
        f"{module} -> {target}"
        for module, targets in graph.items()
        for target in targets
        if step(module) and step(target) and step(module) != step(target)
        and level[step(target)] >= level[step(module)]
    )


def write_package(root: Path, files: dict[str, str]) -> Path:
    for name, text in files.items():
        (root / name).parent.mkdir(parents=True, exist_ok=True)
        (root / name).write_text(text)
    return root


def test_there_is_no_import_circle_in_src_and_nodes():
    graph = import_graph(PACKAGES)
    assert len(graph) > 100 and graph["bonegraph.geometry.removal.boolean_ops"]  # the walk saw the tree
    cycle = find_cycle(graph)
    assert cycle == [], "import circle: " + " -> ".join(cycle)


def test_geometry_steps_import_only_the_layers_below_them():
    graph = import_graph(PACKAGES)
    assert "bonegraph.geometry.spatial.signed_distance" in graph["bonegraph.geometry.removal.pair_parts"]
    assert layer_violations(graph) == []
    steps = {p.name for p in (PACKAGES["bonegraph"] / "geometry").iterdir() if (p / "__init__.py").is_file()}
    assert steps == {s for layer in GEOMETRY_LAYERS for s in layer}  # a new step must take its place here


def test_no_removal_method_imports_another():
    graph = import_graph(PACKAGES)
    methods = {f"bonegraph.geometry.removal.{m}" for m in ("laplacian_flatten", "clearance_projection", "boolean_ops")}
    assert {m: graph[m] & methods for m in methods} == {m: set() for m in methods}


def test_a_circle_through_a_relative_and_a_function_level_import_is_found(tmp_path):
    root = write_package(
        tmp_path / "toy",
        {
            "__init__.py": "",
            "a.py": "from toy.sub import b\n",
            "sub/__init__.py": "",
            "sub/b.py": "from . import c\n",
            "sub/c.py": "def late():\n    from ..a import late_name\n",
        },
    )
    graph = import_graph({"toy": root})
    assert graph == {"toy": set(), "toy.a": {"toy.sub.b"}, "toy.sub": set(), "toy.sub.b": {"toy.sub.c"},
                     "toy.sub.c": {"toy.a"}}
    assert find_cycle(graph) == ["toy.a", "toy.sub.b", "toy.sub.c", "toy.a"]
    (root / "sub" / "c.py").write_text("import json\n")  # the circle broken: nothing left to find
    assert find_cycle(import_graph({"toy": root})) == []


@pytest.mark.parametrize(
    ("importer", "imported"), [("mesh", "removal"), ("measure", "removal"), ("overlap", "measure"), ("spatial", "mesh")]
)
def test_a_step_importing_a_sibling_or_a_layer_above_is_reported(tmp_path, importer, imported):
    files = {"__init__.py": "", "geometry/__init__.py": ""}
    for step in (importer, imported):
        files[f"geometry/{step}/__init__.py"] = ""
    files[f"geometry/{importer}/user.py"] = f"from bonegraph.geometry.{imported}.used import thing\n"
    files[f"geometry/{imported}/used.py"] = "thing = 1\n"
    graph = import_graph({"bonegraph": write_package(tmp_path / "bonegraph", files)})
    expected = [f"bonegraph.geometry.{importer}.user -> bonegraph.geometry.{imported}.used"]
    assert layer_violations(graph) == expected
    assert layer_violations({**graph, expected[0].split(" -> ")[0]: set()}) == []
