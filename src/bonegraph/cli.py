"""cli.py — ``bonegraph run | validate | explain | nodes | show | diff | cache | batch``.

Errors print one line (what, where, what to do) and exit 2 for user errors, 1 for a
failure inside a node; ``--debug`` adds the traceback.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import traceback
from pathlib import Path

from bonegraph.errors import BonegraphError, UserError
from bonegraph.termination import EXIT_CODE, Terminated, raise_on_sigterm


def _pairs(values: list[str], flag: str) -> dict[str, str]:
    out = {}
    for text in values or []:
        if "=" not in text:
            raise UserError(f"{flag} {text!r}: expected name=value")
        name, value = text.split("=", 1)
        out[name] = value
    return out


def _overrides(values: list[str]) -> dict[str, object]:
    from bonegraph.graph import parse_override

    out = {}
    for text in values or []:
        node_id, name, value = parse_override(text)
        out[f"{node_id}.{name}"] = value
    return out


def _load(args) -> object:
    from bonegraph.graph import load_graph

    return load_graph(Path(args.graph), _overrides(getattr(args, "set", [])))


def _cache_for(args, graph=None):
    from bonegraph.cache import Cache, default_cache_root

    if getattr(args, "cache_dir", None):
        return Cache(Path(args.cache_dir))
    source = (
        graph.source if graph is not None else (Path(args.graph) if getattr(args, "graph", None) else None)
    )
    return Cache(default_cache_root(source))


def cmd_run(args) -> int:
    from bonegraph.scheduler import Scheduler

    graph = _load(args)
    scheduler = Scheduler(
        graph, _cache_for(args, graph), executor=args.executor, jobs=args.jobs, progress=not args.quiet
    )
    if args.explain:
        return _print_explain(scheduler.explain(_pairs(args.input, "--input")))
    out = Path(args.out) if args.out else Path("out") / graph.name
    result = scheduler.run(out, _pairs(args.input, "--input"), tuple(args.force or ()), args.until)
    _after_run(result, out)
    failed = [(n, s) for n, s in result.states.items() if s.status == "failed"]
    if failed:
        node_id, state = failed[0]
        if args.debug and state.traceback:
            print(state.traceback, file=sys.stderr)
        print(
            f"bonegraph: error: node '{node_id}' ({graph.nodes[node_id].type}): {state.error}",
            file=sys.stderr,
        )
        return state.exit_code or 1
    counts = {s: sum(1 for n in result.manifest["nodes"] if n["status"] == s) for s in ("hit", "miss")}
    print(
        f"{graph.name}: {counts['miss']} computed, {counts['hit']} cached, "
        f"{result.manifest['seconds']:.2f} s -> {out}/manifest.json"
    )
    return 0


def _after_run(result, out: Path) -> None:
    """After a successful run: print the nodes' warnings and the summary table, add the run
    section to report.html."""
    if not result.ok:
        return
    from bonegraph.summary import print_run_summary, run_warnings

    for line in run_warnings(result):
        print(f"bonegraph: warning: {line}", file=sys.stderr)
    print_run_summary(out)
    report = out / "report.html"
    if report.is_file():
        from bonegraph.report.html import add_run_section

        staged = report.with_name(f".{report.name}.tmp")
        staged.write_text(add_run_section(report.read_text(), result.manifest))
        os.replace(staged, report)
        print(f"report: {report.resolve()}")


def _print_explain(rows: list[dict]) -> int:
    for row in rows:
        detail = "" if row["status"] == "hit" else "  <- " + ", ".join(row["changed"])
        print(f"  {row['status']:<5} {row['node']}{detail}")
    return 0


def cmd_explain(args) -> int:
    from bonegraph.scheduler import Scheduler

    graph = _load(args)
    scheduler = Scheduler(graph, _cache_for(args, graph), executor="serial", progress=False)
    return _print_explain(scheduler.explain(_pairs(args.input, "--input")))


def cmd_validate(args) -> int:
    graph = _load(args)
    print(f"{args.graph}: valid ({len(graph.nodes)} nodes, outputs: {', '.join(graph.outputs) or 'none'})")
    return 0


def cmd_nodes(args) -> int:
    from bonegraph.params import params_doc
    from bonegraph.registry import catalogue, unknown_type_hint

    nodes = catalogue()
    if args.type:
        spec = nodes.get(args.type)
        if spec is None:
            raise UserError(unknown_type_hint(args.type))
        doc = {
            "type": spec.type,
            "version": spec.version,
            "interface": spec.interface,
            "package": spec.package,
            "description": spec.description,
            "inputs": {p.name: {"types": p.type_names, "optional": p.optional} for p in spec.inputs.values()},
            "outputs": {p.name: p.type_names for p in spec.outputs.values()},
            "params": params_doc(spec.params),
            "libraries": spec.library_versions(),
        }
        if args.json:
            print(json.dumps(doc, indent=2, default=str))
            return 0
        print(f"{spec.type}  v{spec.version}" + (f"  (interface {spec.interface})" if spec.interface else ""))
        print(f"  {spec.description}")
        print(
            "  inputs:  "
            + ", ".join(f"{n}: {v['types']}{'?' if v['optional'] else ''}" for n, v in doc["inputs"].items())
        )
        print("  outputs: " + ", ".join(f"{n}: {t}" for n, t in doc["outputs"].items()))
        print("  params:")
        for p in doc["params"]:
            unit = f" [{p['unit']}]" if p["unit"] else ""
            bounds = " ".join(f"{k}={v}" for k, v in p["bounds"].items())
            print(f"    {p['name']}: {p['type']} = {p['default']!r}{unit} {bounds}  {p['description']}")
        return 0
    if args.json:
        print(
            json.dumps(
                {
                    t: {
                        "version": s.version,
                        "interface": s.interface,
                        "summary": s.description.split("\n")[0],
                    }
                    for t, s in nodes.items()
                },
                indent=2,
            )
        )
        return 0
    width = max((len(t) for t in nodes), default=10)
    for type_name, spec in nodes.items():
        print(
            f"{type_name:<{width}}  v{spec.version}  {spec.description.splitlines()[0] if spec.description else ''}"
        )
    return 0


def cmd_show(args) -> int:
    from bonegraph.show import graph_dot, graph_text, write_png

    graph = _load(args)
    if args.dot:
        Path(args.dot).write_text(graph_dot(graph))
        print(f"wrote {args.dot}")
    if args.png:
        write_png(graph, Path(args.png))
        print(f"wrote {args.png}")
    if not (args.dot or args.png):
        print(graph_text(graph))
    return 0


def cmd_diff(args) -> int:
    from bonegraph.graph import load_graph
    from bonegraph.show import graph_diff

    lines = graph_diff(load_graph(Path(args.a)), load_graph(Path(args.b)))
    print("\n".join(lines) if lines else "no differences")
    return 0


def cmd_cache(args) -> int:
    cache = _cache_for(args)
    if args.action == "ls":
        records = cache.records() if cache.root.exists() else []
        for record in records:
            print(
                f"{record.key[:16]}  {record.node_type:<28} {record.seconds:8.2f}s  {len(record.outputs)} outputs"
            )
        print(f"{len(records)} entries in {cache.root}")
    elif args.action == "verify":
        problems = cache.verify() if cache.root.exists() else []
        for line in problems:
            print(line)
        print(f"{cache.root}: " + ("clean" if not problems else f"{len(problems)} problems fixed"))
        return 1 if problems else 0
    elif args.action == "gc":
        removed = cache.gc() if cache.root.exists() else {}
        print(f"{cache.root}: removed " + ", ".join(f"{v} {k}" for k, v in removed.items()))
    elif args.action == "clear":
        cache.clear()
        print(f"{cache.root}: cleared")
    return 0


def cmd_batch(args) -> int:
    """Print one line per case and exit 1 if any case failed."""
    from bonegraph.batch import batch

    rows = batch(
        Path(args.graph),
        args.cases,
        Path(args.out),
        args.executor,
        args.scheduler_address,
        args.workers,
        _overrides(args.set),
        Path(args.cache_dir) if args.cache_dir else None,
    )
    for row in rows:
        note = f"  {row['error']}" if row["error"] else ""
        print(
            f"  {row['status']:<6} {row['case']:<20} {row['seconds']:7.2f}s "
            f"({row['computed']} computed, {row['cached']} cached){note}"
        )
    failed = sum(row["status"] != "ok" for row in rows)
    print(f"{len(rows) - failed}/{len(rows)} cases ok -> {Path(args.out) / 'batch_summary.csv'}")
    return 1 if failed else 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="bonegraph", description=__doc__.split("\n")[0])
    parser.add_argument("--debug", action="store_true", help="show tracebacks")
    sub = parser.add_subparsers(dest="command", required=True)

    def graph_command(name: str, help_text: str):
        p = sub.add_parser(name, help=help_text)
        p.add_argument("graph", help="graph JSON file")
        p.add_argument("--set", action="append", default=[], metavar="NODE.PARAM=VALUE")
        p.add_argument("--input", action="append", default=[], metavar="NAME=PATH")
        p.add_argument(
            "--cache-dir", help="cache folder (default $BONEGRAPH_CACHE or .bonegraph-cache beside the graph)"
        )
        p.add_argument("--debug", action="store_true", default=argparse.SUPPRESS, help="show tracebacks")
        return p

    p = graph_command("run", "run a graph")
    p.add_argument("--out", help="output folder (default out/<graph name>)")
    p.add_argument("--executor", default="pool", choices=["pool", "serial"])
    p.add_argument("--jobs", type=int, default=None, help="worker processes (default: cores)")
    p.add_argument("--force", action="append", metavar="NODE", help="recompute NODE and its descendants")
    p.add_argument("--until", metavar="NODE", help="run only NODE and what it needs")
    p.add_argument("--explain", action="store_true", help="say what would rerun and why, run nothing")
    p.add_argument("--quiet", action="store_true", help="no progress display")
    p.set_defaults(func=cmd_run)
    graph_command("validate", "check a graph file").set_defaults(func=cmd_validate)
    graph_command("explain", "per node: hit or miss, and which key component changed").set_defaults(
        func=cmd_explain
    )
    p = graph_command("show", "print the DAG, or write it as Graphviz dot / PNG")
    p.add_argument("--dot", metavar="FILE")
    p.add_argument("--png", metavar="FILE")
    p.set_defaults(func=cmd_show)
    p = sub.add_parser("diff", help="nodes and params that differ between two graphs (after extends)")
    p.add_argument("a")
    p.add_argument("b")
    p.set_defaults(func=cmd_diff)
    p = sub.add_parser("nodes", help="list the node catalogue, or show one node type")
    p.add_argument("type", nargs="?")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_nodes)
    p = sub.add_parser("cache", help="inspect or maintain the cache")
    p.add_argument("action", choices=["ls", "verify", "gc", "clear"])
    p.add_argument("--cache-dir")
    p.add_argument("--graph", help="use the cache beside this graph file")
    p.set_defaults(func=cmd_cache)
    p = sub.add_parser("batch", help="run one graph over many cases (local or Dask)")
    p.add_argument("graph")
    p.add_argument("--cases", required=True, help="cases CSV (case,<input>...) or a folder glob")
    p.add_argument("--out", required=True)
    p.add_argument("--executor", default="local", choices=["local", "dask"])
    p.add_argument("--scheduler-address", help="tcp://host:port of a Dask scheduler")
    p.add_argument("--workers", type=int, default=2, help="LocalCluster workers when no address is given")
    p.add_argument("--set", action="append", default=[])
    p.add_argument("--cache-dir")
    p.set_defaults(func=cmd_batch)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    debug = args.debug
    raise_on_sigterm()
    try:
        return args.func(args)
    except BonegraphError as exc:
        print(f"bonegraph: error: {exc}", file=sys.stderr)
        if debug:
            traceback.print_exc()
        return exc.exit_code
    except KeyboardInterrupt:
        print("bonegraph: interrupted", file=sys.stderr)
        return 130
    except Terminated:
        print("bonegraph: terminated (SIGTERM): workers stopped, finished nodes stay cached", file=sys.stderr)
        return EXIT_CODE
    except BrokenPipeError:  # output piped into `head` and closed: not an error
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
