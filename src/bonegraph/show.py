"""show.py — a graph as text, Graphviz dot or PNG, and the differences between two graphs."""

from __future__ import annotations

from pathlib import Path

from bonegraph.graph import Graph


def graph_text(graph: Graph) -> str:
    """One line per node in run order: id, type, and where each input comes from."""
    lines = [f"{graph.name}: {graph.description}".rstrip(": ")]
    for name, decl in graph.inputs.items():
        lines.append(f"  input  ${name}  ({decl['type']}) {decl['description']}".rstrip())
    for node_id in graph.order():
        decl = graph.nodes[node_id]
        wires = ", ".join(f"{port}<-{wire}" for port, wire in decl.inputs.items())
        lines.append(f"  node   {node_id} [{decl.type}]  {wires}")
    for name, ref in graph.outputs.items():
        lines.append(f"  output {name} <- {ref}")
    return "\n".join(lines)


def graph_dot(graph: Graph) -> str:
    """Graphviz dot text of the DAG (graph inputs as ellipses, nodes as boxes)."""
    lines = [f'digraph "{graph.name}" {{', "  rankdir=LR;", "  node [shape=box, fontname=Helvetica];"]
    for name in graph.inputs:
        lines.append(f'  "$inputs.{name}" [shape=ellipse, label="{name}"];')
    for node_id, decl in graph.nodes.items():
        lines.append(f'  "{node_id}" [label="{node_id}\\n{decl.type}"];')
        for port, wire in decl.inputs.items():
            head, _, tail = wire.partition(".")
            source = wire if head == "$inputs" else head
            label = port if head == "$inputs" else f"{tail} -> {port}"
            lines.append(f'  "{source}" -> "{node_id}" [label="{label}", fontsize=9];')
    lines.append("}")
    return "\n".join(lines) + "\n"


def write_png(graph: Graph, path: Path) -> None:
    """Render the DAG with matplotlib (layered left-to-right layout, no Graphviz needed)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import networkx as nx

    dag = graph.dag.copy()
    for layer, nodes in enumerate(nx.topological_generations(dag)):
        for node_id in nodes:
            dag.nodes[node_id]["layer"] = layer
    positions = nx.multipartite_layout(dag, subset_key="layer")
    labels = {n: f"{n}\n{graph.nodes[n].type}" for n in dag}
    width = max(6, 2.2 * (max(nx.get_node_attributes(dag, "layer").values(), default=0) + 1))
    figure, axes = plt.subplots(figsize=(width, 4))
    nx.draw_networkx(
        dag,
        positions,
        ax=axes,
        labels=labels,
        node_shape="s",
        node_color="#dde8f5",
        node_size=2600,
        font_size=7,
        arrows=True,
    )
    axes.set_axis_off()
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def graph_diff(a: Graph, b: Graph) -> list[str]:
    """Lines naming nodes added/removed, type changes and param changes (defaults resolved)."""
    lines = []
    for node_id in sorted(set(a.nodes) | set(b.nodes)):
        left, right = a.nodes.get(node_id), b.nodes.get(node_id)
        if left is None:
            lines.append(f"+ {node_id} [{right.type}]")
            continue
        if right is None:
            lines.append(f"- {node_id} [{left.type}]")
            continue
        if left.type != right.type:
            lines.append(f"~ {node_id}.type: {left.type} -> {right.type}")
        pa, pb = left.params.model_dump(mode="json"), right.params.model_dump(mode="json")
        for name in sorted(set(pa) | set(pb)):
            if pa.get(name) != pb.get(name):
                lines.append(f"~ {node_id}.params.{name}: {pa.get(name)!r} -> {pb.get(name)!r}")
        if left.inputs != right.inputs:
            lines.append(f"~ {node_id}.inputs: {left.inputs} -> {right.inputs}")
    for name in sorted(set(a.outputs) | set(b.outputs)):
        if a.outputs.get(name) != b.outputs.get(name):
            lines.append(f"~ outputs.{name}: {a.outputs.get(name)} -> {b.outputs.get(name)}")
    return lines
