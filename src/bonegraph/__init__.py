"""bonegraph — CT of a fractured bone to printable fragment models, as a cached JSON graph.

Python API: ``load_graph(path)`` and ``run(graph, overrides=..., inputs=..., out=...)``.
"""

__version__ = "0.1.0"

__all__ = ["__version__"]
