"""A module's fingerprint covers the files it lists in ``ASSET_FILES`` (the report viewer's script)."""

from __future__ import annotations

import ast
import importlib.util

from bonegraph import fingerprint


def fresh_fingerprint(name: str) -> str:
    for cached in (fingerprint._module_info, fingerprint._fingerprint, fingerprint.module_spec):
        cached.cache_clear()
    return fingerprint.module_fingerprint(name)


def test_an_asset_edit_changes_the_fingerprint_and_a_comment_does_not(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(tmp_path))
    (tmp_path / "asset_case.py").write_text('ASSET_FILES = ("page.js",)\n')
    (tmp_path / "page.js").write_text("draw(1);\n")
    first = fresh_fingerprint("asset_case")
    (tmp_path / "asset_case.py").write_text('# a comment\nASSET_FILES = ("page.js",)\n')
    assert fresh_fingerprint("asset_case") == first
    (tmp_path / "page.js").write_text("draw(2);\n")
    assert fresh_fingerprint("asset_case") != first


def test_the_report_node_fingerprint_covers_viewer_js():
    """report.html reaches bonegraph.report.viewer, which lists viewer.js."""
    assert "bonegraph.report.viewer" in fingerprint._module_info("bonegraph_nodes.report")[1]
    source = importlib.util.find_spec("bonegraph.report.viewer").origin
    with open(source, encoding="utf-8") as handle:
        assert fingerprint._asset_files(ast.parse(handle.read())) == ("viewer.js",)
