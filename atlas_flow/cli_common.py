"""What the ``atlas-flow`` commands share: loading a graph file with its problems printed one a
line, and the options and session of a tool that joins a running graph (``topics``, ``echo``,
``hz``, ``pub``, ``top``, ``task``). The command modules (:mod:`.cli`, :mod:`.top`, plug-ins)
import it; it imports none of them."""

from __future__ import annotations

import argparse
import sys
from typing import Any, Callable

# the runtime's modules are imported where they are used: ``atlas-flow run`` imports this module
# before it starts the graph's zygote (cli.main), and every import before that delays it


def load_or_report(
    path: str, overrides: list[str] | None = None, import_operators: bool = True, machine: str | None = None
):
    """The graph spec, or None after printing each problem (``FILE:LINE:COL: ...``) and their count.
    ``import_operators=False``: the graph's shape only (tools that only talk to a running graph
    need no operator classes, and importing them all takes seconds: torch, MuJoCo, models).
    ``machine``: only that machine's operators are imported (see :func:`atlas_flow.graph.load_graph`)."""
    from .graph import GraphError, load_graph

    try:
        return load_graph(path, overrides, import_operators=import_operators, machine=machine)
    except GraphError as e:
        for p in e.problems:
            print(p, file=sys.stderr)
        n = len(e.problems)
        print(f"{path}: {n} problem{'s' if n != 1 else ''}", file=sys.stderr)
        return None


def join_run(ep, graph: str, run: str | None, wait_s: float = 5.0, what: str = "atlas-flow") -> Any:
    """``ep`` in the key space of run ``run`` (``-``: none, the bare ``atlas/...`` keys), or of
    the one live run of ``graph`` it can reach; exits with one line when there is none or several."""
    from .transport import RunNotFound, find_run, run_namespace

    if run == "-":
        ep.namespace = None
        return ep
    try:
        ep.namespace = run_namespace(run if run else find_run(ep, graph, wait_s))
    except (RunNotFound, ValueError) as e:
        print(f"{what}: {e}", file=sys.stderr)
        raise SystemExit(2) from None
    return ep


def connect_tool(args: argparse.Namespace):
    """(session, graph name) for a CLI tool: from --graph FILE or --connect ENDPOINT, in the
    run given by --run or else the one live run of that graph."""
    from .graph import endpoints_for
    from .transport import Endpoints, open_session

    run, wait_s = getattr(args, "run", None), getattr(args, "run_wait", 5.0)
    what = f"atlas-flow {getattr(args, 'command', '')}".rstrip()
    if getattr(args, "graph", None):
        spec = load_or_report(args.graph, import_operators=False)
        if spec is None:
            raise SystemExit(2)
        ep = endpoints_for(spec, getattr(args, "machine", None), role="tool", connect=args.connect or None)
        if any(e.split("#", 1)[0].endswith(":auto") for e in ep.connect):
            print(
                f"{what}: {args.graph} listens on a port chosen at start (listen: auto): give --connect "
                "tcp/HOST:PORT as the launcher printed it",
                file=sys.stderr,
            )
            raise SystemExit(2)
        return open_session(join_run(ep, spec.name, run, wait_s, what)), spec.name
    connect = args.connect or ["tcp/127.0.0.1:7447"]
    graph = args.name or "*"
    return open_session(join_run(Endpoints(connect=connect), graph, run, wait_s, what)), graph


def tool_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--graph", "-g", help="graph file (for its name and network settings)")
    p.add_argument("--connect", "-c", action="append", help="zenoh endpoint of the running graph")
    p.add_argument("--name", help="graph name (with --connect; default: any)")
    p.add_argument("--machine", help="machine of the graph whose endpoints to use")
    p.add_argument(
        "--run",
        help="the run to join (its name as `atlas-flow run` printed it; '-': no run, bare atlas/... keys); "
        "default: the one live run of the graph",
    )
    p.add_argument("--run-wait", type=float, default=5.0, help="seconds to wait for a live run to appear")


def plugin_main(register: Callable[[Any], None], argv: list[str] | None = None) -> int:
    """The stand-alone entry of a command plug-in (``python -m PACKAGE.cli ...``): its
    ``register(subparsers)`` sub-commands, parsed as ``atlas-flow`` parses them."""
    ap = argparse.ArgumentParser(prog="atlas-flow")
    register(ap.add_subparsers(dest="command", required=True))
    args = ap.parse_args(argv)
    return int(args.func(args) or 0)
