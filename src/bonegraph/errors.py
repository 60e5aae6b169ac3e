"""errors.py — the one error family of bonegraph.

Every error carries a one-line message (what, where, what to do) and the exit code
the CLI returns: 2 for problems in what the user gave (graph, parameters, input
files), 1 for failures inside a node's computation.
"""

from __future__ import annotations


class BonegraphError(Exception):
    """Base of all bonegraph errors; ``str(err)`` is the one line the CLI prints."""

    exit_code = 1


class UserError(BonegraphError):
    """The user's graph, parameters or inputs are wrong; fixing them fixes the run."""

    exit_code = 2


class GraphError(UserError):
    """A graph file is malformed or invalid (all problems listed, one per line)."""

    def __init__(self, problems: list[str] | str, source: str | None = None) -> None:
        self.problems = [problems] if isinstance(problems, str) else list(problems)
        self.source = source
        head = f"{source}: " if source else ""
        if len(self.problems) == 1:
            text = head + self.problems[0]
        else:
            text = head + f"{len(self.problems)} problems:\n" + "\n".join(
                f"  - {p}" for p in self.problems
            )
        super().__init__(text)


class ParamError(UserError):
    """A node parameter is unknown, mistyped or out of range."""


class InputFileError(UserError):
    """An input file or folder is missing, unreadable or not what the node expects."""

    def __init__(self, path: object, problem: str) -> None:
        self.path = str(path)
        super().__init__(f"{self.path}: {problem}")


class InputDataError(UserError):
    """Input artefacts are readable but unusable (degenerate landmarks, empty mesh...)."""


class CacheError(BonegraphError):
    """The cache store cannot be written or read (full disk, permissions)."""


class NodeExecutionError(BonegraphError):
    """A node raised while computing; wraps the original error with the node id."""

    def __init__(self, node_id: str, node_type: str, message: str, exit_code: int = 1) -> None:
        self.node_id = node_id
        self.node_type = node_type
        self.exit_code = exit_code
        super().__init__(f"node '{node_id}' ({node_type}): {message}")
