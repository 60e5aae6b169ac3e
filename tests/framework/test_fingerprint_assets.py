"""A module's fingerprint covers the files it lists in ``ASSET_FILES`` (the report viewer's script)."""

from __future__ import annotations

import ast
import importlib.util
import os
import time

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


def test_a_cached_rerun_parses_no_unchanged_source_and_an_edit_is_seen(tmp_path, monkeypatch):
    """The source memo (``remember_sources``): a second process-like pass takes the unchanged module
    from the memo file without parsing it; an edit (size or mtime) is parsed again."""
    monkeypatch.syspath_prepend(str(tmp_path))
    module = tmp_path / "memo_case.py"

    def write(text: str, age_s: float) -> None:
        module.write_text(text)
        stamp = time.time() - age_s  # older than filehash.FRESH_SECONDS: the memo may trust it
        os.utime(module, (stamp, stamp))

    write("VALUE = 1\n", 60.0)
    memo = tmp_path / "memo" / "sources.json"
    fingerprint.remember_sources(memo)
    try:
        first = fresh_fingerprint("memo_case")
        fingerprint.save_sources()
        assert memo.is_file()
        fingerprint.remember_sources(None)
        fingerprint.remember_sources(memo)  # a new run reads the memo back

        def no_parse(*args, **kwargs):
            raise AssertionError("an unchanged source was parsed")

        with monkeypatch.context() as patched:
            patched.setattr(fingerprint.ast, "parse", no_parse)
            assert fresh_fingerprint("memo_case") == first
        write("VALUE = 22\n", 30.0)
        assert fresh_fingerprint("memo_case") != first
    finally:
        fingerprint.remember_sources(None)
