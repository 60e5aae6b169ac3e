"""Every package folder is shipped, and the console script and schema are installed."""

import shutil
import tomllib
from pathlib import Path

PROJECT = Path(__file__).resolve().parents[1]


def test_every_package_folder_is_listed_in_pyproject():
    config = tomllib.loads((PROJECT / "pyproject.toml").read_text())
    listed = set(config["tool"]["setuptools"]["packages"])
    found = {
        ".".join(p.parent.relative_to(PROJECT / "src").parts) for p in (PROJECT / "src").rglob("__init__.py")
    } | {"bonegraph_nodes"}
    assert found == listed


def test_console_script_and_schema_are_installed():
    from importlib import resources

    assert shutil.which("bonegraph") or (Path(__import__("sys").executable).parent / "bonegraph").exists()
    assert resources.files("bonegraph").joinpath("schema/graph.schema.json").is_file()


def test_open3d_imports_without_system_libusb():
    from bonegraph.backends import open3d

    o3d = open3d()
    assert o3d.core.Tensor([1.0]).shape[0] == 1
