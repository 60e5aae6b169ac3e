"""Framework tests run real graphs of the toy nodes in tests/framework/toy_nodes.py."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

HERE = Path(__file__).resolve().parent
BONEGRAPH = [sys.executable, "-m", "bonegraph.cli"]


@pytest.fixture(autouse=True)
def toy_nodes(monkeypatch):
    """Make the toy nodes importable here and in spawned workers / CLI subprocesses."""
    monkeypatch.setenv("BONEGRAPH_NODE_MODULES", "toy_nodes")
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]))
    monkeypatch.syspath_prepend(str(HERE))
    monkeypatch.delenv("BONEGRAPH_CACHE", raising=False)
    import bonegraph.registry as registry

    registry._DISCOVERED = False
    registry.discover()


def write_graph(folder: Path, document: dict, name: str = "g.json") -> Path:
    path = folder / name
    path.write_text(json.dumps(document, indent=2))
    return path


def cli(*args: str, cwd: Path | None = None, timeout: float = 120) -> subprocess.CompletedProcess:
    """Run the bonegraph CLI in a subprocess (the way a user does)."""
    return subprocess.run([*BONEGRAPH, *args], cwd=cwd, capture_output=True, text=True, timeout=timeout)


def chain_graph(log: Path | None = None, amount: float = 1.0, sleep_s: float = 0.0) -> dict:
    """c -> a -> round, plus an independent branch c2 -> b."""
    extra = {"log": str(log)} if log else {}
    return {
        "bonegraph": 1,
        "name": "chain",
        "nodes": {
            "c": {"type": "test.const", "params": {"value": 2.0}},
            "a": {
                "type": "test.add",
                "params": {"amount": amount, "sleep_s": sleep_s, **extra},
                "inputs": {"a": "c.out"},
            },
            "round": {"type": "test.round", "inputs": {"a": "a.out"}},
            "c2": {"type": "test.const", "params": {"value": 5.0}},
            "b": {"type": "test.add", "params": {"amount": 1.0, **extra}, "inputs": {"a": "c2.out"}},
        },
        "outputs": {"result": "round.out", "other": "b.out"},
    }


def statuses(manifest: dict) -> dict[str, str]:
    return {n["id"]: n["status"] for n in manifest["nodes"]}
