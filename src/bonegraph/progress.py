"""progress.py — live display of node states (pending / cached / running / done / failed)."""

from __future__ import annotations

import sys
import time

STYLES = {
    "pending": "dim",
    "hit": "cyan",
    "running": "yellow",
    "miss": "green",
    "failed": "bold red",
    "skipped": "magenta",
}
LABELS = {
    "hit": "cached",
    "miss": "done",
    "pending": "pending",
    "running": "running",
    "failed": "failed",
    "skipped": "skipped",
}


class Progress:
    """Shows every node's state: a rich live table on a terminal, one line per event otherwise."""

    def __init__(self, nodes: dict[str, str], enabled: bool = True, stream=None) -> None:
        self.stream = stream or sys.stderr
        self.enabled = enabled
        self.types = nodes
        self.state = dict.fromkeys(nodes, "pending")
        self.seconds: dict[str, float] = {}
        self.started: dict[str, float] = {}
        self.live = None
        if enabled and self.stream.isatty():
            from rich.console import Console
            from rich.live import Live

            self.live = Live(
                self._table(), console=Console(file=self.stream), refresh_per_second=4, transient=False
            )
            self.live.start()

    def _table(self):
        from rich.table import Table

        table = Table(box=None, show_header=True, header_style="bold")
        table.add_column("node")
        table.add_column("type", style="dim")
        table.add_column("state")
        table.add_column("s", justify="right")
        now = time.perf_counter()
        for node_id, state in self.state.items():
            if state == "running":
                seconds = f"{now - self.started[node_id]:.1f}"
            else:
                seconds = f"{self.seconds[node_id]:.2f}" if node_id in self.seconds else ""
            table.add_row(node_id, self.types[node_id], f"[{STYLES[state]}]{LABELS[state]}[/]", seconds)
        return table

    def update(self, node_id: str, state: str, seconds: float | None = None, note: str = "") -> None:
        self.state[node_id] = state
        if state == "running":
            self.started[node_id] = time.perf_counter()
        if seconds is not None:
            self.seconds[node_id] = seconds
        if self.live is not None:
            self.live.update(self._table())
        elif self.enabled and state != "running":
            timing = f" {seconds:.2f}s" if seconds is not None and state == "miss" else ""
            extra = f"  {note}" if note else ""
            print(f"  {LABELS[state]:<8} {node_id} ({self.types[node_id]}){timing}{extra}", file=self.stream)

    def message(self, line: str) -> None:
        """Print one line above the live table (or among the event lines); nothing when disabled."""
        if self.live is not None:
            from rich.markup import escape

            # markup stays on: the live table re-rendered with this print needs it
            self.live.console.print(escape(line), highlight=False)
        elif self.enabled:
            print(line, file=self.stream, flush=True)

    def close(self) -> None:
        if self.live is not None:
            self.live.update(self._table())
            self.live.stop()
