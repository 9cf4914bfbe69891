"""``dgmem graph stats|nodes|edges|node|path|render``: query a running stack's graph over
Zenoh (JSON on stdout)."""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from dgmem.cli.options import EXIT_FAILURE, Parser, add_config_args, stack_config
from dgmem.common.errors import InvalidInput

QUERIES = (("stats", "graph statistics"), ("nodes", "all nodes"), ("edges", "all edges"),
           ("node", "one node's image and pose"), ("path", "BFS path between two nodes"),
           ("render", "draw the graph as a PNG"))


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Register ``graph`` and one subcommand per query."""
    gr = sub.add_parser("graph", help="query a running stack's graph over Zenoh")
    gr_sub = gr.add_subparsers(dest="graph_command", required=True, parser_class=Parser)
    for gname, ghelp in QUERIES:
        gp = gr_sub.add_parser(gname, help=ghelp)
        if gname == "node":
            gp.add_argument("id", type=int)
            gp.add_argument("--out", required=True, metavar="FILE", help="JPEG to write")
        if gname == "path":
            gp.add_argument("a", type=int)
            gp.add_argument("b", type=int)
        if gname == "render":
            gp.add_argument("--out", required=True, metavar="PNG")
        gp.add_argument("--connect", default=None, metavar="ENDPOINT")
        gp.add_argument("--namespace", default=None)
        gp.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for a reply")
        add_config_args(gp)
        gp.set_defaults(func=cmd_graph)


def cmd_graph(args: argparse.Namespace) -> int:
    """One query; ``render`` asks for nodes and edges and draws them. No stack answering
    is one line and exit 1 (the command was fine; nothing was there to answer it)."""
    cfg = stack_config(args)
    from dgmem.ops.graph_client import NoStack, ask
    params: dict[str, object] = {}
    name = args.graph_command
    if name == "node":
        params = {"id": args.id}
    elif name == "path":
        params = {"a": args.a, "b": args.b}
    query = "nodes" if name == "render" else name
    try:
        answer = ask(cfg, query, params, args.connect, args.timeout)
        if name == "render":
            edges = ask(cfg, "edges", {}, args.connect, args.timeout)["edges"]
    except NoStack as exc:
        sys.stderr.write(f"dgmem: {exc}\n")
        return EXIT_FAILURE
    if name == "node":
        jpeg = answer.pop("jpeg", b"")
        if not jpeg:
            raise InvalidInput(f"node {args.id} has no stored image")
        Path(args.out).write_bytes(jpeg)
        answer["image"] = args.out
    if name == "render":
        from dgmem.tools.plots import render_graph
        render_graph(answer["nodes"], edges, Path(args.out))
        answer = {"nodes": len(answer["nodes"]), "edges": len(edges), "image": args.out}
    print(json.dumps(answer))
    return 0
