"""bonegraph — CT of a fractured bone to printable fragment models, as a cached JSON graph.

Python API::

    import bonegraph
    graph = bonegraph.load_graph("graphs/demo.json", overrides={"remove.clearance_mm": 0.3})
    result = bonegraph.run(graph, out="out/demo")
    result.manifest["nodes"], result.outputs["report"]
"""

from bonegraph.errors import BonegraphError
from bonegraph.graph import load_graph
from bonegraph.scheduler import RunResult, run

__version__ = "0.1.0"

__all__ = ["BonegraphError", "RunResult", "__version__", "load_graph", "run"]
